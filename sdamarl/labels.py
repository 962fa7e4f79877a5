"""Tracking-quality labels (Algorithm 1, eq30–eq34b) and the harvest rule (Algorithm 2).

Everything is vectorised over any leading dims (worlds, time) and over agents: positions are
``[..., N, D]`` tensors and labels are ``[..., N]`` booleans.

Choices the paper leaves open (see ``docs/replay_and_labels.md``):

* Moving targets, eq33: the distance *before* the step is measured to the target where it was
  before the step, the distance *after* the step to where it is after the step,
  ``||p_curr - target_curr|| < ||p_prev - target_prev||``. The direction of eq30/eq32 uses the
  target before the step (what the agent could aim at when it acted).
* The boundary ``||Δp|| == eps_min`` gives label 0 (eq31 asks for ``>``).
* Zero-length vectors (no move, or an agent sitting on its target) give ``aligned = 0``, never NaN.
* Harvest threshold: ``max(1, floor(N * min_ratio))`` valid agents, so N < 3 still needs one
  (``at_least_one=False``: the printed ``floor(N * min_ratio)``, 0 for N < 3).
* Ocean current (our reading, ``drift_correction``): eq31 and the direction of eq32/eq34a use the
  displacement through the water, ``Δp − c·Δt`` (``c`` the current at the agent held over the
  decision, ``Δt`` the decision period), so a drifting agent with zero thrust is not "moving";
  eq33 stays on true positions. ``drift_correction=False`` is the paper's raw ``Δp``.

Beyond the paper (off by default; issue 18), ``hold``: an agent-step that starts and ends within
the tracking threshold of its target (distance < ``hold_threshold × ring_radius``, the world's
``normalized_distance < 0.08`` of the evaluation's tracking accuracy) is valid too, whether or not
it moved ε_min or got closer: Algorithm 1 alone never labels station-keeping valid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

__all__ = [
    "QualityLabeller",
    "harvest_mask",
    "harvest_threshold",
    "labels_from_tensordict",
    "quality_labels",
]

POSITION_KEY = ("agents", "info", "position")
NEXT_POSITION_KEY = ("next", "agents", "info", "position")
ASSIGNED_KEY = ("agents", "info", "assigned_target")
TARGETS_KEY = ("targets", "position")
NEXT_TARGETS_KEY = ("next", "targets", "position")
CURRENT_KEY = ("agents", "info", "current")  # m/s at each agent, held over the decision
LABEL_KEY = ("agents", "quality_label")
HARVEST_KEY = "harvest"
DEFAULT_DECISION_PERIOD = 8.0  # s, the default world's decision period (0.1 s x 80 sub-steps)
DEFAULT_RING_RADIUS = 2000.0  # m, the default world's ring radius (normalized_distance = d / it)
DEFAULT_HOLD_THRESHOLD = 0.08  # of the ring radius: sdamarl.evaluation.TRACKING_THRESHOLD


def _check_params(eps_min: float, theta_threshold: float) -> None:
    if not (math.isfinite(eps_min) and eps_min > 0):
        raise ValueError(f"eps_min must be a finite number > 0 (eq31), got eps_min={eps_min!r}")
    if not (0.0 < theta_threshold < math.pi / 2):
        raise ValueError(
            "theta_threshold must be in radians in the open interval (0, pi/2) (eq34a), "
            f"got theta_threshold={theta_threshold!r}"
        )


def _check_period(decision_period: float) -> None:
    if isinstance(decision_period, bool) or not isinstance(decision_period, int | float):
        raise ValueError(f"decision_period must be a number of seconds > 0, got {decision_period!r}")
    if not (math.isfinite(decision_period) and decision_period > 0):
        raise ValueError(
            f"decision_period must be a finite number of seconds > 0 (env.cfg.decision_period, 8 s by "
            f"default), got decision_period={decision_period!r}"
        )


def _check_positive(name: str, value: float, hint: str) -> None:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not (math.isfinite(value) and value > 0)
    ):
        raise ValueError(f"{name} must be a finite number > 0 ({hint}), got {name}={value!r}")


def _check_flag(name: str, value: bool) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be True or False, got {value!r}")


def _check_ratio(min_ratio: float) -> None:
    if not (0.0 <= min_ratio <= 1.0):
        raise ValueError(f"min_ratio must be in [0, 1] (Alg. 2 uses 1/3), got {min_ratio!r}")


def quality_labels(
    p_prev: torch.Tensor,
    p_curr: torch.Tensor,
    target_prev: torch.Tensor,
    target_curr: torch.Tensor,
    eps_min: float,
    theta_threshold: float,
    current: torch.Tensor | None = None,
    decision_period: float | None = None,
    hold_radius: float | None = None,
) -> torch.Tensor:
    """Per-agent quality label ``L_i`` of Algorithm 1 (optionally also accepting holding).

    Args:
        p_prev, p_curr: agent positions before / after the step, ``[..., N, D]``.
        target_prev, target_curr: position of each agent's target before / after the step,
            broadcastable to ``[..., N, D]``.
        eps_min: minimum displacement (same unit as positions), > 0 (eq31).
        theta_threshold: angular tolerance in radians, in (0, pi/2) (eq34a).
        current: water velocity at each agent held over the step, broadcastable to
            ``[..., N, D]`` (position unit per second). Given, eq31 and eq32/eq34a use the
            displacement through the water ``Δp − current·decision_period``; None (default) is
            the paper's raw ``Δp``. eq33 always uses the true positions.
        decision_period: duration of the step in seconds, needed with ``current``.
        hold_radius: beyond the paper: given (same unit as positions, > 0), a step with
            ``||p_prev − target_prev|| < hold_radius`` and ``||p_curr − target_curr|| <
            hold_radius`` is valid too (holding station on the target); None (default) is
            Algorithm 1 exactly.

    Returns:
        bool tensor ``[..., N]``: ``valid`` of eq34b (``∨ hold`` with ``hold_radius``).
    """
    _check_params(eps_min, theta_threshold)
    if hold_radius is not None:
        _check_positive("hold_radius", hold_radius, "position units, e.g. 0.08 x ring radius")
    if (current is None) != (decision_period is None):
        raise ValueError(
            "give both current and decision_period (drift correction) or neither (raw eq31); got "
            f"current={'None' if current is None else tuple(current.shape)}, "
            f"decision_period={decision_period!r}"
        )
    shapes = [p_prev.shape, p_curr.shape, target_prev.shape, target_curr.shape]
    if current is not None:
        _check_period(decision_period)
        shapes.append(current.shape)
    try:
        shape = torch.broadcast_shapes(*shapes)
    except RuntimeError as err:
        raise ValueError(
            "positions must broadcast to one shape [..., N, D]; got p_prev "
            f"{tuple(p_prev.shape)}, p_curr {tuple(p_curr.shape)}, target_prev "
            f"{tuple(target_prev.shape)}, target_curr {tuple(target_curr.shape)}"
            + ("" if current is None else f", current {tuple(current.shape)}")
        ) from err
    if len(shape) < 2:
        raise ValueError(f"positions must have shape [..., N, D], got {tuple(shape)}")

    dp = p_curr - p_prev  # eq30, actual movement
    if current is not None:
        dp = dp - current * decision_period  # through the water: net of the current's drift
    dp_target = target_prev - p_prev  # eq30, desired direction
    n_dp = torch.linalg.vector_norm(dp, dim=-1)
    n_target = torch.linalg.vector_norm(dp_target, dim=-1)

    moved = n_dp > eps_min  # eq31 (Alg. 1 lines 4-6: smaller moves get L_i = 0)
    denom = (n_dp * n_target).clamp_min(torch.finfo(n_dp.dtype).tiny)
    cos = (dp * dp_target).sum(-1) / denom  # eq32
    aligned = (cos > math.cos(theta_threshold)) & (n_dp > 0) & (n_target > 0)  # eq34a
    d_curr = torch.linalg.vector_norm(p_curr - target_curr, dim=-1)
    d_prev = torch.linalg.vector_norm(p_prev - target_prev, dim=-1)
    converge = d_curr < d_prev  # eq33, target taken at each time (moving targets)
    valid = moved & aligned & converge  # eq34b
    if hold_radius is not None:  # beyond the paper: within the tracking margin before and after
        valid = valid | ((d_prev < hold_radius) & (d_curr < hold_radius))
    return valid.expand(shape[:-1])


def _gather_targets(targets: torch.Tensor, assigned: torch.Tensor) -> torch.Tensor:
    """``targets [..., T, D]`` and ``assigned [..., N]`` → each agent's target ``[..., N, D]``."""
    idx = assigned.unsqueeze(-1).expand(*assigned.shape, targets.shape[-1])
    return targets.gather(-2, idx)


