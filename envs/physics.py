"""Hydrodynamic forces, ocean current and soft contact of §3.2, as batched tensor functions.

All functions broadcast over leading dimensions ``[..., 3]`` and work in SI units; z points up.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from envs.config import CurrentParams

_TINY = 1e-12


def drag_force(u_rel: torch.Tensor, drag_constant: float, damping: float) -> torch.Tensor:
    """eq3 quadratic drag plus Table 1's linear damping, against the flow-relative velocity.

    ``F = -c (|u| + D * 1 m/s) u`` with ``c = rho C_D A / 2``: the linear part equals ``D`` times the
    quadratic part at 1 m/s, so quadratic drag dominates at cruise speed (ratio D/|u|).
    """
    speed = torch.linalg.vector_norm(u_rel, dim=-1, keepdim=True)
    return -drag_constant * (speed + damping) * u_rel


def lift_force(u_rel: torch.Tensor, lift_constant: float) -> torch.Tensor:
    """eq4 lift ``|F_L| = rho C_L A |u|^2 / 2``, perpendicular to the flow, in its vertical plane.

    Direction: the unit vertical with its component along the flow removed (``z - (z.u)u``
    normalised); zero when the flow is vertical. ``lift_constant = rho C_L A / 2``.
    """
    speed2 = (u_rel * u_rel).sum(-1, keepdim=True)
    uz = u_rel[..., 2:3]
    horizontal = torch.sqrt((speed2 - uz * uz).clamp_min(0.0))  # h = |u_xy|
    ez = torch.zeros_like(u_rel)
    ez[..., 2] = 1.0
    direction = speed2 * ez - uz * u_rel  # |u|^2 (z - (z.u^) u^), norm |u| h
    scale = lift_constant * torch.sqrt(speed2) / horizontal.clamp_min(_TINY)
    return torch.where(horizontal > 1e-9, scale * direction, 0.0)


def thrust_force(action: torch.Tensor, max_thrust: float) -> torch.Tensor:
    """Normalised thrust per axis (§3.3), capped in norm: ``F_T = F_max a / max(1, |a|)``."""
    norm = torch.linalg.vector_norm(action, dim=-1, keepdim=True)
    return max_thrust * action / norm.clamp_min(1.0)


def soft_penetration(gap: torch.Tensor, smoothing: float) -> torch.Tensor:
    """eq_penetration: ``sigma = k log(1 + exp(-gap / k))`` with ``gap = d - (r_a + r_b)``."""
    return smoothing * F.softplus(-gap / smoothing)


def pairwise_contact_force(
    pos: torch.Tensor, radius: float, stiffness: float, smoothing: float
) -> torch.Tensor:
    """eq_force summed over all other AUVs: ``sum_b F_contact sigma(d_ab) (p_a - p_b) / d_ab``.

    ``pos`` is ``[..., N, 3]``; returns ``[..., N, 3]``.
    """
    diff = pos.unsqueeze(-2) - pos.unsqueeze(-3)  # [..., N, N, 3]: p_a - p_b
    dist = torch.linalg.vector_norm(diff, dim=-1, keepdim=True)
    sigma = soft_penetration(dist - 2 * radius, smoothing)
    n = pos.shape[-2]
    not_self = ~torch.eye(n, dtype=torch.bool, device=pos.device).unsqueeze(-1)
    f = stiffness * sigma * diff / dist.clamp_min(1e-6)
    return torch.where(not_self, f, 0.0).sum(-2)


def sphere_contact_force(
    pos: torch.Tensor,
    centres: torch.Tensor,
    radii: torch.Tensor,
    auv_radius: float,
    stiffness: float,
    smoothing: float,
) -> torch.Tensor:
    """eq_force against spherical obstacles: ``pos [..., N, 3]``, ``centres [..., M, 3]``."""
    diff = pos.unsqueeze(-2) - centres.unsqueeze(-3)  # [..., N, M, 3]
    dist = torch.linalg.vector_norm(diff, dim=-1, keepdim=True)
    sigma = soft_penetration(dist - radii.unsqueeze(-2).unsqueeze(-1) - auv_radius, smoothing)
    return (stiffness * sigma * diff / dist.clamp_min(1e-6)).sum(-2)


def boundary_force(
    z: torch.Tensor, seabed_depth: float, auv_radius: float, stiffness: float, smoothing: float
) -> torch.Tensor:
    """eq_force against the sea surface (z = 0) and the seabed (z = -depth): the vertical force."""
    surface = soft_penetration(-z - auv_radius, smoothing)  # pushes down
    seabed = soft_penetration(z + seabed_depth - auv_radius, smoothing)  # pushes up
    return stiffness * (seabed - surface)


class DoubleGyreCurrent:
    """Time-varying double gyre (Shadden et al. 2005) plus a uniform drift, scaled to metres.

    Stream function ``psi = A L sin(pi f(X, t)) sin(pi Y)`` with ``X = x/L + x0``, ``Y = y/L + y0``,
    ``f = e sin(wt) X^2 + (1 - 2 e sin(wt)) X``; ``u = -d psi/dy``, ``v = d psi/dx``: divergence-free
    in the horizontal plane by construction, no vertical current. ``pi A`` is the peak gyre speed.
    ``offset [..., 2]`` (``x0, y0``) and ``drift [..., 3]`` are per world.
    """

    def __init__(self, params: CurrentParams, strength: float):
        self.amplitude = strength * params.gyre_speed / math.pi
        self.scale = params.gyre_scale
        self.eps = params.gyre_epsilon
        self.omega = 2 * math.pi / params.gyre_period
        self.strength = strength

    def __call__(
        self, pos: torch.Tensor, t: torch.Tensor, offset: torch.Tensor, drift: torch.Tensor
    ) -> torch.Tensor:
        """``pos [B, N, 3]``, ``t [B, 1]`` (s), ``offset [B, 2]``, ``drift [B, 3]`` -> ``[B, N, 3]``."""
        big_x = pos[..., 0] / self.scale + offset[..., :1]
        big_y = pos[..., 1] / self.scale + offset[..., 1:2]
        e = self.eps * torch.sin(self.omega * t)  # [B, 1]
        f = e * big_x * big_x + (1 - 2 * e) * big_x
        dfdx = 2 * e * big_x + 1 - 2 * e
        pa = math.pi * self.amplitude
        u = -pa * torch.sin(math.pi * f) * torch.cos(math.pi * big_y)
        v = pa * torch.cos(math.pi * f) * torch.sin(math.pi * big_y) * dfdx
        return torch.stack((u, v, torch.zeros_like(u)), -1) + drift.unsqueeze(-2)
