# SDA-MARL (Algorithm 3): what differs from recipes/defaults.yaml, and its own keys.
# python recipes/sdamarl.py [preset=paper] [key=value ...]; docs/training.md has the learning curves.
network:
  eps_hidden: 64
  eps_depth: 2
  share_eps: true        # one diffusion network for all AUVs (false: one per AUV, the paper)
algo:
  base: twin             # normal agents: twin (Alg. 3 line 15: twin critics + the min target of eq27/eq29;
                         #   the default by the diagnosis, docs/departures.md) | maddpg (line 1: one
                         #   critic each; preset=paper) | matd3 (twin, delay, smoothing)
  diffusion: true        # false: no diffusion agents (plain MADDPG = algo.base, bc weight 0)
  supervised: true       # false: diffusion agents learn from all transitions (no quality labels)
  harvest: diffusion     # source 1 from: diffusion (Alg. 2: the EMA diffusion policy acts) | behaviour
  diffusion_lr: null
  policy_delay: null     # actor (and target actor) every k critic updates; null: maddpg 1, matd3 2
  diffusion_interval: 4  # diffusion agents update every k updates of the normal agents (paper: 1)
  target_policy_noise: null  # target smoothing of the normal agents' backup; null: maddpg 0, matd3 0.2
  target_noise_clip: null    # null: 0.5
  q_head: first          # DDPG actor's Q: first | min | mean
  bc_weight: 0.1         # λ of the DDPG actor's behaviour-cloning term
  bc_target: stored      # BC toward: stored (the replay action on source-1 rows only: "high-quality replay
                         #   actions", the abstract; the default by the diagnosis) | diffusion (a_diff of
                         #   the EMA policy; preset=paper) | mixed (stored on source 1, a_diff elsewhere)
  bc_ratio: 0.33         # beyond the paper: move λ so that ‖g_BC‖/‖g_Q‖ on the DDPG actors' parameters is this
                         #   (λ starts at bc_weight, stays within [bc_weight/10, 10 bc_weight]); null: λ = bc_weight
                         #   (the paper; preset=paper). The default by preset=bcweight (docs/departures.md)
  bc_ratio_horizon: 10   # measurements of the ratio that λ's geometric moving average spans
  bc_ratio_interval: 4   # measure the ratio every k-th behaviour batch (with the diagnostics on or off; RNG preserved)
  bc_ratio_batch: 256    # rows of that measurement, drawn from the replay as the normal agents' batches are
  bc_filter: false       # Q-filter (Nair et al. 2018): clone only where Q(s, a_target) > Q(s, pi(s))
  eta: 1.0               # η of eq23 (Q term of the diffusion actor)
  normalize_q: true      # eq26's -E[Q_i] divided by the detached E|Q_other| (Diffusion-QL's scale; false:
                         #   eq26 as printed, preset=paper)
  diffusion_steps: 5     # T
  schedule: vp           # vp | linear | cosine
  grad_steps: 1          # truncated BPTT through the last k reverse steps (null = all)
  num_candidates: 4      # |A| of eq29
  candidate_sampler: ddim  # ddpm | ddim
  candidate_steps: 2     # DDIM steps of the candidates (null = T)
  bc_sampler: ddim       # sampler of a_diff in the DDPG actor's BC term
  bc_steps: 2
  ema_decay: 0.995
  ema_interval: 5        # I_ema: updates between EMA steps
  ema_start: 200         # hard-copy the EMA net until this many diffusion updates; BC starts then
                         #   (0: no hard copy, EMA and BC from the first update, as printed; preset=paper)
  ema_horizon: null      # EMA time constant in diffusion updates (decay exp(-ema_interval / H)); null: ema_decay
  critic_batch: replay   # the normal agents' critic learns from: replay (both sources, the actors' batch;
                         #   Alg. 3 line 16) | interaction (source 0 only: the labelled rows reach the
                         #   actors and their BC term, not the critic's TD loss; beyond the paper, a probe)
  actor_batch_priorities: false  # with critic_batch=interaction: the critic's TD errors on the actors' batch
                         #   set its priorities too (else source 1's stay at the maximum and fill the batch)
  diffusion_batch: null   # the diffusion agents learn from: null (harvested with supervision, the replay
                         #   without) | harvested (a full source-1 batch of their own) | replay_harvested
                         #   (Alg. 3 line 17 as printed: the source-1 rows of the normal agents' batch B;
                         #   preset=paper) | mixed (the replay, both sources, while the labels still choose
                         #   source 1 for the BC rows; beyond the paper)
  diffusion_priorities: false  # also update priorities from the diffusion critic's TD errors
  actor_loss: bc_regularised        # any name registered with sdamarl.algorithms.register_loss
  critic_loss: twin_q
  diffusion_loss: diffusion_ql
  diffusion_critic_loss: twin_q_max
harvest:                 # Algorithm 2 (algo.harvest=diffusion): the EMA diffusion policy acts in its own worlds
  num_envs: 32           # worlds of the harvest rollouts
  frames_per_batch: 256  # harvest frames per harvest round
  in_budget: true        # harvest frames count in collector.total_frames (false: the budget counts the
                         #   DDPG agents' steps only, as Alg. 3's t_total; the harvest comes on top)
  interval: 1            # a harvest round before every k-th behaviour batch (Alg. 3 line 6)
  store: labelled        # labelled: the harvested steps as source 1, the rest dropped (Alg. 2) | all:
                         #   every step also as source 0 (beyond the paper: the critic's data unselected)
  sigma: 0.1             # exploration noise N(0, sigma) on the diffusion actions (Alg. 2 line 6)
  policy: ema            # the diffusion policy that acts: ema (its EMA copy) | online (pi_theta, Alg. 2
                         #   line 6 as printed; preset=paper)
  sampler: ddpm          # ddpm | ddim: how the acting diffusion policy samples
  steps: null            # reverse steps (null = T)
labels:                  # Algorithm 1 (eq30-eq34b) and the harvest rule of Algorithm 2
  eps_min: 2.0           # m
  theta_threshold_deg: 30.0
  min_ratio: 0.3333333333333333
  at_least_one: true     # harvest needs max(1, floor(N min_ratio)) valid agents; false: floor(N/3) as printed
                         #   (Alg. 2 line 10; 0 on 2v1, so every harvest step is stored; preset=paper)
  drift_correction: true # eq31/eq32 on the displacement through the water (net of the current's drift)
  hold: false            # beyond the paper: a step within hold_threshold of the target before and after
                         #   is valid too (Algorithm 1 alone never labels holding station)
  hold_threshold: 0.08   # x ring radius (the tracking threshold)
diagnostics:             # logged as diag/*: BC vs Q gradients, Q(a_diff) > Q(pi), EMA vs online, source-1 share
  interval: 4            # every k-th behaviour batch, on a batch of its own (RNG preserved); 0: off
  batch_size: 256
