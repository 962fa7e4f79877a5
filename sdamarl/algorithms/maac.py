"""MAAC (Iqbal & Sha, ICML 2019) in continuous actions: MASAC with the attention critic.

Everything but the critic is :class:`~sdamarl.algorithms.masac.MASAC` (TorchRL's ``SACLoss``:
decentralised TanhNormal actors, twin critics made by ``SACLoss`` from one
:class:`~sdamarl.algorithms.attention.AttentionCritic`, a learned temperature, the prioritised buffer). Where
this departs from the paper's discrete-action algorithm: ``docs/algorithms.md`` ("MAAC").
"""

from __future__ import annotations

from omegaconf import DictConfig
from tensordict.nn import TensorDictModule

from envs import AUVTrackingEnv
from sdamarl.algorithms.attention import QUERY_CHOICES, make_attention_critic
from sdamarl.algorithms.masac import MASAC
from sdamarl.algorithms.registry import register_algorithm

__all__ = ["MAAC"]


@register_algorithm
class MAAC(MASAC):
    """MASAC whose centralised critic is MAAC's attention critic (``algo.attention_heads`` heads,
    ``algo.attention_query`` query, ``algo.encoder_depth`` encoder layers; ``network.critic_hidden``
    wide, ``network.share_critic`` for the per-agent encoders and output MLP)."""

    name = "maac"
    label = "MAAC"
    choices = {"algo.attention_query": QUERY_CHOICES}  # noqa: RUF012

    def make_critic(self, cfg: DictConfig, env: AUVTrackingEnv) -> TensorDictModule:
        a, net = cfg.algo, cfg.network
        return make_attention_critic(
            env.n_agents,
            env.obs_dim,
            hidden=net.critic_hidden,
            heads=a.attention_heads,
            share_params=net.share_critic,
            encoder_depth=a.encoder_depth,
            query=a.attention_query,
            device=cfg.device,
        )
