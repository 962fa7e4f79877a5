"""Evaluation videos (``sdamarl/video.py``): one frame per decision, the file, the loggers, the
recipes' ``eval.video``, and that filming changes no result."""

import io
import json
import warnings

import imageio_ffmpeg
import numpy as np
import pytest
import torch
from PIL import Image
from torchrl.record.loggers import CSVLogger, TensorboardLogger

from envs import AUVTrackingEnv, PursuitExpert
from sdamarl import video
from sdamarl.evaluation import evaluate
from sdamarl.loggers import MultiLogger
from sdamarl.video import VIDEO_TAG, EvalFilm, gif_bytes, write_video
from tests.recipe_runs import TINY, load_recipe

STEPS = 12


def _env(num_envs: int = 2) -> AUVTrackingEnv:
    return AUVTrackingEnv(scenario="2v1", num_envs=num_envs, seed=0, max_steps=STEPS, compile_physics=False)


def _gif_frames(data: bytes) -> list[np.ndarray]:
    img = Image.open(io.BytesIO(data))
    frames = []
    for k in range(img.n_frames):
        img.seek(k)
        frames.append(np.asarray(img.convert("RGB")))
    return frames


@pytest.fixture(scope="module")
def filmed(tmp_path_factory):
    """A filmed evaluation of the expert: the film, its metrics, the video file."""
    env = _env()
    film = EvalFilm(env, tmp_path_factory.mktemp("run") / "videos", fps=10)
    metrics = evaluate(film.wrap(PursuitExpert(env)), env, seed=5)
    frames = [np.asarray(f.convert("RGB")) for f in film.frames]
    path = film.publish(None, step=240)
    return {"env": env, "metrics": metrics, "frames": frames, "path": path}


def test_the_video_of_a_short_evaluation_has_one_frame_per_decision(filmed):
    path = filmed["path"]
    assert path.name == "eval_000000240.mp4" and path.exists()
    assert imageio_ffmpeg.count_frames_and_secs(str(path)) == (STEPS, STEPS / 10)
    assert len(filmed["frames"]) == STEPS


def test_frame_k_shows_the_world_as_decision_k_is_taken(filmed):
    env = _env()
    env.set_seed(5)  # evaluate reseeds, then resets: the same worlds
    env.reset()
    assert np.array_equal(filmed["frames"][0], env.render())  # the palette frame is exact
    assert not np.array_equal(filmed["frames"][0], filmed["frames"][-1])


def test_filming_returns_the_metrics_of_an_unfilmed_evaluation(filmed):
    env = _env()
    plain = evaluate(PursuitExpert(env), env, seed=5)
    assert plain == filmed["metrics"]


def test_without_an_encoder_the_video_is_a_gif_with_the_same_frames(filmed, tmp_path, monkeypatch):
    monkeypatch.setattr(video, "mp4_available", lambda: False)
    path = write_video(filmed["frames"], tmp_path / "eval.mp4", fps=10)
    assert path.name == "eval.gif" and not (tmp_path / "eval.mp4").exists()
    back = _gif_frames(path.read_bytes())
    assert len(back) == STEPS
    assert all(np.array_equal(a, b) for a, b in zip(back, filmed["frames"]))
    assert Image.open(path).info["duration"] == 100  # ms per frame at 10 fps


def test_the_loggers_receive_the_video(filmed, tmp_path):
    frames = filmed["frames"]
    film = EvalFilm(filmed["env"], tmp_path / "videos", fps=10)
    film.frames = [video._palette(f) for f in frames]

    class Broken:  # a backend that fails: warned about, disabled, the others still get the video
        pass

    csv = CSVLogger("run", log_dir=str(tmp_path / "logs"))
    tb = TensorboardLogger("run", log_dir=str(tmp_path / "logs"))
    logger = MultiLogger({"csv": csv, "tensorboard": tb})
    broken = type("TensorboardLogger", (), {"experiment": Broken()})()
    logger.loggers.insert(0, broken)
    logger.names.insert(0, "broken")
    with pytest.warns(RuntimeWarning, match="'broken' failed in log_video"):
        path = film.publish(logger, step=7)
    assert path.exists() and film.frames == []
    tb.experiment.flush()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tb.experiment.log_dir), size_guidance={"images": 0})
    events.Reload()
    (image,) = events.Images(VIDEO_TAG)
    assert (image.step, image.width, image.height) == (7, 640, 480)
    back = _gif_frames(image.encoded_image_string)  # what TensorBoard shows: an animated GIF
    assert len(back) == STEPS and np.array_equal(back[3], frames[3])
    assert list((tmp_path / "logs").rglob("*.pt")) == []  # CSV: no video tensor dump


