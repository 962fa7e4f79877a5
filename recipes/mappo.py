"""MAPPO (Yu et al. 2022; IPPO with algo.centralised_critic=false), from TorchRL's MAPPOLoss.

    python recipes/mappo.py [env.scenario=4v2] [seed=3] [algo.centralised_critic=false] [resume=<run>] ...

    1   env; decentralised TanhNormal actors, state-value critic      MAPPO.__init__ (sdamarl.algorithms)
    3   for each batch: the actors sample, a fresh [worlds, time] batch  sdamarl.loop.train
    4     GAE(γ, λ) with the critic as it is (truncation bootstraps)     OnPolicyAlgorithm.process_batch
    5     algo.epochs passes of algo.minibatches shuffled minibatches     MinibatchEpochs ("fresh")
    6       clipped surrogate + entropy (actor), value loss (critic)      the "mappo" update step
    8   the batch is dropped (no replay)

Writes ``runs/mappo-<scenario>-<time>/`` like every recipe (config.yaml, logs/, checkpoint.pt,
curve.json, metrics.json).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.loop import recipe

configure, main = recipe("mappo")  # recipes/defaults.yaml + recipes/mappo.yaml + argv, checked; train

if __name__ == "__main__":
    main(sys.argv[1:])
