"""The paper's tracking metrics (§6.2), computed from rollouts of the AUV tracking world.

Two views of one rollout with batch ``[..., worlds, time]`` (each row along the last dim read as an
episode starting at index 0; full definitions and units in ``docs/metrics.md``):

- :func:`episode_metrics`: **one value per episode** (world), tensors of shape ``batch[:-1]``, so
  that a table reports mean ± SD over episodes and seeds, as the paper's Tables 2–5 do
  (:func:`summarize` gives those). Only the first episode of each row counts.
- :func:`tracking_metrics`: the pooled summary (floats). Its original keys pool agent-steps or
  AUVs over all worlds (``tracking_accuracy``, distances, ``velocity_difference_*``: every step of
  the rollout; ``path_length``, ``relative_path_length``, ``capture_rate``: first episodes); the
  keys added with :func:`episode_metrics` are means over episodes.

Capture: an AUV is captured at its first step (of the first episode) with
``distance_to_target / ring_radius < threshold`` (0.08, i.e. 160 m with the 2 km ring); its
tracking phase is that step and every later step of the episode.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from envs import AUVTrackingEnv

TRACKING_THRESHOLD = 0.08

METRIC_KEYS = (
    "tracking_accuracy",
    "mean_distance",
    "final_distance",
    "velocity_difference_mean",
    "velocity_difference_std",
    "path_length",
    "relative_path_length",
    "capture_rate",
    "episode_reward",
    "obstacle_violation_rate",
    # added with episode_metrics: means over episodes
    "velocity_difference_tracking_mean",
    "velocity_difference_tracking_std",
    "team_path_length",
    "path_length_radii",
    "team_path_length_radii",
)

EPISODE_METRIC_KEYS = (
    "tracking_accuracy",
    "mean_distance",
    "final_distance",
    "velocity_difference_mean",
    "velocity_difference_std",
    "velocity_difference_tracking_mean",
    "velocity_difference_tracking_std",
    "path_length",
    "team_path_length",
    "path_length_radii",
    "team_path_length_radii",
    "relative_path_length",
    "capture_rate",
    "episode_reward",
    "obstacle_violation_rate",
    "episode_length",
)

_NEEDED = (
    ("agents", "info", "position"),
    ("next", "agents", "info", "position"),
    ("next", "agents", "info", "normalized_distance"),
    ("next", "agents", "info", "distance_to_target"),
    ("next", "agents", "info", "velocity"),
    ("next", "agents", "info", "target_velocity"),
    ("next", "agents", "reward"),
    ("next", "done"),
)


def _check(rollout: TensorDictBase, threshold: float, ring_radius: float | None) -> None:
    if isinstance(threshold, bool) or not isinstance(threshold, int | float) or not threshold > 0:
        raise ValueError(f"threshold must be a positive number (paper: 0.08), got {threshold!r}")
    if ring_radius is not None and (
        isinstance(ring_radius, bool)
        or not isinstance(ring_radius, int | float)
        or not (math.isfinite(ring_radius) and ring_radius > 0)
    ):
        raise ValueError(
            f"ring_radius must be None (inferred) or a positive number of metres, got {ring_radius!r}"
        )
    if rollout.batch_dims < 1:
        raise ValueError("rollout needs a time dimension: batch size [..., time]")
    missing = [k for k in _NEEDED if rollout.get(k, None) is None]
    if missing:
        raise ValueError(f"rollout lacks the keys {missing}; it needs {list(_NEEDED)} (env.rollout output)")


def _parts(rollout: TensorDictBase, threshold: float, ring_radius: float | None) -> dict:
    """Per-agent-step tensors ``[..., T, N]``, the first-episode mask and the capture times."""
    _check(rollout, threshold, ring_radius)
    info = rollout.get(("next", "agents", "info"))
    norm_d = info["normalized_distance"].squeeze(-1)  # [..., T, N]
    dist = info["distance_to_target"].squeeze(-1)
    if ring_radius is None:  # distance = ring_radius * normalized_distance at every agent-step
        total = norm_d.sum()
        ring_radius = (dist.sum() / total).item() if total > 0 else math.nan  # NaN: cannot infer
    pos_before = rollout.get(("agents", "info", "position"))
    pos_after = info["position"]
    n_t = norm_d.shape[-2]
    done = rollout.get(("next", "done")).reshape(norm_d.shape[:-1])  # [..., T]
    prior_done = torch.cumsum(done.long(), -1) - done.long()
    first = (prior_done == 0).unsqueeze(-1)  # [..., T, 1]: steps up to and including the first done
    t_idx = torch.arange(n_t, device=norm_d.device).view(-1, 1)
    captured_now = (norm_d < threshold) & first
    t_first = torch.where(captured_now, t_idx, n_t).amin(-2)  # [..., N], T when never captured
    land = info.get("r_land", None)
    return {
        "norm_d": norm_d,
        "dist": dist,
        "ring_radius": float(ring_radius),
        "pos_before": pos_before,
        "pos_after": pos_after,
        "vdiff": torch.linalg.vector_norm(info["velocity"] - info["target_velocity"], dim=-1),
        "reward": rollout.get(("next", "agents", "reward")).squeeze(-1),
        "first": first,
        "t_idx": t_idx,
        "captured": captured_now.any(-2),  # [..., N]
        "t_first": t_first,
        "step_len": torch.linalg.vector_norm(pos_after - pos_before, dim=-1) * first,  # [..., T, N]
        "violation": torch.zeros_like(norm_d, dtype=torch.bool) if land is None else land.squeeze(-1) < 0,
        "n_steps": first.squeeze(-1).sum(-1),  # [...]
    }


def _relative_path(p: dict) -> torch.Tensor:
    """Path until capture / straight line from the start to the capture point, ``[..., N]``."""
    t_first, n_t = p["t_first"], p["norm_d"].shape[-2]
    path_to_capture = (p["step_len"] * (p["t_idx"] <= t_first.unsqueeze(-2))).sum(-2)
    gather_t = t_first.clamp_max(n_t - 1).unsqueeze(-2).unsqueeze(-1)  # [..., 1, N, 1]
    pos = p["pos_after"]
    capture_point = pos.gather(-3, gather_t.expand(*gather_t.shape[:-1], pos.shape[-1])).squeeze(-3)
    straight = torch.linalg.vector_norm(capture_point - p["pos_before"].select(-3, 0), dim=-1)
    return path_to_capture / straight.clamp_min(1e-6)


def _masked_mean_sd(x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and population SD of ``x [..., T, N]`` over the masked entries of each episode; NaN if none."""
    w = mask.to(x.dtype)
    count = w.sum((-2, -1))
    mean = (x * w).sum((-2, -1)) / count
    var = ((x - mean[..., None, None]).pow(2) * w).sum((-2, -1)) / count
    nan = torch.full_like(mean, math.nan)
    return torch.where(count > 0, mean, nan), torch.where(count > 0, var.sqrt(), nan)