def labels_from_tensordict(
    td: TensorDictBase,
    eps_min: float,
    theta_threshold: float,
    drift_correction: bool = True,
    decision_period: float = DEFAULT_DECISION_PERIOD,
    hold: bool = False,
    hold_threshold: float = DEFAULT_HOLD_THRESHOLD,
    ring_radius: float = DEFAULT_RING_RADIUS,
) -> torch.Tensor:
    """Labels of Algorithm 1 from a collected TensorDict of any batch shape.

    Reads ``("agents","info","position")``, ``("next","agents","info","position")``,
    ``("agents","info","assigned_target")``, ``("targets","position")`` and
    ``("next","targets","position")``; with ``drift_correction`` also
    ``("agents","info","current")`` (m/s, the current the env holds over the step). Each agent is
    judged against the target it was assigned when it acted (the assignment before the step),
    at both times.

    Args:
        drift_correction: eq31/eq32 on the displacement through the water,
            ``Δp − current·decision_period`` (default); False gives the paper's raw ``Δp``.
        decision_period: seconds per step (``env.cfg.decision_period``); used with the correction.
        hold: beyond the paper: also valid when the agent is within ``hold_threshold`` of its
            target before and after the step, in the world's normalised distance
            ``distance / ring_radius`` (its ``normalized_distance``), computed from the
            positions above against the target assigned before the step, at both times.
        hold_threshold: the holding margin as a fraction of the ring radius (0.08, the
            evaluation's tracking threshold); used with ``hold``.
        ring_radius: metres per ring radius (``env.cfg.ring_radius``); used with ``hold``.

    Returns:
        bool tensor ``td.batch_size + (N,)``.
    """
    _check_flag("drift_correction", drift_correction)
    _check_flag("hold", hold)
    if hold:
        _check_positive("hold_threshold", hold_threshold, "a fraction of the ring radius, e.g. 0.08")
        _check_positive("ring_radius", ring_radius, "metres, env.cfg.ring_radius")
    needed = (POSITION_KEY, NEXT_POSITION_KEY, ASSIGNED_KEY, TARGETS_KEY, NEXT_TARGETS_KEY)
    if drift_correction:
        needed = (*needed, CURRENT_KEY)
    missing = [k for k in needed if td.get(k, None) is None]
    if missing:
        hint = " (or drift_correction=False)" if CURRENT_KEY in missing else ""
        raise KeyError(f"labels_from_tensordict needs keys {needed}; missing {missing}{hint}")
    assigned = td.get(ASSIGNED_KEY).long()
    targets = td.get(TARGETS_KEY)
    n_targets = targets.shape[-2]
    if assigned.numel() and (assigned.min() < 0 or assigned.max() >= n_targets):
        raise ValueError(
            f"assigned_target must be in [0, {n_targets - 1}] (T={n_targets} targets), got "
            f"values in [{int(assigned.min())}, {int(assigned.max())}]"
        )
    return quality_labels(
        td.get(POSITION_KEY),
        td.get(NEXT_POSITION_KEY),
        _gather_targets(targets, assigned),
        _gather_targets(td.get(NEXT_TARGETS_KEY), assigned),
        eps_min,
        theta_threshold,
        current=td.get(CURRENT_KEY) if drift_correction else None,
        decision_period=decision_period if drift_correction else None,
        hold_radius=hold_threshold * ring_radius if hold else None,
    )


