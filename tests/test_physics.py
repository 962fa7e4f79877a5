"""Physics terms of §3.2 against hand computation."""

import math

import pytest
import torch

from envs import AUVTrackingEnv, WorldConfig, physics
from envs.config import CurrentParams

CFG = WorldConfig()
RHO, CD, CL = 1000.0, 0.42, 0.05
AREA = math.pi * 0.095**2


def test_derived_constants_match_hand_values():
    assert CFG.auv.frontal_area == pytest.approx(0.028353, rel=1e-4)
    assert CFG.drag_constant == pytest.approx(0.5 * RHO * CD * AREA)  # eq3: rho C_D A / 2 = 5.954
    assert CFG.drag_constant == pytest.approx(5.954, rel=1e-3)
    # eq5: rho C_VM V with V = A L: 1000 * 0.5 * 0.02835 * 1.6 = 22.68 kg
    assert CFG.virtual_mass == pytest.approx(22.682, rel=1e-3)
    assert CFG.effective_mass == pytest.approx(31 + 22.682, rel=1e-4)
    # top speed solves c (u^2 + D u) = F_max: u = (-D + sqrt(D^2 + 4F/c)) / 2
    c = 0.5 * RHO * CD * AREA
    assert CFG.top_speed == pytest.approx((-0.25 + math.sqrt(0.0625 + 4 * 40 / c)) / 2)
    assert 2.4 < CFG.top_speed < 2.5  # REMUS 100: about 2.5 m/s


def test_drag_force_is_quadratic_plus_linear_damping():
    c = CFG.drag_constant
    u = torch.tensor([1.5, 0.0, 0.0])
    f = physics.drag_force(u, c, 0.25)
    assert f[0].item() == pytest.approx(-c * (1.5 + 0.25) * 1.5)  # eq3 + D term
    assert f[1:].abs().max() == 0
    u = torch.tensor([0.0, -2.0, 0.0])
    assert physics.drag_force(u, c, 0.0)[1].item() == pytest.approx(c * 4.0)  # 1/2 rho u^2 C_D A
    # quadratic dominates at cruise speed: linear / quadratic = D / |u|
    quad = c * 1.5**2
    lin = c * 0.25 * 1.5
    assert lin / quad == pytest.approx(0.25 / 1.5)


def test_lift_force_magnitude_and_direction():
    lc = 0.5 * RHO * CL * AREA
    u = torch.tensor([[2.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 1.5]])
    f = physics.lift_force(u, lc)
    # horizontal flow: straight up with |F| = rho C_L A u^2 / 2 (eq4)
    assert torch.allclose(f[0], torch.tensor([0.0, 0.0, lc * 4.0]))
    # oblique flow: magnitude L |u|^2, orthogonal to u, positive vertical component
    assert f[1].norm().item() == pytest.approx(lc * 3.0, rel=1e-5)
    assert (f[1] @ u[1]).abs().item() < 1e-5
    assert f[1, 2] > 0
    # vertical flow: no lift direction is defined -> zero
    assert f[2].abs().max() == 0


def test_thrust_is_capped_in_norm():
    a = torch.tensor([[1.0, 1.0, 1.0], [0.5, 0.0, 0.0], [0.0, -1.0, 0.0]])
    f = physics.thrust_force(a, 40.0)
    assert f[0].norm().item() == pytest.approx(40.0)
    assert torch.allclose(f[1], torch.tensor([20.0, 0.0, 0.0]))
    assert torch.allclose(f[2], torch.tensor([0.0, -40.0, 0.0]))


def test_soft_penetration_and_contact_force_values():
    k = 0.5
    # eq_penetration at contact (d = r_a + r_b): k log 2
    assert physics.soft_penetration(torch.tensor(0.0), k).item() == pytest.approx(k * math.log(2))
    gap = torch.tensor(-1.0)
    assert physics.soft_penetration(gap, k).item() == pytest.approx(k * math.log(1 + math.exp(2.0)))
    # two AUVs 1.5 m apart on x, radii 1 m: eq_force = F_c sigma(d) (p_a - p_b)/|p_a - p_b|
    pos = torch.tensor([[[0.0, 0.0, 0.0], [1.5, 0.0, 0.0]]])
    f = physics.pairwise_contact_force(pos, 1.0, 200.0, k)
    sigma = k * math.log(1 + math.exp(-(1.5 - 2.0) / k))
    assert f[0, 0, 0].item() == pytest.approx(-200.0 * sigma, rel=1e-5)  # pushed away from b
    assert torch.allclose(f.sum(1), torch.zeros(1, 3), atol=1e-5)  # Newton's third law
    assert f[0, :, 1:].abs().max() < 1e-6
    # far apart: negligible
    far = torch.tensor([[[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]]])
    assert physics.pairwise_contact_force(far, 1.0, 200.0, k).abs().max() < 1e-30


