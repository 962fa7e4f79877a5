"""The benchmark's figures: CI bands by hand, curve alignment, wall time per frame, phase boundaries,
and that every figure is written as a PNG from a synthetic benchmark folder and a real rollout."""

import dataclasses
import json

import matplotlib.image
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from sdamarl.benchmark.figures import (
    ablation_figure,
    convergence_figure,
    diffusion_steps_figure,
    group_curves,
    make_all_figures,
    mean_and_band,
    ms_per_frame,
    phase_boundaries,
    phases_figure,
    threshold_lines,
)
from sdamarl.benchmark.records import CellRecord, load_benchmark

SCENARIOS, SEEDS, FRAMES = ["2v1", "4v2"], [0, 1, 2], [1000, 2000, 3000, 4000]
BASE = {"sdamarl": 0.5, "maddpg": 0.2, "sdamarl_T10": 0.4, "sdamarl_no_bc": 0.3}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _value(group: str, seed: int, j: int) -> float:
    """The known curve: group base + 0.1 per seed + 0.05 per evaluation."""
    return BASE[group] + 0.1 * seed + 0.05 * j


def _write_cell(root, group, scenario, seed, frames, status="done", value=_value):
    folder = root / "cells" / group / scenario / f"seed{seed}"
    folder.mkdir(parents=True)
    curve = [
        {
            "frames": f,
            "wall_s": 2.0 * (1 + seed) * f / 1000,  # 2 (1 + seed) ms per frame
            "tracking_accuracy": value(group, seed, j),
            "episode_reward": 10 * value(group, seed, j),
        }
        for j, f in enumerate(frames)
    ]
    (folder / "curve.json").write_text(json.dumps(curve))
    last3 = {k: float(np.mean([e[k] for e in curve[-3:]])) for k in ("tracking_accuracy", "episode_reward")}
    if status == "done":
        (folder / "metrics.json").write_text(json.dumps({**curve[-1], "mean_last_3": last3}))
    (folder / "cell.json").write_text(json.dumps({"status": status, "wall_s": 99.0}))


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench")
    cfg = {
        "total_frames": 4000,
        "scenarios": SCENARIOS,
        "seeds": SEEDS,
        "groups": {
            "sdamarl": {"label": "SDA-MARL", "algorithm": "sdamarl"},
            "maddpg": {"label": "MADDPG", "algorithm": "maddpg"},
            "sdamarl_T10": {"label": "SDA-MARL T=10", "params": {"diffusion_steps": 10}},
            "sdamarl_no_bc": {"label": "no BC", "algorithm": "sdamarl"},
        },
        "studies": {
            "main": ["sdamarl", "maddpg"],
            "diffusion_steps": ["sdamarl", "sdamarl_T10"],
            "ablation": ["sdamarl", "sdamarl_no_bc"],
        },
    }
    OmegaConf.save(OmegaConf.create(cfg), root / "benchmark.yaml")
    for group in BASE:
        for sc in SCENARIOS:
            for seed in SEEDS:
                if (group, sc, seed) == ("maddpg", "2v1", 2):  # interrupted: a short, wild curve
                    _write_cell(root, group, sc, seed, FRAMES[:2], "pending", lambda *a: 99.0)
                elif (group, sc, seed) == ("sdamarl", "4v2", 0):  # one extra evaluation the others lack
                    _write_cell(root, group, sc, seed, [*FRAMES, 5000])
                else:
                    _write_cell(root, group, sc, seed, FRAMES)
    for sc in SCENARIOS:
        refs = {"expert": {"tracking_accuracy": 0.73}, "random": {"tracking_accuracy": 0.01}}
        (root / "reference" / sc).mkdir(parents=True)
        (root / "reference" / sc / "metrics.json").write_text(json.dumps(refs))
    return load_benchmark(root)


def _is_png(path) -> bool:
    return path.read_bytes()[:8] == PNG_MAGIC and matplotlib.image.imread(path).ndim == 3


# ------------------------------------------------------------------------------------------ statistics


