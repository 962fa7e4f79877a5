"""SDA-MARL's variants of the diagnosis (issue 18) as they reach the algorithm: the ``twin`` base's
target by hand, the EMA horizon, the BC target and filter, the harvest budget, holding labels, and
the run-time diagnostics (logged, and without effect on the run)."""

from __future__ import annotations

import json
import math

import pytest
import torch
from recipe_runs import TINY as TINY_RUN
from recipe_runs import load_recipe, loss_params
from tensordict import TensorDict
from test_sdamarl_wiring import ACT, OBS, OD, N, _Run, _transitions

from sdamarl.algorithms.sdamarl import balanced_bc_weight
from sdamarl.checkpoint import load_checkpoint
from sdamarl.networks import q_values

sdamarl_recipe = load_recipe("sdamarl")

TINY = [
    *TINY_RUN,
    "network.eps_hidden=16",
    "algo.diffusion_steps=3",
    "algo.num_candidates=3",
    "algo.ema_start=3",
    "algo.ema_interval=2",
    "algo.diffusion_interval=1",
    "harvest.num_envs=2",
    "harvest.frames_per_batch=20",
]


# ------------------------------------------------------------------------------------ algo.base=twin
def test_twin_base_is_twin_critics_and_the_min_target_without_delay_or_smoothing():
    run = _Run("algo.base=twin", "algo.gamma=0.9")
    algo, loss = run.algo, run.algo.critic_loss
    assert q_values(algo.critic, torch.zeros(3, N, OD), torch.zeros(3, N, 3)).shape == (3, N, 2)
    assert loss.policy_noise == 0.0 and algo.steps[1].every == 1
    # y = r + γ (1 − d) min_k Q'_k(s', μ'(s')), evaluated by hand from the target parameters
    td = _transitions(5, 7)
    td["next", "terminated"][1] = True
    actor = algo.actor
    with loss.target_actor_network_params.to_module(actor):
        a_next = actor(TensorDict({OBS: td["next", "agents", "observation"]}, [5]))[ACT]
    with loss.target_qvalue_network_params.to_module(loss.qvalue_network):
        q2 = q_values(loss.qvalue_network, td["next", "agents", "observation"], a_next)  # [5, N, 2]
    not_done = 1.0 - td["next", "terminated"].float().unsqueeze(-1)
    expected = td["next", "agents", "reward"] + 0.9 * not_done * torch.minimum(q2[..., :1], q2[..., 1:])
    torch.testing.assert_close(loss.target_value(td), expected)
    assert not torch.allclose(q2[..., 0], q2[..., 1])  # the heads differ: the min is not a no-op
    torch.testing.assert_close(loss.target_value(td), loss.target_value(td))  # no smoothing noise


# ------------------------------------------------------------------------------------ EMA horizon
@pytest.mark.parametrize(("horizon", "interval"), [(40.0, 2), (1000.0, 5)])
def test_ema_horizon_sets_the_decay_and_each_ema_step_uses_it(horizon, interval):
    run = _Run(f"algo.ema_horizon={horizon}", f"algo.ema_interval={interval}", "algo.ema_start=2")
    algo = run.algo
    d = math.exp(-interval / horizon)
    assert algo.ema_decay == pytest.approx(d, rel=1e-12)
    algo.diffusion_updates = 2 * interval - 1  # the next diffusion update is an EMA step
    ema_before = {k: v.clone() for k, v in algo.ema_policy.state_dict().items()}
    with torch.no_grad():
        for p in algo.policy.parameters():
            p.add_(0.5)
    algo._after_diffusion_step(TensorDict({}, []))
    online = algo.policy.state_dict()
    for k, v in algo.ema_policy.state_dict().items():
        if v.is_floating_point():
            torch.testing.assert_close(v, d * ema_before[k] + (1 - d) * online[k])


def test_without_a_horizon_the_decay_is_ema_decay():
    assert _Run("algo.ema_decay=0.9").algo.ema_decay == 0.9
    with pytest.raises(ValueError, match=r"algo\.ema_horizon"):
        _Run("algo.ema_horizon=-1")


# ------------------------------------------------------------------------------------ BC term
def test_bc_target_and_filter_reach_the_actor_loss_and_the_switch_sets_the_weight():
    algo = _Run("algo.bc_target=stored", "algo.bc_filter=true", "algo.bc_weight=0.3").algo
    loss = algo.actor_loss
    assert loss.bc_target == "stored" and loss.q_filter is True
    assert loss.bc_coef == 0.0 and not algo.bc_on  # off until ema_start diffusion updates
    algo.diffusion_updates = algo.algo.ema_start
    algo._switch_bc()
    assert algo.bc_on and loss.bc_coef == 0.3
    default = _Run().algo.actor_loss  # the diagnosis's default: the stored source-1 actions, unfiltered
    assert default.bc_target == "stored" and default.q_filter is False
    assert _Run("algo.bc_target=diffusion").algo.actor_loss.bc_target == "diffusion"  # preset=paper's
    with pytest.raises(ValueError, match=r"algo\.bc_target"):
        _Run("algo.bc_target=demo")


