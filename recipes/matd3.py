"""MATD3 (Ackermann et al. 2019), a baseline of the paper's comparison, from TorchRL's own TD3Loss.

    python recipes/matd3.py [env.scenario=4v2] [seed=3] [resume=<run folder>] ...

    1   env; decentralised actors, centralised critic(s)          MATD3.__init__ (sdamarl.algorithms)
    2   prioritised replay buffer                                  OffPolicyAlgorithm.make_buffer
    4   for each batch: the noisy actors act, transitions stored   sdamarl.loop.train, process_batch
    12  every I_update frames once |buffer| >= S_min:              UpdateSchedule
    14    critic, then actor, on one sampled batch                 the "matd3" update step
    16    soft-update the target networks                          sdamarl.learner.Learner

Writes ``runs/matd3-<scenario>-<time>/`` like every recipe (config.yaml, logs/, checkpoint.pt,
curve.json, metrics.json).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.loop import recipe

configure, main = recipe("matd3")  # recipes/defaults.yaml + recipes/matd3.yaml + argv, checked; train

if __name__ == "__main__":
    main(sys.argv[1:])