def episode_metrics(
    rollout: TensorDictBase, threshold: float = TRACKING_THRESHOLD, ring_radius: float | None = None
) -> dict[str, torch.Tensor]:
    """One value per episode: a dict of tensors of shape ``rollout.batch_size[:-1]`` (``[num_worlds]``
    for ``env.rollout``), keys :data:`EPISODE_METRIC_KEYS`.

    Each row along the last batch dim is an episode starting at index 0, up to and including its
    first ``done``; later steps do not count. Per episode:

    - ``tracking_accuracy``: share of its agent-steps within ``threshold`` (normalised distance).
    - ``mean_distance`` (m): over its agent-steps; ``final_distance`` (m): team mean at its last step.
    - ``velocity_difference_mean`` / ``_std`` (m/s): mean and population SD of ``|v_AUV − v_target|``
      over its agent-steps; ``velocity_difference_tracking_mean`` / ``_std``: the same over the
      tracking phase only (each AUV from its first step within the threshold on; NaN if no AUV
      gets there).
    - ``path_length`` (m): distance travelled per AUV, team mean; ``team_path_length`` (m): summed
      over the team; ``path_length_radii`` / ``team_path_length_radii``: the same in ring radii.
    - ``relative_path_length``: path until capture over the straight line from the start to the
      capture point, mean over the captured AUVs (NaN if none); ``capture_rate``: share of AUVs
      captured.
    - ``episode_reward``: per-agent return, team mean; ``obstacle_violation_rate``: share of
      agent-steps inside the obstacle margin (``r_land < 0``, 0 without that key);
      ``episode_length``: its number of steps.

    Args:
        rollout: batch ``[..., time]`` with the keys of ``env.rollout``.
        threshold: capture / accuracy threshold on ``distance_to_target / ring_radius``.
        ring_radius: metres per ring radius; None infers it as
            ``sum(distance_to_target) / sum(normalized_distance)``.

    Example:
        >>> from envs import AUVTrackingEnv, PursuitExpert
        >>> env = AUVTrackingEnv(scenario="2v1", num_envs=3, seed=0, max_steps=5)
        >>> m = episode_metrics(env.rollout(5, PursuitExpert(env)))
        >>> m["team_path_length"].shape
        torch.Size([3])
    """
    p = _parts(rollout, threshold, ring_radius)
    if math.isnan(p["ring_radius"]):
        raise ValueError("cannot infer the ring radius (every normalized_distance is 0): pass ring_radius")
    return _episode(p, threshold)


