"""What an algorithm is: a few hooks over the shared :class:`~sdamarl.learner.Learner` and loop.

In the spirit of BenchMARL's ``Algorithm``, a subclass says

- what it builds: ``collection_policy`` (acts while collecting), ``eval_policy`` (deterministic
  evaluation), its loss modules and :class:`~sdamarl.learner.UpdateStep` list (``steps``);
- which batches its steps read: :meth:`sources` (``"replay"`` by default; SDA-MARL adds
  ``"harvested"``; on-policy algorithms read the fresh rollout);
- how a collected batch is processed before storage: :meth:`process_batch` (labels and harvest for
  SDA-MARL; advantages for on-policy algorithms) and how many updates are due
  (:meth:`updates_due`);
- extra rollouts before a batch (:meth:`before_batch`, SDA-MARL's harvest), what changes after one
  (:meth:`after_batch`, exploration annealing), and its own state for exact resume.

The loop (:mod:`sdamarl.loop`) owns collection, storage, evaluation, logging and checkpoints.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule

from envs import AUVTrackingEnv
from sdamarl.algorithms.registry import resolve_loss
from sdamarl.collect import TRANSITION_KEYS, ResumableCollector, expand_done, make_exploration_policy
from sdamarl.config import check_choices
from sdamarl.learner import Learner, Objective, UpdateStep, params
from sdamarl.networks import make_critic, make_ddpg_actor
from sdamarl.replay import SourceTaggedReplayBuffer
from sdamarl.tensor_losses import tensor_loss

__all__ = [
    "COMMON_CHOICES",
    "CRITIC_KEYS",
    "RECIPES",
    "Algorithm",
    "OffPolicyAlgorithm",
    "UpdateSchedule",
    "build_actor",
    "build_critic",
    "critic_params",
    "make_replay_buffer",
    "objective_keys",
]

#: where an algorithm's recipe (``<name>.py``) and config (``<name>.yaml``) live
RECIPES = Path(__file__).resolve().parents[2] / "recipes"
#: allowed values of the keys every recipe shares (``recipes/defaults.yaml``); scenario and logger
#: backends are added by :mod:`sdamarl.loop`, which owns them
COMMON_CHOICES: dict[str, Sequence[Any]] = {"algo.loss_function": ("l2", "l1", "smooth_l1")}


def build_actor(cfg: DictConfig, env: AUVTrackingEnv) -> TensorDictModule:
    """Decentralised deterministic actors of the ``network`` section (the same for every algorithm)."""
    net = cfg.network
    return make_ddpg_actor(
        env.n_agents,
        env.obs_dim,
        hidden=net.actor_hidden,
        depth=net.actor_depth,
        share_params=net.share_actor,
        device=cfg.device,
    )


def build_critic(
    cfg: DictConfig, env: AUVTrackingEnv, num_q: int = 1, centralised: bool = True
) -> TensorDictModule:
    """Critic(s) of the ``network`` section (the same for every algorithm): centralised
    Q_i(o_1..o_N, a_1..a_N), or local Q_i(o_i, a_i) with ``centralised=False``."""
    net = cfg.network
    return make_critic(
        env.n_agents,
        env.obs_dim,
        hidden=net.critic_hidden,
        depth=net.critic_depth,
        share_params=net.share_critic,
        centralised=centralised,
        device=cfg.device,
        num_q=num_q,
    )


#: ``loss_*`` keys that train a critic (ours and TorchRL's); every other ``loss_*`` key of a
#: swapped-in loss trains its actor (``loss_alpha``: SAC's temperature, left out of both).
CRITIC_KEYS = ("loss_qvalue", "loss_value", "loss_critic")


def objective_keys(loss, role: str) -> list[str]:
    """The ``loss_*`` outputs of ``loss`` that a ``role`` (``"critic"`` or ``"actor"``) optimiser
    sums, from the loss module's ``out_keys``: a swapped-in TorchRL ``TD3Loss`` in the critic
    slot contributes its ``loss_qvalue``, a ``DDPGLoss`` in the actor slot its ``loss_actor``."""
    keys = [k for k in loss.out_keys if isinstance(k, str) and k.startswith("loss_")]
    if role == "critic":
        out = [k for k in keys if k in CRITIC_KEYS]
    else:
        out = [k for k in keys if k not in CRITIC_KEYS and k != "loss_alpha"]
    if not out:
        raise ValueError(f"{type(loss).__name__} outputs no {role} loss among {keys}")
    return out


def critic_params(loss) -> list:
    for net in ("qvalue_network", "value_network"):
        if getattr(loss, f"{net}_params", None) is not None:
            return params(loss, net)
    raise ValueError(f"{type(loss).__name__} has no qvalue_network_params or value_network_params")


class Algorithm:
    """Base class: subclasses set ``collection_policy``, ``eval_policy`` and ``steps``.

    A subclass registers itself with ``@register_algorithm`` (``sdamarl.algorithms.registry``) under
    its ``name``; its config is ``recipes/<name>.yaml`` (:meth:`config_path`) and its recipe
    ``recipes/<name>.py``. It owns the allowed values of its keys (``choices``, checked with the
    shared ones by :meth:`check_config`) and any further check (:meth:`check`).
    """

    #: registry name (``ALGORITHMS[name]``), recipe and yaml name
    name: ClassVar[str] = ""
    #: how tables and figures call it (the benchmark's default label)
    label: ClassVar[str] = ""
    #: allowed values of the algorithm's own enum-like keys (dotted keys → allowed values)
    choices: ClassVar[Mapping[str, Sequence[Any]]] = {}
    #: on-policy algorithms learn from the fresh batch only (no replay)
    on_policy: ClassVar[bool] = False
    #: what the frames of :meth:`before_batch` are called in the logs (``frames/<name>``)
    extra_frames_name: ClassVar[str] = "extra"
    #: whether :meth:`before_batch`'s frames count in the frame budget (``collector.total_frames``)
    extra_frames_in_budget: bool = True

    collection_policy: TensorDictModule
    eval_policy: TensorDictModule
    steps: list[UpdateStep]

    def __init__(self, cfg: DictConfig, env: AUVTrackingEnv) -> None:
        type(self).check_config(cfg)  # however it is built: recipe, load_run, bench_train, a test
        self.cfg, self.env = cfg, env
        self.algo = cfg.algo
        self.device = cfg.device

    # -------------------------------------------------------------- config
    @classmethod
    def config_path(cls) -> Path:
        """The algorithm's yaml, found by its name: ``recipes/<name>.yaml``."""
        return RECIPES / f"{cls.name}.yaml"

    @classmethod
    def check_config(cls, cfg: DictConfig) -> None:
        """Raise ``ValueError`` naming the key, the bad value and what is allowed: the shared
        choices, the algorithm's ``choices`` and its own :meth:`check`. Every way of building an
        algorithm from a config (recipes, ``sdamarl.runs.load_run``, ``bench_train``) runs it."""
        check_choices(cfg, {**COMMON_CHOICES, **cls.choices})
        cls.check(cfg)

    @classmethod
    def check(cls, cfg: DictConfig) -> None:
        """Checks beyond :attr:`choices` (loss names, ranges...); none by default."""

    def step_loss(self, default: Callable[[], Any]) -> Any:
        """The loss of the algorithm's update step: ``algo.loss`` (a name registered with
        ``register_loss("step", ...)`` or ``module:factory``, called as ``factory(algorithm,
        algo_cfg)``) when set, else ``default()``."""
        name = self.algo.get("loss")
        return default() if name is None else resolve_loss("step", name)(self, self.algo)

    # -------------------------------------------------------------- storage and schedule
    def make_buffer(self) -> SourceTaggedReplayBuffer | None:
        return None

    def sources(self, rb: SourceTaggedReplayBuffer | None) -> dict[str, Callable[[], TensorDictBase]]:
        return {}

    def process_batch(self, batch: TensorDictBase, rb: SourceTaggedReplayBuffer | None) -> dict[str, float]:
        return {}

    def updates_due(self, counters: Mapping[str, int], rb: SourceTaggedReplayBuffer | None) -> int:
        return 0

    def store(
        self, batch: TensorDictBase, rb: SourceTaggedReplayBuffer | None, counters: Mapping[str, int]
    ) -> dict[str, float]:
        """Line 10: what the loop calls after each behaviour batch (:meth:`process_batch` here;
        off-policy algorithms also anneal the replay and report its sizes)."""
        return self.process_batch(batch, rb)

    def make_collector(self, env: AUVTrackingEnv) -> ResumableCollector:
        """What collects the behaviour batches: the synchronous, exactly resumable
        :class:`~sdamarl.collect.ResumableCollector` over ``env`` by default (MA-A3C: workers)."""
        c = self.cfg.collector
        return ResumableCollector(env, self.collection_policy, c.frames_per_batch, c.total_frames)

    # -------------------------------------------------------------- around a batch
    def before_batch(
        self, counters: Mapping[str, int], rb: SourceTaggedReplayBuffer | None
    ) -> tuple[int, dict[str, float]]:
        """Extra interaction before the next behaviour batch: ``(frames used, scalars)``."""
        return 0, {}

    def after_batch(self, counters: Mapping[str, int]) -> dict[str, float]:
        return {}

    def make_learner(self, rb: SourceTaggedReplayBuffer | None) -> Learner:
        a = self.algo
        return Learner(
            self.steps,
            tau=a.tau,
            grad_clip=a.grad_clip,
            on_priorities=None if rb is None else rb.update_priority,
            lr_scale=float(a.get("lr_scale", 1.0)),
            compile=bool(self.cfg.get("compile", False)),
            compile_mode=str(self.cfg.get("compile_mode", "default")),
            precision=str(self.cfg.get("precision", "fp32")),
        )

    # -------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        pass


