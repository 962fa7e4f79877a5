"""SDA-MARL (Algorithm 3): MADDPG (or MATD3) normal agents + supervised diffusion agents.

Normal agents: decentralised DDPG actors, centralised critics (``algo.base``); actor loss
``-Q + λ‖π(s) - a_diff(s)‖²`` with a_diff from the EMA diffusion policy. Diffusion agents: per-agent
diffusion policies (eq23-26) with their own twin critics whose backup maximises over EMA-policy
candidates (eq27-29), trained on the harvested source-1 experience that the EMA diffusion policy
collects in worlds of its own (Algorithm 2). See ``docs/training.md``.

Everything Algorithm 3 adds to the shared loop and learner lives here: what ``algo.base`` makes of
the normal agents (:func:`base_settings`), the harvest (Algorithm 2: :func:`make_harvest_policy`,
:func:`store_harvest`), the quality labels (Algorithm 1: :func:`make_labeller`,
:func:`store_transitions`), the registered loss factories of its four update steps (``algo.actor_loss``,
``algo.critic_loss``, ``algo.diffusion_loss``, ``algo.diffusion_critic_loss``; add your own with
``sdamarl.algorithms.register_loss``) and the :class:`SDAMARL` hooks.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import Tensor
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import DDPGLoss, LossModule, TD3Loss, ValueEstimators

from envs import AUVTrackingEnv
from sdamarl.algorithms.base import (
    OffPolicyAlgorithm,
    build_actor,
    build_critic,
    critic_params,
    objective_keys,
)
from sdamarl.algorithms.maddpg import MULTIAGENT_KEYS
from sdamarl.algorithms.registry import LOSS_KEYS, register_algorithm, register_loss, resolve_loss
from sdamarl.checkpoint import rng_preserved
from sdamarl.collect import TRANSITION_KEYS, ResumableCollector, expand_done, make_env
from sdamarl.diagnostics import (
    bc_q_gradient_stats,
    ema_decay_for_horizon,
    ema_online_distance,
    ema_snapshot_weight,
    source_share,
)
from sdamarl.diffusion import (
    SAMPLERS,
    SCHEDULES,
    DiffusionActor,
    DiffusionPolicy,
    ema_copy,
    ema_update,
    make_diffusion_policy,
    sync,
)
from sdamarl.evaluation import batch_stats
from sdamarl.labels import QualityLabeller
from sdamarl.learner import Objective, UpdateStep, params
from sdamarl.losses import (
    BC_TARGETS,
    DIAGNOSTIC_KEYS,
    BCRegularisedActorLoss,
    DiffusionActorLoss,
    DiffusionCandidates,
    TwinQLoss,
)
from sdamarl.networks import ACTION_KEY, OBS_KEY, critic_view
from sdamarl.replay import SOURCE_HARVESTED, SOURCE_KEY, SourceTaggedReplayBuffer

__all__ = [
    "BASES",
    "DIFFUSION_BATCHES",
    "HARVEST_MODES",
    "HARVEST_POLICIES",
    "HARVEST_STORES",
    "SDAMARL",
    "base_settings",
    "check_loss_names",
    "harvested_rows",
    "make_harvest_policy",
    "make_labeller",
    "store_harvest",
    "store_transitions",
]

#: ``algo.base``: what the normal agents are (Algorithm 3 line 1 says MADDPG).
BASES = ("maddpg", "matd3", "twin")
#: ``algo.harvest``: who produces source 1 (Algorithm 2: the diffusion policy acting in the world).
HARVEST_MODES = ("diffusion", "behaviour")
#: ``algo.critic_batch``: the normal agents' critic batch. ``replay``: both sources, the actor's batch
#: (Alg. 3 line 16); ``interaction``: source 0 only, a draw of its own (the harvested rows reach the
#: actors' batch, and so the BC term, but never the critic's TD loss: beyond the paper, a probe of
#: what the labelled rows do to the critic, docs/sdamarl_diagnosis.md).
CRITIC_BATCHES = ("replay", "interaction")
#: ``algo.actor_batch_priorities`` (with ``critic_batch=interaction``): the critic's TD errors on the
#: actors' batch are written as its priorities too (step ``critic_td``, a forward without an
#: optimiser or graph), so source 1's priorities follow the critic's errors as under ``replay``.
#: ``harvest.store``: what of a harvest round is stored. ``labelled``: the harvested steps as
#: source 1, the rest dropped (Algorithm 2); ``all``: also every step as source 0 (beyond the paper:
#: the critic sees the diffusion policy's rollouts unselected, docs/sdamarl_diagnosis.md).
HARVEST_STORES = ("labelled", "all")

#: ``algo.diffusion_batch``: what the diffusion agents (policy and critics) learn from. ``null``: the
#: default pairing, ``harvested`` (a full batch of source 1 of its own) with supervision and ``mixed``
#: (the replay, both sources) without; ``replay_harvested``: Alg. 3 line 17 read literally, the
#: source-1 rows of the normal agents' batch B (the step skipped when B holds none; a batch of varying
#: size, so ``compile=true`` recompiles); ``mixed`` with supervision decouples the two: the diffusion
#: agents learn from every transition while the labels still choose source 1, the normal agents' BC
#: rows (beyond the paper, docs/sdamarl_diagnosis.md). ``harvested`` and ``replay_harvested`` need
#: ``algo.supervised=true``.
DIFFUSION_BATCHES = (None, "harvested", "replay_harvested", "mixed")
#: ``harvest.policy``: the diffusion policy that acts in the harvest (Algorithm 2): ``ema`` (its EMA
#: copy, the default) or ``online`` (π_θ itself, Alg. 2 line 6 as printed; ``preset=paper``).
HARVEST_POLICIES = ("ema", "online")


def harvested_rows(batch: TensorDictBase) -> TensorDictBase:
    """The source-1 (harvested) rows of a replay batch: Alg. 3 line 17's "transitions with source
    = 1" of B (``algo.diffusion_batch=replay_harvested``); an empty batch when it has none."""
    tags = batch.get(SOURCE_KEY).reshape(batch.batch_size[0], -1)[:, 0]
    return batch[tags == SOURCE_HARVESTED]


