"""The benchmark runner (recipes/benchmark.py, sdamarl.benchmark.cells/runners/robustness):
the cells a preset plans, their commands, skip/resume/retry, failures that do not stop the others,
the Ray runner, and the whole smoke preset end to end (tables, figures, results.md)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
import torch
from omegaconf import OmegaConf

from sdamarl.benchmark.cells import cell_command, cell_state, plan_cells, run_cell
from sdamarl.benchmark.ledger import ledger_run_config
from sdamarl.benchmark.records import budget, cell_folder, load_benchmark
from sdamarl.benchmark.robustness import conditions
from tests.recipe_runs import ROOT, load_recipe

bench = load_recipe("benchmark")


def test_quick_preset_plans_every_cell_once_in_scenario_then_seed_order():
    cfg = bench.configure(["preset=quick"])
    cells = plan_cells(cfg)
    # main: 8 algorithms x 2 scenarios x 5 seeds; the T sweep (3 new groups) on 2v1; the ablation on 4v2
    assert len(cells) == 8 * 2 * 5 + 3 * 5 + 3 * 5
    assert len({c.name for c in cells}) == len(cells)
    scenarios = [c.scenario for c in cells]
    assert scenarios == sorted(scenarios)  # every 2v1 cell before any 4v2 one
    first_2v1 = [c.seed for c in cells if c.scenario == "2v1"]
    assert first_2v1 == sorted(first_2v1)  # whole seeds of every group first
    by_group = {}
    for c in cells:
        by_group.setdefault(c.group, set()).add(c.scenario)
    assert by_group["sdamarl"] == {"2v1", "4v2"}  # in all three studies, trained once per scenario
    assert by_group["sdamarl_T50"] == {"2v1"}
    assert by_group["sdamarl_no_bc"] == {"4v2"}
    t10 = next(c for c in cells if c.group == "sdamarl_T10")
    assert t10.algorithm == "sdamarl" and t10.overrides == ("algo.diffusion_steps=10",)


def test_runner_shorthand():
    assert bench.configure(["runner=ray"]).runner.kind == "ray"
    assert bench.configure([]).runner.kind == "local"


def test_overrides_group_then_common_then_algorithm_only():
    cells = plan_cells(bench.configure(["preset=smoke"]))
    assert len(cells) == 14  # every group once on 2v1
    sda = next(c for c in cells if c.group == "sdamarl_no_bc")
    assert sda.overrides[0] == "algo.bc_weight=0.0"
    assert sda.overrides[-2:] == ("harvest.num_envs=4", "harvest.frames_per_batch=40")
    maddpg = next(c for c in cells if c.group == "maddpg")
    assert not any(o.startswith("harvest.") for o in maddpg.overrides)  # MADDPG has no harvest keys


def test_cell_command_fresh_and_resumed(tmp_path):
    cfg = bench.configure(["preset=quick"])
    cell = next(c for c in plan_cells(cfg) if c.group == "sdamarl_T20")
    folder = cell_folder(tmp_path, cell.group, cell.scenario, cell.seed)
    fresh = cell_command(cell, folder, cfg, resume=False)
    assert fresh[1].endswith("recipes/sdamarl.py")
    for arg in (
        f"out_dir={folder}",
        "seed=0",
        "env.scenario=2v1",
        "collector.total_frames=160000",
        "eval.interval=20000",  # 160 k / 8 evaluations
        "checkpoint.interval=40000",  # 160 k / 4 checkpoints
        "threads=1",
        "algo.diffusion_steps=20",
    ):
        assert arg in fresh, arg
    # no videos in benchmark cells, unless the benchmark's overrides (which come later) ask for them
    assert fresh.index("eval.video=false") < fresh.index("algo.diffusion_steps=20")
    resumed = cell_command(cell, folder, cfg, resume=True)
    assert f"resume={folder}" in resumed
    assert not any(a.startswith(("seed=", "out_dir=", "algo.")) for a in resumed)  # its own config


@pytest.mark.parametrize(
    "argv, match",
    [
        (["action=train"], "'action'"),
        (["runner.kind=slurm"], "'runner.kind'"),
        (["total_frames=0"], "'total_frames'"),
        (["seeds=[]"], "'seeds'"),
        (["studies.main=[sdamarl,ppo]"], "unknown group 'ppo'"),
        (["studies.main=[]", "studies.diffusion_steps=[]", "studies.ablation=[]"], "every study"),
    ],
)
def test_bad_config_names_the_key(argv, match):
    with pytest.raises(ValueError, match=match):
        bench.configure(argv)


def test_an_empty_study_is_left_out():
    # a subset of the benchmark: two groups of the main study on 2v1, no T sweep, no ablation
    argv = ["studies={main: [sdamarl, matd3]}", "studies.diffusion_steps=[]", "studies.ablation=[]"]
    cells = plan_cells(bench.configure([*argv, "scenarios=[2v1]", "seeds=[0,1]"]))
    assert [(c.group, c.seed) for c in cells] == [("sdamarl", 0), ("matd3", 0), ("sdamarl", 1), ("matd3", 1)]
    assert {c.scenario for c in cells} == {"2v1"}


def test_rerun_into_a_folder_refuses_other_cells(tmp_path):
    bench.benchmark_folder(bench.configure(["preset=smoke", f"out_dir={tmp_path}"]))
    bench.benchmark_folder(bench.configure(["preset=smoke", f"out_dir={tmp_path}", "runner.workers=1"]))  # ok
    with pytest.raises(ValueError, match=r"budgets\.2v1"):  # total_frames is 2v1's budget here
        bench.benchmark_folder(bench.configure(["preset=smoke", f"out_dir={tmp_path}", "total_frames=800"]))
    with pytest.raises(ValueError, match=r"budgets\.2v1"):
        bench.benchmark_folder(bench.configure(["preset=smoke", f"out_dir={tmp_path}", "budgets.2v1=800"]))
    # a budget for a scenario no cell of the folder has is no change to its cells
    bench.benchmark_folder(bench.configure(["preset=smoke", f"out_dir={tmp_path}", "budgets.8v3=800"]))
    with pytest.raises(ValueError, match="'evaluations'"):
        bench.benchmark_folder(bench.configure(["preset=smoke", f"out_dir={tmp_path}", "evaluations=4"]))


def test_robustness_conditions_scale_the_runs_own_world():
    conds = conditions({"scenario": "2v1", "current_strength": 0.5}, current=[0, 2], sonar_noise=[2])
    assert conds["current_x0.0"] == {"current_strength": 0.0}
    assert conds["current_x2.0"] == {"current_strength": 1.0}  # x the trained 0.5, not x the default
    sonar = conds["sonar_noise_x2.0"]["sonar"]
    # defaults (envs.config.SonarParams): 1 m, 1e-3 per m, 1 deg, 1 deg
    assert sonar == pytest.approx(
        {
            "range_noise": 2.0,
            "range_noise_fraction": 2e-3,
            "azimuth_noise_deg": 2.0,
            "elevation_noise_deg": 2.0,
        }
    )
    with pytest.raises(ValueError, match="current factors"):
        conditions({"scenario": "2v1"}, current=[-1])


def _smoke(tmp_path, *extra):
    return ["preset=smoke", f"out_dir={tmp_path}", *extra]


@pytest.mark.slow  # ~1 min: two benchmark runs of two cells
def test_failed_cell_is_reported_others_finish_and_rerun_retries(tmp_path, capsys):
    argv = _smoke(
        tmp_path,
        "action=run",
        "studies.main=[maddpg,broken]",
        "studies.diffusion_steps=[]",
        "studies.ablation=[]",
        "groups.broken={label: broken, algorithm: maddpg, overrides: [algo.no_such_key=1]}",
        "robustness=null",
    )
    bench.main(argv)
    out = capsys.readouterr().out
    assert "broken/2v1/seed0: failed" in out and "no_such_key" in out  # the log tail names the cause
    assert "maddpg/2v1/seed0: done" in out
    data = load_benchmark(tmp_path)
    status = {r.group: r.status for r in data.records}
    assert status == {"maddpg": "done", "broken": "failed"}
    bench.main(argv)  # rerun: the done cell is skipped, the failed one retried (and kept aside)
    out = capsys.readouterr().out
    assert "maddpg/2v1/seed0: done (already done)" in out
    assert "broken/2v1/seed0: failed" in out
    assert list((tmp_path / "cells" / "broken" / "2v1").glob("seed0.failed-*"))


@pytest.mark.slow  # ~30 s: a cell stopped at half its frames, then resumed
def test_a_checkpointed_cell_resumes(tmp_path):
    cfg = bench.configure(_smoke(tmp_path, "robustness=null"))
    cell = next(c for c in plan_cells(cfg) if c.group == "maddpg")
    folder = cell_folder(tmp_path, cell.group, cell.scenario, cell.seed)
    folder.parent.mkdir(parents=True)
    interrupted = [*cell_command(cell, folder, cfg, resume=False), "stop_at=200"]
    subprocess.run(interrupted, check=True, cwd=ROOT, capture_output=True)
    assert cell_state(folder) == "resumable"
    result = run_cell(cell, tmp_path, cfg)
    assert result["status"] == "done"
    assert f"resume={folder}" in folder.with_name("seed0.log").read_text()
    assert json.loads((folder / "curve.json").read_text())[-1]["frames"] == 400


@pytest.mark.slow  # starts a local Ray instance (~1 min); CI runs it with the learning runs
def test_ray_runner_runs_the_smoke_cells(tmp_path):
    pytest.importorskip("ray")
    argv = _smoke(
        tmp_path,
        "action=run",
        "runner.kind=ray",
        "studies.main=[maddpg,mappo]",
        "studies.diffusion_steps=[]",
        "studies.ablation=[]",
    )
    bench.main(argv)
    data = load_benchmark(tmp_path)
    assert sorted(r.group for r in data.records if r.done) == ["maddpg", "mappo"]
    assert all(r.robustness and "sonar_noise_x2.0" in r.robustness for r in data.records)


def test_smoke_preset_end_to_end(tmp_path):
    """The CI test of the pipeline: every group trains, is re-evaluated, and lands in the report."""
    proc = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "benchmark.py"), *_smoke(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "14 done here, 0 resumable, 0 failed, 0 pending" in proc.stdout
    data = load_benchmark(tmp_path)
    assert len(data.records) == 14 and all(r.done for r in data.records)
    for r in data.records:
        info = json.loads((r.folder / "cell.json").read_text())
        assert info["platform"]["torch"] == torch.__version__ and info["platform"]["cpu"]
        assert (r.folder / "config.yaml").exists() and (r.folder / "checkpoint.pt").exists()
        assert len(r.curve) == 2 and all(math.isfinite(e["wall_s"]) for e in r.curve)  # 2 evaluations
        assert set(r.robustness) == {"current_x0.0", "current_x1.0", "current_x3.0", "sonar_noise_x2.0"}
        cfg = OmegaConf.load(r.folder / "config.yaml")
        assert cfg.seed == 0 and cfg.env.scenario == "2v1" and cfg.collector.total_frames == 400
    assert set(data.references["2v1"]) == {"expert", "random"}
    results = tmp_path / "results"
    for name in ("results.md", "tables_main.md", "tables_main.csv", "marl_eval.json"):
        assert (results / name).stat().st_size > 0, name
    for name in ("convergence.png", "diffusion_steps.png", "ablation.png", "phases_2v1.png"):
        assert (results / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    text = (results / "results.md").read_text()
    assert all(f"C{k}" in text for k in range(1, 7))
    again = subprocess.run(  # a rerun trains nothing
        [sys.executable, str(ROOT / "recipes" / "benchmark.py"), *_smoke(tmp_path), "action=run"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert again.stdout.count("(already done)") == 14


def test_reference_rows_are_the_cells_evaluation_of_the_expert_and_random():
    from envs import PursuitExpert
    from sdamarl.benchmark.reference import reference_metrics
    from sdamarl.collect import make_env
    from sdamarl.evaluation import evaluate

    world = ["env.max_steps=30", "env.compile_physics=false", "eval.episodes=3", "algo.lr=0.5"]
    ref = reference_metrics("2v1", world)
    env = make_env({"scenario": "2v1", "max_steps": 30, "compile_physics": False}, 3, 1000003)
    expert = evaluate(PursuitExpert(env), env, 1000003)  # what a cell's evaluation would report
    assert ref["expert"]["mean_distance"] == pytest.approx(expert["mean_distance"])
    assert ref["expert"]["episodes"] == 3
    assert ref["random"]["mean_distance"] > ref["expert"]["mean_distance"]
    assert math.isfinite(ref["expert"]["mean_distance_sd"]) and ref["expert"]["mean_distance_sd"] > 0


@pytest.mark.parametrize(
    "preset",
    ["smoke", "quick", "standard", "paper", "paper_literal", "diagnosis", "confirm", "tuning", "bcweight"],
)
def test_every_cell_of_every_preset_configures_in_its_recipe(preset, tmp_path):
    """A bad override would fail cells hours into a cluster run: each cell's command must resolve."""
    from sdamarl.loop import configure

    cfg = bench.configure([f"preset={preset}"])
    for cell in plan_cells(cfg):
        command = cell_command(cell, tmp_path / cell.name, cfg, resume=False)
        run_cfg = configure(ROOT / "recipes" / f"{cell.algorithm}.yaml", command[2:])
        assert run_cfg.collector.total_frames == budget(cfg, cell.scenario)
        assert run_cfg.env.scenario == cell.scenario and run_cfg.seed == cell.seed
        if preset.startswith("paper"):
            assert run_cfg.device == "cuda" and run_cfg.network.actor_hidden == 256
            assert run_cfg.collector.total_frames == 1_600_000  # Table 1: 4 000 episodes x 400
            if cell.algorithm == "sdamarl":  # its own Table 1 preset: the diffusion model sizes
                assert run_cfg.algo.diffusion_interval == 1 and not run_cfg.network.share_eps
            if cell.algorithm not in ("mappo", "ma_a3c"):  # the update ratio: learning / literal
                ratio = (1024, 32) if preset == "paper" else (400, 1)
                assert (run_cfg.algo.update_interval, run_cfg.algo.updates_per_step) == ratio, cell.name


