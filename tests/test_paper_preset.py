"""``preset=paper`` is the paper's literal reading: each value against a table written from
paper/sda-marl.tex (its label beside each row), the benchmark's paper presets, and one short run."""

from __future__ import annotations

import functools
import math

import pytest
import torch
from omegaconf import OmegaConf
from recipe_runs import load_recipe

from sdamarl.algorithms.sdamarl import harvested_rows
from sdamarl.benchmark.cells import plan_cells
from sdamarl.labels import harvest_mask, harvest_threshold
from sdamarl.loop import Run, configure, train
from sdamarl.replay import SOURCE_KEY

BENCH = load_recipe("benchmark")

#: (config key, the paper's value, where the paper says it): written from the paper, not the yaml
PAPER = [
    ("algo.lr", 1e-3, "Table 1: l_r"),
    ("algo.gamma", 0.95, "Table 1: gamma"),
    ("algo.tau", 1e-2, "Table 1: tau"),
    ("algo.batch_size", 256, "Table 1: B"),
    ("algo.min_buffer", 4000, "Table 1: M_s"),
    ("algo.update_interval", 400, "Table 1: U_i; Alg. 3 l.12"),
    ("algo.updates_per_step", 1, "Alg. 3 l.13: one batch B per update"),
    ("replay.capacity", 1_000_000, "Table 1: B_s"),
    ("network.actor_hidden", 256, "Table 1: N_h"),
    ("network.critic_hidden", 256, "Table 1: N_h"),
    ("env.max_steps", 400, "Table 1: L_e"),
    ("collector.total_frames", 4000 * 400, "Table 1: N_E x L_e"),
    ("harvest.in_budget", False, "Alg. 3 l.11: t_total counts the DDPG agents' steps"),
    ("algo.base", "maddpg", "Alg. 3 l.1: the MADDPG model"),
    ("network.share_critic", False, "Alg. 3 l.1: MADDPG, a critic per AUV"),
    ("replay.alpha", 0.0, "Alg. 3 l.2: a buffer with source identifiers, no priorities"),
    ("algo.diffusion_interval", 1, "Alg. 3 l.17: with every update of the normal agents"),
    ("algo.diffusion_batch", "replay_harvested", "Alg. 3 l.17: the source-1 transitions of B"),
    ("algo.ema_start", 0, "Alg. 3 l.18-19: EMA every I_ema steps, no hard copy, no BC gate"),
    ("algo.normalize_q", False, "eq26: L_Q = -E[Q_i(s, pi(s))]"),
    ("algo.bc_target", "diffusion", "contribution 3: actions synthesized by the diffusion model"),
    ("algo.bc_ratio", None, "(no weight rule in the paper)"),
    ("algo.candidate_sampler", "ddpm", "Step 2: the reverse chain"),
    ("algo.candidate_steps", None, "Step 2: all T steps"),
    ("algo.bc_sampler", "ddpm", "Step 2"),
    ("algo.grad_steps", None, "eq26: pi_theta(s), the whole chain"),
    ("network.share_eps", False, "Alg. 3 l.17: diffusion AUV i's own model"),
    ("harvest.policy", "online", "Alg. 2 l.6: a = pi_theta(s) + N(0, sigma)"),
    ("harvest.sampler", "ddpm", "Alg. 2 l.6 / Step 2"),
    ("labels.drift_correction", False, "eq30: Delta p = p_curr - p_prev"),
    ("labels.at_least_one", False, "Alg. 2 l.10: at least floor(N/3) valid agents"),
    ("labels.min_ratio", 1.0 / 3.0, "Alg. 2: alpha = 1/3"),
    ("env.reward.collision_form", "printed", "eq_col as printed"),
    ("env.sonar.measurement_noise", False, "eq1: detection only"),
    ("env.sonar.fluctuation_db", 0.0, "eq1: no scintillation term"),
]


@functools.cache
def _paper():
    return configure("sdamarl", ["preset=paper"])


def _value(cfg, key):
    return OmegaConf.select(cfg, key, default="<missing>")


@pytest.mark.parametrize(("key", "paper", "label"), PAPER, ids=[k for k, _, _ in PAPER])
def test_preset_paper_takes_the_papers_literal_value(key, paper, label):
    got = _value(_paper(), key)
    ok = got == paper if not isinstance(paper, float) else math.isclose(float(got), paper)
    assert ok, f"{key}: preset=paper has {got!r}, the paper ({label}) {paper!r}"


