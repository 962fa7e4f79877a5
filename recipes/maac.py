"""MAAC (actor-attention-critic, Iqbal & Sha 2019) in continuous actions, on TorchRL's SACLoss.

    python recipes/maac.py [env.scenario=4v2] [seed=3] [algo.attention_heads=4] [resume=<run folder>] ...

    1   env; decentralised TanhNormal actors, the attention critic   MAAC.__init__ (sdamarl.algorithms)
    2   prioritised replay buffer                                  OffPolicyAlgorithm.make_buffer
    4   for each batch: the stochastic actors act, transitions stored   sdamarl.loop.train, process_batch
    12  every I_update frames once |buffer| >= S_min:              UpdateSchedule
    14    twin attention critics, actor, temperature on one batch   the "maac" update step
    16    soft-update the target networks                          sdamarl.learner.Learner

Writes ``runs/maac-<scenario>-<time>/`` like every recipe (config.yaml, logs/, checkpoint.pt,
curve.json, metrics.json).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.loop import recipe

configure, main = recipe("maac")  # recipes/defaults.yaml + recipes/maac.yaml + argv, checked; train

if __name__ == "__main__":
    main(sys.argv[1:])
