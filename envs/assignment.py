"""Target assignment: the global scheduling layer of §4.1 gives each AUV one target at reset.

An assignment rule maps ``agent_pos [B, N, 3]`` and ``target_pos [B, T, 3]`` to ``[B, N]`` target
indices. Rules are batched over worlds; register new ones in ``ASSIGNMENTS`` or pass a callable.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

AssignmentRule = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def capacities(n_agents: int, n_targets: int, device=None) -> torch.Tensor:
    """Balanced load: every target gets ``floor(N/T)`` or ``ceil(N/T)`` AUVs (the first ones more)."""
    base, extra = divmod(n_agents, n_targets)
    cap = torch.full((n_targets,), base, dtype=torch.long, device=device)
    cap[:extra] += 1
    return cap


def greedy_assignment(agent_pos: torch.Tensor, target_pos: torch.Tensor) -> torch.Tensor:
    """Balanced greedy matching by distance: repeatedly bind the closest free (AUV, target) pair.

    Batched over worlds; the loop runs over the N assignment rounds at reset, not over worlds.
    """
    b, n, _ = agent_pos.shape
    t = target_pos.shape[1]
    dist = torch.cdist(agent_pos, target_pos)  # [B, N, T]
    load = capacities(n, t, agent_pos.device).expand(b, t).clone()
    out = torch.full((b, n), -1, dtype=torch.long, device=agent_pos.device)
    free = torch.ones(b, n, dtype=torch.bool, device=agent_pos.device)
    rows = torch.arange(b, device=agent_pos.device)
    inf = torch.finfo(dist.dtype).max
    for _ in range(n):
        mask = free.unsqueeze(-1) & (load > 0).unsqueeze(1)
        flat = torch.where(mask, dist, inf).flatten(1).argmin(-1)
        agent, target = flat // t, flat % t
        out[rows, agent] = target
        free[rows, agent] = False
        load[rows, target] -= 1
    return out


def round_robin_assignment(agent_pos: torch.Tensor, target_pos: torch.Tensor) -> torch.Tensor:
    """AUV ``i`` tracks target ``i mod T``: balanced, ignores distance."""
    b, n, _ = agent_pos.shape
    idx = torch.arange(n, device=agent_pos.device) % target_pos.shape[1]
    return idx.expand(b, n).clone()


ASSIGNMENTS: dict[str, AssignmentRule] = {
    "greedy": greedy_assignment,
    "round_robin": round_robin_assignment,
}
