# MAPPO (Yu et al. 2022): what differs from recipes/defaults.yaml (the replay, explore and
# min_buffer/update_interval keys of the defaults are unused: on-policy, no replay).
# python recipes/mappo.py [key=value ...]     algo.centralised_critic=false gives IPPO
collector:
  frames_per_batch: 4096 # 32 decisions of the 128 worlds per fresh batch
algo:
  loss: null             # the update step's loss: a register_loss("step", ...) name or module:factory
  centralised_critic: true   # V_i(o_1..o_N) ego-first (MAPPO); false: V_i(o_i) (IPPO)
  lr: 5.0e-4             # Adam, actor and critic (Yu et al. 2022 MPE: 7e-4)
  lmbda: 0.95            # GAE λ
  epochs: 10             # passes over each fresh batch (Yu et al.: 10 / 15 on MPE)
  minibatches: 4         # minibatches per pass (1024 decisions of one world each)
  clip_epsilon: 0.2      # PPO ratio clip ε
  entropy_coeff: 0.01    # c_H (Monte-Carlo entropy of the TanhNormal, one sample)
  critic_coeff: 1.0      # c_V
  loss_function: smooth_l1   # value loss ℓ: Huber as in Yu et al. (l2 | l1 | smooth_l1)
  normalize_advantage: true  # standardise A per minibatch (over the batch, not over agents)
  value_norm: false      # TorchRL PopArtValueNorm on the value loss (measured: docs/algorithms.md)
  grad_clip: 10.0        # max gradient norm per optimiser (Yu et al.: 10)
