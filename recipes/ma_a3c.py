"""MA-A3C (Mnih et al. 2016, multi-agent): TorchRL's A2CLoss on batches from asynchronous workers.

    python recipes/ma_a3c.py [env.scenario=4v2] [seed=3] [collector.workers=4] [resume=<run folder>] ...

    1   env; decentralised TanhNormal actors, centralised V critic   MAA3C.__init__ (sdamarl.algorithms)
    2   collector.workers processes, each with its own worlds        AsyncCollector (MultiAsyncCollector)
    3   whichever worker's t_max-step fragment arrives first:         sdamarl.loop.train
    4     n-step advantages to the fragment's end (GAE, λ = 1)        OnPolicyAlgorithm.process_batch
    5     one gradient step: policy gradient + entropy, value loss     the "ma_a3c" update step
    6     new weights to the workers (they act on with older ones until they receive them)

collector.workers=1 collects in this process: synchronous A2C. Writes
``runs/ma_a3c-<scenario>-<time>/`` like every recipe.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.loop import recipe

configure, main = recipe("ma_a3c")  # recipes/defaults.yaml + recipes/ma_a3c.yaml + argv, checked; train

if __name__ == "__main__":
    main(sys.argv[1:])