class OffPolicyAlgorithm(Algorithm):
    """Replay-based algorithms: a source-tagged prioritised buffer, Gaussian exploration noise on a
    deterministic actor (``self.actor``) unless a subclass sets ``collection_policy`` itself, every
    transition stored as source 0, and Algorithm 3's schedule (S_min, I_update)."""

    def __init__(self, cfg: DictConfig, env: AUVTrackingEnv) -> None:
        super().__init__(cfg, env)
        a = self.algo
        self.schedule = UpdateSchedule(a.min_buffer, a.update_interval, a.updates_per_step)
        self.exploration = None

    def add_exploration(self, actor: TensorDictModule) -> None:
        """Behaviour policy ``actor + N(0, σ)``, σ annealed per batch (``explore.*``)."""
        e, c = self.cfg.explore, self.cfg.collector
        self.collection_policy = make_exploration_policy(
            actor,
            self.env,
            e.sigma_init,
            e.sigma_end,
            annealing_num_steps=e.anneal_frames // c.frames_per_batch,
        )
        self.exploration = self.collection_policy[-1]

    def actor_critic_step(self, loss: Any, actor_every: int = 1) -> UpdateStep:
        """One update step of an actor-critic loss: a critic optimiser on its critic keys, an actor
        optimiser on its actor keys (every ``actor_every`` calls), a temperature optimiser on
        ``loss_alpha`` when the loss learns one; priorities from its ``td_error``.

        With ``update_path=fast`` (``recipes/defaults.yaml``) the step's loss is computed by
        :func:`sdamarl.tensor_losses.tensor_loss` of ``loss`` (the same arithmetic as plain tensor
        ops over ``loss``'s own parameters) where it reproduces ``loss``'s configuration; a loss
        swapped in by ``algo.loss`` (the user's), or one it does not cover, runs its own forward
        (as with ``update_path=module``)."""
        a = self.algo
        lr = float(a.lr)
        objectives = {
            "critic": Objective(
                critic_params(loss), float(a.critic_lr or lr), objective_keys(loss, "critic")
            ),
            "actor": Objective(
                params(loss, "actor_network"),
                float(a.actor_lr or lr),
                objective_keys(loss, "actor"),
                every=int(actor_every),
            ),
        }
        if "loss_alpha" in loss.out_keys and getattr(loss, "log_alpha", None) is not None:
            objectives["alpha"] = Objective([loss.log_alpha], float(a.get("alpha_lr") or lr), ["loss_alpha"])
        return UpdateStep(self.name, loss, objectives, priorities=True, forward=self.fast_forward(loss))

    def fast_forward(self, loss: Any) -> Any:
        """The tensor forward of ``loss`` under ``update_path=fast`` (None: the module's forward)."""
        if str(self.cfg.get("update_path", "module")) != "fast" or self.algo.get("loss") is not None:
            return None
        return tensor_loss(loss)

    def make_buffer(self) -> SourceTaggedReplayBuffer:
        return make_replay_buffer(self.cfg.replay, self.algo.batch_size, self.cfg.seed, self.device)

    def sources(self, rb: SourceTaggedReplayBuffer | None) -> dict[str, Callable[[], TensorDictBase]]:
        bs = self.algo.batch_size
        return {"replay": lambda: rb.sample(bs)}

    def process_batch(self, batch: TensorDictBase, rb: SourceTaggedReplayBuffer | None) -> dict[str, float]:
        rb.extend(self.transitions(batch), source=0)
        return {}

    def store(
        self, batch: TensorDictBase, rb: SourceTaggedReplayBuffer | None, counters: Mapping[str, int]
    ) -> dict[str, float]:
        """:meth:`process_batch`, then the importance-weight exponent β annealed linearly from
        ``replay.beta`` to ``replay.beta_end`` over ``collector.total_frames``, and the sizes of the
        buffer's partitions for the logs."""
        stats = self.process_batch(batch, rb)
        r = self.cfg.replay
        if "beta_end" in r:
            rb.beta = r.beta + (r.beta_end - r.beta) * min(
                1.0, counters["frames"] / self.cfg.collector.total_frames
            )
        sizes = rb.size_per_source()
        return {**stats, "buffer/source0": sizes[0], "buffer/source1": sizes[1]}

    def transitions(self, batch: TensorDictBase) -> TensorDictBase:
        """What a transition keeps in the buffer (``TRANSITION_KEYS``), flattened to ``[B]``."""
        return expand_done(batch).reshape(-1).select(*TRANSITION_KEYS)

    def updates_due(self, counters: Mapping[str, int], rb: SourceTaggedReplayBuffer | None) -> int:
        return self.schedule.due(counters["behaviour_frames"], len(rb))

    def after_batch(self, counters: Mapping[str, int]) -> dict[str, float]:
        if self.exploration is None:
            return {}
        self.exploration.step()  # anneal the exploration noise once per batch
        return {"sigma": self.exploration.sigma.item()}

    def state_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"schedule": self.schedule.state_dict()}
        if self.exploration is not None:
            out["exploration"] = self.exploration.state_dict()
        return out

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.schedule.load_state_dict(state["schedule"])
        if self.exploration is not None:
            self.exploration.load_state_dict(state["exploration"])


