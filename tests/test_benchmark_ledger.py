"""The benchmark's results ledger and per-scenario config: publishing cells (and nothing of the
machine they ran on), a ledger cell skipped by the runner, status from a fresh ledger, the code a
cell ran on and the older-code mark, per-scenario budgets and seeds in the cells' commands, the
default groups of registered algorithms, and the report rebuilt byte for byte from the committed
ledger fixture with no local runs.

The fixture ``tests/fixtures/ledger/smoke/`` is one run of the smoke preset (14 tiny cells) and
``tests/fixtures/ledger_report/`` the report made from it. After a change to the smoke preset, the
report's layout or the cells' files, rebuild both (a few minutes):

    rm -rf tests/fixtures/ledger && python recipes/benchmark.py preset=smoke ledger=tests/fixtures/ledger \\
        out_dir=runs/fixture-smoke action=run
    python recipes/benchmark.py preset=smoke ledger=tests/fixtures/ledger action=report \\
        out_dir=runs/fixture-report && cp runs/fixture-report/results/{results.md,tables_main.md} \\
        tests/fixtures/ledger_report/
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from omegaconf import DictConfig, OmegaConf

from sdamarl.benchmark import ledger as ledger_module
from sdamarl.benchmark.cells import REPO, Cell, cell_command, plan_cells
from sdamarl.benchmark.ledger import (
    config_changes,
    drift,
    in_ledger,
    ledger_cell,
    ledger_config,
    ledger_run_config,
    load_ledger,
    neutral,
    publish,
)
from sdamarl.benchmark.provenance import (
    FROZEN_FILE,
    code_version,
    freeze_record,
    is_older,
    lock_hash,
    lock_pins,
    newest,
    platform_info,
    read_frozen,
    resumed_on,
)
from sdamarl.benchmark.records import BenchmarkData, CellRecord, cell_folder
from tests.recipe_runs import ROOT, load_recipe

bench = load_recipe("benchmark")
FIXTURE = ROOT / "tests" / "fixtures" / "ledger"
EXPECTED = ROOT / "tests" / "fixtures" / "ledger_report"
#: the report command of the committed fixture report (the ledger path relative to the repository)
REPORT_ARGV = ["preset=smoke", "ledger=tests/fixtures/ledger", "action=report"]
ONE_CELL = ["studies.main=[maddpg]", "studies.diffusion_steps=[]", "studies.ablation=[]"]


# ------------------------------------------------------------------------------------- budgets


def test_standard_is_the_default_preset_with_per_scenario_budgets():
    cfg = bench.configure([])
    assert cfg.preset == "standard" and list(cfg.scenarios) == ["2v1", "4v2", "6v2", "8v3"]
    cells = plan_cells(cfg)
    # main: 8 x 4 scenarios x 5 seeds; T sweep (3 more groups) and ablation (3 more) on 2v1 and 4v2
    assert len(cells) == 8 * 4 * 5 + 3 * 2 * 5 + 3 * 2 * 5
    assert {c.scenario for c in cells if c.group == "sdamarl_T50"} == {"2v1", "4v2"}
    assert {c.scenario for c in cells if c.group == "sdamarl_no_bc"} == {"2v1", "4v2"}
    expected = {  # frames, eval.interval (20 evaluations), checkpoint.interval (8 checkpoints)
        "2v1": (1_024_000, 51_200, 128_000),
        "4v2": (1_536_000, 76_800, 192_000),
        "6v2": (2_048_000, 102_400, 256_000),
        "8v3": (2_048_000, 102_400, 256_000),
    }
    for sc, (frames, ev, ck) in expected.items():
        cell = next(c for c in cells if c.scenario == sc and c.group == "matd3")
        command = cell_command(cell, Path("x"), cfg, resume=False)
        for arg in (f"collector.total_frames={frames}", f"eval.interval={ev}", f"checkpoint.interval={ck}"):
            assert arg in command, (sc, arg)


def test_budgets_and_seeds_per_scenario_reach_the_cells():
    argv = ["preset=quick", "budgets.4v2=3000", "seeds_per_scenario.4v2=[0,1]", "evaluations=3"]
    cfg = bench.configure(argv)
    cells = plan_cells(cfg)
    assert sorted({c.seed for c in cells if c.scenario == "4v2"}) == [0, 1]
    assert sorted({c.seed for c in cells if c.scenario == "2v1"}) == [0, 1, 2, 3, 4]
    c4 = next(c for c in cells if c.scenario == "4v2")
    c2 = next(c for c in cells if c.scenario == "2v1")
    assert "collector.total_frames=3000" in cell_command(c4, Path("x"), cfg, False)
    assert "eval.interval=1000" in cell_command(c4, Path("x"), cfg, False)
    assert "collector.total_frames=160000" in cell_command(c2, Path("x"), cfg, False)  # total_frames


@pytest.mark.parametrize(
    "argv, match",
    [
        (["budgets.9v9=1000"], r"'budgets\.9v9': not a scenario"),
        (["budgets.2v1=0"], r"'budgets\.2v1': 0"),
        (["budgets.2v1=many"], r"'budgets\.2v1': 'many'"),
        (["seeds_per_scenario.2v1=[]"], r"'seeds_per_scenario\.2v1'"),
        (["seeds_per_scenario.2v1=[0,x]"], r"'seeds_per_scenario\.2v1'"),
        (["groups.reference={label: r, algorithm: maddpg}", "studies.main=[reference]"], "'reference'"),
    ],
)
def test_bad_per_scenario_config_names_the_key(argv, match):
    with pytest.raises(ValueError, match=match):
        bench.configure(["preset=quick", *argv])


def test_time_left_is_each_cells_budget_at_the_measured_rate(tmp_path):
    def cell(group, scenario, wall=None):
        done = wall is not None
        return CellRecord(
            group, scenario, 0, tmp_path, "done" if done else "pending", {} if done else None, wall_s=wall
        )

    records = [cell("a", "2v1", 100.0), cell("a", "4v2"), cell("b", "4v2")]
    data = BenchmarkData(tmp_path, {}, {}, ["2v1", "4v2"], [0], 1000, records, {}, budgets={"4v2": 3000})
    # 0.1 s per frame measured on 2v1 (1 000 frames); a 4v2 cell has 3 000: 300 s each
    assert data.remaining_seconds(workers=1) == (pytest.approx(600.0), 2)


def test_out_is_the_deprecated_name_of_out_dir(capsys):
    cfg = bench.configure(["preset=smoke", "out=runs/elsewhere"])
    assert cfg.out_dir == "runs/elsewhere"
    assert "out= is deprecated: use out_dir=runs/elsewhere" in capsys.readouterr().err


def test_paper_literal_extends_paper():
    paper, literal = bench.configure(["preset=paper"]), bench.configure(["preset=paper_literal"])
    assert literal.preset == "paper_literal" and list(literal.overrides) == list(paper.overrides)
    assert literal.total_frames == paper.total_frames == 1_600_000
    assert list(literal.algorithm_overrides.matd3)[-2:] == [
        "algo.update_interval=400",
        "algo.updates_per_step=1",
    ]


# --------------------------------------------------------------------------- groups from registry


def test_a_registered_algorithm_without_a_group_gets_the_default_one(monkeypatch):
    from sdamarl.algorithms import ALGORITHMS, MADDPG

    class Labelled(MADDPG):
        name, label = "iddpg_test", "IDDPG"

    class Plain(MADDPG):
        name, label = "plain_test", ""  # no label of its own (the base class's default)

    monkeypatch.setitem(ALGORITHMS, Labelled.name, Labelled)
    monkeypatch.setitem(ALGORITHMS, Plain.name, Plain)
    cfg = bench.configure(["preset=quick", "studies.main=[matd3,iddpg_test,plain_test]"])
    assert OmegaConf.to_container(cfg.groups.iddpg_test) == {"label": "IDDPG", "algorithm": "iddpg_test"}
    assert cfg.groups.plain_test.label == "plain_test"
    cells = [c for c in plan_cells(cfg) if c.group == "iddpg_test"]
    assert len(cells) == 2 * 5 and all(c.algorithm == "iddpg_test" and c.overrides == () for c in cells)
    assert cfg.groups.matd3.label == "MATD3"  # a configured group keeps its own entry
    # a real one: IDDPG has a module, a yaml and a recipe but no benchmark group
    real = bench.configure(["preset=quick", "studies.main=[matd3,iddpg]"])
    assert OmegaConf.to_container(real.groups.iddpg) == {"label": "IDDPG", "algorithm": "iddpg"}
    iddpg = next(c for c in plan_cells(real) if c.group == "iddpg")
    assert cell_command(iddpg, Path("x"), real, False)[1].endswith("recipes/iddpg.py")
    with pytest.raises(ValueError, match="unknown group 'nothing_registered'"):
        bench.configure(["preset=quick", "studies.main=[matd3,nothing_registered]"])


# ----------------------------------------------------------------------------------- provenance


def test_code_version_is_the_commit_and_the_trees_of_the_code():
    head = code_version(REPO)
    if head is None:
        pytest.skip("not a git checkout")
    again = code_version(REPO, head["commit"])
    assert again["commit"] == head["commit"] and again["code"] == head["code"]
    assert again["dirty"] is None and isinstance(head["dirty"], bool)  # measured for HEAD only
    assert head["commit_time"].endswith("+00:00")
    assert code_version(REPO, "not-a-commit") is None


def test_newest_and_older_code():
    a = {"commit": "a" * 40, "commit_time": "2026-01-01T00:00:00+00:00", "code": "c1"}
    b = {"commit": "b" * 40, "commit_time": "2026-02-01T00:00:00+00:00", "code": "c2"}
    b_docs = {**b, "commit": "c" * 40, "commit_time": "2026-03-01T00:00:00+00:00"}  # same code, later
    assert newest([a, b, None]) == b and newest([b, a]) == b  # by commit time, not order
    assert newest([{**a, "commit_time": b["commit_time"]}, b])["commit"] == "b" * 40  # ties: larger sha
    assert is_older(a, newest([a, b])) and not is_older(b, newest([a, b]))
    assert not is_older(b, newest([a, b, b_docs]))  # a commit that changed no code marks nothing
    assert not is_older(None, b) and not is_older(a, None)  # unknown: not marked
    resumed = resumed_on(a, b)  # first piece on a's code, the rest on b's
    assert resumed["earlier"] == ["a" * 40] and is_older(resumed, b)
    assert "earlier" not in resumed_on(b, dict(b))  # resumed on the same code


def test_neutral_removes_machine_paths(tmp_path):
    folder = tmp_path / "cells" / "maddpg" / "2v1" / "seed0"
    args = [f"out_dir={folder}", f"{REPO}/recipes/maddpg.py", "/elsewhere/data.pt", "algo.lr=0.001", "a/b"]
    assert neutral(args, folder) == ["out_dir=<cell>", "recipes/maddpg.py", "<path>", "algo.lr=0.001", "a/b"]
    assert neutral({"k": [f"resume={folder}/x"]}, folder) == {"k": ["resume=<cell>/x"]}


# ---------------------------------------------------------------------------------- the ledger


def _fake_cell(root: Path, group: str = "maddpg", seed: int = 0, code: dict | None = None) -> Path:
    """A finished cell's run folder as the runner leaves it (checkpoint, logs and machine paths)."""
    folder = cell_folder(root, group, "2v1", seed)
    (folder / "logs" / f"seed{seed}" / "scalars").mkdir(parents=True)
    (folder / "logs" / f"seed{seed}" / "scalars" / "updates.csv").write_text("200,4\n400,10\n")
    (folder / "checkpoint.pt").write_bytes(b"weights")
    curve = [
        {"frames": 200, "wall_s": 1.0, "tracking_accuracy": 0.1},
        {"frames": 400, "wall_s": 2.0, "tracking_accuracy": 0.2},
    ]
    (folder / "curve.json").write_text(json.dumps(curve))
    (folder / "metrics.json").write_text(
        json.dumps({**curve[-1], "mean_last_3": {"tracking_accuracy": 0.15}})
    )
    (folder / "robustness.json").write_text(json.dumps({"current_x0.0": {"tracking_accuracy": 0.3}}))
    run_cfg = {
        "seed": seed,
        "out_dir": str(folder),
        "resume": str(folder),
        "algo": {"loss": f"{REPO}/x.py:f"},
    }
    OmegaConf.save(OmegaConf.create(run_cfg), folder / "config.yaml")
    info = {
        "status": "done", "returncode": 0, "wall_s": 12.5, "resumed": False, "host": "machine-7",
        "platform": {"cpu": "Some CPU", "torch": "2.15.0"},
        "command": ["/opt/py/bin/python3", f"{REPO}/recipes/{group}.py", f"out_dir={folder}", "seed=0"],
        "finished": "2026-12-01T10:00:00", **({"code": code} if code else {}),
    }  # fmt: skip
    (folder / "cell.json").write_text(json.dumps(info))
    (root / "reference" / "2v1").mkdir(parents=True, exist_ok=True)
    (root / "reference" / "2v1" / "metrics.json").write_text(
        json.dumps({"expert": {"tracking_accuracy": 0.7}})
    )
    return folder