# ------------------------------------------------------------------------------------ algo.bc_ratio
def test_balanced_bc_weight_by_hand():
    # λ* = ρ λ_p / r = 0.3 * 0.1 / 0.6 = 0.05; H = 2: the geometric mean of 0.1 and 0.05
    assert balanced_bc_weight(0.1, 0.1, 0.6, 0.3, horizon=1.0) == pytest.approx(0.05)
    assert balanced_bc_weight(0.1, 0.1, 0.6, 0.3, horizon=2.0) == pytest.approx(math.sqrt(0.1 * 0.05))
    # measured at a probe λ_p = 1 while λ = 0.2: λ* = 0.3 / 0.6 = 0.5, H = 4: 0.2^¾ 0.5^¼
    assert balanced_bc_weight(0.2, 1.0, 0.6, 0.3, horizon=4.0) == pytest.approx(0.2**0.75 * 0.5**0.25)
    assert balanced_bc_weight(0.1, 0.1, 0.01, 0.3, 1.0, bounds=(0.01, 1.0)) == 1.0  # λ* = 3, clamped
    assert balanced_bc_weight(0.1, 0.1, 60.0, 0.3, 1.0, bounds=(0.01, 1.0)) == 0.01
    for ratio in (math.nan, math.inf, 0.0):  # no Q gradient, no BC row: λ stays
        assert balanced_bc_weight(0.1, 0.1, ratio, 0.3, 1.0) == 0.1


def test_bc_ratio_moves_lambda_from_the_ratio_it_measures():
    ratio = ("algo.bc_ratio=0.2", "algo.bc_weight=0.5", "algo.bc_ratio_horizon=2")
    run = _Run(*ratio, "diagnostics.batch_size=32", "algo.bc_ratio_batch=32")
    algo, loss = run.algo, run.algo.actor_loss
    algo.diffusion_updates = algo.algo.ema_start
    algo._switch_bc()
    first = algo.diagnose()  # the diagnostics measure; they do not move λ
    r0 = first["diag/grad_ratio_bc_q"]
    assert first["diag/bc_weight"] == 0.5 and algo.bc_weight == 0.5
    # the rule's own measurement: the same rows (RNG put back), so the same ratio
    assert algo.balance_bc() == pytest.approx(r0)
    moved = balanced_bc_weight(0.5, 0.5, r0, 0.2, 2.0, bounds=(0.05, 5.0))
    assert moved != pytest.approx(0.5) and algo.bc_weight == pytest.approx(moved)
    assert loss.bc_coef == pytest.approx(moved)  # the actor loss trains with the moved λ
    # the same batch probed at the new λ: the ratio is linear in λ
    second = algo.diagnose()
    assert second["diag/bc_weight"] == pytest.approx(moved)
    assert second["diag/grad_ratio_bc_q"] == pytest.approx(r0 * moved / 0.5, rel=1e-4)
    # a ratio given (the diagnostics' of this batch) is used as it is: λ* = 0.2 λ / 0.1 = 2 λ
    assert algo.balance_bc(0.1) == 0.1
    assert algo.bc_weight == pytest.approx(math.sqrt(moved * 2 * moved))
    # a fresh algorithm resumes at the moved λ
    state = algo.state_dict()
    again = _Run(*ratio).algo
    again.load_state_dict(state)
    assert again.bc_weight == algo.bc_weight and again.actor_loss.bc_coef == loss.bc_coef


