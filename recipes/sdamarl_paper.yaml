# preset=paper: the budget and hyper-parameters of Table 1 (a GPU job, not a CPU one).
device: cuda
collector:
  num_envs: 400
  frames_per_batch: 4000
  total_frames: 1600000  # 4000 episodes x 400 steps
explore:
  sigma_init: 0.5
  sigma_end: 0.05
  anneal_frames: 1200000
network:
  actor_hidden: 256
  critic_hidden: 256
  eps_hidden: 256
algo:
  gamma: 0.95
  tau: 0.01
  lr: 1.0e-3
  batch_size: 256
  min_buffer: 4000
  update_interval: 400
  updates_per_step: 1
replay:
  capacity: 1000000
  source1_capacity: 1000000
eval:
  interval: 160000
  episodes: 64
checkpoint:
  interval: 160000