def test_mean_and_band_by_hand():
    # constant over seeds: the band has zero width, the mean is the value
    mean, low, high = mean_and_band(np.tile([1.0, 2.0, 3.0], (4, 1)), reps=500)
    np.testing.assert_allclose(mean, [1, 2, 3])
    np.testing.assert_allclose(low, mean)
    np.testing.assert_allclose(high, mean)
    # two seeds 0 and 1: resampled means are 0, 0.5, 1 (p = 1/4, 1/2, 1/4): 2.5 % -> 0, 97.5 % -> 1
    mean, low, high = mean_and_band([[0.0, 5.0], [1.0, 7.0]], reps=4000, seed=3)
    np.testing.assert_allclose(mean, [0.5, 6.0])
    np.testing.assert_allclose(low, [0.0, 5.0])
    np.testing.assert_allclose(high, [1.0, 7.0])
    # three seeds: the band lies within [min, max] and contains the mean
    values = np.array([[0.1, 0.4], [0.3, 0.2], [0.8, 0.9]])
    mean, low, high = mean_and_band(values, reps=2000)
    np.testing.assert_allclose(mean, values.mean(0))
    assert (low >= values.min(0) - 1e-12).all() and (high <= values.max(0) + 1e-12).all()
    assert (low < mean).all() and (mean < high).all()
    # one seed: nothing to resample, no band (NaN), the mean is the seed
    mean, low, high = mean_and_band([[0.2, 0.6]])
    np.testing.assert_allclose(mean, [0.2, 0.6])
    assert np.isnan(low).all() and np.isnan(high).all()
    # the same seed gives the same band
    np.testing.assert_array_equal(mean_and_band(values, 300, 7)[1], mean_and_band(values, 300, 7)[1])


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((0, 3))])
def test_mean_and_band_rejects_bad_shapes(bad):
    with pytest.raises(ValueError, match="2-D"):
        mean_and_band(bad)


def test_group_curves_uses_finished_cells_on_common_frames(bench):
    frames, values = group_curves(bench, "maddpg", "2v1", "tracking_accuracy")
    np.testing.assert_array_equal(frames, FRAMES)
    assert values.shape == (2, 4)  # the pending seed 2 (values 99) is left out
    np.testing.assert_allclose(values, [[_value("maddpg", s, j) for j in range(4)] for s in (0, 1)])
    # seed 0 has an extra evaluation at 5000 frames: aligned on the frames all three share
    frames, values = group_curves(bench, "sdamarl", "4v2", "episode_reward")
    np.testing.assert_array_equal(frames, FRAMES)
    np.testing.assert_allclose(values[:, -1], [10 * _value("sdamarl", s, 3) for s in SEEDS])
    with pytest.raises(ValueError, match="unknown metric 'nope'"):
        group_curves(bench, "sdamarl", "2v1", "nope")


def test_ms_per_frame(bench, tmp_path):
    ms = [ms_per_frame(r) for r in bench.cells("sdamarl", "2v1")]
    np.testing.assert_allclose(ms, [2.0, 4.0, 6.0])  # 2 (1 + seed) ms per frame
    untimed = CellRecord("g", "2v1", 0, tmp_path, "done", curve=[{"frames": 500}], wall_s=3.0)
    assert ms_per_frame(untimed) == pytest.approx(6.0)  # the process's 3 s over its last 500 frames
    no_curve = CellRecord("g", "2v1", 0, tmp_path, "done", wall_s=3.0)
    assert ms_per_frame(no_curve, total_frames=1000) == pytest.approx(3.0)
    assert ms_per_frame(CellRecord("g", "2v1", 0, tmp_path, "done")) is None


# --------------------------------------------------------------------------------------------- figures


def test_benchmark_figures_are_written(bench, tmp_path):
    out = make_all_figures(bench, tmp_path / "figures", reps=100)
    assert set(out) == {"convergence", "diffusion_steps", "ablation"}
    assert [p.name for p in out.values()] == ["convergence.png", "diffusion_steps.png", "ablation.png"]
    one = convergence_figure(bench, tmp_path / "c1.png", metric="episode_reward", scenarios=["4v2"], reps=100)
    for path in [*out.values(), one]:
        assert path.exists() and _is_png(path), path
    with pytest.raises(ValueError, match="unknown study 'nope'"):
        convergence_figure(bench, tmp_path / "x.png", study="nope")
    with pytest.raises(ValueError, match="bad scenarios"):
        convergence_figure(bench, tmp_path / "x.png", scenarios=["9v9"])
    with pytest.raises(ValueError, match="unknown metric"):
        ablation_figure(bench, tmp_path / "x.png", metric="nope")