def test_bcweight_preset_adds_one_switch_to_the_confirm_presets_runs(tmp_path):
    """preset=bcweight: its arms are one switch off the lambda = 0.1 default they were measured
    against (``sdamarl``: the default with algo.bc_ratio=null, whose cells it adopted from
    preset=confirm before the ratio rule became the default); w/o BC term is confirm's run; and its
    ratio-rule arm resolves to the same run config as confirm's (the default's) cells."""

    cfgs = {p: bench.configure([f"preset={p}"]) for p in ("bcweight", "confirm")}
    cells = {p: {c.name: c for c in plan_cells(cfg)} for p, cfg in cfgs.items()}

    def command(preset: str, name: str) -> list[str]:
        c = cells[preset][name]
        return [
            a
            for a in cell_command(c, tmp_path / c.name, cfgs[preset], resume=False)[2:]
            if "out_dir=" not in a
        ]

    def resolved(preset: str, name: str) -> dict:
        return ledger_run_config(bench.run_config(cells[preset][name], cfgs[preset]))

    bcw = cells["bcweight"]
    assert {n.split("/")[0] for n in bcw} == {
        "sdamarl", "sdamarl_no_bc", "sdamarl_bc_half", "sdamarl_bc_ratio", "sdamarl_rerun"
    }  # fmt: skip
    assert {n.split("/")[1] for n in bcw} == {"2v1", "4v2"}
    for scenario in ("2v1", "4v2"):
        for seed in range(5):
            cell = f"{scenario}/seed{seed}"
            assert command("bcweight", f"sdamarl_no_bc/{cell}") == command("confirm", f"sdamarl_no_bc/{cell}")
            fixed, default = command("bcweight", f"sdamarl/{cell}"), command("confirm", f"sdamarl/{cell}")
            assert [a for a in fixed if a not in default] == ["algo.bc_ratio=null"]
            assert [a for a in default if a not in fixed] == []
            assert resolved("bcweight", f"sdamarl_bc_ratio/{cell}") == resolved("confirm", f"sdamarl/{cell}")
        fixed = command("bcweight", f"sdamarl/{scenario}/seed0")
        for arm, switch in (
            ("sdamarl_bc_half", "algo.bc_weight=0.05"),
            ("sdamarl_bc_ratio", "algo.bc_ratio=0.33"),
        ):
            extra = [a for a in command("bcweight", f"{arm}/{scenario}/seed0") if a not in fixed]
            assert extra == [switch], arm
        assert command("bcweight", f"sdamarl_rerun/{scenario}/seed0") == fixed  # lambda = 0.1, run again


