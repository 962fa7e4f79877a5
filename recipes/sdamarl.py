"""SDA-MARL (paper Algorithm 3): multi-AUV target tracking with supervised diffusion-aided MADDPG.

    python recipes/sdamarl.py [preset=paper] [env.scenario=4v2] [algo.diffusion_steps=10]
                              [logger.backend=wandb] [seed=3] [resume=<run folder>] ...

Algorithm 3, and where each line lives:

    1   env, MADDPG model (normal agents) + diffusion agents   SDAMARL.__init__ (sdamarl.algorithms)
    2   replay buffer with source identifiers                   SDAMARL.make_buffer
    4   for each episode:
    6     harvest with the EMA diffusion policy + noise (Alg. 2) SDAMARL.before_batch -> source 1
    7-9   the noisy DDPG actors act                             sdamarl.loop.train (collector)
    10    store every transition with source 0                  SDAMARL.process_batch
    12    every I_update steps once |buffer| >= S_min:          UpdateSchedule
    14-16   normal agents' critic and actor on a mixed batch    steps "critic", "actor"
    17-21   diffusion agents' critic and actor on source 1, EMA steps "d_critic", "diffusion"
    23      soft-update every target network                     sdamarl.learner.Learner

Writes ``runs/sdamarl-<scenario>-<time>/`` (config.yaml, logs/, checkpoint.pt, curve.json,
metrics.json) and prints the final evaluation table.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.loop import recipe

configure, main = recipe("sdamarl")  # recipes/defaults.yaml + recipes/sdamarl.yaml + argv, checked; train

if __name__ == "__main__":
    main(sys.argv[1:])