def test_the_default_departs_where_docs_departures_says_so():
    """Each key the paper preset flips is one the default departs on (else it is no departure),
    and every one of those keys has its row in docs/departures.md."""
    from pathlib import Path

    default, paper = configure("sdamarl", []), _paper()
    rows = (Path(__file__).resolve().parents[1] / "docs" / "departures.md").read_text()
    flipped = [k for k, _, _ in PAPER if _value(default, k) != _value(paper, k)]
    for key in (
        "replay.alpha",
        "harvest.in_budget",
        "network.share_critic",
        "algo.normalize_q",
        "algo.diffusion_batch",
        "algo.ema_start",
        "harvest.policy",
        "labels.drift_correction",
        "labels.at_least_one",
        "env.reward.collision_form",
        "env.sonar.measurement_noise",
        "env.sonar.fluctuation_db",
        "algo.batch_size",
        "network.actor_hidden",
        "algo.updates_per_step",
    ):
        assert key in flipped, f"{key} is the same at the default and at preset=paper"
        switch = key.removeprefix("env.")
        assert switch in rows, f"docs/departures.md has no row naming {switch}"
    assert default.algo.base == "twin" and default.algo.bc_target == "stored"
    assert default.algo.bc_ratio == 0.33 and default.diagnostics.interval > 0  # the rule measures there


def test_the_benchmarks_paper_presets_give_every_cell_the_papers_world_and_replay():
    for preset in ("paper", "paper_literal"):
        cfg = BENCH.configure([f"preset={preset}"])
        for cell in plan_cells(cfg):
            args = list(cell.overrides)
            for literal in (
                "replay.alpha=0.0",
                "env.reward.collision_form=printed",
                "env.sonar.measurement_noise=false",
                "env.sonar.fluctuation_db=0.0",
            ):
                assert literal in args, f"{preset} {cell.group}: no {literal}"
            if cell.algorithm in ("maddpg", "matd3", "masac", "maac", "dsbm"):
                assert "network.share_critic=false" in args, f"{preset} {cell.group}"
            if cell.algorithm == "sdamarl":
                assert "preset=paper" in args


def test_the_printed_harvest_threshold_is_floor_n_over_3_and_zero_on_two_agents():
    assert [harvest_threshold(n, at_least_one=False) for n in (2, 4, 6, 8)] == [0, 1, 2, 2]
    assert [harvest_threshold(n) for n in (2, 4, 6, 8)] == [1, 1, 2, 2]
    none_valid = torch.zeros(5, 2, dtype=torch.bool)
    assert harvest_mask(none_valid, at_least_one=False).all()  # Alg. 2 l.10 as printed, 2 AUVs
    assert not harvest_mask(none_valid).any()
    with pytest.raises(ValueError, match="at_least_one must be True or False, got 'no'"):
        harvest_threshold(2, at_least_one="no")


def test_the_source_one_rows_of_b_are_the_rows_tagged_harvested():
    from tensordict import TensorDict

    tags = torch.tensor([0, 1, 1, 0, 1])
    batch = TensorDict({SOURCE_KEY: tags, "x": torch.arange(5.0)}, [5])
    rows = harvested_rows(batch)
    assert rows["x"].tolist() == [1.0, 2.0, 4.0]
    assert harvested_rows(batch[tags == 0]).batch_size == torch.Size([0])


#: a few thousand frames of preset=paper on the CPU (its world, networks and schedule otherwise)
SHORT_PAPER = [
    "preset=paper",
    "device=cpu",
    "collector.num_envs=100",
    "collector.frames_per_batch=1000",
    "collector.total_frames=3000",
    "harvest.num_envs=50",
    "harvest.frames_per_batch=500",
    "algo.min_buffer=1000",
    "algo.update_interval=200",
    "eval.episodes=8",
    "eval.interval=3000",
    "checkpoint.interval=3000",
    "env.compile_physics=false",
    "logger.backend=[csv]",
    "logger.progress=false",
]


def test_a_short_preset_paper_run_trains_on_the_literal_paths(tmp_path):
    cfg = configure("sdamarl", [*SHORT_PAPER, f"out_dir={tmp_path / 'run'}"])
    run = Run(cfg, evaluation=False)
    algo = run.algo
    assert algo.harvester.policy[0].module is algo.policy  # Alg. 2 l.6: pi_theta, not the EMA
    assert algo.diffusion_loss.normalize_q is False and algo.labeller.at_least_one is False
    steps = {s.name: s for s in run.learner.steps}
    assert steps["diffusion"].batch == "replay" and steps["diffusion"].rows is harvested_rows
    stats, logs = {}, []
    while run.counters["behaviour_frames"] < 2000:
        _, s, u = run.round()
        stats.update(s)
        logs += u
    assert stats["harvest/harvest_share"] == 1.0  # floor(2/3) = 0 valid agents needed: every step
    assert run.counters["frames"] == run.counters["behaviour_frames"]  # the harvest on top
    assert run.counters["extra_frames"] > 0
    assert logs and all("diffusion/loss_bc" in log for log in logs)  # B always holds source 1 here
    assert all(float(log["diffusion/q_scale"]) == 1.0 for log in logs)  # eq26 unscaled
    assert algo.bc_on and algo.actor_loss.bc_coef == pytest.approx(cfg.algo.bc_weight)  # no gate
    run.collector.shutdown()
    algo.harvester.shutdown()
    metrics = train(configure("sdamarl", [*SHORT_PAPER, f"out_dir={tmp_path / 'whole'}"]), quiet=True)
    assert math.isfinite(metrics["tracking_accuracy"])
    assert (tmp_path / "whole" / "config.yaml").exists()
