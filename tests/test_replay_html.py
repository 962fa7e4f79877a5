"""The HTML replay: its content from a short expert rollout, and its rendering in headless Chromium."""

import os
import re
import shutil

import matplotlib.image
import numpy as np
import plotly.offline
import pytest
import torch
from recipe_runs import TINY, load_recipe

from envs import AUVTrackingEnv, PursuitExpert
from sdamarl.replay_html import replay_figure, replay_html, sphere_mesh

STEPS = 40
NAMES = ("AUV 0 trail", "AUV 1 trail", "target 0 trail", "AUVs", "targets", "sonar detections", "obstacles")


@pytest.fixture(scope="module")
def rollout():
    torch.set_num_threads(1)
    env = AUVTrackingEnv(scenario="2v1", num_envs=2, seed=0, max_steps=STEPS, compile_physics=False)
    return env.rollout(STEPS, PursuitExpert(env), break_when_any_done=False)


@pytest.fixture(scope="module")
def html_file(rollout, tmp_path_factory):
    # 41 states (reset + 40 decisions), 9 frames: steps 0, 5, ..., 40
    return replay_html(rollout, tmp_path_factory.mktemp("replay") / "replay.html", world=1, max_frames=9)


def _trace(frame_or_fig, name):
    return next(t for t in frame_or_fig.data if t.name == name)


def test_html_is_self_contained_with_frames_slider_and_traces(html_file):
    html = html_file.read_text()
    assert f"plotly.js v{plotly.offline.get_plotlyjs_version()}" in html  # the bundle, inlined
    assert html_file.stat().st_size > 3_000_000
    assert '<script src="http' not in html and "<script src=" not in html and "<link" not in html
    names = re.findall(r'"name":"frame-(\d+)"', html)
    assert sorted(map(int, names)) == list(range(0, STEPS + 1, 5))
    assert '"sliders":[' in html and "Plotly.addFrames" in html
    for name in NAMES:
        assert f'"name":"{name}"' in html


def test_frames_hold_the_rollout_state(rollout):
    fig = replay_figure(rollout, world=1, max_frames=9)
    assert [f.name for f in fig.frames] == [f"frame-{s}" for s in range(0, STEPS + 1, 5)]
    assert len(fig.layout.sliders[0].steps) == 9
    ro = rollout[1]
    last = fig.frames[-1]
    pos = ro["next", "agents", "info", "position"][-1].numpy()  # state after decision 40
    auvs = _trace(last, "AUVs")
    np.testing.assert_allclose(np.stack([auvs.x, auvs.y, auvs.z], -1), pos, rtol=1e-6)
    d = ro["next", "agents", "info", "distance_to_target"][-1, 0, 0].item()
    v = ro["next", "agents", "info", "velocity"][-1, 0].norm().item()
    assert auvs.text[0].startswith(f"AUV 0<br>target 0<br>distance {d:.0f} m<br>speed {v:.2f} m/s")
    np.testing.assert_allclose(_trace(fig.frames[0], "AUVs").x, ro["agents", "info", "position"][0, :, 0])
    # the trail at step 20 runs through the frame steps 0, 5, 10, 15, 20
    trail = _trace(fig.frames[4], "AUV 1 trail")
    assert len(trail.x) == 5
    assert trail.x[-1] == pytest.approx(ro["next", "agents", "info", "position"][19, 1, 0].item())
    # the 4 obstacle spheres: 16 x 9 vertices each, every one a radius from its centre
    mesh = _trace(fig, "obstacles")
    centres, radii = ro[0]["obstacles", "position"].numpy(), ro[0]["obstacles", "radius"].numpy()[:, 0]
    verts = np.stack([mesh.x, mesh.y, mesh.z], -1).reshape(4, 16 * 9, 3)
    np.testing.assert_allclose(
        np.linalg.norm(verts - centres[:, None], axis=-1), np.broadcast_to(radii[:, None], (4, 16 * 9))
    )
    assert fig.layout.scene.aspectmode == "data"


