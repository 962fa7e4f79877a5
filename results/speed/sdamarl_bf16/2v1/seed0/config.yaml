algorithm: sdamarl
seed: 0
device: cpu
threads: 1
compile: false
compile_mode: default
precision: bf16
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
  eps_hidden: 64
  eps_depth: 2
  share_eps: true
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
  base: twin
  diffusion: true
  supervised: true
  harvest: diffusion
  diffusion_lr: null
  policy_delay: null
  diffusion_interval: 4
  target_policy_noise: null
  target_noise_clip: null
  q_head: first
  bc_weight: 0.1
  bc_target: stored
  bc_ratio: 0.33
  bc_ratio_horizon: 10
  bc_ratio_interval: 4
  bc_ratio_batch: 256
  bc_filter: false
  eta: 1.0
  diffusion_steps: 5
  schedule: vp
  grad_steps: 1
  num_candidates: 4
  candidate_sampler: ddim
  candidate_steps: 2
  bc_sampler: ddim
  bc_steps: 2
  ema_decay: 0.995
  ema_interval: 5
  ema_start: 200
  ema_horizon: null
  critic_batch: replay
  actor_batch_priorities: false
  diffusion_batch: null
  diffusion_priorities: false
  actor_loss: bc_regularised
  critic_loss: twin_q
  diffusion_loss: diffusion_ql
  diffusion_critic_loss: twin_q_max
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
harvest:
  num_envs: 32
  frames_per_batch: 256
  in_budget: true
  interval: 1
  store: labelled
  sigma: 0.1
  sampler: ddpm
  steps: null
labels:
  eps_min: 2.0
  theta_threshold_deg: 30.0
  min_ratio: 0.3333333333333333
  drift_correction: true
  hold: false
  hold_threshold: 0.08
diagnostics:
  interval: 4
  batch_size: 256