def base_settings(algo: DictConfig) -> dict[str, Any]:
    """What ``algo.base`` makes of the normal agents; explicit ``algo.*`` values override.

    - ``maddpg`` (Algorithm 3 line 1): one centralised critic per agent, no target smoothing,
      the actor updated with every critic update;
    - ``matd3``: twin critics (clipped double-Q), target policy smoothing N(0, 0.2²) clipped at
      ±0.5, the actor (and its target) updated every 2nd critic update (Fujimoto et al. 2018);
    - ``twin``: line 15 read literally ("(Eqs. 27, 29)"): twin critics and the min-over-critics
      target of eq27/eq29, no target smoothing, no policy delay.
    """
    if algo.base not in BASES:
        raise ValueError(f"bad value for 'algo.base': {algo.base!r}; allowed: {list(BASES)}")
    matd3 = algo.base == "matd3"
    out = {
        "num_q": 1 if algo.base == "maddpg" else 2,
        "policy_delay": 2 if matd3 else 1,
        "target_policy_noise": 0.2 if matd3 else 0.0,
        "target_noise_clip": 0.5,
    }
    for key in ("policy_delay", "target_policy_noise", "target_noise_clip"):
        if algo.get(key) is not None:
            out[key] = algo[key]
    if (
        isinstance(out["policy_delay"], bool)
        or not isinstance(out["policy_delay"], int)
        or (out["policy_delay"] < 1)
    ):
        raise ValueError(f"bad value for 'algo.policy_delay': {out['policy_delay']!r}; allowed: an int >= 1")
    return out


def check_loss_names(algo: DictConfig) -> None:
    """Raise ``ValueError`` for a loss name that is neither registered nor importable."""
    kinds = ["actor", "critic"] + (["diffusion", "diffusion_critic"] if algo.diffusion else [])
    for kind in kinds:
        resolve_loss(kind, algo[LOSS_KEYS[kind]])


# ---- the BC weight
#: ``algo.bc_ratio`` keeps λ within [``algo.bc_weight`` / this, ``algo.bc_weight`` × this].
BC_RATIO_RANGE = 10.0


def balanced_bc_weight(
    weight: float,
    probe_weight: float,
    ratio: float,
    target: float,
    horizon: float,
    bounds: tuple[float, float] = (0.0, math.inf),
) -> float:
    r"""One step of ``algo.bc_ratio`` (beyond the paper): λ towards the weight at which the BC
    gradient on the actor parameters is ``target`` times the Q gradient.

    The ratio r = ‖g_BC‖/‖g_Q‖ measured at λ_p (``probe_weight``) is linear in λ, so the weight
    that gives the target ρ is λ* = ρ λ_p / r. The step is a geometric moving average over
    ``horizon`` H measurements, clamped to ``bounds``:

    .. math:: \lambda \leftarrow \mathrm{clip}\big(\lambda^{1 - 1/H}\,(\lambda^*)^{1/H}\big)

    A ratio that is not a finite number > 0 (no Q gradient, or no BC row in the batch) leaves λ
    as it is. Example: λ = 0.1 measured at 0.6 with ρ = 0.3 and H = 1 gives 0.05.

    >>> round(balanced_bc_weight(0.1, 0.1, 0.6, 0.3, horizon=1.0), 6)
    0.05
    """
    if not (math.isfinite(ratio) and ratio > 0 and weight > 0):
        return weight
    wanted = target * probe_weight / ratio
    beta = 1.0 / horizon
    moved = math.exp((1.0 - beta) * math.log(weight) + beta * math.log(wanted))
    return min(max(moved, bounds[0]), bounds[1])


