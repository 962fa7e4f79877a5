"""IDDPG (independent DDPG: MADDPG with local critics), the baseline that isolates the centralised
critic, from TorchRL's own DDPGLoss.

    python recipes/iddpg.py [env.scenario=4v2] [seed=3] [resume=<run folder>] ...

    1   env; decentralised actors, local critics Q_i(o_i, a_i)   IDDPG (sdamarl.algorithms.iddpg)
    2   prioritised replay buffer                                OffPolicyAlgorithm.make_buffer
    4   for each batch: the noisy actors act, transitions stored sdamarl.loop.train, process_batch
    12  every I_update frames once |buffer| >= S_min:            UpdateSchedule
    14    critic, then actor, on one sampled batch               the "iddpg" update step
    16    soft-update the target networks                        sdamarl.learner.Learner

Writes ``runs/iddpg-<scenario>-<time>/`` like every recipe.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.loop import recipe

configure, main = recipe("iddpg")  # recipes/defaults.yaml + recipes/iddpg.yaml + argv, checked; train

if __name__ == "__main__":
    main(sys.argv[1:])
