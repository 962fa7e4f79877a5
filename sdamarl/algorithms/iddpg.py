"""IDDPG: MADDPG with local critics (independent DDPG learners), from TorchRL's own ``DDPGLoss``.

Decentralised deterministic actors μ_i(o_i) as MADDPG's, but each critic sees only its own AUV,
Q_i(o_i, a_i) (one shared-parameter network, ``network.share_critic``), as TorchRL's
``sota-implementations/multiagent/maddpg_iddpg.py`` with ``centralised_critic=False`` and
BenchMARL's IDDPG. Everything else (exploration, the prioritised buffer, TD(0) over per-agent
rewards, the schedule) is MADDPG's: the baseline that isolates what the centralised critic buys.
"""

from __future__ import annotations

from omegaconf import DictConfig
from tensordict.nn import TensorDictModule

from envs import AUVTrackingEnv
from sdamarl.algorithms.base import build_critic
from sdamarl.algorithms.maddpg import MADDPG
from sdamarl.algorithms.registry import register_algorithm

__all__ = ["IDDPG"]


@register_algorithm
class IDDPG(MADDPG):
    """MADDPG whose critic is local: Q_i(o_i, a_i) (``build_critic(..., centralised=False)``)."""

    name = "iddpg"
    label = "IDDPG"

    def make_critic(self, cfg: DictConfig, env: AUVTrackingEnv) -> TensorDictModule:
        return build_critic(cfg, env, num_q=1, centralised=False)
