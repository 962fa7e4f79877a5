"""DSBM (Wang et al., arXiv 2404.13654) as we read its abstract, on TorchRL's DDPGLoss (docs/dsbm.md).

    python recipes/dsbm.py [env.scenario=4v2] [algo.attention.gate=scheduled] [resume=<run folder>] ...

    1   env (ASMA assignment); switching-attention actors, centralised critic   DSBM.__init__
    2   prioritised replay buffer                                  OffPolicyAlgorithm.make_buffer
    4   for each batch: the noisy actors act, transitions stored   sdamarl.loop.train, DSBM.process_batch
    5     the resampling switch sees the batch's mean reward       ResamplingSwitch.observe
    12  every I_update frames once |buffer| >= S_min:              UpdateSchedule
    13    a uniform or prioritised batch, reshaped early on        DSBM.draw, EarlyPhaseShaping
    14    critic, then actor, on it                                the "dsbm" update step
    16    soft-update the target networks                          sdamarl.learner.Learner
    17  the scheduled gate follows the frames                      DSBM.after_batch

Writes ``runs/dsbm-<scenario>-<time>/`` like every recipe (config.yaml, logs/, checkpoint.pt,
curve.json, metrics.json).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.loop import recipe

configure, main = recipe("dsbm")  # recipes/defaults.yaml + recipes/dsbm.yaml + argv, checked; train

if __name__ == "__main__":
    main(sys.argv[1:])