def test_diffusion_steps_figure_draws_accuracy_and_return(bench, tmp_path):
    """Fig. 4: the issue's accuracy and the paper's average return, a panel each, plus the cost bars."""
    both = diffusion_steps_figure(bench, tmp_path / "both.png", reps=50)
    one = diffusion_steps_figure(bench, tmp_path / "one.png", metrics="episode_reward", reps=50)
    h_both, w_both = matplotlib.image.imread(both).shape[:2]
    h_one, w_one = matplotlib.image.imread(one).shape[:2]
    assert h_both == h_one and w_both > 1.3 * w_one  # one more curve panel per scenario row
    with pytest.raises(ValueError, match="metrics is empty"):
        diffusion_steps_figure(bench, tmp_path / "x.png", metrics=[])
    with pytest.raises(ValueError, match="unknown metric 'nope'"):
        diffusion_steps_figure(bench, tmp_path / "x.png", metrics=("tracking_accuracy", "nope"))


def test_threshold_lines_are_the_claims_thresholds(bench):
    # the fixture's references: expert accuracy 73 %, no returns
    ((value, label),) = threshold_lines(bench, "2v1", "tracking_accuracy")
    assert value == pytest.approx(0.5 * 0.73) and label.startswith("C4 threshold")
    assert threshold_lines(bench, "2v1", "episode_reward") == []  # no random or expert return
    refs = {"2v1": {"expert": {"episode_reward": -70.0}, "random": {"episode_reward": -430.0}}}
    with_returns = dataclasses.replace(bench, references=refs)
    ((value, label),) = threshold_lines(with_returns, "2v1", "episode_reward")
    assert value == pytest.approx(-250.0) and label.startswith("C5 threshold")
    assert threshold_lines(with_returns, "2v1", "tracking_accuracy") == []  # no expert accuracy
    assert threshold_lines(bench, "2v1", "team_path_length_radii") == []


def test_study_figures_draw_their_own_scenarios(bench, tmp_path):
    """SDA-MARL is in every study, so it has cells on every scenario; the sweep (on 2v1 here) and
    the ablation (on 4v2) draw only their own: one row / one column instead of two."""
    own = dataclasses.replace(bench, scenarios_of={"diffusion_steps": ["2v1"], "ablation": ["4v2"]})
    tall = matplotlib.image.imread(diffusion_steps_figure(bench, tmp_path / "d2.png", reps=50))
    short = matplotlib.image.imread(diffusion_steps_figure(own, tmp_path / "d1.png", reps=50))
    assert short.shape[0] < 0.7 * tall.shape[0] and short.shape[1] == tall.shape[1]
    wide = matplotlib.image.imread(ablation_figure(bench, tmp_path / "a2.png", reps=50))
    narrow = matplotlib.image.imread(ablation_figure(own, tmp_path / "a1.png", reps=50))
    assert narrow.shape[1] < 0.8 * wide.shape[1]
    # an explicit choice still wins
    chosen = diffusion_steps_figure(own, tmp_path / "d3.png", scenarios=["2v1", "4v2"], reps=50)
    assert matplotlib.image.imread(chosen).shape == tall.shape


def test_make_all_figures_skips_absent_and_unfinished_studies(bench, tmp_path, capsys):
    # no ablation study, and a diffusion study whose cells are all unfinished
    unfinished = [
        dataclasses.replace(r, status="pending") if r.group == "sdamarl_T10" else r for r in bench.records
    ]
    studies = {"main": ["maddpg"], "diffusion_steps": ["sdamarl_T10"]}
    partial = dataclasses.replace(bench, studies=studies, records=unfinished)
    out = make_all_figures(partial, tmp_path / "partial", reps=100)
    assert set(out) == {"convergence"} and _is_png(out["convergence"])
    printed = capsys.readouterr().out
    assert "skipped ablation.png: no 'ablation' study" in printed
    assert "skipped diffusion_steps.png: no finished cell" in printed
    with pytest.raises(ValueError, match="no finished cell"):
        diffusion_steps_figure(partial, tmp_path / "x.png")