def _one_cell_cfg(tmp_path: Path, *extra: str):
    argv = [
        "preset=smoke",
        f"out_dir={tmp_path / 'bench'}",
        f"ledger={tmp_path / 'ledger'}",
        *ONE_CELL,
        *extra,
    ]
    return bench.configure(argv)


def test_publish_round_trip_keeps_the_small_files_and_no_machine_paths(tmp_path):
    cfg = _one_cell_cfg(tmp_path)
    root, ledger = tmp_path / "bench", tmp_path / "ledger" / "smoke"
    code = code_version(REPO) or {"commit": "f" * 40, "commit_time": "2026-12-01T00:00:00+00:00", "code": "x"}
    _fake_cell(root, code=code)
    cells = plan_cells(cfg)
    assert publish(root, ledger, cfg, cells) == {
        "published": ["maddpg/2v1/seed0"],
        "in ledger": [],
        "not done": [],
    }
    target = ledger_cell(ledger, "maddpg", "2v1", 0)
    kept = sorted(p.name for p in target.iterdir())
    assert kept == [
        "cell.json",
        "config.yaml",
        "curve.json",
        "metrics.json",
        "robustness.json",
        "train.json",
    ]  # no checkpoint, no logs: their end is train.json
    assert json.loads((target / "train.json").read_text())["updates"] == 10
    assert (ledger / "reference" / "2v1" / "metrics.json").exists() and (ledger / "benchmark.yaml").exists()
    for path in ledger.rglob("*"):
        if path.is_file():
            text = path.read_text()
            assert str(tmp_path) not in text and str(REPO) not in text and "machine-7" not in text, path
    info = json.loads((target / "cell.json").read_text())
    assert info["command"] == ["python", "recipes/maddpg.py", "out_dir=<cell>", "seed=0"]
    assert info["code"] == code and info["frames"] == 400 and info["wall_s"] == 12.5
    assert info["platform"] == {"cpu": "Some CPU", "torch": "2.15.0"} and "host" not in info
    run_cfg = OmegaConf.load(target / "config.yaml")
    assert run_cfg.out_dir is None and run_cfg.resume is None and run_cfg.algo.loss == "x.py:f"
    saved = OmegaConf.load(ledger / "benchmark.yaml")
    assert "out_dir" not in saved and "runner" not in saved and saved.total_frames == 400
    # read back: the record is the run folder's
    (rec,) = load_ledger(ledger, cfg).records
    assert (
        rec.done
        and rec.curve[-1]["frames"] == 400
        and rec.robustness["current_x0.0"]["tracking_accuracy"] == 0.3
    )
    assert rec.score("tracking_accuracy") == 0.15 and rec.wall_s == 12.5 and rec.code == code
    assert publish(root, ledger, cfg, cells)["in ledger"] == ["maddpg/2v1/seed0"]  # published once


