"""Hydrodynamic forces, ocean current and soft contact of §3.2, as batched tensor functions.

All functions broadcast over leading dimensions ``[..., 3]`` and work in SI units; z points up.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from envs.config import CurrentParams


def drag_force(u_rel: torch.Tensor, drag_constant: float, damping: float) -> torch.Tensor:
    """eq3 quadratic drag plus Table 1's linear damping, against the flow-relative velocity.

    ``F = -c (|u| + D * 1 m/s) u`` with ``c = rho C_D A / 2``: the linear part equals ``D`` times the
    quadratic part at 1 m/s, so quadratic drag dominates at cruise speed (ratio D/|u|).
    """
    return torch.stack(hydro_force_components(*u_rel.unbind(-1), drag_constant, damping, 0.0), -1)


def lift_force(u_rel: torch.Tensor, lift_constant: float) -> torch.Tensor:
    """eq4 lift ``|F_L| = rho C_L A |u|^2 / 2``, perpendicular to the flow, in its vertical plane.

    Direction: the unit vertical with its component along the flow removed (``z - (z.u^)u^``,
    normalised); zero when the flow is vertical. ``lift_constant = rho C_L A / 2``.
    """
    return torch.stack(hydro_force_components(*u_rel.unbind(-1), 0.0, 0.0, lift_constant), -1)


def hydro_force_components(
    ux: torch.Tensor,
    uy: torch.Tensor,
    uz: torch.Tensor,
    drag_constant: float,
    damping: float,
    lift_constant: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Drag (eq3 + linear damping) plus lift (eq4) on component tensors: the fused kernel's form.

    With ``s = |u|`` and ``h = |u_xy|``, lift is ``L s / h * (-uz ux, -uz uy, h^2)``: magnitude
    ``L s^2``, orthogonal to ``u``, in the vertical plane containing ``u``.
    """
    h2 = ux * ux + uy * uy
    speed = torch.sqrt(h2 + uz * uz)
    drag = -drag_constant * (speed + damping)
    fx, fy, fz = drag * ux, drag * uy, drag * uz
    if lift_constant:
        h = torch.sqrt(h2)
        k = torch.where(h > 1e-9, lift_constant * speed / h.clamp_min(1e-9), 0.0)
        fx, fy, fz = fx - k * uz * ux, fy - k * uz * uy, fz + k * h2
    return fx, fy, fz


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
    return torch.stack(pairwise_contact_components(*pos.unbind(-1), radius, stiffness, smoothing), -1)


def pairwise_contact_components(x, y, z, radius: float, stiffness: float, smoothing: float):
    """``pairwise_contact_force`` on component tensors ``[..., N]`` (the self-pair adds 0)."""
    dx = x.unsqueeze(-1) - x.unsqueeze(-2)  # [..., N, N]: p_a - p_b
    dy = y.unsqueeze(-1) - y.unsqueeze(-2)
    dz = z.unsqueeze(-1) - z.unsqueeze(-2)
    d = torch.sqrt(dx * dx + dy * dy + dz * dz)
    f = stiffness * soft_penetration(d - 2 * radius, smoothing) / d.clamp_min(1e-6)
    return (f * dx).sum(-1), (f * dy).sum(-1), (f * dz).sum(-1)


def sphere_contact_force(
    pos: torch.Tensor,
    centres: torch.Tensor,
    radii: torch.Tensor,
    auv_radius: float,
    stiffness: float,
    smoothing: float,
) -> torch.Tensor:
    """eq_force against spherical obstacles: ``pos [..., N, 3]``, ``centres [..., M, 3]``."""
    comps = sphere_contact_components(
        *pos.unbind(-1), *centres.unbind(-1), radii, auv_radius, stiffness, smoothing
    )
    return torch.stack(comps, -1)


def sphere_contact_components(
    x, y, z, cx, cy, cz, radii, auv_radius: float, stiffness: float, smoothing: float
):
    """``sphere_contact_force`` on components: AUVs ``[..., N]``, obstacles ``[..., M]``."""
    dx = x.unsqueeze(-1) - cx.unsqueeze(-2)  # [..., N, M]
    dy = y.unsqueeze(-1) - cy.unsqueeze(-2)
    dz = z.unsqueeze(-1) - cz.unsqueeze(-2)
    d = torch.sqrt(dx * dx + dy * dy + dz * dz)
    gap = d - radii.unsqueeze(-2) - auv_radius
    f = stiffness * soft_penetration(gap, smoothing) / d.clamp_min(1e-6)
    return (f * dx).sum(-1), (f * dy).sum(-1), (f * dz).sum(-1)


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

    def velocity_xy(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        t: torch.Tensor,
        offset: torch.Tensor,
        drift: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Horizontal current ``(u, v)`` at ``x, y [B, N]``, time ``t [B, 1]`` (s); ``offset [B, 2]``,
        ``drift [B, 3]``."""
        big_x = x / self.scale + offset[..., :1]
        big_y = y / self.scale + offset[..., 1:2]
        e = self.eps * torch.sin(self.omega * t)  # [B, 1]
        f = e * big_x * big_x + (1 - 2 * e) * big_x
        dfdx = 2 * e * big_x + 1 - 2 * e
        pa = math.pi * self.amplitude
        u = -pa * torch.sin(math.pi * f) * torch.cos(math.pi * big_y)
        v = pa * torch.cos(math.pi * f) * torch.sin(math.pi * big_y) * dfdx
        return u + drift[..., :1], v + drift[..., 1:2]

    def __call__(
        self, pos: torch.Tensor, t: torch.Tensor, offset: torch.Tensor, drift: torch.Tensor
    ) -> torch.Tensor:
        """``pos [B, N, 3]``, ``t [B, 1]`` (s), ``offset [B, 2]``, ``drift [B, 3]`` -> ``[B, N, 3]``."""
        u, v = self.velocity_xy(pos[..., 0], pos[..., 1], t, offset, drift)
        return torch.stack((u, v, torch.zeros_like(u)), -1)
