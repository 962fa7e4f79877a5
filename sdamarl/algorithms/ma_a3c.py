"""MA-A3C: advantage actor-critic (Mnih et al. 2016) with asynchronous workers, multi-agent.

Decentralised TanhNormal actors π_i(a_i | o_i), a centralised ego-first state-value critic V_i(s)
(``algo.centralised_critic``), TorchRL's ``A2CLoss``. ``collector.workers`` worker processes
(TorchRL ``MultiAsyncCollector``, :class:`~sdamarl.collect.AsyncCollector`) each step their
own ``collector.num_envs`` worlds with their copy of the policy; every batch that arrives (a
fragment of ``t_max = frames_per_batch / num_envs`` decisions of one worker's worlds, possibly
collected by an older policy) gives ``algo.epochs × algo.minibatches`` (default 1 × 1) gradient
steps, after which the new weights go to the workers. ``collector.workers=1`` collects
synchronously in this process: synchronous A2C, exactly resumable (the fast tests use it).

Advantages are A3C's n-step ones: every step of a fragment bootstraps from V at the fragment's end
(or from 0 at a termination; a truncation bootstraps), i.e. GAE with λ = ``algo.lmbda`` = 1:

    A_t = Σ_{k=0}^{n_t − 1} γ^k r_{t+k} + γ^{n_t} V(s_{t+n_t}) − V(s_t)
    L = −E[log π(a_t | o_t) A_t] − c_H H[π] + c_V E[ℓ(V(s_t), A_t + V(s_t))]

How this differs from A3C's per-thread Hogwild gradients, and why: ``docs/algorithms.md``
("MA-A3C").
"""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.objectives import A2CLoss, ValueEstimators

from envs import AUVTrackingEnv
from sdamarl.algorithms.masac import build_stochastic_actor
from sdamarl.algorithms.onpolicy import OnPolicyAlgorithm, multiagent_keys
from sdamarl.algorithms.registry import register_algorithm
from sdamarl.collect import AsyncCollector

__all__ = ["MAA3C"]


@register_algorithm
class MAA3C(OnPolicyAlgorithm):
    """TorchRL ``A2CLoss`` on batches from asynchronous workers (``collector.workers`` >= 2) or
    collected synchronously (``collector.workers=1``: A2C)."""

    name = "ma_a3c"
    label = "MA-A3C"

    def __init__(self, cfg: DictConfig, env: AUVTrackingEnv) -> None:
        super().__init__(cfg, env)
        workers = cfg.collector.workers
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"bad value for 'collector.workers': {workers!r}; must be an int >= 1")
        self.actor = build_stochastic_actor(cfg, env, min_scale=float(self.algo.min_scale))
        self.critic = self.build_value_critic()
        self.loss = self.step_loss(self._default_loss)  # algo.loss swaps it (module:factory)
        self.steps = [self.on_policy_step(self.loss)]
        self.collection_policy = self.actor
        self.eval_policy = self.actor

    def _default_loss(self) -> A2CLoss:
        a = self.algo
        loss = A2CLoss(
            self.actor,
            self.critic,
            entropy_coeff=float(a.entropy_coeff),
            critic_coeff=float(a.critic_coeff),
            loss_critic_type=a.loss_function,
        )
        loss.set_keys(**multiagent_keys(log_prob=False))
        loss.make_value_estimator(ValueEstimators.GAE, gamma=float(a.gamma), lmbda=float(a.lmbda))
        return loss

    def make_collector(self, env: AUVTrackingEnv):
        c = self.cfg.collector
        if c.workers == 1:
            return super().make_collector(env)
        return AsyncCollector(
            OmegaConf.to_container(self.cfg.env, resolve=True),
            self.collection_policy,
            workers=int(c.workers),
            num_envs=int(c.num_envs),
            frames_per_batch=int(c.frames_per_batch),
            seed=int(self.cfg.seed),
            device=self.device,
            threads=int(c.worker_threads),
        )

    def process_batch(self, batch: TensorDictBase, rb: None) -> dict[str, float]:
        stats = super().process_batch(batch, rb)
        if "policy_lag" in batch.keys():  # asynchronous workers: how stale the acting policy was
            lag = batch.get("policy_lag").float()
            stats.update({"policy_lag/mean": lag.mean().item(), "policy_lag/max": lag.max().item()})
        return stats
