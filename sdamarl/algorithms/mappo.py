"""MAPPO (Yu et al., NeurIPS 2022) and IPPO (de Witt et al. 2020) from TorchRL's own losses.

Decentralised TanhNormal actors π_i(a_i | o_i) (:func:`~sdamarl.algorithms.masac.build_stochastic_actor`,
the ``network`` section's sizes), state-value critics V_i (centralised ego-first for MAPPO,
``algo.centralised_critic=false`` for IPPO's V_i(o_i)), TorchRL's ``MAPPOLoss`` / ``IPPOLoss``
(clipped surrogate, entropy bonus, value loss, advantages standardised per minibatch over the batch
but not over agents), GAE(γ, λ) on every fresh ``[worlds, time]`` batch, then ``algo.epochs``
passes of ``algo.minibatches`` minibatches; no replay, no target networks:

    r_t(θ) = π_θ(a_t | o_t) / π_old(a_t | o_t)
    L_clip = −E[min(r_t A_t, clip(r_t, 1 − ε, 1 + ε) A_t)] − c_H H[π_θ]       (loss_objective, loss_entropy)
    L_V    = c_V E[ℓ(V(s_t), value_target_t)]                                    (loss_critic)

``algo.value_norm=true`` gives the loss TorchRL's ``PopArtValueNorm`` (targets and predictions
normalised by running return statistics before ℓ; Yu et al. 2022, §4 "value normalisation").
"""

from __future__ import annotations

from omegaconf import DictConfig
from torchrl.modules import PopArtValueNorm
from torchrl.objectives import ValueEstimators
from torchrl.objectives.multiagent import IPPOLoss, MAPPOLoss

from envs import AUVTrackingEnv
from sdamarl.algorithms.masac import build_stochastic_actor
from sdamarl.algorithms.onpolicy import OnPolicyAlgorithm, multiagent_keys
from sdamarl.algorithms.registry import register_algorithm

__all__ = ["MAPPO"]


@register_algorithm
class MAPPO(OnPolicyAlgorithm):
    """TorchRL ``MAPPOLoss`` (``IPPOLoss`` without a centralised critic): one update step per
    minibatch, an actor optimiser (surrogate + entropy) and a critic optimiser (value loss)."""

    name = "mappo"
    label = "MAPPO"

    def __init__(self, cfg: DictConfig, env: AUVTrackingEnv) -> None:
        super().__init__(cfg, env)
        self.actor = build_stochastic_actor(cfg, env)  # writes ("agents", "action_log_prob")
        self.critic = self.build_value_critic()
        self.loss = self.step_loss(self._default_loss)  # algo.loss swaps it (module:factory)
        self.steps = [self.on_policy_step(self.loss)]
        self.collection_policy = self.actor  # samples from π_old under ExplorationType.RANDOM
        self.eval_policy = self.actor  # the TanhNormal's deterministic action under DETERMINISTIC

    def _default_loss(self) -> MAPPOLoss:
        a = self.algo
        loss_cls = MAPPOLoss if a.centralised_critic else IPPOLoss
        loss = loss_cls(
            self.actor,
            self.critic,
            clip_epsilon=float(a.clip_epsilon),
            entropy_coeff=float(a.entropy_coeff),
            critic_coeff=float(a.critic_coeff),
            loss_critic_type=a.loss_function,
            normalize_advantage=bool(a.normalize_advantage),
            value_norm=PopArtValueNorm(shape=1, device=self.device) if a.value_norm else None,
        )
        loss.set_keys(**multiagent_keys())
        loss.make_value_estimator(ValueEstimators.GAE, gamma=float(a.gamma), lmbda=float(a.lmbda))
        return loss
