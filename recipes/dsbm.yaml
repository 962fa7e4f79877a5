# DSBM (Wang et al., arXiv 2404.13654) as we read its abstract (docs/dsbm.md): MADDPG with a
# dynamic-switching attention actor, dynamic-switching resampling and early-phase reward reshaping.
# What differs from recipes/defaults.yaml, and DSBM's own keys. python recipes/dsbm.py [key=value ...]
env:
  assignment: asma       # ASMA: fuzzy-rule AUV-to-target assignment under currents (envs/assignment.py)
algo:
  loss: null             # the update step's loss: a register_loss("step", ...) name or module:factory
  attention:             # actor features f = g·attention + (1 − g)·plain MLP
    gate: learned        # learned: g = σ(w_iᵀo_i + b_i) | scheduled: ramp over frames | attention: g = 1 | plain: g = 0 (an MLP actor)
    heads: 4             # attention heads; network.actor_hidden must be a multiple
    gate_init: 0.5       # learned: g at the start (w = 0, b = logit(gate_init))
    ramp_start: 0        # scheduled: frames before the ramp starts (g = gate_from until then)
    ramp_frames: 100000  # scheduled: frames of the linear ramp from gate_from to gate_to
    gate_from: 0.0
    gate_to: 1.0
  resampling:            # switch uniform <-> prioritised replay when the batch reward stalls
    switch: true         # false: keep `start` for the whole run
    start: prioritised   # uniform | prioritised (replay.alpha)
    patience: 20         # batches without improvement of the best mean batch reward before a switch
    min_delta: 0.0       # an improvement must exceed the best by more than this
  shaping:               # r + w(f)·(γΦ(o') − Φ(o)), Φ = −believed distance to the target (ring radii)
    weight: 1.0          # w0 (0: no shaping)
    frames: 100000       # w decays linearly from w0 to 0 over the first `frames` frames
    apply: sample        # sample: shape each sampled batch at the current weight | store: shape before storing