def test_a_run_of_a_few_cells_never_shrinks_the_ledgers_selection(tmp_path):
    """Publishing from a run that selects one study, one group or one seed keeps what the ledger's
    benchmark.yaml already names (the union, saved items first), so the ledger still says it holds
    the whole preset; a new group or seed is added."""
    full = bench.configure(["preset=smoke", f"ledger={tmp_path / 'ledger'}"])
    root, ledger = tmp_path / "bench", tmp_path / "ledger" / "smoke"
    code = code_version(REPO) or {"commit": "f" * 40, "commit_time": "2026-12-01T00:00:00+00:00", "code": "x"}
    publish(root, ledger, full, [])
    as_full = OmegaConf.load(ledger / "benchmark.yaml")
    assert as_full == ledger_config(full)
    one = _one_cell_cfg(tmp_path, "seeds=[7]")
    _fake_cell(root, seed=7, code=code)
    assert publish(root, ledger, one, plan_cells(one))["published"] == ["maddpg/2v1/seed7"]
    saved = OmegaConf.load(ledger / "benchmark.yaml")
    assert list(saved.studies.main) == list(full.studies.main)  # not [maddpg]
    assert list(saved.studies.ablation) == list(full.studies.ablation)  # not []
    assert list(saved.seeds) == [*full.seeds, 7]
    assert set(saved.groups) == set(full.groups)
    # the union of two partial selections, in the order they came
    other = tmp_path / "other" / "smoke"
    publish(root, other, one, [])
    publish(root, other, _one_cell_cfg(tmp_path, "studies.main=[matd3]", "seeds=[1]"), [])
    both = OmegaConf.load(other / "benchmark.yaml")
    assert list(both.studies.main) == ["maddpg", "matd3"] and list(both.seeds) == [7, 1]
    assert list(both.studies.ablation) == []
    # a group both name keeps cfg's definition whole: its override list is not a union of the two
    pinned = OmegaConf.merge(full, {"groups": {"maddpg": {"overrides": ["algo.lr=0.001"]}}})
    assert list(ledger_config(full, pinned).groups.maddpg.get("overrides", [])) == []
    assert list(ledger_config(pinned, full).groups.maddpg.overrides) == ["algo.lr=0.001"]
    assert list(ledger_config(pinned, full).groups) == list(full.groups)  # the saved order, then new ones
    # per-scenario budgets: a run that names fewer scenarios (or an older preset file) keeps the rest
    saved = OmegaConf.merge(full, {"budgets": {"2v1": 1000, "4v2": 2000}})
    kept = ledger_config(OmegaConf.merge(full, {"budgets": {"4v2": 2000}}), saved)
    assert dict(kept.budgets) == {"2v1": 1000, "4v2": 2000}


def test_platform_info_names_the_builds_and_the_cpu_without_the_host():
    import platform
    import socket

    import tensordict
    import torch
    import torchrl

    info = platform_info()
    assert set(info) == {"cpu", "machine", "python", "torch", "torchrl", "tensordict"}
    assert info["torch"] == torch.__version__ and info["torchrl"] == torchrl.__version__
    assert info["tensordict"] == tensordict.__version__ and info["python"] == platform.python_version()
    assert info["cpu"] and socket.gethostname() not in info.values()