def test_obstacle_and_boundary_contact_values():
    k = 0.5
    pos = torch.tensor([[[0.0, 0.0, -100.0]]])
    centre = torch.tensor([[[0.0, 31.0, -100.0]]])
    f = physics.sphere_contact_force(pos, centre, torch.tensor([[30.0]]), 1.0, 200.0, k)
    # gap = 31 - 30 - 1 = 0 -> sigma = k ln 2, pushing along -y
    assert f[0, 0, 1].item() == pytest.approx(-200.0 * k * math.log(2), rel=1e-5)
    z = torch.tensor([-1.0, -200.0, -399.0])
    fz = physics.boundary_force(z, 400.0, 1.0, 200.0, k)
    assert fz[0].item() == pytest.approx(-200.0 * k * math.log(2), rel=1e-5)  # surface pushes down
    assert fz[2].item() == pytest.approx(200.0 * k * math.log(2), rel=1e-5)  # seabed pushes up
    assert abs(fz[1].item()) < 1e-30


def test_current_is_divergence_free_and_scales():
    cur = physics.DoubleGyreCurrent(CurrentParams(), strength=1.0)
    gen = torch.Generator().manual_seed(0)
    pos = (torch.rand(4, 16, 3, generator=gen, dtype=torch.float64) * 4000 - 2000).requires_grad_(True)
    t = torch.rand(4, 1, generator=gen, dtype=torch.float64) * 3600
    offset = torch.rand(4, 2, generator=gen, dtype=torch.float64) * 2
    drift = torch.zeros(4, 3, dtype=torch.float64)
    u = cur(pos, t, offset, drift)
    du_dx = torch.autograd.grad(u[..., 0].sum(), pos, retain_graph=True)[0][..., 0]
    dv_dy = torch.autograd.grad(u[..., 1].sum(), pos)[0][..., 1]
    scale = u.detach().abs().max() / 2000
    assert (du_dx + dv_dy).abs().max() < 1e-9 * scale  # incompressible (eq2 consistent), float64
    assert u[..., 2].abs().max() == 0
    assert u.detach().norm(dim=-1).max() <= 0.25 * 1.5 + 1e-6  # peak gyre speed (1 + 2 eps) pi A
    half = physics.DoubleGyreCurrent(CurrentParams(), strength=0.5)(pos.detach(), t, offset, drift)
    assert torch.allclose(half, 0.5 * u.detach(), atol=1e-6)
    zero = physics.DoubleGyreCurrent(CurrentParams(), strength=0.0)(pos.detach(), t, offset, drift)
    assert zero.abs().max() == 0
    # a point of the steady gyre: X = 0.5, Y = 0 -> u = -pi A sin(pi/2) cos(0) = -pi A
    steady = physics.DoubleGyreCurrent(CurrentParams(gyre_epsilon=0.0), strength=1.0)
    p0 = torch.tensor([[[0.0, 0.0, -100.0]]])
    val = steady(p0, torch.zeros(1, 1), torch.tensor([[0.5, 0.0]]), torch.zeros(1, 3))
    assert val[0, 0, 0].item() == pytest.approx(-0.25, rel=1e-5)


def _single_auv(**kw):
    return AUVTrackingEnv(
        n_agents=1, n_targets=1, num_envs=1, n_obstacles=0, seed=0, max_steps=10**6, **kw
    )


def test_first_substep_acceleration_uses_virtual_mass():
    env = _single_auv(current_strength=0.0, substeps=1)
    td = env.reset()
    td["agents", "action"] = torch.tensor([[[1.0, 0.0, 0.0]]])
    out = env.step(td)["next"]
    v = out["agents", "info", "velocity"][0, 0]
    # from rest, drag is zero: v1 = dt F / (m + rho C_VM V)  (eq5)
    assert v[0].item() == pytest.approx(0.1 * 40.0 / CFG.effective_mass, rel=1e-5)
    assert v[1:].abs().max() < 1e-9


