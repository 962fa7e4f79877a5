"""The factorial's table (sdamarl.benchmark.diagnosis) on a hand-made benchmark folder."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from sdamarl.benchmark.diagnosis import curve_table, diagnosis_table, train_summary


def _rows(values: list[float]) -> str:
    return "".join(f"{1024 * (i + 1)},{v}\n" for i, v in enumerate(values))


def _cell(
    root: Path, group: str, seed: int, score: float, updates: int, cos: list[float], top: str = "cells"
) -> Path:
    folder = root / top / group / "2v1" / f"seed{seed}"
    scalars = folder / "logs" / f"seed{seed}" / "scalars"
    (scalars / "diag").mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps({"mean_last_3": {"tracking_accuracy": score}}))
    (scalars / "updates.csv").write_text(
        "".join(f"{1024 * (i + 1)},{u}\n" for i, u in enumerate([0, updates]))
    )
    (scalars / "frames_per_s.csv").write_text("1024,500\n2048,600\n")
    (scalars / "diag" / "grad_cos_bc_q.csv").write_text(
        "".join(f"{1024 * (i + 1)},{c}\n" for i, c in enumerate(cos))
    )
    return folder


def test_train_summary_keeps_the_gradient_norms_tabled_on_request(tmp_path):
    folder = _cell(tmp_path, "sdamarl", 0, 0.5, 320, [0.1, 0.2])
    scalars = next((folder / "logs").glob("*/scalars")) / "diag"
    (scalars / "grad_norm_q.csv").write_text(_rows([9.0, 0.02, 0.04]))
    (scalars / "grad_norm_bc.csv").write_text(_rows([0.01] * 7))
    (scalars / "bc_weight.csv").write_text(_rows([0.1, 0.1, 0.08, 0.06, 0.05, 0.05]))  # algo.bc_ratio
    s = train_summary(folder)
    assert s["diag/grad_norm_q"] == pytest.approx((9.0 + 0.02 + 0.04) / 3)  # fewer than 5 points: all
    assert s["diag/grad_norm_bc"] == pytest.approx(0.01)
    assert s["diag/bc_weight"] == pytest.approx((0.1 + 0.08 + 0.06 + 0.05 + 0.05) / 5)  # the last 5
    other = _cell(tmp_path, "sdamarl", 1, 0.6, 320, [0.1, 0.2])  # run before the norms were kept
    train_summary(other)
    table = diagnosis_table(tmp_path, ["sdamarl"], "2v1")
    assert "| ‖g_Q‖ |" not in table and "‖g_BC‖/‖g_Q‖" in table  # not tabled unless asked
    head, _, row = diagnosis_table(tmp_path, ["sdamarl"], "2v1", norms=True).splitlines()
    assert head.endswith("| ‖g_Q‖ | ‖g_BC‖ | λ |")
    # 1 of the 2 seeds kept them
    assert row.endswith(f"| {(9.0 + 0.02 + 0.04) / 3:.3f} (1) | 0.010 (1) | 0.068 (1) |")


def test_train_summary_keeps_the_end_of_the_logs_and_survives_their_loss(tmp_path):
    folder = _cell(tmp_path, "sdamarl", 0, 0.5, 320, [0.9, -1.0, -0.5, 0.0, 0.5, -1.0, -0.5])
    s = train_summary(folder)
    assert s["updates"] == 320 and s["frames"] == 2048
    assert s["diag/grad_cos_bc_q"] == pytest.approx((-0.5 + 0.0 + 0.5 - 1.0 - 0.5) / 5)  # the last 5 points
    assert s["frames_per_s"] == pytest.approx(550)
    assert "diag/q_prefers_target" not in s  # not logged, not invented
    shutil.rmtree(folder / "logs")
    assert train_summary(folder) == s  # from train.json
    shutil.rmtree(tmp_path / "cells")
    with pytest.raises(FileNotFoundError, match=r"train\.json"):
        train_summary(folder)


def test_the_table_gives_every_seed_the_spread_and_p_against_the_default(tmp_path):
    for seed, (a, b) in enumerate([(0.10, 0.40), (0.20, 0.50), (0.30, 0.60)]):
        _cell(tmp_path, "sdamarl", seed, a, 300, [-0.8])
        _cell(tmp_path, "variant", seed, b, 400, [0.2])
    _cell(tmp_path, "unfinished", 0, 0.9, 1, [0.0]).joinpath("metrics.json").unlink()
    table = diagnosis_table(tmp_path, ["sdamarl", "variant", "unfinished"], labels={"variant": "V"})
    lines = table.splitlines()
    assert len(lines) == 4  # header, rule, two arms: the unfinished one is left out
    ref, var = (line.split(" | ") for line in lines[2:])
    assert ref[1:4] == ["10.0", "20.0", "30.0"] and ref[4] == "20.0 ± 10.0" and ref[5] == "–"
    assert var[0] == "| V" and var[4] == "50.0 ± 10.0"
    assert var[5] == "1.00 [1.00, 1.00]"  # every variant seed beats every default seed
    assert var[6] == "400" and var[7] == "550" and var[8] == "0.20"
    with pytest.raises(ValueError, match="reference group 'nope'"):
        diagnosis_table(tmp_path, ["variant"], reference="nope")


def test_the_table_reads_the_results_ledger_layout_without_logs(tmp_path):
    """results/<preset>/<group>/<scenario>/seed<k>/ (no cells/ folder, no CSV logs: train.json)."""
    for seed, (a, b) in enumerate([(0.10, 0.40), (0.20, 0.50)]):
        for group, score in (("sdamarl", a), ("variant", b)):
            folder = _cell(tmp_path, group, seed, score, 300, [-0.8], top="")
            train_summary(folder)  # writes train.json, as publishing does
            shutil.rmtree(folder / "logs")
    lines = diagnosis_table(tmp_path, ["sdamarl", "variant"]).splitlines()
    assert len(lines) == 4
    var = lines[3].split(" | ")
    assert var[1:3] == ["40.0", "50.0"] and var[5] == "300"  # scores per seed, updates from train.json


def test_the_curve_table_averages_each_evaluation_over_the_seeds(tmp_path):
    for seed, accs in enumerate([(0.0, 0.2, 0.4), (0.1, 0.4, 0.6)]):
        folder = _cell(tmp_path, "sdamarl", seed, accs[-1], 300, [-0.8])
        curve = [{"frames": 1000 * (i + 1), "tracking_accuracy": a} for i, a in enumerate(accs)]
        (folder / "curve.json").write_text(json.dumps(curve))
    short = _cell(tmp_path, "variant", 0, 0.9, 300, [0.1])  # a curve with fewer points bounds the columns
    (short / "curve.json").write_text(json.dumps([{"frames": 1000, "tracking_accuracy": 0.5}] * 2))
    lines = curve_table(tmp_path, ["sdamarl", "variant"], labels={"sdamarl": "S"}).splitlines()
    assert lines[0] == "| arm | 1 k | 2 k | seeds |"
    assert lines[2] == "| S | 5.0 | 30.0 | 2 |" and lines[3] == "| variant | 50.0 | 50.0 | 1 |"
    with pytest.raises(ValueError, match="no finished cell"):
        curve_table(tmp_path, ["nope"])


def test_the_command_tables_every_study_s_groups_once(tmp_path, capsys):
    """``python -m sdamarl.benchmark.diagnosis <folder>``: preset=confirm's ablations (a study of
    their own) are tabled beside its main study, each group once, main's first."""
    from sdamarl.benchmark.diagnosis import main

    (tmp_path / "benchmark.yaml").write_text(
        "studies: {main: [sdamarl, matd3], diffusion_steps: [], ablation: [sdamarl, no_bc]}\n"
        "groups: {sdamarl: {label: S}, matd3: {label: M}, no_bc: {label: w/o BC}}\n"
    )
    for group, score in (("sdamarl", 0.5), ("matd3", 0.4), ("no_bc", 0.3)):
        folder = _cell(tmp_path, group, 0, score, 300, [0.0])
        (folder / "curve.json").write_text(json.dumps([{"frames": 1000, "tracking_accuracy": score}]))
    main([str(tmp_path)])
    head, table, _, curves = capsys.readouterr().out.strip().split("\n\n")
    assert head == "**2v1**, finished seeds per arm (S: 1; M: 1; w/o BC: 1):"
    arms = [line.split(" | ")[0] for line in table.splitlines()[2:]]
    assert arms == ["| S", "| M", "| w/o BC"]
    assert [line.split(" | ")[0] for line in curves.splitlines()[2:]] == arms
    # --groups picks arms in its order, --reference the arm P(better) is against
    main([str(tmp_path), "2v1", "--groups", "no_bc,matd3", "--reference", "matd3"])
    _, table, _, _ = capsys.readouterr().out.strip().split("\n\n")
    rows = table.splitlines()[2:]
    assert [line.split(" | ")[0] for line in rows] == ["| w/o BC", "| M"]
    assert rows[0].split(" | ")[3] == "0.00 [–, –]" and rows[1].split(" | ")[3] == "–"  # 30 % < 40 %
    with pytest.raises(SystemExit, match=r"bad value for --groups: \['nope'\]"):
        main([str(tmp_path), "--groups", "nope"])