# ---------------------------------------------------------------------------------------------- phases


def _hand_rollout(distances, done_at=None):
    """One world; per AUV a normalised-distance sequence, positions along x, target at the origin."""
    d = torch.tensor(distances, dtype=torch.float32).T  # [T, N]
    t, n = d.shape
    pos = torch.zeros(t, n, 3)
    pos[..., 0] = d * 2000
    done = torch.zeros(t, 1, dtype=torch.bool)
    if done_at is not None:
        done[done_at] = True
    pos = pos.requires_grad_()  # as a policy's rollout may carry: the figure must detach
    info = {"position": pos, "normalized_distance": d.unsqueeze(-1), "assigned_target": torch.zeros(t, n)}
    td = TensorDict(
        {
            "agents": {"info": {**info, "position": pos + 10}},
            "targets": {"position": torch.zeros(t, 1, 3)},
            "next": {"agents": {"info": info}, "targets": {"position": torch.zeros(t, 1, 3)}, "done": done},
        },
        batch_size=[t],
    )
    return td.unsqueeze(0)  # [worlds=1, T]


def test_phase_boundaries_by_hand(tmp_path):
    ro = _hand_rollout([[0.5, 0.2, 0.1, 0.05, 0.04], [0.6, 0.5, 0.4, 0.3, 0.3], [0.3, 0.07, 0.3, 0.3, 0.3]])
    # AUV 0: encircle from decision 1 (< 0.25), track from 3 (< 0.08); AUV 1 never (T = 5);
    # AUV 2: both at decision 1 (0.07 is inside both rings), and stays "tracking" once captured
    assert phase_boundaries(ro).tolist() == [[1, 3], [5, 5], [1, 1]]
    assert phase_boundaries(ro, encircle_radius=0.55).tolist() == [[0, 3], [1, 5], [0, 1]]
    # only the first episode counts: done after decision 1 -> T = 2, AUV 0 never tracks
    ro = _hand_rollout([[0.5, 0.2, 0.1, 0.05, 0.04]], done_at=1)
    assert phase_boundaries(ro).tolist() == [[1, 2]]
    with pytest.raises(ValueError, match="threshold < encircle_radius"):
        phase_boundaries(ro, threshold=0.3)
    with pytest.raises(ValueError, match="world must be"):
        phase_boundaries(ro, world=1)
    assert _is_png(phases_figure(ro, tmp_path / "hand.png"))  # no obstacles in this rollout


def test_phases_of_an_expert_rollout(bench, tmp_path):
    from envs import AUVTrackingEnv, PursuitExpert

    torch.manual_seed(0)
    env = AUVTrackingEnv(scenario="2v1", num_envs=2, seed=0, max_steps=130, compile_physics=False)
    ro = env.rollout(130, PursuitExpert(env), break_when_any_done=False)
    for world in range(2):
        bounds = phase_boundaries(ro, world)
        d = ro[world]["next", "agents", "info", "normalized_distance"][..., 0]  # [T, N]
        for i, (b0, b1) in enumerate(bounds.tolist()):
            assert 0 < b0 < b1 < 130  # the expert approaches, encircles and is captured in 130 decisions
            assert d[b0, i] < 0.25 and (d[:b0, i] >= 0.25).all()
            assert d[b1, i] < 0.08 and (d[:b1, i] >= 0.08).all()
    out = make_all_figures(
        dataclasses.replace(bench, studies={}), tmp_path, phases_rollout=ro, phases_note="x"
    )
    assert set(out) == {"phases_2v1"} and out["phases_2v1"].name == "phases_2v1.png"
    assert _is_png(out["phases_2v1"])


def test_tracking_world_is_the_first_where_every_auv_tracks():
    from sdamarl.benchmark.figures import tracking_world

    partial = _hand_rollout([[0.5, 0.2, 0.05], [0.6, 0.5, 0.4]])[0]  # AUV 1 never tracks
    full = _hand_rollout([[0.5, 0.1, 0.05], [0.3, 0.07, 0.05]])[0]
    ro = torch.stack([partial.detach(), full.detach(), full.detach()])
    assert tracking_world(ro) == 1
    assert tracking_world(torch.stack([partial.detach()])) is None
