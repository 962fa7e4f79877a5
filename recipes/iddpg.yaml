# IDDPG (MADDPG with local critics Q_i(o_i, a_i)): what differs from recipes/defaults.yaml.
# python recipes/iddpg.py [key=value ...]
algo:
  loss: null             # the update step's loss: a register_loss("step", ...) name or module:factory
