"""What every on-policy algorithm shares: advantages on the fresh batch, minibatch epochs, actors.

An on-policy algorithm (MAPPO, MA-A3C) learns from the batch it has just collected, never from
replay:

1. :func:`compute_advantages`: the loss module's value estimator (TorchRL's ``GAE``) runs once on
   the whole ``[worlds, time]`` batch with the critic as it is now (no gradient), writing
   ``("agents", "advantage")`` and ``("agents", "value_target")``. Per-agent ``done`` and
   ``terminated`` come from :func:`~sdamarl.collect.expand_done`. A **truncation** (the episode
   limit, or the end of the batch) is not a termination: GAE bootstraps from V(s') there
   (``terminated`` is False) and only stops the recursion (``done``); a termination would
   bootstrap with 0.
2. :class:`MinibatchEpochs`: the flattened batch is served as ``epochs`` passes of
   ``minibatches`` shuffled minibatches (the ``"fresh"`` batch source of the learner), from its
   own generator so a resumed run draws the same permutations.

:class:`OnPolicyAlgorithm` wires both into the algorithm hooks; subclasses set the loss and the
update step.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.objectives import LossModule

from envs import AUVTrackingEnv
from sdamarl.algorithms.base import Algorithm
from sdamarl.algorithms.maddpg import AGENT_SIGNAL_KEYS
from sdamarl.collect import expand_done
from sdamarl.learner import Objective, UpdateStep, params
from sdamarl.networks import ACTION_KEY, VALUE_KEY, make_value_network

__all__ = [
    "ADVANTAGE_KEY",
    "LOG_PROB_KEY",
    "VALUE_TARGET_KEY",
    "MinibatchEpochs",
    "OnPolicyAlgorithm",
    "compute_advantages",
    "multiagent_keys",
]

ADVANTAGE_KEY = ("agents", "advantage")
VALUE_TARGET_KEY = ("agents", "value_target")
LOG_PROB_KEY = ("agents", "action_log_prob")


def multiagent_keys(log_prob: bool = True) -> dict[str, Any]:
    """``set_keys`` of TorchRL's PPO (``log_prob=True``) and A2C (``False``: it reads no behaviour
    log-probability) losses for the ``"agents"`` group, as TorchRL's multi-agent examples set them:
    per-agent reward, done, terminated, value, advantage."""
    return {
        "action": ACTION_KEY,
        **({"sample_log_prob": LOG_PROB_KEY} if log_prob else {}),
        "value": VALUE_KEY,
        "advantage": ADVANTAGE_KEY,
        "value_target": VALUE_TARGET_KEY,
        **AGENT_SIGNAL_KEYS,
    }


@torch.no_grad()
def compute_advantages(loss: LossModule, batch: TensorDictBase) -> TensorDictBase:
    """GAE of ``batch`` ``[worlds, time]`` (time the last batch dim) with ``loss``'s value
    estimator, in place; returns the batch flattened to ``[worlds · time]``.

    The critic runs on ``batch`` and on ``batch["next"]``; where ``("next", "terminated")`` is
    True the next value is 0, where ``("next", "done")`` is True the recursion restarts:

        δ_t = r_t + γ (1 − term_t) V(s_{t+1}) − V(s_t)
        A_t = δ_t + γ λ (1 − done_t) A_{t+1},    value_target_t = A_t + V(s_t)
    """
    if batch.ndim != 2:
        raise ValueError(f"compute_advantages needs a [worlds, time] batch, got {tuple(batch.shape)}")
    expand_done(batch)
    loss.value_estimator(batch)
    return batch.reshape(-1)


class MinibatchEpochs:
    """``epochs`` passes over a fresh batch in ``minibatches`` shuffled minibatches.

    ``set_batch(td)`` starts a new batch; ``next()`` returns the next minibatch (a new permutation
    at every epoch, drawn from this object's generator). ``len(self)`` is ``epochs · minibatches``,
    the number of updates one batch gives.

    >>> from tensordict import TensorDict
    >>> it = MinibatchEpochs(epochs=2, minibatches=2, seed=0)
    >>> it.set_batch(TensorDict({"x": torch.arange(6)}, [6]))
    >>> batches = [it.next()["x"] for _ in range(len(it))]
    >>> [b.numel() for b in batches], sorted(torch.cat(batches[:2]).tolist())
    ([3, 3, 3, 3], [0, 1, 2, 3, 4, 5])
    """

    def __init__(self, epochs: int, minibatches: int, seed: int = 0) -> None:
        for name, v in (("epochs", epochs), ("minibatches", minibatches)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"bad value for {name!r}: {v!r}; must be an int >= 1")
        self.epochs, self.minibatches = epochs, minibatches
        self.generator = torch.Generator().manual_seed(int(seed))
        self._batch: TensorDictBase | None = None
        self._chunks: list[torch.Tensor] = []

    def __len__(self) -> int:
        return self.epochs * self.minibatches

    def set_batch(self, batch: TensorDictBase) -> None:
        n = batch.shape[0]
        if n < self.minibatches:
            raise ValueError(f"a batch of {n} transitions cannot make {self.minibatches} minibatches")
        self._batch = batch
        perms = [torch.randperm(n, generator=self.generator) for _ in range(self.epochs)]
        self._chunks = [c for p in perms for c in p.tensor_split(self.minibatches)]
        self._chunks.reverse()

    def next(self) -> TensorDictBase:
        if self._batch is None or not self._chunks:
            raise RuntimeError("no minibatch left: call set_batch with a fresh batch first")
        idx = self._chunks.pop()
        return self._batch[idx.to(self._batch.device)]

    def state_dict(self) -> dict[str, Any]:
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.generator.set_state(state["generator"])


class OnPolicyAlgorithm(Algorithm):
    """The fresh batch as the only batch source: advantages on arrival (:func:`compute_advantages`),
    then :class:`MinibatchEpochs` (``algo.epochs`` × ``algo.minibatches`` updates per batch).

    Subclasses build ``self.actor`` (stochastic, writes ``("agents", "action_log_prob")``),
    ``self.critic`` (:meth:`build_value_critic`) and ``self.loss``, then call
    :meth:`on_policy_step`. No replay buffer, no target networks.
    """

    on_policy = True

    def __init__(self, cfg: DictConfig, env: AUVTrackingEnv) -> None:
        super().__init__(cfg, env)
        a = self.algo
        self.minibatches = MinibatchEpochs(int(a.epochs), int(a.minibatches), seed=cfg.seed)

    def build_value_critic(self) -> TensorDictModule:
        """State values ``V_i``: centralised ego-first (``algo.centralised_critic=true``, MAPPO's
        and MA-A3C's) or one per agent on its own observation (IPPO), ``network.critic_*`` sizes."""
        net = self.cfg.network
        return make_value_network(
            self.env.n_agents,
            self.env.obs_dim,
            hidden=net.critic_hidden,
            depth=net.critic_depth,
            share_params=net.share_critic,
            centralised=bool(self.algo.centralised_critic),
            device=self.device,
        )

    def on_policy_step(self, loss: LossModule) -> UpdateStep:
        """One update step on the ``"fresh"`` minibatches: an actor optimiser on the policy terms
        (``loss_objective`` and ``loss_entropy``), a critic optimiser on ``loss_critic``."""
        a = self.algo
        lr = float(a.lr)
        actor_keys = [k for k in ("loss_objective", "loss_entropy") if k in loss.out_keys]
        objectives = {
            "actor": Objective(params(loss, "actor_network"), float(a.actor_lr or lr), actor_keys),
            "critic": Objective(params(loss, "critic_network"), float(a.critic_lr or lr), ["loss_critic"]),
        }
        return UpdateStep(self.name, loss, objectives, batch="fresh")

    def sources(self, rb: None) -> dict[str, Callable[[], TensorDictBase]]:
        return {"fresh": self.minibatches.next}

    def process_batch(self, batch: TensorDictBase, rb: None) -> dict[str, float]:
        flat = compute_advantages(self.loss, batch)
        self.minibatches.set_batch(flat)
        adv = flat.get(ADVANTAGE_KEY)
        return {"advantage/mean": adv.mean().item(), "advantage/std": adv.std().item()}

    def updates_due(self, counters: Mapping[str, int], rb: None) -> int:
        return len(self.minibatches)

    def state_dict(self) -> dict[str, Any]:
        return {"minibatches": self.minibatches.state_dict()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.minibatches.load_state_dict(state["minibatches"])
