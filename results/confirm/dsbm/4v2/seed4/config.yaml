algorithm: dsbm
seed: 4
device: cpu
threads: 1
compile: false
compile_mode: default
out_dir: null
resume: null
stop_at: null
env:
  scenario: 4v2
  max_steps: 400
  compile_physics: auto
  assignment: asma
collector:
  num_envs: 128
  frames_per_batch: 1024
  total_frames: 768000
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
  attention:
    gate: learned
    heads: 4
    gate_init: 0.5
    ramp_start: 0
    ramp_frames: 100000
    gate_from: 0.0
    gate_to: 1.0
  resampling:
    switch: true
    start: prioritised
    patience: 20
    min_delta: 0.0
  shaping:
    weight: 1.0
    frames: 100000
    apply: sample
replay:
  capacity: 300000
  source1_capacity: 150000
  alpha: 0.6
  beta: 0.4
  beta_end: 1.0
eval:
  interval: 96000
  episodes: 128
  seed: 1000003
  threshold: 0.08
  video: false
  video_fps: 20
checkpoint:
  interval: 192000
logger:
  backend:
  - csv
  project: sdamarl
  progress: false