def harvest_threshold(n_agents: int, min_ratio: float = 1.0 / 3.0, at_least_one: bool = True) -> int:
    """Valid agents needed to harvest a step (Alg. 2 line 10): ``max(1, floor(N * min_ratio))``, or
    with ``at_least_one=False`` the printed ``floor(N * min_ratio)``, which is 0 for N < 3 (every
    step of a 2-AUV team is harvested, valid or not)."""
    _check_ratio(min_ratio)
    _check_flag("at_least_one", at_least_one)
    if n_agents < 1:
        raise ValueError(f"n_agents must be >= 1, got {n_agents}")
    # the tiny slack keeps e.g. 6 * (1/3) from flooring to 1 on rounding error
    printed = math.floor(n_agents * min_ratio + 1e-9)
    return max(1, printed) if at_least_one else printed


def harvest_mask(
    labels: torch.Tensor, min_ratio: float = 1.0 / 3.0, at_least_one: bool = True
) -> torch.Tensor:
    """Alg. 2 line 10: a step is harvested when enough of its N agents are valid.

    Args:
        labels: bool ``[..., N]`` from :func:`quality_labels`.
        min_ratio: minimum share of valid agents (paper: 1/3).
        at_least_one: require one valid agent even where ``floor(N * min_ratio) = 0`` (N < 3);
            ``False`` is the printed rule (:func:`harvest_threshold`).

    Returns:
        bool tensor ``[...]``.
    """
    if labels.ndim < 1:
        raise ValueError("labels must have shape [..., N], got a scalar")
    k = harvest_threshold(labels.shape[-1], min_ratio, at_least_one)
    return labels.to(torch.long).sum(-1) >= k