def test_wandb_offline_receives_the_video_file(filmed, tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    from torchrl.record.loggers.wandb import WandbLogger

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    lg = WandbLogger("run", offline=True, save_dir=str(tmp_path), project="test")
    try:
        film = EvalFilm(filmed["env"], tmp_path / "videos", fps=10)
        film.frames = [video._palette(f) for f in filmed["frames"]]
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # a failing backend would warn
            film.publish(MultiLogger({"wandb": lg}), step=3)
        media = list(tmp_path.rglob("media/videos/**/*.mp4"))
        assert len(media) == 1
        assert imageio_ffmpeg.count_frames_and_secs(str(media[0]))[0] == STEPS
    finally:
        lg.experiment.finish()


def test_a_video_that_cannot_be_written_warns_and_the_run_goes_on(filmed, tmp_path):
    (tmp_path / "videos").write_text("a file where the folder should be")
    film = EvalFilm(filmed["env"], tmp_path / "videos", fps=10)
    film.frames = [video._palette(f) for f in filmed["frames"]]
    with pytest.warns(RuntimeWarning, match="evaluation video at step 4 not written"):
        assert film.publish(None, step=4) is None
    assert film.frames == []


def test_gif_encoding_and_video_files_refuse_bad_input(tmp_path):
    frame = np.zeros((32, 32, 3), np.uint8)
    with pytest.raises(ValueError, match="no frames"):
        gif_bytes([], 10)
    with pytest.raises(ValueError, match=r"suffix must be '\.mp4' or '\.gif'"):
        write_video([frame], tmp_path / "v.avi", 10)
    with pytest.raises(ValueError, match="fps=0 is not allowed"):
        write_video([frame], tmp_path / "v.mp4", 0)
    with pytest.raises(ValueError, match="frame of shape"):
        write_video([frame, np.zeros((16, 32, 3), np.uint8)], tmp_path / "v.mp4", 10)


def test_film_config_errors_name_the_bad_value(tmp_path):
    env = _env()
    assert EvalFilm.from_config({"video": False}, env, tmp_path) is None
    assert EvalFilm.from_config({}, env, tmp_path) is None  # a run from before eval.video
    with pytest.raises(ValueError, match=r"'eval\.video': 'yes'; allowed: true or false"):
        EvalFilm.from_config({"video": "yes"}, env, tmp_path)
    with pytest.raises(ValueError, match=r"'eval\.video_fps': 0"):
        EvalFilm.from_config({"video": True, "video_fps": 0}, env, tmp_path)
    with pytest.raises(ValueError, match=r"world=2 is not allowed: an integer in \[0, 1\]"):
        EvalFilm(env, tmp_path, world=2)


def test_a_recipe_with_eval_video_films_its_evaluation(tmp_path):
    out = tmp_path / "run"
    load_recipe("maddpg").main([*TINY, f"out_dir={out}", "eval.video=true", "collector.total_frames=200"])
    (path,) = (out / "videos").iterdir()  # one evaluation, at the end (200 frames)
    assert path.name == "eval_000000200.mp4"
    assert imageio_ffmpeg.count_frames_and_secs(str(path))[0] == 20  # env.max_steps=20


def test_filming_draws_no_global_random_number():
    env = _env()
    torch.manual_seed(0)
    evaluate(PursuitExpert(env), env, seed=5)
    plain = torch.random.get_rng_state()
    torch.manual_seed(0)
    evaluate(EvalFilm(env, "unused").wrap(PursuitExpert(env)), env, seed=5)
    assert torch.equal(torch.random.get_rng_state(), plain)


@pytest.mark.slow
def test_a_recipe_gives_the_same_results_with_and_without_eval_video(tmp_path):
    mod = load_recipe("maddpg")
    runs = {}
    for flag in ("true", "false"):
        runs[flag] = tmp_path / flag
        mod.main([*TINY, f"out_dir={runs[flag]}", f"eval.video={flag}"])
    on, off = runs["true"], runs["false"]
    videos = sorted((on / "videos").iterdir())
    assert [v.name for v in videos] == ["eval_000000200.mp4", "eval_000000400.mp4"]  # eval.interval=200
    assert not (off / "videos").exists()

    def curve(run):
        entries = json.loads((run / "curve.json").read_text())
        return [{k: v for k, v in e.items() if k != "wall_s"} for e in entries]

    assert curve(on) == curve(off)
    a = torch.load(on / "checkpoint.pt", weights_only=False)
    b = torch.load(off / "checkpoint.pt", weights_only=False)
    assert _equal(a["learner"], b["learner"]) and _equal(a["rng"], b["rng"])


def _equal(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    return a == b


def test_film_recipe_films_a_scripted_policy_and_writes_one_frame_as_png(tmp_path):
    film = load_recipe("film")
    out, png = tmp_path / "film.mp4", tmp_path / "frame.png"
    world = ["scenario=2v1", "env.max_steps=6", "env.compile_physics=false"]
    written = film.main(["policy=expert", *world, f"out={out}", f"png={png}", "frame=5", "focus=1"])
    assert written == [out, png]
    assert imageio_ffmpeg.count_frames_and_secs(str(out))[0] == 6
    frame = np.asarray(Image.open(png).convert("RGB"))
    assert frame.shape == (480, 640, 3)
    with pytest.raises(ValueError, match=r"bad value for 'frame': 6; allowed: 0\.\.5"):
        film.main(["policy=random", "env.max_steps=6", f"out={out}", f"png={png}", "frame=6"])
    with pytest.raises(ValueError, match="give exactly one of run="):
        film.main([])
