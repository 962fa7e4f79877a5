# Shared defaults of every recipe (recipes/<algorithm>.yaml holds only what differs, plus the
# algorithm's own keys). Overrides: python recipes/<algorithm>.py key=value ...
algorithm: null          # the algorithm of the recipe (its registry name), set from the recipe
seed: 0
device: cpu
threads: null            # torch.set_num_threads; null keeps torch's default
compile: false           # torch.compile each update step's loss forward (its backward too); docs/performance.md
compile_mode: default    # with compile=true: default | reduce-overhead (CUDA graphs on a GPU) | max-autotune | max-autotune-no-cudagraphs
precision: fp32          # fp32 | bf16: every update's loss forward under bf16 autocast, fp32 weights and Adam (docs/performance.md)
update_path: fast        # fast | module: off-policy losses as plain tensor ops over the loss module's weights (sdamarl/tensor_losses.py), or TorchRL's module forward (docs/performance.md)
out_dir: null            # default: runs/<algorithm>-<scenario>-<time>
resume: null             # a run folder: continue from its last checkpoint
stop_at: null            # frames: checkpoint and stop there, as if interrupted (resume later)
env:                     # scenario + any AUVTrackingEnv keyword, e.g. env.current_strength=0.5
  scenario: 2v1          # 2v1 | 4v2 | 6v2 | 8v3
  max_steps: 400         # decisions per episode (L_e)
  compile_physics: auto  # torch.compile the physics from 32 worlds (true | false | auto): ~5 s compile, then 2-5x faster
collector:
  num_envs: 128          # worlds stepped together
  frames_per_batch: 1024 # world-steps per collected batch (a multiple of num_envs)
  total_frames: 512000   # world-steps of training (one frame = one decision of one world)
explore:                 # Gaussian noise on the deterministic actions, annealed linearly per batch
  sigma_init: 0.3
  sigma_end: 0.05
  anneal_frames: 400000
network:
  actor_hidden: 128
  actor_depth: 2
  share_actor: false     # one actor network per AUV
  critic_hidden: 128
  critic_depth: 2
  share_critic: true     # centralised ego-first critic, shared parameters
algo:
  gamma: 0.95
  tau: 0.01
  lr: 1.0e-3
  actor_lr: null         # null = lr
  critic_lr: null
  lr_scale: 1.0          # multiplies every learning rate above and the algorithm's own (the tuning sweep's knob)
  batch_size: 512
  min_buffer: 4000       # S_min: transitions before the first update
  update_interval: 1024  # I_update: behaviour frames between update rounds
  updates_per_step: 32   # gradient updates per round
  grad_clip: null
  loss_function: l2      # l2 | l1 | smooth_l1
replay:
  capacity: 300000       # source-0 partition
  source1_capacity: 150000
  alpha: 0.6             # priority exponent (Schaul et al. 2016); 0 = uniform replay
  beta: 0.4              # importance-weight exponent at the start ...
  beta_end: 1.0          # ... annealed linearly to this over collector.total_frames
eval:
  interval: 51200        # frames between evaluations (and one at the end)
  episodes: 128          # worlds, one full episode each, deterministic policy
  seed: 1000003
  threshold: 0.08
  video: false           # true: film world 0 of each evaluation into <run>/videos/, TensorBoard, W&B (docs/rendering.md; 5-15 % of a run's time)
  video_fps: 20          # frames per second of the video (one frame per decision)
checkpoint:
  interval: 102400       # frames between checkpoints (and one at the end)
logger:
  backend: [csv, tensorboard]   # any of csv | tensorboard | wandb (offline) | none
  project: sdamarl
  progress: true         # tqdm progress bar
