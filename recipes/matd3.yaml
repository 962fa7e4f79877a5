# MATD3 (Ackermann et al. 2019; TD3 of Fujimoto et al. 2018): what differs from recipes/defaults.yaml.
# python recipes/matd3.py [key=value ...]
algo:
  loss: null             # the update step's loss: a register_loss("step", ...) name or module:factory
  policy_delay: 2        # actor (and target actor) every k critic updates
  target_policy_noise: 0.2   # target smoothing N(0, 0.2^2) ...
  target_noise_clip: 0.5     # ... clipped at +-0.5