@pytest.mark.slow  # ~1 min: a real interruption and the rerun that resumes it
def test_sigterm_checkpoints_the_running_cell_and_the_rerun_resumes_it(tmp_path):
    import signal
    import time

    argv = _smoke(
        tmp_path,
        "action=run",
        "studies.main=[maddpg]",
        "studies.diffusion_steps=[]",
        "studies.ablation=[]",
        "total_frames=8000",
        "checkpoints=8",  # every 1000 frames
        "robustness=null",
    )
    command = [sys.executable, str(ROOT / "recipes" / "benchmark.py"), *argv]
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    folder = cell_folder(tmp_path, "maddpg", "2v1", 0)
    deadline = time.time() + 120
    while not (folder / "checkpoint.pt").exists() and time.time() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)  # the benchmark passes it on: the cell checkpoints and stops
    proc.communicate(timeout=120)
    log = folder.with_name("seed0.log").read_text()
    assert "SIGTERM received: checkpointed at" in log
    assert cell_state(folder) == "resumable" and not (folder / "metrics.json").exists()
    rerun = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    assert "maddpg/2v1/seed0: done" in rerun.stdout, rerun.stdout[-2000:]
    assert f"resume={folder}" in folder.with_name("seed0.log").read_text()
    assert json.loads((folder / "curve.json").read_text())[-1]["frames"] == 8000


