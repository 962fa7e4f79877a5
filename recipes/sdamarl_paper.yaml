# preset=paper: the budget and hyper-parameters of Table 1 (a GPU job, not a CPU one).
# Table 1: 4000 episodes x 400 steps, lr 1e-3, gamma 0.95, tau 1e-2, batch 256, buffer 1e6,
# update interval 400, minimal buffer 4000, 256 hidden neurons. What Table 1 leaves open keeps the
# CPU default, except the diffusion agents, which get the full model of the paper back.
device: cuda
collector:
  num_envs: 400
  frames_per_batch: 4000
  total_frames: 1600000  # 4000 episodes x 400 steps
explore:
  anneal_frames: 1200000
network:
  actor_hidden: 256
  critic_hidden: 256
  eps_hidden: 256
  eps_depth: 3
  share_eps: false       # one diffusion model per AUV
algo:
  base: maddpg             # Alg. 3 line 1: "the MADDPG model" (the default is line 15's twin critics)
  bc_target: diffusion     # clone a_diff, sampled from the EMA diffusion policy (the default: the stored actions)
  bc_ratio: null           # λ = bc_weight throughout (the paper names no weight; the default moves λ to hold ‖g_BC‖/‖g_Q‖)
  gamma: 0.95
  tau: 0.01
  lr: 1.0e-3
  batch_size: 256
  min_buffer: 4000
  update_interval: 400
  updates_per_step: 1
  diffusion_interval: 1
  grad_steps: null
  num_candidates: 10
  candidate_sampler: ddpm  # Step 2: ancestral DDPM over all T steps for the eq29 candidates ...
  candidate_steps: null
  bc_sampler: ddpm         # ... and for the BC target a_diff of the DDPG actor
  bc_steps: null
  ema_start: 1000
harvest:                   # the CPU default's ratio: 1 harvest frame per 4 behaviour frames
  num_envs: 100
  frames_per_batch: 1000
  sampler: ddpm
  steps: null
replay:
  capacity: 1000000
  source1_capacity: 1000000
eval:
  interval: 160000
  episodes: 128
checkpoint:
  interval: 160000
