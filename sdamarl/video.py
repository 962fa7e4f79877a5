"""Evaluation videos: film one world of an evaluation, write the file, show it on the dashboards.

    film = EvalFilm.from_config(cfg.eval, eval_env, run_folder)   # None when eval.video is false
    metrics = evaluate(film.wrap(policy), eval_env, seed)          # the evaluation, filmed
    path = film.publish(logger, step=frames)                       # videos/eval_<frames>.mp4 + loggers

:class:`EvalFilm` wraps the evaluation policy: before each decision it renders world ``world``
(``env.render``, :mod:`envs.render`) and keeps the frame, so a ``max_steps``-decision evaluation
gives ``max_steps`` frames, frame ``k`` showing the world as decision ``k`` is taken. Rendering reads
the world and draws no random number, so a filmed evaluation returns exactly the metrics of an
unfilmed one, and the run does not change.

:meth:`EvalFilm.publish` writes ``<run>/videos/eval_<frames>.mp4`` (H.264 through imageio-ffmpeg's
bundled ffmpeg; ``.gif`` where it is not installed) and sends the video to every active backend of a
:class:`sdamarl.loggers.MultiLogger`:

- TensorBoard: an animated GIF image summary under ``eval/video``, what ``SummaryWriter.add_video``
  writes (Images tab), written here directly because ``add_video`` needs moviepy 1.x;
- W&B (offline too): ``wandb.Video`` of the written file under ``eval/video`` (media panel), the
  payload TorchRL's ``WandbLogger.log_video`` sends, from the file (no moviepy);
- CSV: nothing (the file is in the run folder).
"""

from __future__ import annotations

import importlib.util
import io
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from envs.render import PALETTE

__all__ = ["VIDEO_TAG", "EvalFilm", "gif_bytes", "log_video", "mp4_available", "write_video"]

#: The name of the video on every dashboard.
VIDEO_TAG = "eval/video"

_PALETTE_IMAGE = Image.new("P", (1, 1))
_PALETTE_IMAGE.putpalette([c for rgb in PALETTE for c in rgb] + [0] * (768 - 3 * len(PALETTE)))


def mp4_available() -> bool:
    """Whether an H.264 encoder is installed (imageio-ffmpeg ships its own ffmpeg)."""
    return importlib.util.find_spec("imageio_ffmpeg") is not None


def _palette(frame: np.ndarray | Image.Image) -> Image.Image:
    """An RGB frame as a palette image: exact for the renderer's colours (no dithering)."""
    if isinstance(frame, Image.Image) and frame.mode == "P":
        return frame
    img = frame if isinstance(frame, Image.Image) else Image.fromarray(np.asarray(frame, dtype=np.uint8))
    return img.convert("RGB").quantize(palette=_PALETTE_IMAGE, dither=Image.Dither.NONE)


def gif_bytes(frames: Sequence[np.ndarray | Image.Image], fps: float) -> bytes:
    """An animated GIF of ``frames`` (``H x W x 3`` uint8 arrays or PIL images), looping."""
    if not frames:
        raise ValueError("no frames to encode: film at least one decision")
    images = [_palette(f) for f in frames]
    buf = io.BytesIO()
    duration = max(20, round(1000 / fps))  # ms per frame; browsers slow faster GIFs down
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0)
    return buf.getvalue()


def write_video(frames: Sequence[np.ndarray | Image.Image], path: str | Path, fps: float) -> Path:
    """Write ``frames`` to ``path`` (``.mp4``, or ``.gif``); an ``.mp4`` becomes a ``.gif`` beside it
    where no encoder is installed. Returns the path written."""
    path = Path(path)
    if path.suffix not in (".mp4", ".gif"):
        raise ValueError(f"video file {path.name!r}: the suffix must be '.mp4' or '.gif'")
    if not frames:
        raise ValueError("no frames to encode: film at least one decision")
    if not fps > 0:
        raise ValueError(f"fps={fps!r} is not allowed: a positive number of frames per second")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".mp4" and not mp4_available():
        path = path.with_suffix(".gif")
    if path.suffix == ".gif":
        path.write_bytes(gif_bytes(frames, fps))
        return path
    import imageio_ffmpeg

    first = np.asarray(_rgb(frames[0]))
    h, w = first.shape[:2]
    writer = imageio_ffmpeg.write_frames(
        str(path),
        (w, h),
        fps=fps,
        codec="libx264",
        pix_fmt_in="rgb24",
        macro_block_size=16,
        ffmpeg_log_level="error",
        output_params=["-preset", "ultrafast", "-threads", "1"],  # about 1.5 ms a frame on one core
    )
    writer.send(None)
    for frame in frames:
        rgb = _rgb(frame)
        if rgb.shape[:2] != (h, w):
            raise ValueError(f"frame of shape {rgb.shape} in a video of {h} x {w} frames")
        writer.send(np.ascontiguousarray(rgb))
    writer.close()
    return path


def _rgb(frame: np.ndarray | Image.Image) -> np.ndarray:
    return np.asarray(frame.convert("RGB")) if isinstance(frame, Image.Image) else np.asarray(frame, np.uint8)


