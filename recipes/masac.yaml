# MASAC (soft actor-critic, Haarnoja et al. 2018, with centralised critics): what differs from
# recipes/defaults.yaml. python recipes/masac.py [key=value ...]
algo:
  loss: null             # the update step's loss: a register_loss("step", ...) name or module:factory
  alpha_init: 1.0        # initial temperature α
  alpha_lr: null         # null = lr
