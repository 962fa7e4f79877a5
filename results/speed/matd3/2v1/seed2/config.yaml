algorithm: matd3
seed: 2
device: cpu
threads: 1
compile: false
compile_mode: default
precision: fp32
out_dir: null
resume: null
stop_at: null
env:
  scenario: 2v1
  max_steps: 400
  compile_physics: auto
collector:
  num_envs: 128
  frames_per_batch: 1024
  total_frames: 480000
explore:
  sigma_init: 0.3
  sigma_end: 0.05
  anneal_frames: 400000
network:
  actor_hidden: 128
  actor_depth: 2
  share_actor: false
  critic_hidden: 128
  critic_depth: 2
  share_critic: true
algo:
  gamma: 0.95
  tau: 0.01
  lr: 0.001
  actor_lr: null
  critic_lr: null
  lr_scale: 1.0
  batch_size: 512
  min_buffer: 4000
  update_interval: 1024
  updates_per_step: 32
  grad_clip: null
  loss_function: l2
  loss: null
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
replay:
  capacity: 300000
  source1_capacity: 150000
  alpha: 0.6
  beta: 0.4
  beta_end: 1.0
eval:
  interval: 60000
  episodes: 128
  seed: 1000003
  threshold: 0.08
  video: false
  video_fps: 20
checkpoint:
  interval: 120000
logger:
  backend:
  - csv
  project: sdamarl
  progress: false