def _episode(p: dict, threshold: float) -> dict[str, torch.Tensor]:
    first, n_agents = p["first"], p["norm_d"].shape[-1]
    steps = first.expand_as(p["norm_d"])  # [..., T, N]
    n_as = steps.sum((-2, -1)).to(p["dist"].dtype)  # agent-steps per episode
    tracking = steps & (p["t_idx"] >= p["t_first"].unsqueeze(-2))
    dv_mean, dv_sd = _masked_mean_sd(p["vdiff"], steps)
    dvt_mean, dvt_sd = _masked_mean_sd(p["vdiff"], tracking)
    last = (p["n_steps"] - 1).clamp_min(0)  # index of each episode's last step
    final = p["dist"].gather(-2, last[..., None, None].expand(*last.shape, 1, n_agents)).squeeze(-2)
    path = p["step_len"].sum(-2)  # [..., N]
    captured = p["captured"]
    n_capt = captured.sum(-1)
    rel = torch.where(captured, _relative_path(p), 0.0).sum(-1) / n_capt.clamp_min(1)
    radius = p["ring_radius"]
    return {
        "tracking_accuracy": ((p["norm_d"] < threshold) & steps).sum((-2, -1)) / n_as,
        "mean_distance": (p["dist"] * steps).sum((-2, -1)) / n_as,
        "final_distance": final.mean(-1),
        "velocity_difference_mean": dv_mean,
        "velocity_difference_std": dv_sd,
        "velocity_difference_tracking_mean": dvt_mean,
        "velocity_difference_tracking_std": dvt_sd,
        "path_length": path.mean(-1),
        "team_path_length": path.sum(-1),
        "path_length_radii": path.mean(-1) / radius,
        "team_path_length_radii": path.sum(-1) / radius,
        "relative_path_length": torch.where(n_capt > 0, rel, math.nan),
        "capture_rate": captured.to(path.dtype).mean(-1),
        "episode_reward": (p["reward"] * first).sum(-2).mean(-1),
        "obstacle_violation_rate": (p["violation"] & steps).sum((-2, -1)) / n_as,
        "episode_length": p["n_steps"].to(path.dtype),
    }


def summarize(
    per_episode: Mapping[str, torch.Tensor] | Sequence[Mapping[str, torch.Tensor]],
) -> dict[str, float]:
    """Mean and SD over episodes (and seeds) of :func:`episode_metrics` output.

    ``per_episode`` is one dict or a list of them (e.g. one per seed); every value is flattened and
    concatenated. Returns ``{key: mean, key + "_sd": SD}`` (sample SD, ``n − 1``; NaN below two
    values), NaN episodes (e.g. no capture) left out of that key.
    """
    dicts = [per_episode] if isinstance(per_episode, Mapping) else list(per_episode)
    if not dicts:
        raise ValueError("summarize needs at least one episode_metrics dict, got none")
    keys = list(dicts[0])
    if any(set(d) != set(keys) for d in dicts):
        raise ValueError(f"every dict must have the same keys, got {[sorted(d) for d in dicts]}")
    out: dict[str, float] = {}
    for key in keys:
        x = torch.cat([d[key].detach().reshape(-1).double().cpu() for d in dicts])
        x = x[~x.isnan()]
        out[key] = x.mean().item() if x.numel() else math.nan
        out[f"{key}_sd"] = x.std().item() if x.numel() > 1 else math.nan
    return out


def tracking_metrics(rollout: TensorDictBase, threshold: float = TRACKING_THRESHOLD) -> dict[str, float]:
    """Pooled summary of a rollout with batch ``[..., time]`` (as returned by ``env.rollout``).

    Each row along the last batch dim is read as an episode starting at index 0; steps after the
    first ``done`` only count for the pooled per-step metrics (accuracy, distances, velocities).
    The keys from ``velocity_difference_tracking_mean`` on are means over episodes of
    :func:`episode_metrics` (NaN episodes left out).

    Example:
        >>> from envs import AUVTrackingEnv, PursuitExpert
        >>> env = AUVTrackingEnv(scenario="2v1", num_envs=2, seed=0, max_steps=5)
        >>> m = tracking_metrics(env.rollout(5, PursuitExpert(env)))
        >>> sorted(m) == sorted(METRIC_KEYS)
        True
    """
    p = _parts(rollout, threshold, None)
    norm_d, dist, vdiff = p["norm_d"], p["dist"], p["vdiff"]
    rel = _relative_path(p)[p["captured"]]
    per_episode = summarize(_episode(p, threshold))
    return {
        "tracking_accuracy": (norm_d < threshold).float().mean().item(),
        "mean_distance": dist.mean().item(),
        "final_distance": dist.select(-2, -1).mean().item(),
        "velocity_difference_mean": vdiff.mean().item(),
        "velocity_difference_std": vdiff.std(unbiased=False).item(),
        "path_length": p["step_len"].sum(-2).mean().item(),
        "relative_path_length": rel.mean().item() if rel.numel() else math.nan,
        "capture_rate": p["captured"].float().mean().item(),
        "episode_reward": (p["reward"] * p["first"]).sum(-2).mean().item(),
        "obstacle_violation_rate": p["violation"].float().mean().item(),
        **{k: per_episode[k] for k in METRIC_KEYS[10:]},
    }