@dataclass
class QualityLabeller:
    """Algorithm 1 + the harvest rule of Algorithm 2, applied to collected TensorDicts.

    Defaults: ``eps_min = 2 m`` is about a tenth of what an AUV at top speed covers in one
    decision period of the default world (2.46 m/s x 8 s); ``theta_threshold = pi/6`` (30 deg).
    The paper gives no values: tune per world. With ``drift_correction`` (default) the move of
    eq31/eq32 is measured through the water, net of the current's drift over
    ``decision_period`` seconds (pass ``env.cfg.decision_period``); a current of up to ~0.5 m/s
    drifts an AUV 4 m per 8 s decision, more than ``eps_min``.

    ``at_least_one=False`` harvests with the printed threshold ``floor(N/3)`` (0 on 2v1: every step).
    ``hold=True`` (beyond the paper, default off) also labels valid an agent-step that starts and
    ends within ``hold_threshold`` (0.08) of the ring radius of its target (pass
    ``env.cfg.ring_radius``), so source 1 also shows holding station, not only approaching.
    """

    eps_min: float = 2.0
    theta_threshold: float = math.pi / 6
    min_ratio: float = 1.0 / 3.0
    drift_correction: bool = True
    at_least_one: bool = True
    decision_period: float = DEFAULT_DECISION_PERIOD
    hold: bool = False
    hold_threshold: float = DEFAULT_HOLD_THRESHOLD
    ring_radius: float = DEFAULT_RING_RADIUS

    def __post_init__(self) -> None:
        _check_params(self.eps_min, self.theta_threshold)
        _check_ratio(self.min_ratio)
        _check_flag("drift_correction", self.drift_correction)
        _check_flag("at_least_one", self.at_least_one)
        _check_period(self.decision_period)
        _check_flag("hold", self.hold)
        _check_positive("hold_threshold", self.hold_threshold, "a fraction of the ring radius, e.g. 0.08")
        _check_positive("ring_radius", self.ring_radius, "metres, env.cfg.ring_radius")

    def __call__(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """Writes ``("agents","quality_label")`` ``[*B, N]`` and ``"harvest"`` ``[*B]`` into
        ``td`` (in place) and returns ``(labels, harvest)``."""
        labels = labels_from_tensordict(
            td,
            self.eps_min,
            self.theta_threshold,
            self.drift_correction,
            self.decision_period,
            hold=self.hold,
            hold_threshold=self.hold_threshold,
            ring_radius=self.ring_radius,
        )
        harvest = harvest_mask(labels, self.min_ratio, self.at_least_one)
        td.set(LABEL_KEY, labels)
        td.set(HARVEST_KEY, harvest)
        return labels, harvest