def check_bc_ratio(cfg: DictConfig) -> None:
    """``algo.bc_ratio`` (null, or a number > 0) moves λ from ``algo.bc_weight``, which must be
    >= 0 (0: the BC term is off and the rule has nothing to move); it measures the ratio every
    ``algo.bc_ratio_interval`` (an int >= 1) behaviour batches on ``algo.bc_ratio_batch`` (an int
    >= 1) rows, whether the diagnostics are on or not, and ``algo.bc_ratio_horizon`` is >= 1."""
    a = cfg.algo
    rho = a.get("bc_ratio")
    if rho is None:
        return
    if isinstance(rho, bool) or not isinstance(rho, int | float) or rho <= 0:
        raise ValueError(f"bad value for 'algo.bc_ratio': {rho!r}; allowed: null or a number > 0")
    h = a.get("bc_ratio_horizon", 10)
    if isinstance(h, bool) or not isinstance(h, int | float) or h < 1:
        raise ValueError(f"bad value for 'algo.bc_ratio_horizon': {h!r}; allowed: a number >= 1")
    for key in ("bc_ratio_interval", "bc_ratio_batch"):
        v = a.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"bad value for 'algo.{key}': {v!r}; allowed: an int >= 1")
    w = a.bc_weight
    if isinstance(w, bool) or not isinstance(w, int | float) or w < 0:
        raise ValueError(
            f"algo.bc_ratio={rho} moves λ from algo.bc_weight, which is {w!r}; allowed: a number >= 0"
        )


# ---- harvest
def make_harvest_policy(
    policy: DiffusionPolicy,
    env: AUVTrackingEnv,
    sigma: float = 0.1,
    sampler: str = "ddpm",
    steps: int | None = None,
) -> TensorDictSequential:
    """Algorithm 2 line 6: ``a = π_θ(s) + N(0, σ)`` with the (EMA) diffusion policy ``policy``.

    The policy samples with ``sampler`` over ``steps`` reverse steps (None = all T; set on the
    policy as its acting sampler); the Gaussian noise is constant (TorchRL's
    ``AdditiveGaussianModule`` with ``sigma_init = sigma_end``) and the action is clipped to [-1, 1].
    """
    policy.act_sampler = sampler
    policy.act_steps = None if steps is None else policy._check_steps(int(steps))
    noise = AdditiveGaussianModule(
        spec=env.full_action_spec,
        sigma_init=float(sigma),
        sigma_end=float(sigma),
        annealing_num_steps=1,
        action_key=ACTION_KEY,
        device=env.device,
    )
    return TensorDictSequential(DiffusionActor(policy), noise)


def store_transitions(
    batch: TensorDictBase,
    rb: SourceTaggedReplayBuffer,
    labeller: QualityLabeller | None,
    supervised: bool = True,
) -> dict[str, float]:
    """Algorithm 3 lines 8-12 with Algorithm 2: flatten ``batch`` to transitions, label them,
    store all as source 0 and the harvested ones (also) as source 1.

    With ``supervised=False`` (or no labeller) nothing is labelled or harvested and nothing is
    returned; otherwise the share of harvested steps and of valid agent-steps.
    """
    flat = expand_done(batch).reshape(-1)
    stats: dict[str, float] = {}
    harvest = None
    if supervised and labeller is not None:
        labels, harvest = labeller(flat)
        stats = {"harvest_share": harvest.float().mean().item(), "label_share": labels.float().mean().item()}
    data = flat.select(*TRANSITION_KEYS)
    rb.extend(data, source=0)
    if harvest is not None and harvest.any():
        rb.extend(data[harvest], source=1)
    return stats


def store_harvest(
    batch: TensorDictBase,
    rb: SourceTaggedReplayBuffer,
    labeller: QualityLabeller | None,
    store: str = "labelled",
) -> dict[str, float]:
    """Algorithm 2 on a rollout of the diffusion policy: label every step (Algorithm 1) and store
    the harvested ones as source 1. ``store="labelled"`` (the paper) drops the rest; ``"all"``
    stores every step as source 0 too, as line 10 stores behaviour steps, so the critic's data of
    the diffusion policy is not selected on its outcome (``harvest.store``, beyond the paper).
    Without a labeller (``supervised=false``) nothing is judged and every step goes to source 0.
    Returns the harvested share."""
    if store not in HARVEST_STORES:
        raise ValueError(f"bad value for 'harvest.store': {store!r}; allowed: {list(HARVEST_STORES)}")
    flat = expand_done(batch).reshape(-1)
    data = flat.select(*TRANSITION_KEYS)
    if labeller is None:
        rb.extend(data, source=0)
        return {"harvest/harvest_share": 0.0, "harvest/label_share": 0.0}
    labels, harvest = labeller(flat)
    if store == "all":
        rb.extend(data, source=0)
    if harvest.any():
        rb.extend(data[harvest], source=1)
    return {
        "harvest/harvest_share": harvest.float().mean().item(),
        "harvest/label_share": labels.float().mean().item(),
    }