def test_the_command_writes_its_tables_into_a_files_block_and_nothing_else(tmp_path, capsys):
    """``--into FILE --block NAME``: the tables of each scenario with finished cells replace the
    block's old text; the text around it stays; bad markers or a lone option are errors that leave
    the file as it was."""
    from sdamarl.benchmark.diagnosis import main, write_block

    (tmp_path / "benchmark.yaml").write_text(
        "studies: {main: [sdamarl, matd3]}\ngroups: {sdamarl: {label: S}, matd3: {label: M}}\n"
    )
    for group, score in (("sdamarl", 0.5), ("matd3", 0.4)):
        folder = _cell(tmp_path, group, 0, score, 300, [0.0])
        (folder / "curve.json").write_text(json.dumps([{"frames": 1000, "tracking_accuracy": score}]))
    doc = tmp_path / "doc.md"
    doc.write_text("before\n<!-- t -->\nold table\n<!-- /t -->\nafter\n")
    main([str(tmp_path), "2v1,4v2", "--into", str(doc), "--block", "t"])  # 4v2 has no cell: left out
    assert capsys.readouterr().out.strip().endswith("block 't' rewritten")
    text = doc.read_text()
    assert text.startswith("before\n<!-- t -->\n**2v1**, finished seeds per arm (S: 1; M: 1):\n\n| arm |")
    assert text.endswith("| M | 40.0 | 1 |\n<!-- /t -->\nafter\n") and "old table" not in text
    assert "4v2" not in text
    main([str(tmp_path), "2v1", "--into", str(doc), "--block", "t"])
    assert capsys.readouterr().out.strip().endswith("block 't' unchanged") and doc.read_text() == text
    for bad in ("x\n<!-- t -->\ny\n", "<!-- /t -->\n<!-- t -->\n", "<!-- t -->\n<!-- /t -->\n" * 2):
        doc.write_text(bad)
        with pytest.raises(SystemExit, match=r"needs one '<!-- t -->' line and one '<!-- /t -->'"):
            main([str(tmp_path), "2v1", "--into", str(doc), "--block", "t"])
        assert doc.read_text() == bad
    with pytest.raises(SystemExit, match="--into and --block go together"):
        main([str(tmp_path), "--into", str(doc)])
    with pytest.raises(ValueError, match="bad block name 'a b'"):
        write_block(doc, "a b", "x")


