# preset=paper: the paper's literal reading, item by item (a GPU job, not a CPU one). Every key
# below is what paper/sda-marl.tex says; tests/test_paper_preset.py checks each against the paper's
# label, and docs/departures.md lists where the default differs and why. What the paper leaves open
# keeps the CPU default, except the diffusion agents, which get the full model of the paper back.
# Not literal, because it cannot be: Table 1's 400 steps of 0.1 s are 40 s, too short to close a 2 km
# ring; the nearest reading keeps 0.1 s as the physics step and makes each of the 400 decisions 80 of
# them (env.substeps, 8 s; docs/departures.md, "World").
device: cuda
collector:
  num_envs: 400
  frames_per_batch: 4000
  total_frames: 1600000  # Table 1: N_E = 4000 episodes x L_e = 400 steps of the DDPG agents (harvest on top)
explore:
  anneal_frames: 1200000
env:
  reward:
    collision_form: printed  # eq_col as printed: d_a - delta_a inside delta_a, -d_a beyond
  sonar:
    measurement_noise: false  # eq1 decides detection only; a detected contact is seen exactly
    fluctuation_db: 0.0       # eq1 has no scintillation term: EM is deterministic
network:
  actor_hidden: 256        # Table 1: N_h = 256
  critic_hidden: 256
  share_critic: false      # Alg. 3 line 1, MADDPG: a centralised critic of its own per AUV
  eps_hidden: 256
  eps_depth: 3
  share_eps: false         # one diffusion model per AUV ("diffusion AUV i", Alg. 3 line 17)
algo:
  base: maddpg             # Alg. 3 line 1: "the MADDPG model" (the default is line 15's twin critics)
  bc_target: diffusion     # clone a_diff, sampled from the diffusion model (the default: the stored actions)
  bc_ratio: null           # λ = bc_weight throughout (the paper names no weight; the default moves λ to hold ‖g_BC‖/‖g_Q‖)
  gamma: 0.95              # Table 1
  tau: 0.01                # Table 1
  lr: 1.0e-3               # Table 1
  batch_size: 256          # Table 1: B
  min_buffer: 4000         # Table 1: M_s
  update_interval: 400     # Table 1: U_i (Alg. 3 line 12: t_total mod I_update = 0)
  updates_per_step: 1      # Alg. 3 lines 13-21: one sampled batch per update
  diffusion_interval: 1    # Alg. 3 line 17: the diffusion agents update with the normal agents
  diffusion_batch: replay_harvested  # Alg. 3 line 17: the source-1 transitions of the batch B
  normalize_q: false       # eq26: L_Q = -E[Q_i(s, pi_theta(s))], no rescaling
  grad_steps: null
  num_candidates: 10
  candidate_sampler: ddpm  # Step 2: ancestral DDPM over all T steps for the eq29 candidates ...
  candidate_steps: null
  bc_sampler: ddpm         # ... and for the BC target a_diff of the DDPG actor
  bc_steps: null
  ema_start: 0             # Alg. 3 lines 18-19: EMA every I_ema steps from the first (no hard copy, no BC gate)
harvest:                   # the CPU default's ratio: 1 harvest frame per 4 behaviour frames
  num_envs: 100
  frames_per_batch: 1000
  in_budget: false         # Alg. 3 line 11: t_total counts the DDPG agents' steps; the harvest comes on top
  policy: online           # Alg. 2 line 6: a = pi_theta(s) + N(0, sigma), the diffusion policy itself
  sampler: ddpm
  steps: null
labels:
  drift_correction: false  # eq30-eq31: Delta p = p_curr - p_prev, the raw displacement
  at_least_one: false      # Alg. 2 line 10: at least floor(N/3) valid agents (0 on 2v1: every step)
replay:
  alpha: 0.0               # Alg. 3 line 2: a replay buffer with source identifiers (uniform draws)
  capacity: 1000000        # Table 1: B_s
  source1_capacity: 1000000
eval:
  interval: 160000
  episodes: 128
checkpoint:
  interval: 160000
