"""MASAC: multi-agent soft actor-critic from TorchRL's own ``SACLoss``.

Decentralised TanhNormal actors π_i(a_i | o_i) (a ``MultiAgentMLP`` giving mean and log-std, TorchRL's
``NormalParamExtractor`` and ``ProbabilisticActor``), centralised twin critics (``SACLoss`` makes the
two copies of one centralised critic), a learned temperature α with target entropy −dim(a_i) = −3
per agent, the prioritised buffer; the policy's own sampling explores (no extra noise) and the
evaluation acts with the deterministic mode of the TanhNormal.
"""

from __future__ import annotations

from omegaconf import DictConfig
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import ProbabilisticActor, TanhNormal
from torchrl.objectives import SACLoss, ValueEstimators

from envs import AUVTrackingEnv
from sdamarl.algorithms.base import OffPolicyAlgorithm, build_critic
from sdamarl.algorithms.maddpg import MULTIAGENT_KEYS
from sdamarl.algorithms.registry import register_algorithm
from sdamarl.multiagent_mlp import StackedMultiAgentMLP
from sdamarl.networks import ACTION_KEY, OBS_KEY

__all__ = ["MASAC", "build_stochastic_actor"]


def build_stochastic_actor(
    cfg: DictConfig, env: AUVTrackingEnv, min_scale: float = 1e-4
) -> ProbabilisticActor:
    """Decentralised TanhNormal actors on [-1, 1]³ with the ``network`` section's sizes; the
    pre-tanh standard deviation is at least ``min_scale`` (TorchRL's default 1e-4)."""
    net = cfg.network
    mlp = StackedMultiAgentMLP(
        n_agent_inputs=env.obs_dim,
        n_agent_outputs=2 * 3,
        n_agents=env.n_agents,
        centralised=False,
        share_params=net.share_actor,
        depth=net.actor_depth,
        num_cells=net.actor_hidden,
        activation_class=nn.ReLU,
        device=cfg.device,
    )
    module = TensorDictModule(
        nn.Sequential(mlp, NormalParamExtractor(scale_lb=float(min_scale))),
        in_keys=[OBS_KEY],
        out_keys=[("agents", "loc"), ("agents", "scale")],
    )
    return ProbabilisticActor(
        module,
        in_keys=[("agents", "loc"), ("agents", "scale")],
        out_keys=[ACTION_KEY],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True,
        log_prob_key=("agents", "action_log_prob"),
    )


@register_algorithm
class MASAC(OffPolicyAlgorithm):
    """TorchRL ``SACLoss``: one update step, three optimisers — critic (``loss_qvalue``), actor
    (``loss_actor``) and temperature (``loss_alpha``)."""

    name = "masac"
    label = "MASAC"

    def __init__(self, cfg: DictConfig, env: AUVTrackingEnv) -> None:
        super().__init__(cfg, env)
        self.actor = build_stochastic_actor(cfg, env)
        self.critic = self.make_critic(cfg, env)
        self.loss = self.step_loss(self._default_loss)  # algo.loss swaps it (module:factory)
        self.steps = [self.actor_critic_step(self.loss)]
        self.collection_policy = self.actor  # samples from π under ExplorationType.RANDOM
        self.eval_policy = self.actor  # the TanhNormal's deterministic action under DETERMINISTIC

    def _default_loss(self) -> SACLoss:
        a = self.algo
        loss = SACLoss(
            self.actor,
            self.critic,
            num_qvalue_nets=2,
            loss_function=a.loss_function,
            alpha_init=float(a.alpha_init),
            target_entropy=-3.0,  # −dim(a_i): the per-agent log-prob is summed over the 3 thrust axes
            delay_qvalue=True,
        )
        loss.set_keys(action=ACTION_KEY, log_prob=("agents", "action_log_prob"), **MULTIAGENT_KEYS)
        loss.make_value_estimator(ValueEstimators.TD0, gamma=a.gamma)
        return loss

    def make_critic(self, cfg: DictConfig, env: AUVTrackingEnv) -> TensorDictModule:
        """One centralised critic (``SACLoss`` makes the twin copies); MAAC overrides it."""
        return build_critic(cfg, env, num_q=1)