def test_platform_info_records_the_lock_and_whether_its_builds_are_installed(tmp_path):
    import hashlib

    import torch
    import torchrl

    assert "lock" not in platform_info() and platform_info(tmp_path)["lock"] is None  # no lock file
    assert platform_info(tmp_path)["lock_installed"] is None
    tensordict_version = platform_info()["tensordict"]
    text = (
        f"torch=={torch.__version__.split('+')[0]} \\\n    --hash=sha256:00\n"
        f"torchrl=={torchrl.__version__}\n    # via sdamarl\ntensordict=={tensordict_version}\n"
        'numpy==2.0.0 ; python_version >= "3.10"\n'
    )
    (tmp_path / "requirements.lock").write_text(text)
    assert lock_pins(tmp_path)["numpy"] == "2.0.0" and lock_pins(tmp_path)["torchrl"] == torchrl.__version__
    info = platform_info(tmp_path)
    assert info["lock"] == hashlib.sha256(text.encode()).hexdigest()[:12] == lock_hash(tmp_path)
    assert info["lock_installed"] is True
    (tmp_path / "requirements.lock").write_text(
        text.replace(f"torchrl=={torchrl.__version__}", "torchrl==0.0.1")
    )
    assert platform_info(tmp_path)["lock_installed"] is False  # another torchrl than the lock pins
    assert platform_info(tmp_path)["lock"] != info["lock"]


def test_publish_of_cells_without_a_commit_needs_one(tmp_path):
    cfg = _one_cell_cfg(tmp_path)
    root, ledger = tmp_path / "bench", tmp_path / "ledger" / "smoke"
    _fake_cell(root)  # a cell.json of before cells recorded their code
    cells = plan_cells(cfg)
    with pytest.raises(ValueError, match=r"record no commit.*commit=<sha>"):
        publish(root, ledger, cfg, cells)
    assert not in_ledger(ledger, cells[0])
    with pytest.raises(ValueError, match="'commit': 'no-such-commit' is not a commit"):
        publish(root, ledger, cfg, cells, commit="no-such-commit")
    head = code_version(REPO)
    if head is None:
        pytest.skip("not a git checkout")
    publish(root, ledger, cfg, cells, commit=head["commit"])
    info = json.loads((ledger_cell(ledger, "maddpg", "2v1", 0) / "cell.json").read_text())
    assert info["code"] == code_version(REPO, head["commit"])  # dirty: None (not measured)


def test_a_ledger_with_other_budgets_refuses_the_run(tmp_path):
    cfg = _one_cell_cfg(tmp_path)
    bench.benchmark_folder(cfg)
    (tmp_path / "ledger" / "smoke").mkdir(parents=True)
    OmegaConf.save(
        OmegaConf.create({**OmegaConf.to_container(cfg), "total_frames": 800}),
        tmp_path / "ledger" / "smoke" / "benchmark.yaml",
    )
    with pytest.raises(ValueError, match=r"the ledger .* changes \['budgets\.2v1'\].*ledger=null"):
        bench.benchmark_folder(_one_cell_cfg(tmp_path, f"out_dir={tmp_path / 'other'}"))


def test_a_group_defined_anew_as_the_same_runs_keeps_its_ledger(tmp_path):
    """A group's new label, or an override that pins what its recipe already does (before that
    default changes), leaves its cells the same runs: the ledger accepts it and records the new
    definition; an override that changes a run refuses, naming the group."""
    cfg = _one_cell_cfg(tmp_path)
    ledger = tmp_path / "ledger" / "smoke"
    publish(tmp_path / "bench", ledger, cfg, [])  # the ledger's benchmark.yaml
    relabelled = "groups.maddpg={label: MADDPG (relabelled), algorithm: maddpg}"
    pinned = "groups.maddpg={label: MADDPG, algorithm: maddpg, overrides: [algo.lr=0.001, algo.tau=0.01]}"
    changed = "groups.maddpg={label: MADDPG, algorithm: maddpg, overrides: [algo.lr=0.5]}"
    saved = OmegaConf.load(ledger / "benchmark.yaml")
    assert bench.frozen_changes(saved, _one_cell_cfg(tmp_path, relabelled)) == []
    assert bench.frozen_changes(saved, _one_cell_cfg(tmp_path, pinned)) == []
    assert bench.frozen_changes(saved, _one_cell_cfg(tmp_path, changed)) == ["groups.maddpg"]
    assert bench.same_runs(saved, _one_cell_cfg(tmp_path, pinned), "maddpg")
    assert not bench.same_runs(saved, _one_cell_cfg(tmp_path, changed), "maddpg")
    bench.benchmark_folder(_one_cell_cfg(tmp_path, relabelled, "seeds=[9]"))
    renewed = OmegaConf.load(ledger / "benchmark.yaml")
    assert renewed.groups.maddpg.label == "MADDPG (relabelled)"
    assert list(renewed.seeds) == list(saved.seeds)  # a status or report run selects nothing into it
    (ledger / "maddpg" / "2v1" / "seed0").mkdir(parents=True)  # a cell of it (its files do not matter)
    with pytest.raises(ValueError, match=r"the ledger .* changes \['groups\.maddpg'\].*would mix configs"):
        bench.benchmark_folder(_one_cell_cfg(tmp_path, changed, f"out_dir={tmp_path / 'other'}"))
    assert OmegaConf.load(ledger / "benchmark.yaml").groups.maddpg.label == "MADDPG (relabelled)"  # kept


def test_a_group_with_no_cells_may_be_defined_anew(tmp_path):
    """The ledger's benchmark.yaml records every group of the preset, run or not. A group with no
    cell in the ledger (or in the benchmark folder) ran with no definition yet, so a changed run is
    accepted and recorded; once a cell of it is there, the same change refuses."""
    cfg = _one_cell_cfg(tmp_path)
    ledger = tmp_path / "ledger" / "smoke"
    publish(tmp_path / "bench", ledger, cfg, [])
    saved = OmegaConf.load(ledger / "benchmark.yaml")
    other = next(g for g in saved.groups if g != "maddpg")  # recorded, though only maddpg is selected
    changed = f"groups.{other}={{label: changed, algorithm: maddpg, overrides: [algo.lr=0.5]}}"
    assert bench.frozen_changes(saved, _one_cell_cfg(tmp_path, changed)) == [f"groups.{other}"]
    assert bench.frozen_changes(saved, _one_cell_cfg(tmp_path, changed), bench.cells_under(ledger)) == []
    bench.benchmark_folder(_one_cell_cfg(tmp_path, changed))
    assert OmegaConf.load(ledger / "benchmark.yaml").groups[other].label == "changed"  # recorded
    (tmp_path / "bench" / "cells" / other / "2v1" / "seed0").mkdir(parents=True)  # started here
    again = f"groups.{other}={{label: again, algorithm: maddpg, overrides: [algo.lr=0.25]}}"
    with pytest.raises(ValueError, match=rf"bench holds cells; this run changes \['groups\.{other}'\]"):
        bench.benchmark_folder(_one_cell_cfg(tmp_path, again))
    (ledger / other / "2v1" / "seed0").mkdir(parents=True)  # and in the ledger
    with pytest.raises(ValueError, match=rf"the ledger .* changes \['groups\.{other}'\]"):
        bench.benchmark_folder(_one_cell_cfg(tmp_path, again, f"out_dir={tmp_path / 'other'}"))