class _Filming(TensorDictModuleBase):
    """``policy`` that renders ``world`` of ``env`` before acting (see :class:`EvalFilm`)."""

    def __init__(self, policy: Any, film: EvalFilm):
        super().__init__()
        self.policy = policy
        self.film = film
        self.in_keys = list(getattr(policy, "in_keys", []))
        self.out_keys = list(getattr(policy, "out_keys", []))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.film.shoot()
        return self.policy(tensordict)


class EvalFilm:
    """Films world ``world`` of ``env`` while a policy acts in it; writes and logs the video.

    Args:
        env: the evaluation env (an :class:`envs.AUVTrackingEnv`, or anything with VMAS's
            ``render(mode="rgb_array", env_index=...)``).
        folder: where the videos go (``<run>/videos``).
        fps: frames per second of the video (a frame per decision).
        world: the world filmed (``env_index`` of ``render``).
        focus: an AUV to follow (``agent_index_focus`` of ``render``), or ``None``: the whole scene.
    """

    def __init__(
        self, env: Any, folder: str | Path, fps: float = 20.0, world: int = 0, focus: int | None = None
    ):
        if not fps > 0:
            raise ValueError(f"bad value for 'eval.video_fps': {fps!r}; allowed: a positive number")
        num_envs = int(getattr(env, "num_envs", 1))
        if isinstance(world, bool) or not isinstance(world, int) or not 0 <= world < num_envs:
            raise ValueError(f"world={world!r} is not allowed: an integer in [0, {num_envs - 1}]")
        self.env, self.folder, self.fps, self.world, self.focus = env, Path(folder), float(fps), world, focus
        self.frames: list[Image.Image] = []

    @classmethod
    def from_config(cls, eval_cfg: Mapping[str, Any], env: Any, run_folder: str | Path) -> EvalFilm | None:
        """The film of a recipe's ``eval`` section (``video``, ``video_fps``); ``None`` when
        ``eval.video`` is false."""
        video = eval_cfg.get("video", False)
        if not isinstance(video, bool):
            raise ValueError(f"bad value for 'eval.video': {video!r}; allowed: true or false")
        if not video:
            return None
        return cls(env, Path(run_folder) / "videos", fps=eval_cfg.get("video_fps", 20.0))

    def wrap(self, policy: Any) -> TensorDictModuleBase:
        """``policy``, filming a frame before each of its decisions (from a fresh film)."""
        self.frames = []
        return _Filming(policy, self)

    def shoot(self) -> None:
        """Render the filmed world now and keep the frame (as a palette image: a third of the memory)."""
        if hasattr(self.env, "render_image"):  # AUVTrackingEnv: the palette frame itself
            self.frames.append(self.env.render_image(self.world, self.focus))
            return
        frame = self.env.render(mode="rgb_array", env_index=self.world, agent_index_focus=self.focus)
        self.frames.append(_palette(frame))

    def publish(self, logger: Any = None, step: int = 0) -> Path | None:
        """Write ``videos/eval_<step>.mp4`` (``.gif`` without an encoder) and send it to ``logger``
        (a :class:`sdamarl.loggers.MultiLogger`); returns the file. Frees the frames.

        A video that cannot be written (disk full, a broken encoder) is a ``RuntimeWarning`` and
        ``None``, not the end of the run; a logger backend that fails is disabled by the logger."""
        frames, self.frames = self.frames, []
        try:
            path = write_video(frames, self.folder / f"eval_{int(step):09d}.mp4", self.fps)
        except (OSError, RuntimeError) as err:
            warnings.warn(
                f"evaluation video at step {step} not written ({type(err).__name__}: {err})",
                RuntimeWarning,
                stacklevel=2,
            )
            return None
        if logger is not None:
            log_video(logger, frames, path, step, self.fps)
        return path


def log_video(logger: Any, frames: Sequence[Image.Image], path: Path, step: int, fps: float) -> None:
    """``frames`` (written to ``path``) on every active backend of ``logger`` (a MultiLogger)."""
    gif: list[bytes] = []  # encoded once, for the TensorBoard backends

    def send(name: str, backend: Any) -> None:
        kind = type(backend).__name__
        if kind == "TensorboardLogger":
            if not gif:
                gif.append(gif_bytes(frames, fps))
            _tensorboard_gif(backend.experiment, VIDEO_TAG, gif[0], frames[0].size, step)
        elif kind == "WandbLogger":
            import wandb

            video = wandb.Video(str(path), format=path.suffix[1:])
            backend._log_payload({VIDEO_TAG: video}, step=step)  # as WandbLogger.log_video does
        # CSVLogger and others: the file in the run folder is the record

    logger.each("log_video", send)


def _tensorboard_gif(writer: Any, tag: str, gif: bytes, size: tuple[int, int], step: int) -> None:
    """What ``SummaryWriter.add_video`` writes: an image summary holding an animated GIF."""
    from torch.utils.tensorboard.summary import Summary

    w, h = size
    image = Summary.Image(height=h, width=w, colorspace=3, encoded_image_string=gif)
    writer._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)
