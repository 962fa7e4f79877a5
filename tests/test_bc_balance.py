"""``algo.bc_ratio``'s rule as SDA-MARL applies it (:meth:`SDAMARL.balance_bc`): λ moved towards the
weight that holds ‖g_BC‖/‖g_Q‖ at the target, from hand-made ratios, and kept within
[λ₀/10, 10 λ₀] around the configured ``algo.bc_weight`` λ₀ (``BC_RATIO_RANGE``), whatever λ is now."""

from __future__ import annotations

import math

import pytest
from test_sdamarl_wiring import _Run

from sdamarl.algorithms.sdamarl import BC_RATIO_RANGE

# λ₀ = 0.5, target ρ = 0.2, horizon H = 2: one step is λ ← clip(√(λ λ*)), λ* = ρ λ / r (the ratio r
# measured at the probe weight λ), the clip to [0.5 / 10, 0.5 × 10] = [0.05, 5]
RULE = ("algo.bc_weight=0.5", "algo.bc_ratio=0.2", "algo.bc_ratio_horizon=2")
LOW, HIGH = 0.5 / 10, 0.5 * 10


def test_the_bounds_are_a_tenth_and_ten_times_the_configured_weight():
    assert BC_RATIO_RANGE == 10.0 and (LOW, HIGH) == (0.05, 5.0)


def test_balance_bc_moves_by_the_rule_and_stops_exactly_at_both_bounds():
    algo = _Run(*RULE).algo
    algo.diffusion_updates = algo.algo.ema_start  # the BC term on: the actor loss follows λ
    algo._switch_bc()
    loss = algo.actor_loss
    assert algo.bc_weight == 0.5 and loss.bc_coef == 0.5

    def step(ratio: float) -> float:
        assert algo.balance_bc(ratio) == ratio  # a ratio given is the ratio used
        assert loss.bc_coef == algo.bc_weight  # and the actor loss trains with the moved λ
        return algo.bc_weight

    # within the bounds: r = 0.4 at λ = 0.5, λ* = 0.2 × 0.5 / 0.4 = 0.25, λ = √(0.5 × 0.25) = √0.125
    assert step(0.4) == pytest.approx(math.sqrt(0.125), rel=1e-12)
    # r = 1e-4 at λ = √0.125: λ* = 2000 √0.125 ≈ 707, √(λ λ*) = √250 ≈ 15.8: clamped to 10 λ₀ = 5
    assert step(1e-4) == HIGH == 5.0
    assert step(1e-4) == 5.0  # λ* = 1e4: held there
    # off the bound again: r = 0.4 at λ = 5, λ* = 2.5, λ = √12.5
    assert step(0.4) == pytest.approx(math.sqrt(12.5), rel=1e-12)
    # r = 1e4 at λ = √12.5: λ* = 2e-5 √12.5, √(λ λ*) = √2.5e-4 ≈ 0.0158: clamped to λ₀ / 10 = 0.05
    # (the bound of λ₀, not of the λ it moved from: that would be √12.5 / 10 ≈ 0.35)
    assert step(1e4) == LOW == 0.05
    assert step(1e4) == 0.05
    # r = 0.1 at λ = 0.05: λ* = 0.2 × 0.05 / 0.1 = 0.1, λ = √(0.05 × 0.1) = √0.005
    assert step(0.1) == pytest.approx(math.sqrt(0.005), rel=1e-12)
    # a ratio on target (r = ρ) leaves λ where it is
    assert step(0.2) == pytest.approx(math.sqrt(0.005), rel=1e-12)


def test_the_bounds_follow_the_configured_weight_and_hold_with_one_step_horizon():
    # λ₀ = 2, H = 1: λ = λ* = ρ λ / r, clipped to [0.2, 20]
    algo = _Run("algo.bc_weight=2.0", "algo.bc_ratio=0.3", "algo.bc_ratio_horizon=1").algo
    algo.balance_bc(0.3 / 4)  # λ* = 0.3 × 2 / 0.075 = 8, within
    assert algo.bc_weight == pytest.approx(8.0, rel=1e-12)
    algo.balance_bc(0.03)  # λ* = 0.3 × 8 / 0.03 = 80: clamped to 20
    assert algo.bc_weight == 2.0 * 10 == 20.0
    algo.balance_bc(3000.0)  # λ* = 0.3 × 20 / 3000 = 0.002: clamped to 0.2
    assert algo.bc_weight == 2.0 / 10 == 0.2