# ------------------------------------------------------------------------------------ replay
@dataclass
class UpdateSchedule:
    """Algorithm 3: no update until the buffer holds ``min_buffer`` (S_min) transitions, then
    ``updates_per_step`` gradient updates every ``update_interval`` (I_update) frames."""

    min_buffer: int
    update_interval: int
    updates_per_step: int
    last_update_frame: int = 0

    def due(self, frames: int, buffer_size: int) -> int:
        """Number of gradient updates to run now (0 if none), given the frame counter."""
        if buffer_size < self.min_buffer:
            self.last_update_frame = frames
            return 0
        rounds = (frames - self.last_update_frame) // self.update_interval
        self.last_update_frame += rounds * self.update_interval
        return rounds * self.updates_per_step

    def state_dict(self) -> dict[str, int]:
        return {"last_update_frame": self.last_update_frame}

    def load_state_dict(self, state: Mapping[str, int]) -> None:
        self.last_update_frame = int(state["last_update_frame"])


def make_replay_buffer(
    replay: DictConfig, batch_size: int, seed: int, device="cpu"
) -> SourceTaggedReplayBuffer:
    """The source-tagged buffer of Algorithm 3 line 2 from the ``replay`` config section."""
    return SourceTaggedReplayBuffer(
        capacity=replay.capacity,
        source1_capacity=replay.source1_capacity,
        alpha=replay.alpha,
        beta=replay.beta,
        batch_size=batch_size,
        seed=seed,
        device=device,
    )
