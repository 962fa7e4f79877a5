# preset=paper: Table 1's budget (4000 episodes x 400 decisions) and sizes on all four scenarios, for
# a GPU machine or a Ray cluster (runner=ray runner.address=...). SDA-MARL cells take its own
# preset=paper (recipes/sdamarl_paper.yaml); the others get Table 1's shared hyper-parameters.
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
  - replay.capacity=1000000
  - explore.anneal_frames=1200000
algorithm_overrides:
  sdamarl: [preset=paper]
  maddpg: [collector.frames_per_batch=4000, algo.update_interval=400, algo.updates_per_step=1]
  matd3: [collector.frames_per_batch=4000, algo.update_interval=400, algo.updates_per_step=1]
  masac: [collector.frames_per_batch=4000, algo.update_interval=400, algo.updates_per_step=1]
  maac: [collector.frames_per_batch=4000, algo.update_interval=400, algo.updates_per_step=1]
  dsbm: [collector.frames_per_batch=4000, algo.update_interval=400, algo.updates_per_step=1]
  mappo: [collector.frames_per_batch=4000]
  ma_a3c: [collector.num_envs=64]  # worlds per worker: its 320-frame fragments
runner:
  workers: 1
  threads: null