def _on(folder: Path, torch: str | None) -> None:
    """Give a cell a cell.json platform record (None: a cell.json without one)."""
    record = {"status": "done"} if torch is None else {"status": "done", "platform": {"torch": torch}}
    (folder / "cell.json").write_text(json.dumps(record))


def test_a_group_of_another_folder_and_the_cells_of_one_platform(tmp_path, capsys):
    """``<folder>:<group>`` tables a group of another ledger beside this one's (its label, and P
    against it as the reference); ``platform`` keeps only the cells whose cell.json matches, so a
    cell of another platform, or one that never recorded its platform, drops out."""
    from sdamarl.benchmark.diagnosis import main, split_group

    here, there = tmp_path / "confirm", tmp_path / "bcweight"
    here.mkdir()
    there.mkdir()
    (here / "benchmark.yaml").write_text("studies: {main: [matd3]}\ngroups: {matd3: {label: M}}\n")
    (there / "benchmark.yaml").write_text("studies: {main: [rerun]}\ngroups: {rerun: {label: R}}\n")
    for seed, score, torch in ((0, 0.9, "2.15"), (1, 0.2, "2.16"), (2, 0.8, None)):
        _on(_cell(here, "matd3", seed, score, 300, [0.0], top=""), torch)
    for seed, score in ((1, 0.5), (2, 0.6)):
        _on(_cell(there, "rerun", seed, score, 200, [-0.3], top=""), "2.16")
    other = f"{there}:rerun"
    assert split_group(here, other) == (there, "rerun") and split_group(here, "matd3") == (here, "matd3")

    every = diagnosis_table(here, [other, "matd3"], reference=other).splitlines()
    assert every[3].split(" | ")[1:4] == ["90.0", "20.0", "80.0"]  # no filter: all three seeds
    lines = diagnosis_table(here, [other, "matd3"], reference=other, platform={"torch": "2.16"}).splitlines()
    rerun, matd3 = (line.split(" | ") for line in lines[2:])
    assert lines[0].startswith("| arm | seed 1 | seed 2 | mean ± SD |")  # seed 0 is on no platform kept
    assert rerun[0] == f"| {other}" and rerun[1:3] == ["50.0", "60.0"] and rerun[4] == "–"
    assert matd3[1:3] == ["20.0", "–"]  # seed 0 ran on 2.15, seed 2 recorded no platform
    assert matd3[4] == "0.00 [–, –]" and rerun[5] == "200"  # 20 % below both rerun seeds
    with pytest.raises(
        ValueError, match=r"reference group 'matd3' on 2v1 in .* on platform \{'torch': '2.17'\}"
    ):
        diagnosis_table(here, ["matd3"], reference="matd3", platform={"torch": "2.17"})

    for seed in (1, 2):
        (there / "rerun" / "2v1" / f"seed{seed}" / "curve.json").write_text(
            json.dumps([{"frames": 1000, "tracking_accuracy": 0.5}])
        )
    (here / "matd3" / "2v1" / "seed1" / "curve.json").write_text(
        json.dumps([{"frames": 1000, "tracking_accuracy": 0.2}])
    )
    main([str(here), "--groups", f"{other},matd3", "--reference", other, "--platform", "torch=2.16"])
    head, table, _, curves = capsys.readouterr().out.strip().split("\n\n")
    assert head == "**2v1**, finished seeds per arm (R: 2; M: 1):"  # the other ledger's label
    assert [line.split(" | ")[0] for line in table.splitlines()[2:]] == ["| R", "| M"]
    assert curves.splitlines()[3] == "| M | 20.0 | 1 |"
    with pytest.raises(SystemExit, match=r"bad value for --groups: \['nope'\] not in .*bcweight"):
        main([str(here), "--groups", f"{there}:nope"])
    with pytest.raises(SystemExit, match=r"bad value for --groups: .*elsewhere.* has no benchmark\.yaml"):
        main([str(here), "--groups", f"{tmp_path / 'elsewhere'}:rerun"])
    for bad in ("torch", "=2.16", "torch=2.16=x"):
        with pytest.raises(SystemExit, match="bad value for --platform"):
            main([str(here), "--groups", "matd3", "--reference", "matd3", "--platform", bad])
    with pytest.raises(SystemExit, match="on platform"):
        main([str(here), "--groups", "matd3", "--reference", "matd3", "--platform", "torch=2.17"])