def test_remaining_time_from_the_finished_cells(tmp_path):
    from sdamarl.benchmark.records import BenchmarkData, CellRecord

    def cell(group, scenario, seed, wall=None):
        status = "done" if wall else "pending"
        return CellRecord(
            group, scenario, seed, tmp_path, status, {"mean_last_3": {}} if wall else None, wall_s=wall
        )

    records = [
        cell("a", "2v1", 0, 100.0),
        cell("a", "2v1", 1, 300.0),
        cell("b", "2v1", 0, 50.0),
        cell("a", "2v1", 2),  # median of a/2v1: 200
        cell("b", "2v1", 1),  # 50
        cell("c", "2v1", 0),  # no c yet: median of 2v1 = 100
        cell("a", "4v2", 0),  # no 4v2 yet: median of all = 100
    ]
    data = BenchmarkData(tmp_path, {}, {}, ["2v1"], [0], 10, records, {})
    assert data.remaining_seconds(workers=1) == (450.0, 4)
    assert data.remaining_seconds(workers=2) == (225.0, 4)
    empty = BenchmarkData(tmp_path, {}, {}, ["2v1"], [0], 10, [cell("a", "2v1", 0)], {})
    assert math.isnan(empty.remaining_seconds()[0])


def test_publish_writes_results_and_replaces_the_previous_figures(tmp_path):
    from sdamarl.benchmark.records import BenchmarkData, GroupSpec

    data = BenchmarkData(
        tmp_path / "bench", {"sdamarl": GroupSpec("sdamarl", "SDA-MARL", "sdamarl")},
        {"main": ["sdamarl"]}, ["2v1"], [0], 1000, [], {},
    )  # fmt: skip
    docs = tmp_path / "docs"
    (docs / "figures" / "benchmark").mkdir(parents=True)
    (docs / "figures" / "benchmark" / "phases_2v1.png").write_bytes(b"old")  # an earlier report's
    (docs / "figures" / "benchmark" / "convergence.png").write_bytes(b"old")
    made = {}
    for name in ("convergence", "phases_4v2"):
        (tmp_path / f"{name}.png").write_bytes(name.encode())
        made[name] = str(tmp_path / f"{name}.png")
    bench.publish_docs(data, made, docs, "the command")
    figs = docs / "figures" / "benchmark"
    assert sorted(p.name for p in figs.iterdir()) == ["convergence.png", "phases_4v2.png"]
    assert (figs / "convergence.png").read_bytes() == b"convergence"  # the new one
    text = (docs / "results.md").read_text()
    assert "Generated by `the command`" in text and "![phases_4v2](figures/benchmark/phases_4v2.png)" in text