def test_bc_ratio_steps_on_its_own_schedule_and_reuses_the_diagnostics_rows():
    run = _Run(
        "algo.bc_ratio=0.2", "algo.bc_ratio_interval=3", "diagnostics.interval=2", "algo.min_buffer=97"
    )
    algo, calls = run.algo, []
    assert algo.after_batch({"batches": 6}) == {"sigma": pytest.approx(algo.exploration.sigma.item())}
    run.rb.extend(_transitions(1, 3), source=0)  # 97 rows: updates run, so do the measurements
    algo.balance_bc = lambda ratio=None: calls.append((batches, ratio))
    for batches in range(1, 7):
        out = algo.after_batch({"batches": batches})
        assert ("diag/grad_ratio_bc_q" in out) == (batches % 2 == 0)
    # batches 3 (own measurement) and 6 (the diagnostics' ratio: same rows, 256 each)
    assert [b for b, _ in calls] == [3, 6] and calls[0][1] is None and calls[1][1] is not None
    fixed = _Run("algo.bc_ratio=null", "diagnostics.interval=1", "algo.min_buffer=1").algo  # λ fixed
    fixed.diffusion_updates = fixed.algo.ema_start
    fixed.after_batch({"batches": 4})
    assert fixed.bc_weight == fixed.algo.bc_weight


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["algo.bc_ratio=-1"], r"algo\.bc_ratio"),
        (["algo.bc_ratio=0.3", "algo.bc_ratio_horizon=0"], r"algo\.bc_ratio_horizon"),
        (
            ["algo.bc_ratio=0.3", "algo.bc_weight=-0.1"],
            r"algo\.bc_weight, which is -0\.1; allowed: a number >= 0",
        ),
        (
            ["algo.bc_ratio=0.3", "algo.bc_ratio_interval=0"],
            r"'algo\.bc_ratio_interval': 0; allowed: an int >= 1",
        ),
        (["algo.bc_ratio=0.3", "algo.bc_ratio_batch=0"], r"'algo\.bc_ratio_batch': 0; allowed: an int >= 1"),
    ],
)
def test_bad_bc_ratio_settings_are_refused(extra, match):
    with pytest.raises(ValueError, match=match):
        sdamarl_recipe.configure([*TINY, *extra])


def test_bc_ratio_leaves_a_bc_term_that_is_off_at_zero():
    """algo.bc_weight=0 (the w/o BC term ablation) with the rule on: nothing to move, λ stays 0
    whatever the diagnostics measure, and the diagnostics may be off."""
    algo = _Run("algo.bc_ratio=0.33", "algo.bc_weight=0", "diagnostics.batch_size=32").algo
    algo.diffusion_updates = algo.algo.ema_start
    algo._switch_bc()
    out = algo.diagnose()
    assert out["diag/grad_ratio_bc_q"] > 0  # measured at the probe λ = 1 ...
    assert algo.bc_weight == 0.0 and algo.actor_loss.bc_coef == 0.0  # ... and λ not moved


# ------------------------------------------------------------------------------------ labels.hold
def test_hold_labels_reach_the_labeller():
    algo = _Run("labels.hold=true", "labels.hold_threshold=0.05").algo
    assert algo.labeller.hold is True and algo.labeller.hold_threshold == 0.05
    assert algo.labeller.ring_radius == algo.env.cfg.ring_radius
    assert _Run().algo.labeller.hold is False


# ------------------------------------------------------------------------------------ runs
def _run(tmp_path, name: str, *extra: str):
    out = tmp_path / name
    metrics = sdamarl_recipe.main([*TINY, f"out_dir={out}", *extra])
    return metrics, out


def test_harvest_out_of_the_budget_counts_behaviour_frames_only(tmp_path):
    _, out = _run(tmp_path, "in", "collector.total_frames=400")
    inside = load_checkpoint(out)["counters"]
    assert inside["frames"] == inside["behaviour_frames"] + inside["extra_frames"] >= 400
    _, out = _run(tmp_path, "out", "collector.total_frames=400", "harvest.in_budget=false")
    outside = load_checkpoint(out)["counters"]
    assert outside["frames"] == outside["behaviour_frames"] == 400 and outside["extra_frames"] > 0
    assert outside["behaviour_frames"] > inside["behaviour_frames"]  # more DDPG steps, more updates


def test_diagnostics_are_logged_and_leave_the_run_bit_identical(tmp_path):
    # the ratio rule on (the default), measuring on its own schedule: the diagnostics move nothing
    rule = ("algo.bc_ratio=0.33", "algo.bc_ratio_interval=2", "algo.bc_ratio_batch=32")
    m_on, on = _run(tmp_path, "on", "diagnostics.interval=1", "diagnostics.batch_size=32", *rule)
    m_off, off = _run(tmp_path, "off", "diagnostics.interval=0", *rule)
    assert json.dumps(m_on) == json.dumps(m_off)  # NaN entries compare equal as text
    a, b = loss_params(on), loss_params(off)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    moved = load_checkpoint(on)["algorithm"]["bc_weight"]
    assert moved != 0.1 and moved == load_checkpoint(off)["algorithm"]["bc_weight"]  # λ moved alike
    logged = {p.stem for p in (on / "logs").rglob("*.csv") if p.parent.name == "diag"}
    assert {
        "source1_share",
        "grad_cos_bc_q",
        "grad_ratio_bc_q",
        "q_prefers_target",
        "ema_online_distance",
        "online_resample_distance",
        "ema_snapshot_weight",
        "bc_on",
        "bc_weight",
    } <= logged
    assert not any(p.parent.name == "diag" for p in (off / "logs").rglob("*.csv"))
    with pytest.raises(ValueError, match=r"diagnostics\.interval"):
        sdamarl_recipe.configure([*TINY, "diagnostics.interval=-1"])
