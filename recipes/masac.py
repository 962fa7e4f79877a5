"""MASAC (soft actor-critic with centralised critics), built from TorchRL's own SACLoss.

    python recipes/masac.py [env.scenario=4v2] [seed=3] [resume=<run folder>] ...

    1   env; decentralised actors, centralised critic(s)          MASAC.__init__ (sdamarl.algorithms)
    2   prioritised replay buffer                                  OffPolicyAlgorithm.make_buffer
    4   for each batch: the stochastic actors act, transitions stored   sdamarl.loop.train, process_batch
    12  every I_update frames once |buffer| >= S_min:              UpdateSchedule
    14    critic, actor, temperature on one batch                   the "masac" update step
    16    soft-update the target networks                          sdamarl.learner.Learner

Writes ``runs/masac-<scenario>-<time>/`` like every recipe (config.yaml, logs/, checkpoint.pt,
curve.json, metrics.json).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.loop import recipe

configure, main = recipe("masac")  # recipes/defaults.yaml + recipes/masac.yaml + argv, checked; train

if __name__ == "__main__":
    main(sys.argv[1:])