def test_the_committed_ledger_holds_the_preset_as_committed(tmp_path):
    """An exploration at other budgets may not fill results/<preset>/, even before its first cell."""
    bench.benchmark_folder(bench.configure(["preset=quick", f"out_dir={tmp_path / 'a'}", "seeds=[0]"]))  # ok
    argv = ["preset=quick", f"out_dir={tmp_path / 'b'}", "total_frames=480000"]
    with pytest.raises(ValueError, match=r"results/quick .*changes \['budgets\.2v1', 'budgets\.4v2'\].*null"):
        bench.benchmark_folder(bench.configure(argv))
    bench.benchmark_folder(bench.configure([*argv, "ledger=null"]))  # no ledger: fine
    own = [*argv, f"out_dir={tmp_path / 'c'}", f"ledger={tmp_path / 'own'}"]  # a ledger of its own: fine
    bench.benchmark_folder(bench.configure(own))


def test_a_cell_published_on_one_machine_is_skipped_on_another(tmp_path, capsys):
    """One tiny cell: trained and published as it finishes; a fresh benchmark folder (another
    machine, the ledger committed) trains nothing and its status counts the cell done."""
    argv = ["preset=smoke", f"ledger={tmp_path / 'ledger'}", *ONE_CELL, "robustness=null"]
    bench.main([*argv, f"out_dir={tmp_path / 'first'}", "action=run"])
    assert in_ledger(tmp_path / "ledger" / "smoke", Cell("maddpg", "maddpg", "2v1", 0, ()))
    assert "published 1 cells" in capsys.readouterr().out
    bench.main([*argv, f"out_dir={tmp_path / 'second'}", "action=run", "seeds=[0,1]"])
    out = capsys.readouterr().out
    assert "1 cells are done in the ledger" in out and "maddpg/2v1/seed0" not in out
    assert not cell_folder(tmp_path / "second", "maddpg", "2v1", 0).exists()  # not retrained
    assert (
        ledger_cell(tmp_path / "ledger" / "smoke", "maddpg", "2v1", 1) / "cell.json"
    ).exists()  # seed 1 was
    bench.main([*argv, f"out_dir={tmp_path / 'third'}", "action=status", "seeds=[0,1,2]"])
    assert "2 in the ledger, 0 done here, 0 resumable, 0 failed, 1 pending" in capsys.readouterr().out


# ------------------------------------------------------------------------- the committed fixture


def test_status_on_a_fresh_clone_plans_only_what_the_ledger_lacks(tmp_path, capsys):
    argv = ["preset=smoke", f"ledger={FIXTURE}", f"out_dir={tmp_path}", "seeds=[0,1]", "action=status"]
    bench.main(argv)
    out = capsys.readouterr().out
    assert "14 in the ledger, 0 done here, 0 resumable, 0 failed, 14 pending" in out
    assert "h left for 14 cells" in out  # from the ledger cells' wall times
    states = bench.status(tmp_path, bench.configure(argv))
    assert all(name.endswith("seed1") for name in states["new"])


def test_the_fixture_ledger_holds_kilobytes_and_no_machine_paths():
    cells = [p for p in (FIXTURE / "smoke").glob("*/2v1/seed0") if p.is_dir()]
    assert len(cells) == 14
    for path in FIXTURE.rglob("*"):
        if path.is_file():
            assert path.suffix in (".json", ".yaml") and path.stat().st_size < 64_000, path
            assert neutral(path.read_text()) == path.read_text(), path  # no absolute path of any machine
    info = json.loads((FIXTURE / "smoke" / "maddpg" / "2v1" / "seed0" / "cell.json").read_text())
    assert len(info["code"]["commit"]) == 40 and info["code"]["dirty"] is False
    assert (FIXTURE / "smoke" / "sdamarl" / "2v1" / "seed0" / "phases.json").exists()  # Fig. 7's episode


@pytest.mark.parametrize("ledger", sorted(p.parent.name for p in (ROOT / "results").glob("*/benchmark.yaml")))
def test_every_committed_ledger_holds_its_preset_as_committed(ledger):
    """results/<preset>/: its cells are those of the committed preset (no frozen key, budget or group
    changed), every cell is complete, and no file holds a machine path."""
    saved = OmegaConf.load(ROOT / "results" / ledger / "benchmark.yaml")
    assert saved.preset == ledger
    assert bench.frozen_changes(saved, bench.configure([f"preset={ledger}"])) == []
    for cell in (ROOT / "results" / ledger).glob("*/*/seed*"):
        info = json.loads((cell / "cell.json").read_text())
        assert info["status"] == "done" and len(info["code"]["commit"]) == 40, cell
        assert (cell / "metrics.json").exists() and (cell / "config.yaml").exists(), cell
    for path in (ROOT / "results" / ledger).rglob("*"):
        if path.is_file():  # Fig. 7's episode: every body's track (4v2 ~80 kB, 8v3 about twice)
            limit = 200_000 if path.name == "phases.json" else 64_000
            assert path.stat().st_size < limit and neutral(path.read_text()) == path.read_text(), path


def _report(out_dir: Path, ledger: Path | None = None, docs: Path | None = None) -> Path:
    argv = [*REPORT_ARGV, f"out_dir={out_dir}"]
    if ledger is not None:
        argv[1] = f"ledger={ledger}"
    cfg = bench.configure(argv)
    root = bench.benchmark_folder(cfg)
    bench.report(root, cfg, argv, docs=docs or out_dir / "docs")
    return root / "results"


def test_the_report_is_rebuilt_byte_for_byte_from_the_ledger_alone(tmp_path):
    """No run folder at all: every table, figure and results.md from the committed ledger, twice
    (identical bytes), and results.md and the main tables as committed."""
    first, second = _report(tmp_path / "a"), _report(tmp_path / "b")
    assert not (tmp_path / "a" / "cells").exists()  # nothing trained, nothing read from a run folder
    names = sorted(str(p.relative_to(first)) for p in first.rglob("*") if p.is_file())
    assert {"results.md", "tables_main.md", "marl_eval.json", "figures/phases_2v1.png"} <= set(names)
    assert {"figures/convergence.png", "figures/diffusion_steps.png", "figures/ablation.png"} <= set(names)
    for name in names:
        assert (first / name).read_bytes() == (second / name).read_bytes(), name
    assert b"Matplotlib" not in (first / "figures" / "convergence.png").read_bytes()  # no version stamp
    text = (first / "results.md").read_text()
    assert "14 finished, 0 pending, 0 failed" in text
    assert (
        "Generated by `python recipes/benchmark.py preset=smoke ledger=tests/fixtures/ledger action=report`"
        in text
    )
    assert "from the benchmark folder `tests/fixtures/ledger/smoke`" in text
    for name in ("results.md", "tables_main.md"):
        assert (first / name).read_text() == (EXPECTED / name).read_text(), (
            f"{name}: see the module docstring"
        )


