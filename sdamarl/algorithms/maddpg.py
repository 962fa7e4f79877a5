"""MADDPG (Lowe et al. 2017) and MATD3 (Ackermann et al. 2019) from TorchRL's own losses.

Decentralised deterministic actors μ_i(o_i), centralised critics Q_i(o_1..o_N, a_1..a_N) (one
shared-parameter network, each AUV's own input first, ``sdamarl.networks``), Gaussian exploration
noise, the source-tagged prioritised buffer; TorchRL ``DDPGLoss`` (one critic, no smoothing) or
``TD3Loss`` (twin critics, target policy smoothing, the actor and its target every 2nd update) with
a TD(0) value estimator over per-agent reward and done flags.
"""

from __future__ import annotations

from omegaconf import DictConfig
from tensordict.nn import TensorDictModule
from torchrl.objectives import DDPGLoss, TD3Loss, ValueEstimators

from envs import AUVTrackingEnv
from sdamarl.algorithms.base import OffPolicyAlgorithm, build_actor, build_critic
from sdamarl.algorithms.registry import register_algorithm
from sdamarl.networks import ACTION_KEY, Q_KEY

__all__ = ["AGENT_SIGNAL_KEYS", "MADDPG", "MATD3", "MULTIAGENT_KEYS"]

#: Where TorchRL's losses and value estimators find the per-agent reward and done flags.
AGENT_SIGNAL_KEYS = {
    "reward": ("agents", "reward"),
    "done": ("agents", "done"),
    "terminated": ("agents", "terminated"),
}
#: Where TorchRL's Q-value losses find the per-agent entries of this world.
MULTIAGENT_KEYS = {"state_action_value": Q_KEY, **AGENT_SIGNAL_KEYS}


@register_algorithm
class MADDPG(OffPolicyAlgorithm):
    """TorchRL ``DDPGLoss``: one update step, two optimisers (critic ``loss_value``, actor
    ``loss_actor``), target actor and target critic soft-updated after their own optimiser."""

    name = "maddpg"
    label = "MADDPG"

    def __init__(self, cfg: DictConfig, env: AUVTrackingEnv) -> None:
        super().__init__(cfg, env)
        self.actor = build_actor(cfg, env)
        self.critic = self.make_critic(cfg, env)
        self.loss = self.step_loss(self._default_loss)  # algo.loss swaps it (module:factory)
        self.steps = [self.actor_critic_step(self.loss)]
        self.add_exploration(self.actor)
        self.eval_policy = self.actor

    def make_critic(self, cfg: DictConfig, env: AUVTrackingEnv) -> TensorDictModule:
        """The centralised critic Q_i(o_1..o_N, a_1..a_N) of the ``network`` section (a subclass
        may swap it: IDDPG's local critics)."""
        return build_critic(cfg, env, num_q=1)

    def _default_loss(self) -> DDPGLoss:
        a = self.algo
        loss = DDPGLoss(
            self.actor, self.critic, delay_actor=True, delay_value=True, loss_function=a.loss_function
        )
        loss.set_keys(**MULTIAGENT_KEYS)
        loss.make_value_estimator(ValueEstimators.TD0, gamma=a.gamma)
        return loss


@register_algorithm
class MATD3(MADDPG):
    """TorchRL ``TD3Loss``: twin critics (clipped double-Q), target policy smoothing
    N(0, ``algo.target_policy_noise``²) clipped at ``algo.target_noise_clip``, the actor (and, through
    the learner, the target actor) every ``algo.policy_delay`` updates."""

    name = "matd3"
    label = "MATD3"

    def __init__(self, cfg: DictConfig, env: AUVTrackingEnv) -> None:
        OffPolicyAlgorithm.__init__(self, cfg, env)
        a = self.algo
        self.actor = build_actor(cfg, env)
        self.critic = self.make_critic(cfg, env)  # TD3Loss makes the twin copies
        self.loss = self.step_loss(self._default_loss)
        self.steps = [self.actor_critic_step(self.loss, actor_every=int(a.policy_delay))]
        self.add_exploration(self.actor)
        self.eval_policy = self.actor

    def _default_loss(self) -> TD3Loss:
        a = self.algo
        loss = TD3Loss(
            self.actor,
            self.critic,
            bounds=(-1.0, 1.0),
            num_qvalue_nets=2,
            policy_noise=float(a.target_policy_noise),
            noise_clip=float(a.target_noise_clip),
            loss_function=a.loss_function,
        )
        loss.set_keys(action=ACTION_KEY, **MULTIAGENT_KEYS)
        loss.make_value_estimator(ValueEstimators.TD0, gamma=a.gamma)
        return loss
