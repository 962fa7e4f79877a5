# preset=paper: Table 1's budget and sizes on all four scenarios (1.6 M frames per cell = 4 000
# episodes x 400 decisions; 256 hidden units, batch 256, buffer 1e6, lr 1e-3, gamma 0.95, tau 0.01)
# with an update ratio that learns: the project's default of 32 updates per 1 024 frames (50 000
# updates per cell), not Table 1's one update per 400 frames (4 000 updates: preset=paper_literal,
# which did not learn). The ratio is PROVISIONAL until the update-ratio measurement of issue 19 is
# in docs/benchmark.md. SDA-MARL cells take its own preset=paper (recipes/sdamarl_paper.yaml: Table
# 1's diffusion model sizes and its literal reading item by item) at this ratio. Every cell also
# takes the paper's world as printed (eq_col's printed form, eq1's exact sonar) and its uniform
# replay (Alg. 3 line 2: the paper never mentions prioritised replay), and the off-policy baselines
# MADDPG's per-agent critics (network.share_critic=false; MAPPO and MA-A3C keep their shared value
# network). For a GPU machine or a Ray cluster (runner=ray runner.address=...).
preset: paper
scenarios: [2v1, 4v2, 6v2, 8v3]
study_scenarios:
  diffusion_steps: null  # every scenario
  ablation: [4v2, 8v3]   # Fig. 5
total_frames: 1600000
evaluations: 10
checkpoints: 10
overrides:
  - device=cuda
  - collector.num_envs=400
  - network.actor_hidden=256
  - network.critic_hidden=256
  - algo.lr=1.0e-3
  - algo.gamma=0.95
  - algo.tau=0.01
  - algo.batch_size=256
  - algo.min_buffer=4000
  - algo.update_interval=1024  # provisional (see above); after SDA-MARL's preset=paper, so it wins there too
  - algo.updates_per_step=32
  - replay.capacity=1000000
  - explore.anneal_frames=1200000
  - replay.alpha=0.0                      # Alg. 3 line 2: uniform draws
  - env.reward.collision_form=printed     # eq_col as printed
  - env.sonar.measurement_noise=false     # eq1: detection only, contacts seen exactly
  - env.sonar.fluctuation_db=0.0          # eq1: no scintillation
algorithm_overrides:
  sdamarl: [preset=paper]
  maddpg: [collector.frames_per_batch=4000, network.share_critic=false]  # 10 decisions of the 400 worlds per batch
  matd3: [collector.frames_per_batch=4000, network.share_critic=false]
  masac: [collector.frames_per_batch=4000, network.share_critic=false]
  maac: [collector.frames_per_batch=4000, network.share_critic=false]
  dsbm: [collector.frames_per_batch=4000, network.share_critic=false]
  mappo: [collector.frames_per_batch=4000]
  ma_a3c: [collector.num_envs=64]  # worlds per worker: its 320-frame fragments
runner:
  workers: 1
  threads: null
groups:
  # w/o supervision has no labels, so no source-1 rows in B for Alg. 3 line 17: its diffusion agents
  # learn from the whole of B (algo.diffusion_batch=null), the one reading that trains them at all
  sdamarl_no_supervision: {label: w/o supervision, algorithm: sdamarl, overrides: [algo.supervised=false, algo.bc_ratio=null, algo.diffusion_batch=null]}