def test_a_cell_on_older_code_is_marked_in_the_report(tmp_path):
    ledger = tmp_path / "ledger"
    shutil.copytree(FIXTURE, ledger)
    path = ledger / "smoke" / "matd3" / "2v1" / "seed0" / "cell.json"
    info = json.loads(path.read_text())
    info["code"] = {
        **info["code"],
        "commit": "0" * 40,
        "commit_time": "2020-01-01T00:00:00+00:00",
        "code": "0ld",
    }
    path.write_text(json.dumps(info))
    cfg = bench.configure([*REPORT_ARGV, f"ledger={ledger}"])
    data = load_ledger(ledger / "smoke", cfg)
    assert [f"{r.group}/{r.seed}" for r in data.records if data.older(r)] == ["matd3/0"]
    results = _report(tmp_path / "out", ledger=ledger)
    text = (results / "results.md").read_text()
    assert "1 of 14 finished cells ran on older code" in text and "matd3/2v1/seed0 (`0000000000`)" in text
    matd3_row = next(line for line in text.splitlines() if line.startswith("| MATD3 |") and "†" in line)
    assert matd3_row.count("†") == 1
    assert (
        "Seeds run on older code than the newest of the benchmark's cells: MATD3 2v1 (1)"
        in (results / "tables_main.md").read_text()
    )


def _frozen_fixture(tmp_path: Path) -> Path:
    """The fixture ledger as a campaign frozen at its cells' code and a lock ``L1`` they all ran on."""
    ledger = tmp_path / "ledger"
    shutil.copytree(FIXTURE, ledger)
    cells = sorted((ledger / "smoke").glob("*/*/seed*/cell.json"))
    for path in cells:
        info = json.loads(path.read_text())
        info["platform"] = {**(info.get("platform") or {}), "lock": "L1", "lock_installed": True}
        path.write_text(json.dumps(info))
    code = json.loads(cells[0].read_text())["code"]
    frozen = {
        "code": code["code"], "commit": code["commit"], "commit_time": code["commit_time"], "lock": "L1",
        "platform": {"cpu": "Some CPU", "python": "3.11.7", "torch": "2.16.0"},
    }  # fmt: skip
    (ledger / "smoke" / FROZEN_FILE).write_text(json.dumps(frozen))
    return ledger


def test_a_frozen_campaign_scores_only_its_code_and_lock_and_lists_the_rest_apart(tmp_path):
    ledger = _frozen_fixture(tmp_path)
    for group, change in (("matd3", {"code": {"code": "0ther"}}), ("maddpg", {"platform": {"lock": "L2"}})):
        path = ledger / "smoke" / group / "2v1" / "seed0" / "cell.json"
        info = json.loads(path.read_text())
        for key, value in change.items():
            info[key] = {**info[key], **value}
        path.write_text(json.dumps(info))
    cfg = bench.configure([*REPORT_ARGV, f"ledger={ledger}"])
    data = load_ledger(ledger / "smoke", cfg)
    apart = {f"{r.group}/{r.seed}": r.apart for r in data.records if r.status == "apart"}
    assert apart == {
        "matd3/0": "code 0ther, not the campaign's 8ba5fe8802e6",
        "maddpg/0": "lock L2, not the campaign's L1",
    }
    assert not any(r.done for r in data.records if r.status == "apart")  # never scored
    assert data.scores("matd3", "2v1", "tracking_accuracy") == [] and data.cells("matd3", "2v1") == []
    assert [r.status for r in data.cells("matd3", "2v1", done_only=False)] == ["apart"]
    text = (_report(tmp_path / "out", ledger=ledger) / "results.md").read_text()
    assert "12 finished, 0 pending, 0 failed, 2 apart (not of the campaign) (of 14)" in text
    assert "**Campaign, frozen**: every cell scored here ran on code `8ba5fe8802e6`" in text
    assert "with lock `L1` (python 3.11.7, torch 2.16.0; frozen on Some CPU)" in text
    assert (
        "2 finished cells are apart: " in text and "maddpg/2v1/seed0 (lock L2, not the campaign's L1)" in text
    )
    (ledger / "smoke" / FROZEN_FILE).unlink()  # not a campaign: every cell counts, nothing is apart
    text = (_report(tmp_path / "out2", ledger=ledger) / "results.md").read_text()
    assert "14 finished, 0 pending, 0 failed (of 14)" in text and "Campaign" not in text


def _git_tree(repo: Path, lock: str) -> None:
    import subprocess

    for folder in ("sdamarl", "envs", "recipes"):
        (repo / folder).mkdir(parents=True)
        (repo / folder / "x.py").write_text("x = 1\n")
    (repo / "requirements.lock").write_text(lock)
    for args in (
        ["init", "-q"],
        ["add", "."],
        ["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c"],
    ):
        subprocess.run(["git", "-C", str(repo), *args], check=True)


def test_freeze_records_a_clean_tree_on_the_locks_builds_and_refuses_otherwise(tmp_path):
    import torch
    import torchrl

    info = platform_info()
    pins = (
        "".join(
            f"{name}=={version}\n"
            for name, version in (
                ("torch", torch.__version__.split("+")[0]),
                ("torchrl", torchrl.__version__),
            )
        )
        + f"tensordict=={info['tensordict']}\n"
    )
    repo = tmp_path / "repo"
    _git_tree(repo, pins)
    record = freeze_record(repo)
    assert record["code"] == code_version(repo)["code"] and record["lock"] == lock_hash(repo)
    assert record["commit"] == code_version(repo)["commit"] and record["platform"]["torch"] == info["torch"]
    (repo / "sdamarl" / "x.py").write_text("x = 2\n")  # uncommitted code
    with pytest.raises(ValueError, match="uncommitted changes under sdamarl/, envs/, recipes/"):
        freeze_record(repo)
    other = tmp_path / "other"
    _git_tree(other, pins.replace(f"torchrl=={torchrl.__version__}", "torchrl==0.0.1"))
    with pytest.raises(
        ValueError, match=f"installed torch .*torchrl {torchrl.__version__}.*pins .*torchrl 0.0.1"
    ):
        freeze_record(other)