def test_detection_lines_and_tracking_markers_follow_the_flags(rollout):
    ro = rollout.clone()
    ro["agents", "info", "detected"].zero_()
    det = ro["next", "agents", "info", "detected"]
    det.zero_()
    det[1, 19, 1, 0] = 1.0  # world 1, after decision 20: AUV 1 detects target 0
    fig = replay_figure(ro, world=1, max_frames=9)
    auv = ro[1]["next", "agents", "info", "position"][19, 1].tolist()
    tgt = ro[1]["next", "targets", "position"][19, 0].tolist()
    lines = [_trace(f, "sonar detections") for f in fig.frames]
    assert [len(t.x) for t in lines] == [0, 0, 0, 0, 3, 0, 0, 0, 0]
    for c, coord in enumerate("xyz"):
        got = getattr(lines[4], coord)
        assert got[0] == pytest.approx(auv[c], abs=0.051) and got[1] == pytest.approx(tgt[c], abs=0.051)
        assert got[2] is None
    # squares while within the threshold: normalised distances start near 1 (2 km on the 2 km ring)
    norm = ro[1]["next", "agents", "info", "normalized_distance"][-1, :, 0]
    thr = float(norm.mean())  # between the two AUVs' distances: one in, one out
    fig = replay_figure(ro, world=1, threshold=thr, max_frames=9)
    want = ["square" if x < thr else "circle" for x in norm.tolist()]
    assert list(_trace(fig.frames[-1], "AUVs").marker.symbol) == want and sorted(want) == ["circle", "square"]
    assert list(_trace(fig.frames[0], "AUVs").marker.symbol) == ["circle", "circle"]


def test_bad_arguments_raise(rollout, tmp_path):
    for world in (2, -1, True):
        with pytest.raises(ValueError, match=rf"bad world {world!r}: allowed 0\.\.1"):
            replay_html(rollout, tmp_path / "x.html", world=world)
    with pytest.raises(ValueError, match="max_frames"):
        replay_figure(rollout, max_frames=1)
    with pytest.raises(ValueError, match="threshold"):
        replay_figure(rollout, threshold=0)
    with pytest.raises(ValueError, match=r"batch \[worlds, T\]"):
        replay_figure(rollout[0])
    assert not (tmp_path / "x.html").exists()


def test_sphere_mesh_counts():
    x, y, z, i, j, k = sphere_mesh(np.zeros((2, 3)), np.array([1.0, 2.0]), n_lon=4, n_lat=3)
    assert len(x) == 24 and len(i) == 32  # 2 x (3 rings x 4), 2 x (2 bands x 4 quads x 2)
    assert max(max(i), max(j), max(k)) == 23
    np.testing.assert_allclose(np.linalg.norm(np.stack([x, y, z], -1), axis=-1), [1.0] * 12 + [2.0] * 12)


# ---------------------------------------------------------------------------------- headless browser
WEBGL_ARGS = [
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--no-sandbox",
]


def _unavailable(reason: str):
    """Skip locally; on CI (``CI=true``, where the browser is installed) fail instead."""
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (CI installs it: apt-get install chromium; pip install playwright)")
    pytest.skip(
        f"{reason}: install it with `apt-get install chromium` (or set CHROMIUM_PATH), and playwright"
    )


def _chromium() -> str:
    path = os.environ.get("CHROMIUM_PATH") or shutil.which("chromium") or shutil.which("chromium-browser")
    if not path:
        _unavailable("no Chromium found (CHROMIUM_PATH or `chromium` on PATH)")
    return path


