# MAAC (actor-attention-critic, Iqbal & Sha 2019) in continuous actions: MASAC whose centralised
# critic attends over the other AUVs (docs/algorithms.md, "MAAC"). What differs from
# recipes/defaults.yaml. python recipes/maac.py [key=value ...]
algo:
  loss: null             # the update step's loss: a register_loss("step", ...) name or module:factory
  alpha_init: 1.0        # initial temperature α
  alpha_lr: null         # null = lr
  attention_heads: 4     # heads of the shared attention; network.critic_hidden must be a multiple
  attention_query: state # state: query from the observation encoding s_i (original code) | state_action: from e_i
  encoder_depth: 1       # Linear + LeakyReLU layers of the encoders g_i(o_i, a_i) and s_i(o_i) (paper: 1)