_TABLE_COLUMNS = (
    ("tracking_accuracy", "track acc", "{:.1%}"),
    ("mean_distance", "mean d (m)", "{:.0f}"),
    ("final_distance", "final d (m)", "{:.0f}"),
    ("velocity_difference_mean", "dv mean", "{:.2f}"),
    ("velocity_difference_std", "dv sd", "{:.2f}"),
    ("path_length", "path (m)", "{:.0f}"),
    ("relative_path_length", "path/straight", "{:.2f}"),
    ("capture_rate", "captured", "{:.0%}"),
    ("episode_reward", "return", "{:.1f}"),
    ("velocity_difference_tracking_mean", "dv track", "{:.3f}"),
    ("team_path_length_radii", "team path (R)", "{:.2f}"),
)


def format_table(results: dict[str, dict[str, dict[str, float]]]) -> str:
    """Markdown table of ``{scenario: {policy: metrics}}``.

    ``metrics`` is a :func:`tracking_metrics` or :func:`summarize` dict; a column whose key is
    missing prints ``nan``, and a key with a ``<key>_sd`` entry prints ``mean ± sd``.
    """
    head = ["scenario", "policy", *(c[1] for c in _TABLE_COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for scenario, per_policy in results.items():
        for policy, m in per_policy.items():
            cells = []
            for key, _, fmt in _TABLE_COLUMNS:
                cell = fmt.format(m.get(key, math.nan))
                if f"{key}_sd" in m:
                    cell += " ± " + fmt.format(m[f"{key}_sd"])
                cells.append(cell)
            lines.append("| " + " | ".join([scenario, policy, *cells]) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------ in a run
@torch.no_grad()
def evaluate(
    policy: Callable[[TensorDictBase], TensorDictBase],
    env: AUVTrackingEnv,
    seed: int,
    max_steps: int | None = None,
    threshold: float = TRACKING_THRESHOLD,
) -> dict[str, float]:
    """One full episode in every world of ``env`` (reseeded with ``seed``, so every call faces the
    same worlds) with ``policy`` in deterministic mode; returns :func:`tracking_metrics`."""
    env.set_seed(seed)
    steps = max_steps or env.cfg.max_steps
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(steps, policy, break_when_any_done=False)
    return tracking_metrics(rollout, threshold)


#: the x-axes of a curve entry (not metrics): frames and training wall time at the evaluation
CURVE_AXES = ("frames", "wall_s")


def final_metrics(curve: Sequence[Mapping[str, float]], last_k: int = 3) -> dict[str, Any]:
    """What ``metrics.json`` holds: the last evaluation's metrics (flat, the keys of
    :func:`tracking_metrics`) and ``mean_last_<k>``, their mean over the last ``k`` evaluations
    (one evaluation of 128 worlds swings by up to 20 points from the next)."""
    if not curve:
        raise ValueError("no evaluation in the curve: nothing to report")
    tail = list(curve[-last_k:])
    keys = [k for k in tail[-1] if k not in CURVE_AXES]
    mean = {k: sum(float(e[k]) for e in tail) / len(tail) for k in keys}
    return {
        **{k: tail[-1][k] for k in keys},
        f"mean_last_{last_k}": {**mean, "evaluations": len(tail), "from_frames": tail[0]["frames"]},
    }


def batch_stats(batch: TensorDictBase, threshold: float = TRACKING_THRESHOLD) -> dict[str, float]:
    """Training-side numbers of one collected batch: mean finished-episode return, the share of
    agent-steps within the tracking threshold and the mean reward per agent-step."""
    ep = batch.get("episode_reward")
    ep = ep[~torch.isnan(ep)]
    norm_d = batch.get(("next", "agents", "info", "normalized_distance"))
    return {
        "train/episode_reward": ep.mean().item() if ep.numel() else math.nan,
        "train/tracking_accuracy": (norm_d < threshold).float().mean().item(),
        "train/reward": batch.get(("next", "agents", "reward")).mean().item(),
    }