def make_labeller(
    labels: DictConfig, decision_period: float = 8.0, ring_radius: float = 2000.0
) -> QualityLabeller:
    """Algorithm 1 / 2 settings from the ``labels`` config section (angle in degrees);
    ``decision_period`` (s, the world's) converts the held current into its drift over a step;
    ``ring_radius`` (m, the world's) scales ``labels.hold_threshold`` (beyond the paper)."""
    return QualityLabeller(
        labels.eps_min,
        math.radians(labels.theta_threshold_deg),
        labels.min_ratio,
        drift_correction=bool(labels.get("drift_correction", True)),
        at_least_one=bool(labels.get("at_least_one", True)),
        decision_period=float(decision_period),
        hold=bool(labels.get("hold", False)),
        hold_threshold=float(labels.get("hold_threshold", 0.08)),
        ring_radius=float(ring_radius),
    )


# ---- losses
@register_loss("actor", "bc_regularised")
def _bc_actor_loss(algorithm: Any, a: DictConfig) -> LossModule:
    return BCRegularisedActorLoss(
        algorithm.actor,
        algorithm.critic,
        algorithm.ema_policy,
        bc_coef=0.0,  # SDAMARL switches the BC term on (algo.bc_weight, from ema_start)
        q_head=a.q_head,
        diffusion_sampler=a.bc_sampler,
        diffusion_steps=a.bc_steps,
        bc_target=a.bc_target,
        q_filter=bool(a.bc_filter),
    )


@register_loss("critic", "twin_q")
def _twin_q_critic_loss(algorithm: Any, a: DictConfig) -> LossModule:
    base = algorithm.base
    return TwinQLoss(
        algorithm.critic,
        actor_network=algorithm.actor,
        gamma=a.gamma,
        policy_noise=base["target_policy_noise"],
        noise_clip=base["target_noise_clip"],
        loss_function=a.loss_function,
    )


@register_loss("diffusion", "diffusion_ql")
def _diffusion_ql_loss(algorithm: Any, a: DictConfig) -> LossModule:
    return DiffusionActorLoss(
        algorithm.policy,
        algorithm.d_critic,
        eta=a.eta,
        grad_steps=a.grad_steps,
        normalize_q=bool(a.get("normalize_q", True)),  # eq26: false, plain -E[Q_i]
    )


@register_loss("diffusion_critic", "twin_q_max")
def _twin_q_max_loss(algorithm: Any, a: DictConfig) -> LossModule:
    cand = DiffusionCandidates(
        algorithm.ema_policy,
        num_candidates=a.num_candidates,
        sampler=a.candidate_sampler,
        steps=a.candidate_steps,
    )
    return TwinQLoss(algorithm.d_critic, cand, gamma=a.gamma, loss_function=a.loss_function)


def _torchrl_keys(loss: LossModule, a: DictConfig) -> LossModule:
    """Point a TorchRL multi-agent loss at this world's keys and give it a TD(0) estimator."""
    keys = dict(MULTIAGENT_KEYS)
    if "action" in loss._AcceptedKeys.__dataclass_fields__:
        keys["action"] = ACTION_KEY
    loss.set_keys(**keys)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=a.gamma)
    return loss


@register_loss("critic", "td3")
def _td3_critic_loss(algorithm: Any, a: DictConfig) -> LossModule:
    """TorchRL's ``TD3Loss`` as the normal agents' critic step (its ``loss_qvalue``): twin copies
    of the critic, target smoothing N(0, σ²) with σ = ``algo.target_policy_noise`` (0.2 if unset)."""
    noise = a.target_policy_noise if a.get("target_policy_noise") is not None else 0.2
    clip = a.target_noise_clip if a.get("target_noise_clip") is not None else 0.5
    loss = TD3Loss(
        algorithm.actor,
        algorithm.critic,
        bounds=(-1.0, 1.0),
        num_qvalue_nets=2,
        policy_noise=float(noise),
        noise_clip=float(clip),
        loss_function=a.loss_function,
    )
    return _torchrl_keys(loss, a)


# TD3Loss copies a one-head critic itself: a critic factory with this flag gets one head, whatever
# algo.base (any factory, a module:function one included, may set it)
_td3_critic_loss.one_head_critic = True  # type: ignore[attr-defined]