def test_terminal_speed_equals_drag_balance():
    env = _single_auv(current_strength=0.0, auv={"lift_coefficient": 0.0})
    td = env.reset()
    for _ in range(20):  # 160 s, many drag time constants
        td["agents", "action"] = torch.tensor([[[0.0, 1.0, 0.0]]])
        td = env.step(td)["next"]
    v = td["agents", "info", "velocity"][0, 0]
    assert v[1].item() == pytest.approx(env.cfg.top_speed, rel=1e-4)
    assert v[[0, 2]].abs().max() < 1e-6


@pytest.mark.parametrize("update", ["decision", "substep"])
def test_zero_thrust_drifts_with_the_current(update):
    env = _single_auv(current_strength=1.0, current_update=update)
    td = env.reset()
    for _ in range(30):
        td["agents", "action"] = torch.zeros(1, 1, 3)
        td = env.step(td)["next"]
    v = td["agents", "info", "velocity"][0, 0]
    c = td["agents", "info", "current"][0, 0]
    assert c.norm() > 0.05
    assert torch.allclose(v, c, atol=0.02)  # carried along at the local current


def _reference_rollout(env, actions):
    """Straight AoS integration with every contact force at every sub-step."""
    cfg, st = env.cfg, env._state
    pos, vel, t = st["pos"].clone(), st["vel"].clone(), st["time"].clone()
    lift_c = 0.5 * cfg.water_density * cfg.auv.lift_coefficient * cfg.auv.frontal_area
    r, kc, ks = cfg.auv.collision_radius, cfg.contact_stiffness, cfg.contact_smoothing
    for a in actions:
        thrust = physics.thrust_force(a, cfg.auv.max_thrust)
        c = env.current(pos, t, st["current_offset"], st["current_drift"])
        for _ in range(cfg.substeps):
            u = vel - c
            f = thrust + physics.drag_force(u, cfg.drag_constant, cfg.damping)
            f = f + physics.lift_force(u, lift_c) + physics.pairwise_contact_force(pos, r, kc, ks)
            f = f + physics.sphere_contact_force(pos, st["obs_centre"], st["obs_radius"], r, kc, ks)
            f[..., 2] += physics.boundary_force(pos[..., 2], cfg.seabed_depth, r, kc, ks)
            vel = vel + cfg.dt / cfg.effective_mass * f
            pos = pos + cfg.dt * vel
        t = t + cfg.decision_period
    return pos, vel


def test_fused_integrator_with_contact_selection_matches_reference():
    env = AUVTrackingEnv(scenario="4v2", num_envs=6, seed=3, n_obstacles=2, max_steps=10**6)
    env.reset()
    st = env._state
    # world 0: two AUVs about to collide; world 1: an AUV next to an obstacle; world 2: at the surface
    st["pos"][0, 1] = st["pos"][0, 0] + torch.tensor([3.0, 0.0, 0.0])
    st["pos"][1, 0] = st["obs_centre"][1, 0] + torch.tensor([0.0, 0.0, 1.0]) * (st["obs_radius"][1, 0] + 2)
    st["pos"][2, 2, 2] = -1.5
    gen = torch.Generator().manual_seed(0)
    actions = [2 * torch.rand(6, 4, 3, generator=gen) - 1 for _ in range(3)]
    actions[0][0, 0] = torch.tensor([1.0, 0.0, 0.0])  # drive AUV 0 into AUV 1
    ref_pos, ref_vel = _reference_rollout(env, actions)
    td = env._observe(False)
    for a in actions:
        td["agents", "action"] = a
        td = env.step(td)["next"]
    assert torch.allclose(env._state["pos"], ref_pos, atol=1e-3)
    assert torch.allclose(env._state["vel"], ref_vel, atol=1e-4)
    # the collision really happened: AUV 1 was pushed along +x
    assert ref_vel[0, 1, 0] > 0.05


def test_compiled_physics_matches_eager():
    def run(compiled):
        env = AUVTrackingEnv(scenario="4v2", num_envs=3, seed=5, compile_physics=compiled, substeps=20)
        td = env.reset()
        env._state["pos"][0, 1] = env._state["pos"][0, 0] + torch.tensor([2.5, 0.0, 0.0])  # a contact
        td = env._observe(False)
        gen = torch.Generator().manual_seed(1)
        for _ in range(2):
            td["agents", "action"] = 2 * torch.rand(3, 4, 3, generator=gen) - 1
            td = env.step(td)["next"]
        return env._state["pos"], env._state["vel"]

    (pe, ve), (pc, vc) = run(False), run(True)
    assert torch.allclose(pe, pc, atol=1e-3) and torch.allclose(ve, vc, atol=1e-4)