def test_replay_renders_in_headless_chromium(html_file, rollout, tmp_path):
    executable = _chromium()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("python package playwright missing")
    errors: list[str] = []
    fetched: list[str] = []  # every URL the page asks for: only the file itself (and data:/blob:)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=executable, args=WEBGL_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1000, "height": 750})
            page.on("request", lambda r: fetched.append(r.url))
            page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
            page.on("console", lambda m: errors.append(f"console: {m.text}") if m.type == "error" else None)
            page.goto(html_file.resolve().as_uri())
            if not page.evaluate("() => !!document.createElement('canvas').getContext('webgl')"):
                _unavailable(f"WebGL cannot start in headless Chromium ({executable}, flags {WEBGL_ARGS})")
            page.wait_for_selector(".js-plotly-plot .gl-container canvas", timeout=15_000)
            shown = page.evaluate(
                """() => { const gd = document.getElementById('replay');
                const c = gd.querySelector('.gl-container canvas');
                return {w: c.width, h: c.height, scene: !!gd._fullLayout.scene._scene,
                        sliders: document.querySelectorAll('.slider-container').length,
                        names: gd.data.map(d => d.name)}; }"""
            )
            assert shown["w"] > 0 and shown["h"] > 0 and shown["scene"], shown
            assert shown["sliders"] == 1 and shown["names"] == list(NAMES)
            read = (
                "() => ['x','y','z'].map(c => Array.from(document.getElementById('replay')._fullData[3][c]))"
            )
            before = np.array(page.evaluate(read)).T
            page.evaluate(
                "() => Plotly.animate('replay', ['frame-40'], "
                "{mode: 'immediate', frame: {duration: 0, redraw: true}, transition: {duration: 0}})"
            )
            after = np.array(page.evaluate(read)).T
            shot = tmp_path / "replay.png"
            box = page.locator(".gl-container canvas").first.bounding_box()
            page.screenshot(path=str(shot))
        finally:
            browser.close()
    assert errors == []
    assert [u for u in fetched if not u.startswith(("data:", "blob:"))] == [html_file.resolve().as_uri()]
    np.testing.assert_allclose(before, rollout[1]["agents", "info", "position"][0].numpy(), rtol=1e-6)
    np.testing.assert_allclose(after, rollout[1]["next", "agents", "info", "position"][-1].numpy(), rtol=1e-6)
    assert np.abs(after - before).max() > 100  # the AUVs flew: 40 decisions of 8 s at ~2.4 m/s
    pixels = matplotlib.image.imread(shot)
    assert pixels.var() > 0
    # the middle of the 3-D scene (drawn by WebGL only: no legend, title or slider there) is not blank
    x0, y0 = int(box["x"] + box["width"] * 0.3), int(box["y"] + box["height"] * 0.3)
    middle = pixels[y0 : y0 + int(box["height"] * 0.4), x0 : x0 + int(box["width"] * 0.4), :3]
    assert middle.reshape(-1, 3).std(0).max() > 0.01


# ---------------------------------------------------------------------------------- the recipe
def test_recipe_replays_a_trained_run_and_the_scripted_policies(tmp_path):
    train, replay = load_recipe("mappo"), load_recipe("replay")
    short = ["collector.total_frames=80", "eval.interval=80", "checkpoint.interval=80"]
    train.main([*TINY, *short, f"out_dir={tmp_path / 'run'}"])  # 4 worlds of 20-decision episodes
    path = replay.main([f"run={tmp_path / 'run'}", "episodes=2", "world=1", "max_frames=5", "threads=1"])
    html = path.read_text()
    assert path == tmp_path / "run" / "replay.html"
    assert sorted(map(int, re.findall(r'"name":"frame-(\d+)"', html))) == [0, 5, 10, 15, 20]
    assert "mappo@80 frames, 2v1, world 1" in html
    out = replay.main(
        ["policy=random", "scenario=4v2", "episodes=1", "env.max_steps=6", f"out={tmp_path / 'r.html'}"]
    )
    assert out == tmp_path / "r.html"
    assert (
        len(re.findall(r'"name":"frame-\d+"', out.read_text())) == 7
        and '"name":"AUV 3 trail"' in out.read_text()
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        ([], "exactly one of run="),
        (["run=x", "policy=expert"], "exactly one of run="),
        (["policy=greedy"], "bad value for 'policy': 'greedy'"),
        (["policy=expert", "colour=red"], "unknown key 'colour'"),
        (["policy=expert", "episodes=2", "world=2"], r"bad value for 'world': 2; allowed: 0\.\.1"),
        (["policy=expert", "max_frames=1"], "bad value for 'max_frames'"),
        (["run=x", "scenario=4v2"], "scenario= is for policy="),
        (["policy"], "key=value"),
    ],
)
def test_recipe_rejects_bad_arguments(argv, message):
    with pytest.raises(ValueError, match=message):
        load_recipe("replay").parse(argv)
