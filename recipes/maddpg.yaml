# MADDPG (Lowe et al. 2017): what differs from recipes/defaults.yaml.
# python recipes/maddpg.py [key=value ...]
algo:
  loss: null             # the update step's loss: a register_loss("step", ...) name or module:factory