def test_action_freeze_writes_the_ledgers_campaign_once_and_run_refuses_other_code(tmp_path, monkeypatch):
    ledger = tmp_path / "ledger"
    cfg = bench.configure(["preset=smoke", f"ledger={ledger}", "action=freeze"])
    record = {"code": "c0de", "commit": "a" * 40, "commit_time": "2026-12-24", "lock": "L1", "platform": {}}
    monkeypatch.setattr(bench, "freeze_record", lambda repo: dict(record))
    assert bench.freeze(cfg) == record and read_frozen(ledger / "smoke") == record
    assert bench.freeze(cfg) == record  # the same code again: nothing changes
    monkeypatch.setattr(bench, "freeze_record", lambda repo: {**record, "code": "new"})
    with pytest.raises(ValueError, match="frozen at code c0de, lock L1; this tree is code new, lock L1"):
        bench.freeze(cfg)
    assert read_frozen(ledger / "smoke") == record  # refused: the campaign's file is untouched
    here = {"code": "c0de", "dirty": False, "commit": "a" * 40}
    monkeypatch.setattr(bench, "code_version", lambda repo: here)
    monkeypatch.setattr(bench, "platform_info", lambda repo: {"lock": "L1", "lock_installed": True})
    bench.check_frozen(ledger / "smoke")  # the campaign's own code and lock: allowed
    monkeypatch.setattr(bench, "code_version", lambda repo: {**here, "code": "new"})
    with pytest.raises(ValueError, match="this tree has code new, not the campaign's c0de: run it from"):
        bench.check_frozen(ledger / "smoke")
    run_cfg = bench.configure(["preset=smoke", f"ledger={ledger}", f"out_dir={tmp_path / 'b'}", "action=run"])
    with pytest.raises(ValueError, match="is a campaign frozen at code c0de"):
        bench.run(tmp_path / "b", run_cfg)  # refused before any cell trains
    assert not (tmp_path / "b" / "cells").exists()
    bench.check_frozen(tmp_path / "not-frozen")  # no campaign: nothing to check


def test_publish_true_writes_the_docs_from_the_ledger(tmp_path):
    docs = tmp_path / "docs"
    cfg = bench.configure([*REPORT_ARGV, f"out_dir={tmp_path / 'x'}", "publish=true"])
    bench.report(bench.benchmark_folder(cfg), cfg, REPORT_ARGV, docs=docs)
    assert (docs / "results.md").exists() and (docs / "figures" / "benchmark" / "phases_2v1.png").exists()
    assert math.isfinite((docs / "results.md").stat().st_size)


def test_config_changes_by_hand():
    old = {"algo": {"lr": 0.1, "tau": 0.01, "bc": None}, "seed": 0}
    new = {"algo": {"lr": 0.1, "bc": 0.33, "horizon": 10}, "seed": 0}
    changed, added = config_changes(old, new)
    assert changed == {"algo.bc": ("None", 0.33), "algo.tau": (0.01, "(absent)")}
    assert added == {"algo.horizon": 10}
    assert config_changes(old, old) == ({}, {})
    # a cell from before a key of BEFORE_IT_EXISTED ran its value there: the same run while the
    # recipe keeps it (lr_scale 1.0), a changed one once it does not (bc_ratio: a fixed λ there)
    before = {"algo": {"lr": 0.1}, "harvest": {}}
    now = {"algo": {"lr": 0.1, "lr_scale": 1.0, "bc_ratio": 0.33}, "harvest": {"store": "all"}}
    assert config_changes(before, now) == (
        {"algo.bc_ratio": ("None", 0.33), "harvest.store": ("labelled", "all")},
        {},
    )
    assert config_changes(before, {"algo": {"lr": 0.1, "lr_scale": 1.0}}) == ({}, {})


def _ledger_of_one_fixture_cell(tmp_path: Path) -> tuple[list[str], DictConfig, Cell, Path, Path, DictConfig]:
    """A smoke ledger holding the fixture's maddpg cell with the run config it resolves to now:
    ``(argv, cfg, cell, ledger, cell folder, run config)``; write the run config back to change it."""
    argv = ["preset=smoke", f"ledger={tmp_path / 'ledger'}", f"out_dir={tmp_path / 'out'}", *ONE_CELL]
    cfg = bench.configure(argv)
    (cell,) = plan_cells(cfg)
    here = tmp_path / "ledger" / "smoke"
    there = ledger_cell(here, cell.group, cell.scenario, cell.seed)
    shutil.copytree(FIXTURE / "smoke" / "maddpg" / "2v1" / "seed0", there)
    shutil.copyfile(FIXTURE / "smoke" / "benchmark.yaml", here / "benchmark.yaml")
    run_cfg = OmegaConf.create(ledger_run_config(bench.run_config(cell, cfg)))
    (there / "config.yaml").write_text(OmegaConf.to_yaml(run_cfg))
    return argv, cfg, cell, here, there, run_cfg


def test_status_names_the_ledger_cells_whose_config_the_preset_no_longer_resolves_to(tmp_path, capsys):
    """A ledger cell counts as done whatever config it ran: after a recipe default changes,
    action=status says which cells ran the old value (and which predate a key added since), so a
    changed default cannot hide behind old cells."""
    argv, cfg, cell, here, there, run_cfg = _ledger_of_one_fixture_cell(tmp_path)
    resolve = lambda c: bench.run_config(c, cfg)  # noqa: E731
    assert drift(here, [cell], resolve) == {}  # the same run: nothing to say
    bench.main([*argv, "action=status"])
    assert "ledger cells ran" not in capsys.readouterr().out

    OmegaConf.update(run_cfg, "algo.lr", 0.5)  # the cell ran lr 0.5; the recipe now says 0.001
    del run_cfg.eval["threshold"]  # and before eval.threshold existed
    del run_cfg.eval["video"]  # and eval.video, whose value then BEFORE_IT_EXISTED knows: no drift
    (there / "config.yaml").write_text(OmegaConf.to_yaml(run_cfg))
    moved = drift(here, [cell], resolve)
    assert moved == {
        "maddpg/2v1/seed0": {"changed": {"algo.lr": (0.5, 0.001)}, "added": {"eval.threshold": 0.08}}
    }
    bench.main([*argv, "action=status"])
    out = capsys.readouterr().out
    assert "1 ledger cells ran another config than they resolve to now" in out
    assert "\n    algo.lr: 0.5 there, 0.001 now (1 cells)\n" in out and "(e.g. maddpg/2v1/seed0)" in out
    assert "1 ledger cells ran before keys that their config sets now" in out
    assert "\n    eval.threshold=0.08 (1 cells)\n" in out and "eval.video" not in out
    assert in_ledger(here, cell)  # said, not removed: the ledger loses nothing