@register_loss("actor", "ddpg")
def _ddpg_actor_loss(algorithm: Any, a: DictConfig) -> LossModule:
    """TorchRL's ``DDPGLoss`` as the normal agents' actor step (its ``loss_actor``: −Q₁, no BC term),
    on the critic as the critic step trains it (``sdamarl.networks.critic_view``)."""
    crit = algorithm.critic_loss
    net = "qvalue_network" if getattr(crit, "qvalue_network_params", None) is not None else "value_network"
    loss = DDPGLoss(algorithm.actor, critic_view(crit, net), delay_actor=False, delay_value=False)
    return _torchrl_keys(loss, a)


# ------------------------------------------------------------------------------------ the algorithm
@register_algorithm
class SDAMARL(OffPolicyAlgorithm):
    """Algorithm 3. Attributes a loss factory may read (``register_loss``): ``actor``, ``critic``,
    ``critic_loss`` (built first), ``policy``, ``ema_policy``, ``d_critic``, ``base``."""

    name = "sdamarl"
    label = "SDA-MARL"
    extra_frames_name = "harvest"
    choices: ClassVar[Mapping[str, Sequence[Any]]] = {
        "algo.base": BASES,
        "algo.harvest": HARVEST_MODES,
        "algo.schedule": SCHEDULES,
        "algo.candidate_sampler": SAMPLERS,
        "algo.bc_sampler": SAMPLERS,
        "harvest.sampler": SAMPLERS,
        "algo.q_head": ("first", "min", "mean"),
        "algo.bc_target": BC_TARGETS,
        "algo.critic_batch": CRITIC_BATCHES,
        "harvest.store": HARVEST_STORES,
        "algo.diffusion_batch": DIFFUSION_BATCHES,
        "harvest.policy": HARVEST_POLICIES,
    }

    @classmethod
    def check(cls, cfg: DictConfig) -> None:
        base_settings(cfg.algo)
        check_loss_names(cfg.algo)  # registered names (register_loss) or "module:factory"
        h = cfg.algo.get("ema_horizon")
        if h is not None and (isinstance(h, bool) or not isinstance(h, int | float) or h <= 0):
            raise ValueError(f"bad value for 'algo.ema_horizon': {h!r}; allowed: null or a number > 0")
        check_bc_ratio(cfg)
        d_batch = cfg.algo.get("diffusion_batch")
        if d_batch in ("harvested", "replay_harvested") and not cfg.algo.supervised:
            raise ValueError(
                f"bad value for 'algo.diffusion_batch': {d_batch!r} with algo.supervised=false (no "
                "labels, so no source 1 to learn from); allowed there: null or 'mixed'"
            )
        for key in ("normalize_q",):
            v = cfg.algo.get(key, True)
            if not isinstance(v, bool):
                raise ValueError(f"bad value for 'algo.{key}': {v!r}; allowed: true or false")
        abp = cfg.algo.get("actor_batch_priorities", False)
        if not isinstance(abp, bool):
            raise ValueError(f"bad value for 'algo.actor_batch_priorities': {abp!r}; allowed: true or false")
        k = cfg.diagnostics.interval
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(f"bad value for 'diagnostics.interval': {k!r}; allowed: an int >= 0 (0: off)")

    def __init__(self, cfg: DictConfig, env: AUVTrackingEnv) -> None:
        super().__init__(cfg, env)
        a, net, n, obs = self.algo, cfg.network, env.n_agents, env.obs_dim
        self.base = base_settings(a)
        # line 1: the MADDPG model (normal agents)
        self.actor = build_actor(cfg, env)
        # a critic loss that copies its critic itself (TorchRL's TD3Loss) gets one head
        one_head = getattr(resolve_loss("critic", a.critic_loss), "one_head_critic", False)
        heads = 1 if one_head else self.base["num_q"]
        self.critic = build_critic(cfg, env, num_q=heads)
        # the diffusion agents: policy, EMA copy, twin critics (eq27)
        self.diffusion = bool(a.diffusion)
        self.policy: DiffusionPolicy | None = None
        self.ema_policy: DiffusionPolicy | None = None
        self.d_critic = None
        if self.diffusion:
            self.policy = make_diffusion_policy(
                n,
                obs,
                T=a.diffusion_steps,
                schedule=a.schedule,
                hidden=net.eps_hidden,
                depth=net.eps_depth,
                share_params=net.share_eps,
                device=self.device,
            )
            self.ema_policy = ema_copy(self.policy)
            self.d_critic = build_critic(cfg, env, num_q=2)
        self.add_exploration(self.actor)
        self.eval_policy = self.actor
        self.extra_frames_in_budget = bool(cfg.harvest.in_budget)
        # Alg. 3 lines 18-20: per-step EMA decay (algo.ema_horizon: a time constant in updates)
        h = a.get("ema_horizon")
        self.ema_decay = float(a.ema_decay) if h is None else ema_decay_for_horizon(h, int(a.ema_interval))
        self.diffusion_updates = 0
        self.bc_weight = float(a.bc_weight)  # λ; algo.bc_ratio moves it (balanced_bc_weight)
        self._rb: SourceTaggedReplayBuffer | None = None

        # loss modules (registered names or module:factory) and the update steps of lines 14-21
        self.critic_loss = resolve_loss("critic", a.critic_loss)(self, a)  # first: an actor loss may
        self.actor_loss = resolve_loss("actor", a.actor_loss)(self, a)  # read the critic it trains
        self._switch_bc()
        critic_lr, actor_lr = float(a.critic_lr or a.lr), float(a.actor_lr or a.lr)
        self.steps = [
            self._step(
                "critic",
                self.critic_loss,
                critic_lr,
                objective_keys(self.critic_loss, "critic"),
                priorities=True,
                batch=str(a.critic_batch),
            ),  # line 14-15: eq27, eq29
            self._step(
                "actor",
                self.actor_loss,
                actor_lr,
                objective_keys(self.actor_loss, "actor"),
                every=int(self.base["policy_delay"]),
            ),  # line 16
        ]
        if a.critic_batch != "replay" and a.actor_batch_priorities:
            # the critic's TD errors on the actors' batch as its priorities (no optimiser): without
            # them no critic step ever rates a source-1 row, its priorities stay at the maximum and
            # source 1 fills the actors' batches (diag/source1_share, docs/sdamarl_diagnosis.md)
            self.steps.insert(
                1, UpdateStep("critic_td", self.critic_loss, {}, batch="replay", priorities=True)
            )
        if self.diffusion:
            self.diffusion_loss = resolve_loss("diffusion", a.diffusion_loss)(self, a)
            self.d_critic_loss = resolve_loss("diffusion_critic", a.diffusion_critic_loss)(self, a)
            d_lr = float(a.diffusion_lr or a.lr)
            d_batch = a.get("diffusion_batch") or ("harvested" if a.supervised else "mixed")
            rows = d_batch == "replay_harvested"  # Alg. 3 line 17: the source-1 rows of B
            on = {
                "batch": "replay" if rows else d_batch,
                "rows": harvested_rows if rows else None,
                "every": int(a.diffusion_interval),
                "ready": self._has_harvest if d_batch == "harvested" else None,
            }
            self.steps += [
                self._step(
                    "d_critic",
                    self.d_critic_loss,
                    critic_lr,  # lines 17-18: eq27-29
                    priorities=bool(a.diffusion_priorities),
                    **on,
                ),
                self._step(
                    "diffusion",
                    self.diffusion_loss,
                    d_lr,  # lines 19-20: eq23-26, EMA
                    after=self._after_diffusion_step,
                    **on,
                ),
            ]

        # Alg. 2: the EMA diffusion policy (harvest.policy=online: π_θ) + N(0, σ) harvests in
        # worlds of its own
        h = cfg.harvest
        self.harvesting = self.diffusion and a.harvest == "diffusion"
        self.harvester: ResumableCollector | None = None
        if self.harvesting:
            harvest_env = make_env(cfg.env, h.num_envs, cfg.seed + 1, self.device)
            acting = self.policy if h.get("policy", "ema") == "online" else self.ema_policy
            policy = make_harvest_policy(acting, harvest_env, h.sigma, h.sampler, h.steps)
            self.harvester = ResumableCollector(
                harvest_env, policy, h.frames_per_batch, cfg.collector.total_frames
            )
        self.labeller: QualityLabeller | None = None
        if self.diffusion and a.supervised:
            self.labeller = make_labeller(cfg.labels, env.cfg.decision_period, env.cfg.ring_radius)

    @staticmethod
    def _step(
        name: str, loss: LossModule, lr: float, keys: list[str] | None = None, **kwargs: Any
    ) -> UpdateStep:
        """One of the four update steps: one optimiser named like the step, on what the loss
        trains (its actor network, or its critic), summing ``keys`` (None: every ``loss_*``)."""
        trained = params(loss, "actor_network") if name in ("actor", "diffusion") else critic_params(loss)
        return UpdateStep(name, loss, {name: Objective(trained, lr, keys)}, **kwargs)

    @property
    def bc_on(self) -> bool:
        """Whether the DDPG actors' BC term is on: with diffusion agents, from ``algo.ema_start``
        diffusion updates (an untrained diffusion policy would pull the actors towards noise)."""
        return self.diffusion and self.diffusion_updates >= self.algo.ema_start

    def _switch_bc(self) -> None:
        """The one place that sets the actor loss's BC weight: λ (:attr:`bc_weight`: ``algo.bc_weight``,
        or where ``algo.bc_ratio`` has moved it) when :attr:`bc_on`, else 0 (a swapped-in actor
        loss without a BC term is left alone)."""
        if hasattr(self.actor_loss, "bc_coef"):
            self.actor_loss.bc_coef = self.bc_weight if self.bc_on else 0.0

    def balance_bc(self, ratio: float | None = None) -> float | None:
        """``algo.bc_ratio``: move λ towards the weight at which ‖g_BC‖/‖g_Q‖ is the target
        (:func:`balanced_bc_weight`), from ``ratio`` measured at the probe weight (λ, or 1 while λ
        is 0) or, when None, from a measurement of its own on ``algo.bc_ratio_batch`` rows drawn
        as the diagnostics draw theirs (every RNG put back). Returns the ratio used (None: no BC
        term to measure, λ kept)."""
        a = self.algo
        if ratio is None:
            with rng_preserved(self._rb.generator):
                probed = self._bc_probe(self._rb.sample(int(a.bc_ratio_batch)))
            if probed is None:
                return None
            ratio = float(probed[0]["grad_ratio_bc_q"])
        self.bc_weight = balanced_bc_weight(
            self.bc_weight,
            self.bc_weight or 1.0,
            ratio,
            float(a.bc_ratio),
            float(a.bc_ratio_horizon),
            bounds=(float(a.bc_weight) / BC_RATIO_RANGE, float(a.bc_weight) * BC_RATIO_RANGE),
        )
        self._switch_bc()
        return ratio

    def _bc_probe(self, batch: TensorDictBase) -> tuple[dict[str, Tensor], TensorDictBase] | None:
        """The BC and −Q gradient statistics of the DDPG actors on ``batch``
        (:func:`~sdamarl.diagnostics.bc_q_gradient_stats`) and the actor loss's terms, with the
        loss's own target and filter at the probe weight: λ, or 1 while λ is 0 (a probe of the
        direction while the term itself is off). None when the actor loss has no BC term, or no
        target yet (``algo.bc_target=diffusion`` without an EMA policy)."""
        loss, a = self.actor_loss, self.algo
        has_target = a.bc_target == "stored" or self.ema_policy is not None
        if not (isinstance(loss, BCRegularisedActorLoss) and has_target):
            return None
        coef, diag = loss.bc_coef, loss.diagnostics
        loss.bc_coef, loss.diagnostics = self.bc_weight or 1.0, True
        try:
            terms = loss(batch)
            grads = bc_q_gradient_stats(
                terms["loss_q"], terms["loss_bc_reg"], params(loss, "actor_network"), retain_graph=False
            )
        finally:
            loss.bc_coef, loss.diagnostics = coef, diag
        return grads, terms

    # -------------------------------------------------------------- hooks
    def _has_harvest(self) -> bool:
        return self._rb is not None and self._rb.size_per_source()[1] > 0

    def _after_diffusion_step(self, out: TensorDictBase) -> None:
        """Alg. 3 lines 18-20: EMA (hard copy until ema_start, then every I_ema updates); the DDPG
        actors' BC term switches on once the EMA starts."""
        a = self.algo
        self.diffusion_updates += 1
        if self.diffusion_updates < a.ema_start:
            sync(self.ema_policy, self.policy)
        elif self.diffusion_updates % a.ema_interval == 0:
            ema_update(self.ema_policy, self.policy, self.ema_decay)
        self._switch_bc()

    def sources(self, rb: SourceTaggedReplayBuffer | None) -> dict[str, Callable[[], TensorDictBase]]:
        self._rb = rb
        bs = self.algo.batch_size
        return {
            "replay": lambda: rb.sample(bs),  # line 16: both sources
            "interaction": lambda: rb.sample_source(0, bs),  # algo.critic_batch=interaction
            "harvested": lambda: rb.sample_harvested(bs),  # line 17: source 1
            "mixed": lambda: rb.sample(bs),  # algo.diffusion_batch=mixed: a draw of its own
        }

    def before_batch(
        self, counters: Mapping[str, int], rb: SourceTaggedReplayBuffer | None
    ) -> tuple[int, dict[str, float]]:
        """Alg. 3 line 6 (Alg. 2): a harvest round every ``harvest.interval`` behaviour batches."""
        h = self.cfg.harvest
        if self.harvester is None or counters["batches"] % h.interval:
            return 0, {}
        harvest = self.harvester.next()
        stats = store_harvest(harvest, rb, self.labeller, str(h.store))
        stats.update(
            {
                f"harvest/{k.split('/')[-1]}": v
                for k, v in batch_stats(harvest, self.cfg.eval.threshold).items()
            }
        )
        return h.frames_per_batch, stats

    def process_batch(self, batch: TensorDictBase, rb: SourceTaggedReplayBuffer | None) -> dict[str, float]:
        """Line 10: the behaviour transitions are source 0 (``algo.harvest=behaviour``: labelled,
        and the valid ones stored again as source 1)."""
        labeller = self.labeller if self.algo.harvest == "behaviour" else None
        return store_transitions(batch, rb, labeller)

    def after_batch(self, counters: Mapping[str, int]) -> dict[str, float]:
        """Exploration annealing; once updates run, the diagnostics of :meth:`diagnose` every
        ``diagnostics.interval``-th batch, and ``algo.bc_ratio``'s step (:meth:`balance_bc`) every
        ``algo.bc_ratio_interval``-th, after them: where both fall on one batch and draw as many
        rows, the rule takes the ratio the diagnostics just measured (the same rows, the same λ),
        so the run is the same with the diagnostics on or off."""
        out = super().after_batch(counters)
        rb, a = self._rb, self.algo
        if rb is None or len(rb) < a.min_buffer:
            return out
        batches, k = counters["batches"], int(self.cfg.diagnostics.interval)
        diagnosed = bool(k) and batches % k == 0
        if diagnosed:
            out.update(self.diagnose())
        if a.get("bc_ratio") is not None and batches % int(a.bc_ratio_interval) == 0:
            same_rows = diagnosed and int(self.cfg.diagnostics.batch_size) == int(a.bc_ratio_batch)
            self.balance_bc(out.get("diag/grad_ratio_bc_q") if same_rows else None)
        return out

    def diagnose(self) -> dict[str, float]:
        """What costs SDA-MARL, measured on a batch of its own (``diagnostics.batch_size`` from the
        replay, as the normal agents' batches are drawn), with every RNG put back afterwards
        (:func:`~sdamarl.checkpoint.rng_preserved`): the run is bit-identical with or without them.

        - ``diag/source1_share``: share of the normal agents' batch from source 1 (harvested);
        - ``diag/grad_cos_bc_q``, ``diag/grad_ratio_bc_q``: cosine and norm ratio ‖g_BC‖ / ‖g_Q‖ of
          the BC and −Q gradients on the DDPG actors' parameters (:meth:`_bc_probe`: the loss's
          own target and filter at the current λ, or 1 while that is 0); ``diag/bc_on`` says
          whether the term is on, ``diag/bc_weight`` is λ (before ``algo.bc_ratio`` moves it);
        - ``diag/q_prefers_target``: share of (sample, agent) rows with Q(s, a_target) > Q(s, π(s));
          ``diag/bc_share`` (rows that get BC gradient), ``diag/target_mse``,
          ``diag/action_norm``, ``diag/target_action_norm``;
        - ``diag/ema_online_distance`` against ``diag/online_resample_distance``: the EMA policy's
          actions against the online one's under the same noise, and two draws of the online one;
          ``diag/ema_snapshot_weight``: the weight the EMA still gives the copy taken at ``ema_start``.
        """
        rb, a = self._rb, self.algo
        out: dict[str, float] = {"diag/bc_on": float(self.bc_on)}
        with rng_preserved(rb.generator):
            batch = rb.sample(int(self.cfg.diagnostics.batch_size))
            out["diag/source1_share"] = source_share(batch).item()
            probed = self._bc_probe(batch)
            if probed is not None:
                grads, terms = probed
                for key in (*grads, *DIAGNOSTIC_KEYS):
                    value = grads[key] if key in grads else terms[key]
                    out[f"diag/{key}"] = float(value)
                out["diag/bc_weight"] = self.bc_weight
            if self.ema_policy is not None:
                obs = batch.get(OBS_KEY)
                dist = ema_online_distance(
                    self.ema_policy, self.policy, obs, sampler=a.bc_sampler, steps=a.bc_steps
                )
                out.update({f"diag/{k}": v.item() for k, v in dist.items()})
                steps = max(0, (self.diffusion_updates - int(a.ema_start)) // int(a.ema_interval))
                out["diag/ema_snapshot_weight"] = ema_snapshot_weight(self.ema_decay, steps)
        return out

    # -------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict[str, Any]:
        out = super().state_dict()
        out["diffusion_updates"] = self.diffusion_updates  # the BC switch follows from it
        out["bc_weight"] = self.bc_weight  # λ where algo.bc_ratio moved it
        if self.ema_policy is not None:
            out["ema_policy"] = self.ema_policy.state_dict()
        if self.harvester is not None:
            out["harvester"] = self.harvester.state_dict()
        return out

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        super().load_state_dict(state)
        self.diffusion_updates = int(state["diffusion_updates"])
        self.bc_weight = float(state.get("bc_weight", self.algo.bc_weight))  # older checkpoints: none
        self._switch_bc()
        if self.ema_policy is not None:
            self.ema_policy.load_state_dict(state["ema_policy"])
        if self.harvester is not None:
            self.harvester.load_state_dict(state["harvester"])
