"""The paper's tracking metrics (§6.2), computed from rollouts of the AUV tracking world.

Definitions (the paper gives no units; ours are documented in ``docs/metrics.md``):

- ``tracking_accuracy``: share of agent-steps whose distance to the assigned target, divided by the
  ring radius (2 km by default, the ``normalized_distance`` info key), is below ``threshold`` (0.08,
  i.e. 160 m by default).
- ``mean_distance`` (m), ``final_distance`` (m, at the last step).
- ``velocity_difference_mean`` / ``_std`` (m/s): ``|v_AUV - v_target|`` over agent-steps.
- ``path_length`` (m): distance travelled per AUV over its first episode in the rollout.
- ``relative_path_length``: distance travelled until first within the threshold, over the straight
  line from the start to that capture point (1 is a perfect straight intercept), over captured AUVs;
  ``capture_rate`` is the share of AUVs that reach the threshold.
- ``episode_reward``: sum of the per-agent reward over the first episode, averaged over agents.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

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
)


def tracking_metrics(rollout: TensorDictBase, threshold: float = TRACKING_THRESHOLD) -> dict[str, float]:
    """Metrics of a rollout with batch ``[..., time]`` (as returned by ``env.rollout``).

    Each row along the last batch dim is read as an episode starting at index 0; steps after the
    first ``done`` only count for the per-step metrics (accuracy, distances, velocities).

    Example:
        >>> from envs import AUVTrackingEnv, PursuitExpert
        >>> env = AUVTrackingEnv(scenario="2v1", num_envs=2, seed=0, max_steps=5)
        >>> m = tracking_metrics(env.rollout(5, PursuitExpert(env)))
        >>> sorted(m) == sorted(METRIC_KEYS)
        True
    """
    if not isinstance(threshold, int | float) or not threshold > 0:
        raise ValueError(f"threshold must be a positive number, got {threshold!r}")
    if rollout.batch_dims < 1:
        raise ValueError("rollout needs a time dimension: batch size [..., time]")
    info = rollout.get(("next", "agents", "info"))
    norm_d = info["normalized_distance"].squeeze(-1)  # [..., time, N]
    dist = info["distance_to_target"].squeeze(-1)
    pos_before = rollout.get(("agents", "info", "position"))
    pos_after = info["position"]
    vdiff = torch.linalg.vector_norm(info["velocity"] - info["target_velocity"], dim=-1)
    reward = rollout.get(("next", "agents", "reward")).squeeze(-1)

    # first-episode mask over time: steps up to and including the first done
    done = rollout.get(("next", "done")).squeeze(-1)  # [..., time]
    prior_done = torch.cumsum(done.long(), -1) - done.long()
    first = (prior_done == 0).unsqueeze(-1)  # [..., time, 1]

    step_len = torch.linalg.vector_norm(pos_after - pos_before, dim=-1) * first  # [..., time, N]
    path = step_len.sum(-2)  # [..., N]
    captured_now = (norm_d < threshold) & first
    captured = captured_now.any(-2)  # [..., N]
    t_idx = torch.arange(captured_now.shape[-2], device=norm_d.device).view(-1, 1)
    t_first = torch.where(captured_now, t_idx, captured_now.shape[-2]).amin(-2)  # [..., N]
    before_capture = t_idx <= t_first.unsqueeze(-2)
    path_to_capture = (step_len * before_capture).sum(-2)
    gather_t = t_first.clamp_max(captured_now.shape[-2] - 1).unsqueeze(-2).unsqueeze(-1)
    capture_point = pos_after.gather(-3, gather_t.expand(*gather_t.shape[:-1], 3)).squeeze(-3)
    start = pos_before.select(-3, 0)
    straight = torch.linalg.vector_norm(capture_point - start, dim=-1).clamp_min(1e-6)
    rel = (path_to_capture / straight)[captured]

    land = info.get("r_land", None)
    return {
        "tracking_accuracy": (norm_d < threshold).float().mean().item(),
        "mean_distance": dist.mean().item(),
        "final_distance": dist.select(-2, -1).mean().item(),
        "velocity_difference_mean": vdiff.mean().item(),
        "velocity_difference_std": vdiff.std(unbiased=False).item(),
        "path_length": path.mean().item(),
        "relative_path_length": rel.mean().item() if rel.numel() else math.nan,
        "capture_rate": captured.float().mean().item(),
        "episode_reward": (reward * first).sum(-2).mean().item(),
        "obstacle_violation_rate": (land < 0).float().mean().item() if land is not None else 0.0,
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
)


def format_table(results: dict[str, dict[str, dict[str, float]]]) -> str:
    """Markdown table of ``{scenario: {policy: metrics}}``."""
    head = ["scenario", "policy", *(c[1] for c in _TABLE_COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for scenario, per_policy in results.items():
        for policy, m in per_policy.items():
            cells = [fmt.format(m[key]) for key, _, fmt in _TABLE_COLUMNS]
            lines.append("| " + " | ".join([scenario, policy, *cells]) + " |")
    return "\n".join(lines)