def test_a_run_refuses_to_add_cells_to_a_group_whose_ledger_cells_ran_another_config(
    tmp_path, capsys, monkeypatch
):
    """A ledger made before a default changed: its seed 0 ran lr 0.5, the recipe now says 0.001.
    A run of seed 1 alone (seed 0 not even in its selection) would put a cell of the new config
    beside it in one table row: refused before anything trains, naming the key. A key added since
    (eval.threshold) is said and the run goes on; a ledger of its own runs."""
    trained: list[list[str]] = []
    monkeypatch.setattr(
        bench, "run_cells", lambda cells, *a, **k: trained.append([c.name for c in cells]) or []
    )
    argv, _, cell, here, there, run_cfg = _ledger_of_one_fixture_cell(tmp_path)
    del run_cfg.eval["threshold"]  # ran before eval.threshold existed
    (there / "config.yaml").write_text(OmegaConf.to_yaml(run_cfg))
    bench.main([*argv, "action=run", "seeds=[1]"])
    out = capsys.readouterr().out
    assert trained == [["maddpg/2v1/seed1"]] and "\n    eval.threshold=0.08 (1 cells)\n" in out

    # before a key whose earlier value BEFORE_IT_EXISTED knows, and the recipe no longer keeps it
    del run_cfg.algo["lr_scale"]
    (there / "config.yaml").write_text(OmegaConf.to_yaml(run_cfg))
    monkeypatch.setattr(ledger_module, "BEFORE_IT_EXISTED", {"algo": {"lr_scale": 3.0}})
    with pytest.raises(ValueError, match=r"algo.lr_scale: 3.0 there, 1.0 now"):
        bench.main([*argv, "action=run", "seeds=[1]"])
    monkeypatch.undo()
    monkeypatch.setattr(
        bench, "run_cells", lambda cells, *a, **k: trained.append([c.name for c in cells]) or []
    )

    OmegaConf.update(run_cfg, "algo.lr", 0.5)
    (there / "config.yaml").write_text(OmegaConf.to_yaml(run_cfg))
    with pytest.raises(
        ValueError, match=r"1 cells of \['maddpg'\].*algo.lr: 0.5 there, 0.001 now.*mix configs"
    ):
        bench.main([*argv, "action=run", "seeds=[1]"])
    assert len(trained) == 1 and in_ledger(here, cell)  # nothing trained, nothing removed
    bench.main([*argv, "action=run", "seeds=[1]", f"ledger={tmp_path / 'own'}", f"out_dir={tmp_path / 'o2'}"])
    assert trained[-1] == ["maddpg/2v1/seed1"]


def test_adopt_copies_another_ledgers_cell_only_when_it_is_the_same_run(tmp_path, capsys):
    """action=adopt: a cell of another ledger whose resolved run config equals this cell's is copied
    (with where it came from and the code it ran on); a changed value refuses it and names the key;
    a key the source lacks refuses it unless adopt.new_keys names it."""
    source = tmp_path / "src" / "smoke"
    argv = [
        "preset=smoke", f"ledger={tmp_path / 'ledger'}", f"out_dir={tmp_path / 'out'}", *ONE_CELL,
        f"adopt.source={source}", "adopt.groups=[maddpg:other]",
    ]  # fmt: skip
    cfg = bench.configure(argv)
    (cell,) = plan_cells(cfg)
    there = source / "other" / "2v1" / "seed0"
    shutil.copytree(FIXTURE / "smoke" / "maddpg" / "2v1" / "seed0", there)
    shutil.copyfile(FIXTURE / "smoke" / "benchmark.yaml", source / "benchmark.yaml")
    shutil.copytree(FIXTURE / "smoke" / "reference", source / "reference")

    def write_source(change: dict | None = None, drop: str | None = None) -> None:
        run_cfg = ledger_run_config(bench.run_config(cell, cfg))
        flat = OmegaConf.create(run_cfg)
        for key, value in (change or {}).items():
            OmegaConf.update(flat, key, value)
        if drop:
            section, key = drop.rsplit(".", 1)
            del flat[section][key]
        (there / "config.yaml").write_text(OmegaConf.to_yaml(flat))

    here = tmp_path / "ledger" / "smoke"
    write_source(change={"algo.lr": 0.5})
    assert bench.adopt(cfg)["differ"] == ["maddpg/2v1/seed0"]
    assert "algo.lr: 0.5 there, 0.001 here" in capsys.readouterr().out
    write_source(drop="eval.threshold")  # a key BEFORE_IT_EXISTED does not know
    assert bench.adopt(cfg)["differ"] == ["maddpg/2v1/seed0"] and not in_ledger(here, cell)
    assert "eval.threshold: '(absent)' there, 0.08 here" in capsys.readouterr().out
    out = bench.adopt(bench.configure([*argv, "adopt.new_keys=[eval.threshold]"]))
    assert out["adopted"] == ["maddpg/2v1/seed0"] and in_ledger(here, cell)
    info = json.loads((ledger_cell(here, "maddpg", "2v1", 0) / "cell.json").read_text())
    assert info["adopted_from"] == "smoke/other/2v1/seed0"
    assert info["code"] == json.loads((there / "cell.json").read_text())["code"]  # the code it ran on
    assert (ledger_cell(here, "maddpg", "2v1", 0) / "metrics.json").read_bytes() == (
        there / "metrics.json"
    ).read_bytes()
    assert (here / "reference" / "2v1" / "metrics.json").exists()
    assert OmegaConf.load(here / "benchmark.yaml").studies.main == ["maddpg"]  # readable as a ledger
    assert bench.adopt(cfg)["in ledger"] == ["maddpg/2v1/seed0"]  # never overwritten
    bench.main([*argv, "action=status"])
    assert "1 in the ledger, 0 done here, 0 resumable, 0 failed, 0 pending" in capsys.readouterr().out
    with pytest.raises(ValueError, match=r"'adopt.groups': \['nope'\] are not groups of preset=smoke"):
        bench.adopt(bench.configure([*argv, "adopt.groups=[nope:other]"]))
    with pytest.raises(ValueError, match="is not a results ledger"):
        bench.adopt(bench.configure([*argv, f"adopt.source={tmp_path}"]))
    with pytest.raises(ValueError, match=r"action=adopt needs a ledger and adopt\.source"):
        bench.adopt(bench.configure([*argv, "adopt.source=null"]))
