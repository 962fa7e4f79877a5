# MA-A3C (Mnih et al. 2016, multi-agent, centralised critic): what differs from
# recipes/defaults.yaml (the replay, explore and min_buffer/update_interval keys are unused).
# python recipes/ma_a3c.py [key=value ...]     collector.workers=1 gives synchronous A2C
collector:
  workers: 2             # worker processes, each with its own num_envs worlds; 1 = synchronous A2C
  worker_threads: 1      # torch threads per worker process
  num_envs: 64           # worlds per worker
  frames_per_batch: 320  # one worker's fragment: t_max = 5 decisions of its 64 worlds (Mnih et al.: 5)
algo:
  loss: null             # the update step's loss: a register_loss("step", ...) name or module:factory
  centralised_critic: true   # V_i(o_1..o_N) ego-first; false: V_i(o_i)
  lr: 1.0e-4             # Adam (Mnih et al.: shared RMSProp, 1e-4 scale on continuous control)
  min_scale: 0.05        # floor of the policy's pre-tanh std (the stale-policy log-probs blow up below)
  lmbda: 1.0             # n-step returns to the end of each fragment (A3C); < 1 gives GAE
  epochs: 1              # gradient steps per arriving fragment: one, as an A3C worker does
  minibatches: 1
  entropy_coeff: 0.01    # β of Mnih et al.
  critic_coeff: 0.5
  loss_function: l2      # (V − R)² as in Mnih et al.
  grad_clip: 40.0        # max gradient norm (the A3C reference implementations: 40)
