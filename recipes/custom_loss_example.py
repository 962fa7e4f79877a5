"""A loss module registered in user code, then used by the SDA-MARL recipe.

    python recipes/custom_loss_example.py [key=value ...]          # registers, then trains with it
    python recipes/sdamarl.py algo.actor_loss=custom_loss_example:bc_min_q   # the same, by import path

``bc_min_q``: the DDPG actors maximise the smaller of MATD3's twin critics (plus the BC term).
A factory takes the built algorithm (its ``actor``, ``critic``, ``ema_policy``...) and the ``algo``
config section, and returns any TorchRL ``LossModule``; the algorithm switches a ``bc_coef`` it has
to ``algo.bc_weight`` once the diffusion policy is trained (``algo.ema_start``).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.algorithms import register_loss
from sdamarl.losses import BCRegularisedActorLoss


@register_loss("actor", "bc_min_q")
def bc_min_q(algorithm, algo):
    # bc_coef: the algorithm sets it (algo.bc_weight once algo.ema_start diffusion updates ran)
    return BCRegularisedActorLoss(
        algorithm.actor, algorithm.critic, algorithm.ema_policy, bc_coef=0.0, q_head="min"
    )


if __name__ == "__main__":
    import importlib.util

    spec = importlib.util.spec_from_file_location("sdamarl_recipe", Path(__file__).with_name("sdamarl.py"))
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    recipe.main(["algo.actor_loss=bc_min_q", "algo.base=matd3", *sys.argv[1:]])