def test_the_return_is_tabled_as_is_and_p_reads_each_metric_in_its_direction(tmp_path, capsys):
    """``--metric episode_reward``: each seed's return unscaled (accuracy is in %), P(better) with
    higher better, the metric named in the heading; a metric where lower is better gets P in its
    own direction; a metric the evaluation does not score is refused."""
    from sdamarl.benchmark.diagnosis import main

    (tmp_path / "benchmark.yaml").write_text(
        "studies: {main: [sdamarl, no_bc]}\ngroups: {sdamarl: {label: S}, no_bc: {label: N}}\n"
    )
    for group, ret, path in (("sdamarl", -73.5, 3.0), ("no_bc", -76.25, 2.0)):
        folder = _cell(tmp_path, group, 0, 0.5, 300, [0.0])
        scores = {"mean_last_3": {"tracking_accuracy": 0.5, "episode_reward": ret, "path_length": path}}
        (folder / "metrics.json").write_text(json.dumps(scores))
        (folder / "curve.json").write_text(json.dumps([{"frames": 1000, "tracking_accuracy": 0.5}]))
    main([str(tmp_path), "--metric", "episode_reward"])
    head, table, _, _ = capsys.readouterr().out.strip().split("\n\n")
    assert head.startswith("**2v1** (`episode_reward`, the mean of the last 3 evaluations), finished")
    s, n = (line.split(" | ") for line in table.splitlines()[2:])
    assert s[1:3] == ["-73.50", "-73.50 ± –"] and n[1] == "-76.25" and n[3] == "0.00 [–, –]"
    main([str(tmp_path), "--metric", "path_length"])  # lower is better: the shorter path wins
    _, table, _, _ = capsys.readouterr().out.strip().split("\n\n")
    n = table.splitlines()[3].split(" | ")
    assert n[1] == "2.00" and n[3] == "1.00 [–, –]"
    with pytest.raises(SystemExit):
        main([str(tmp_path), "--metric", "speed"])
    assert "invalid choice" in capsys.readouterr().err
