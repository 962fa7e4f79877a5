# preset=smoke: every group on 2v1, one seed, a few seconds per cell (the CI test of the pipeline).
# No ledger: a smoke run leaves the committed results/ alone (ledger=<folder> writes one, as the
# test fixture tests/fixtures/ledger/ was made).
preset: smoke
ledger: null
scenarios: [2v1]
seeds: [0]
total_frames: 400
evaluations: 2
checkpoints: 1
study_scenarios:
  diffusion_steps: [2v1]
  ablation: [2v1]
overrides:               # TINY worlds and networks (tests/recipe_runs.py)
  - env.max_steps=20
  - env.compile_physics=false
  - env.n_obstacles=1
  - collector.num_envs=4
  - collector.frames_per_batch=40
  - explore.anneal_frames=200
  - network.actor_hidden=16
  - network.critic_hidden=16
  - algo.batch_size=32
  - algo.min_buffer=80
  - algo.update_interval=40
  - algo.updates_per_step=2
  - replay.capacity=2000
  - replay.source1_capacity=1000
  - eval.episodes=2
algorithm_overrides:     # keys only some recipes have
  sdamarl: [harvest.num_envs=4, harvest.frames_per_batch=40]
robustness:
  current: [0.0, 1.0, 3.0]
  sonar_noise: [2.0]
  episodes: 2
phases:
  group: sdamarl
  scenario: 2v1
