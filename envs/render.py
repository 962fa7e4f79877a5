"""Frames of one world: a top-down view with depth as colour, a side strip and a legend.

:class:`Renderer` draws what :meth:`envs.AUVTrackingEnv.render` returns, an ``H x W x 3`` uint8
frame (:data:`HEIGHT` x :data:`WIDTH`) of one world, with PIL's ``ImageDraw`` on a palette image
(no figure per frame: 2-4 ms a frame on one core, ``recipes/bench_render.py``), and keeps each
world's paths from the frames drawn since its last reset:

- **top view** (left, :data:`TOP` x :data:`TOP` px, north up, equal scale on both axes): the current
  as arrows on a grid, the AUVs' and targets' paths so far, obstacles (grey discs, outlined in the
  colour of their depth), targets (diamonds) with their tracking rings (radius
  ``reward.tracking_margin``; green while an AUV assigned to the target is inside), AUVs (discs) with
  a velocity tick, each AUV's line to its assigned target (solid yellow: its own sonar detects it;
  dotted grey: it follows the coordinator's track). AUVs and targets are filled with the colour of
  their depth. A detected target has a yellow outline; one no AUV detects is drawn hollow. AUV and
  target markers outside the view are pinned to its edge.
- **side strip** (below, same horizontal axis): x against depth, from the surface to the seabed.
- **legend** (right): step and time, AUVs within the tracking margin, targets detected, the depth
  scale, the symbols, the current's scale.

The default view follows the targets' centroid and spans ``VIEW_SPAN`` ring radii (5.2 km: the AUVs
start 2 km out); ``agent_index_focus=i`` centres it on AUV ``i`` and spans ``FOCUS_SPAN`` tracking
margins (800 m). Rendering reads the world state only: it draws no random number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from PIL import Image, ImageDraw, ImageFont

if TYPE_CHECKING:
    from envs.auv_tracking import AUVTrackingEnv

__all__ = ["FOCUS_SPAN", "HEIGHT", "STRIP", "TOP", "VIEW_SPAN", "WIDTH", "Renderer", "View"]

WIDTH, HEIGHT = 640, 480  # frame size (px); both multiples of 16, as video encoders like
TOP = 384  # the top view is TOP x TOP px at the top left
STRIP = HEIGHT - TOP  # the side strip below it
VIEW_SPAN = 2.6  # default top view: +-1.3 ring radii around the origin
FOCUS_SPAN = 10.0  # agent_index_focus: +-5 tracking margins around the AUV
SURFACE_ROW = TOP + 6  # side strip: the sea surface ...
SEABED_ROW = HEIGHT - 10  # ... and the seabed
CURRENT_STEP = 48  # px between current arrows (650 m in the default view)
DEPTH_LEVELS = 32  # colours of the depth scale

# palette (the frame is a "P" image: drawing and GIF encoding need no colour quantisation)
_COLOURS = {
    "panel": (20, 24, 32),
    "water": (12, 34, 64),
    "grid": (26, 54, 88),
    "current": (52, 88, 128),
    "trail": (120, 140, 170),
    "target_trail": (170, 120, 60),
    "text": (232, 232, 232),
    "dim": (150, 156, 166),
    "sky": (40, 52, 70),
    "surface": (170, 210, 240),
    "seabed": (122, 100, 62),
    "obstacle": (88, 84, 80),
    "ring": (200, 200, 200),
    "tracked": (80, 230, 120),
    "detected": (255, 214, 40),
    "auv_edge": (255, 255, 255),
    "focus": (255, 110, 200),
}
_VIRIDIS = ((68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37))
_NAMES = list(_COLOURS)
C = {name: i for i, name in enumerate(_NAMES)}  # palette index of each named colour
DEPTH0 = len(_NAMES)  # palette indices DEPTH0 .. DEPTH0 + DEPTH_LEVELS - 1: surface -> seabed


def _depth_ramp(levels: int) -> list[tuple[int, int, int]]:
    """``levels`` colours from the surface (bright yellow) to the seabed (dark purple), viridis."""
    anchors = np.array(_VIRIDIS[::-1], dtype=float)
    s = np.linspace(0, len(anchors) - 1, levels)
    lo = np.floor(s).astype(int).clip(0, len(anchors) - 2)
    f = (s - lo)[:, None]
    rgb = anchors[lo] * (1 - f) + anchors[lo + 1] * f
    return [tuple(round(float(c)) for c in row) for row in rgb]


PALETTE: list[tuple[int, int, int]] = [*_COLOURS.values(), *_depth_ramp(DEPTH_LEVELS)]
_FLAT_PALETTE = [c for rgb in PALETTE for c in rgb] + [0] * (768 - 3 * len(PALETTE))


@dataclass(frozen=True)
class View:
    """The top view's window: centre (m) and half-width (m); the side strip shares its x axis."""

    centre_x: float
    centre_y: float
    half_width: float
    seabed_depth: float

    @property
    def metres_per_pixel(self) -> float:
        return 2 * self.half_width / TOP

    @property
    def depth_per_pixel(self) -> float:
        return self.seabed_depth / (SEABED_ROW - SURFACE_ROW)

    def top(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Top-view pixel (column, row) of world ``(x, y)`` (m), north up."""
        mpp = self.metres_per_pixel
        return (x - self.centre_x) / mpp + TOP / 2, TOP / 2 - (y - self.centre_y) / mpp

    def side(self, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Side-strip pixel (column, row) of world ``(x, z)`` (m, z up, surface at 0)."""
        return (x - self.centre_x) / self.metres_per_pixel + TOP / 2, SURFACE_ROW - z / self.depth_per_pixel


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size)  # Pillow >= 10.1 with FreeType
    except TypeError:  # older Pillow or no FreeType: the fixed bitmap font
        return ImageFont.load_default()


class Renderer:
    """Draws frames of the worlds of one :class:`envs.AUVTrackingEnv` (see the module doc).

    ``frame(env_index, agent_index_focus)`` returns a PIL ``"P"`` image (palette :data:`PALETTE`),
    ``rgb(...)`` the ``HEIGHT x WIDTH x 3`` uint8 array. Arguments are checked by the env's
    ``render``.
    """

    def __init__(self, env: AUVTrackingEnv):
        self.env = env
        cfg = env.cfg
        self.seabed = cfg.seabed_depth
        self.margin = cfg.reward.tracking_margin
        self.half_width = VIEW_SPAN * cfg.ring_radius / 2  # default view (m)
        self._trails: dict[int, tuple[list, list, list]] = {}  # per world: steps, AUV and target xy
        self._text_cache: dict[tuple, Image.Image] = {}
        self.font = _font(12)
        self.small = _font(10)
        # current arrows: a grid of pixel centres over the top view; full length at the peak speed
        g = np.arange(CURRENT_STEP / 2, TOP, CURRENT_STEP)
        self.grid_col, self.grid_row = (a.ravel() for a in np.meshgrid(g, g))
        self.arrow_scale = 0.8 * CURRENT_STEP / max(env.max_current_speed, 1e-9)  # px per m/s
        self.base = self._base()
        self.strip_base = self._strip_base()

    # ------------------------------------------------------------------ static parts
    def _base(self) -> Image.Image:
        """The parts that never change: panel background, side strip frame, legend, depth scale."""
        img = Image.new("P", (WIDTH, HEIGHT), C["panel"])
        img.putpalette(_FLAT_PALETTE)
        d = ImageDraw.Draw(img)
        # legend: depth scale
        x0 = TOP + 12
        env = self.env
        d.text((x0, 8), f"AUV tracking {env.scenario}", C["text"], self.font)
        top, bottom = 112, 262
        d.text((x0, top - 18), "depth (colour)", C["text"], self.font)
        for k in range(DEPTH_LEVELS):
            y0 = top + (bottom - top) * k / DEPTH_LEVELS
            y1 = top + (bottom - top) * (k + 1) / DEPTH_LEVELS
            d.rectangle((x0, y0, x0 + 14, y1), fill=DEPTH0 + k)
        for frac in (0.0, 0.25, 0.5, 0.75, 1.0):
            y = top + (bottom - top) * frac
            label = f"{frac * self.seabed:.0f} m" + (" seabed" if frac == 1.0 else "")
            d.line((x0 + 15, y, x0 + 19, y), fill=C["text"])
            d.text((x0 + 23, y - 6), label, C["dim"], self.small)
        # legend: symbols
        y = 282
        lx = x0 + 8
        d.ellipse((lx - 4, y - 4, lx + 4, y + 4), fill=DEPTH0 + 12, outline=C["auv_edge"])
        d.text((x0 + 24, y - 7), "AUV (tick: velocity)", C["text"], self.small)
        y += 18
        _diamond(d, lx, y, 5, DEPTH0 + 12, C["detected"], 2)
        d.text((x0 + 24, y - 7), "target, detected by sonar", C["text"], self.small)
        y += 18
        _diamond(d, lx, y, 5, None, DEPTH0 + 12, 2)
        d.text((x0 + 24, y - 7), "target, not detected", C["text"], self.small)
        y += 18
        d.ellipse((lx - 7, y - 7, lx + 7, y + 7), outline=C["tracked"])
        d.text((x0 + 24, y - 7), f"tracking ring {self.margin:.0f} m (green:", C["text"], self.small)
        d.text((x0 + 24, y + 5), "an AUV inside)", C["text"], self.small)
        y += 26
        d.line((lx - 8, y, lx + 8, y), fill=C["detected"])
        d.text((x0 + 24, y - 7), "sonar lock on own target", C["text"], self.small)
        y += 16
        _dotted(d, lx - 8, y, lx + 8, y, C["dim"])
        d.text((x0 + 24, y - 7), "coordinator track", C["text"], self.small)
        y += 18
        d.ellipse((lx - 6, y - 6, lx + 6, y + 6), fill=C["obstacle"], outline=DEPTH0 + 12)
        d.text((x0 + 24, y - 7), "obstacle", C["text"], self.small)
        y += 18
        ref = 0.25  # m/s
        _arrow(d, lx - 6, y, lx - 6 + ref * self.arrow_scale, y, C["current"])
        d.text(
            (x0 + 24, y - 7), f"current {ref} m/s (peak {env.max_current_speed:.2f})", C["text"], self.small
        )
        return img

    def _strip_base(self) -> Image.Image:
        """The side strip's background: sky, water, surface, depth lines every 100 m, seabed band."""
        img = Image.new("P", (TOP, STRIP), C["water"])
        img.putpalette(_FLAT_PALETTE)
        d = ImageDraw.Draw(img)
        surface, seabed = SURFACE_ROW - TOP, SEABED_ROW - TOP
        d.rectangle((0, 0, TOP - 1, surface), fill=C["sky"])
        dpp = self.seabed / (seabed - surface)
        for depth in range(100, int(self.seabed), 100):
            d.line((0, surface + depth / dpp, TOP - 1, surface + depth / dpp), fill=C["grid"])
        d.rectangle((0, seabed, TOP - 1, STRIP - 1), fill=C["seabed"])
        d.line((0, surface, TOP - 1, surface), fill=C["surface"])
        d.text((4, seabed - 13), f"side view (x, depth); seabed {self.seabed:.0f} m", C["dim"], self.small)
        return img

    # ------------------------------------------------------------------ one frame
    def view(self, env_index: int, agent_index_focus: int | None) -> View:
        """The default window follows the targets' centroid; a focus window follows the AUV."""
        st = self.env._state
        if agent_index_focus is None:
            x, y = st["tgt_pos"][env_index, :, :2].mean(0).tolist()
            return View(x, y, self.half_width, self.seabed)
        x, y = st["pos"][env_index, agent_index_focus, :2].tolist()
        return View(x, y, FOCUS_SPAN * self.margin / 2, self.seabed)

    def _world(self, i: int) -> dict[str, np.ndarray]:
        """World ``i``'s state as numpy arrays (one device-to-host copy per entry)."""
        env, st = self.env, self.env._state
        n, t = env.n_agents, env.n_targets
        out = {
            "pos": st["pos"][i],
            "vel": st["vel"][i],
            "tgt_pos": st["tgt_pos"][i],
            "assigned": st["assigned"][i],
            "step": st["step"][i],
        }
        det = st.get("detected")
        out["detected"] = det[i] if det is not None else torch.zeros(n, t, dtype=torch.bool)
        if env.n_obstacles:
            out["obs_centre"], out["obs_radius"] = st["obs_centre"][i], st["obs_radius"][i]
        return {k: v.detach().cpu().numpy() for k, v in out.items()}

    def _current(self, i: int, view: View) -> tuple[np.ndarray, np.ndarray]:
        """The horizontal current (m/s) at the arrow grid of ``view`` in world ``i``."""
        env, st = self.env, self.env._state
        mpp = view.metres_per_pixel
        x = view.centre_x + (self.grid_col - TOP / 2) * mpp
        y = view.centre_y + (TOP / 2 - self.grid_row) * mpp
        if env.cfg.current_strength == 0:
            return np.zeros_like(x), np.zeros_like(y)
        dev = env.device
        xt = torch.as_tensor(x, dtype=torch.float32, device=dev).unsqueeze(0)
        yt = torch.as_tensor(y, dtype=torch.float32, device=dev).unsqueeze(0)
        u, v = env.current.velocity_xy(
            xt, yt, st["time"][i : i + 1], st["current_offset"][i : i + 1], st["current_drift"][i : i + 1]
        )
        return u[0].cpu().numpy(), v[0].cpu().numpy()

    def _trail(self, i: int, step: int, pos: np.ndarray, tgt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The paths so far in world ``i``: ``[K, N, 2]`` AUV and ``[K, T, 2]`` target positions.

        One point per frame drawn; a frame of an earlier step (a reset) starts a new trail, a second
        frame of the same step replaces its point."""
        trail = self._trails.get(i)
        cap = self.env.cfg.max_steps + 1
        if trail is None or step < trail["step"]:
            trail = {"step": step, "k": 0, "xy": np.empty((cap, self.env.n_agents + self.env.n_targets, 2))}
            self._trails[i] = trail
        if step == trail["step"] and trail["k"] > 0:
            trail["k"] -= 1  # the same step again: replace its point
        elif trail["k"] == cap:  # full (frames of more steps than an episode): drop the oldest
            trail["xy"][:-1] = trail["xy"][1:].copy()
            trail["k"] -= 1
        trail["xy"][trail["k"], : len(pos)] = pos[:, :2]
        trail["xy"][trail["k"], len(pos) :] = tgt[:, :2]
        trail["k"] += 1
        trail["step"] = step
        xy = trail["xy"][: trail["k"]]
        return xy[:, : len(pos)], xy[:, len(pos) :]

    def _text(self, img: Image.Image, xy: tuple[int, int], text: str, colour: int, font) -> None:
        """``text`` on the panel background, rendered once per string and pasted."""
        key = (text, colour, id(font))
        tile = self._text_cache.get(key)
        if tile is None:
            right, bottom = font.getbbox(text)[2:]
            tile = Image.new("P", (right + 8, bottom + 4), C["panel"])  # 1-bit glyphs overhang the bbox
            tile.putpalette(_FLAT_PALETTE)
            ImageDraw.Draw(tile).text((0, 0), text, colour, font)
            if len(self._text_cache) > 4096:
                self._text_cache.clear()
            self._text_cache[key] = tile
        img.paste(tile, xy)

    def frame(self, env_index: int = 0, agent_index_focus: int | None = None) -> Image.Image:
        """World ``env_index`` as a palette image (arguments checked by ``AUVTrackingEnv.render``)."""
        env = self.env
        w = self._world(env_index)
        view = self.view(env_index, agent_index_focus)
        top = Image.new("P", (TOP, TOP), C["water"])  # drawn apart, so that PIL clips at its edges
        top.putpalette(_FLAT_PALETTE)
        d = ImageDraw.Draw(top)
        side = self.strip_base.copy()
        ds = ImageDraw.Draw(side)
        self._grid(d, ds, view)
        for line in _arrows(self.grid_col, self.grid_row, *self._current(env_index, view), self.arrow_scale):
            d.line(line, fill=C["current"])

        pos, tgt, assigned, det = w["pos"], w["tgt_pos"], w["assigned"], w["detected"]
        step = int(w["step"][0])
        trail_auv, trail_tgt = self._trail(env_index, step, pos, tgt)
        depth_auv = _depth_index(pos[:, 2], self.seabed)
        depth_tgt = _depth_index(tgt[:, 2], self.seabed)
        dist = np.linalg.norm(pos - tgt[assigned], axis=-1)  # true distance to the assigned target
        inside = dist <= self.margin
        seen = det.any(0)  # [T]: detected by some AUV this ping
        own = det[np.arange(env.n_agents), assigned]  # [N]: own sonar detects its target
        tracked = np.zeros(env.n_targets, dtype=bool)
        tracked[assigned[inside]] = True
        mpp = view.metres_per_pixel
        r_auv = 4 if mpp > 5 else 6
        r_tgt = 5 if mpp > 5 else 7

        # paths so far (AUVs and targets)
        if len(trail_auv) > 1:
            for series, colour in ((trail_auv, C["trail"]), (trail_tgt, C["target_trail"])):
                xy = _far(np.stack(view.top(series[..., 0], series[..., 1]), -1))  # [K, n, 2]
                for k in range(series.shape[1]):
                    d.line(xy[:, k].ravel().tolist(), fill=colour)

        # obstacles (top view and side strip)
        if env.n_obstacles:
            oc, orad = w["obs_centre"], w["obs_radius"]
            ox, oy = _far(view.top(oc[:, 0], oc[:, 1]))
            sx, sy = _far(view.side(oc[:, 0], oc[:, 2]))
            odepth = _depth_index(oc[:, 2], self.seabed)
            for k in range(env.n_obstacles):
                rr = max(orad[k] / mpp, 2.0)
                box = (ox[k] - rr, oy[k] - rr, ox[k] + rr, oy[k] + rr)
                d.ellipse(box, fill=C["obstacle"], outline=DEPTH0 + odepth[k], width=2)
                ry = max(orad[k] / view.depth_per_pixel, 1.0)
                ds.ellipse((sx[k] - rr, sy[k] - TOP - ry, sx[k] + rr, sy[k] - TOP + ry), fill=C["obstacle"])

        # AUV -> assigned target lines: sonar lock (solid) or coordinator track (dotted)
        ax, ay = _far(view.top(pos[:, 0], pos[:, 1]))
        tx, ty = _far(view.top(tgt[:, 0], tgt[:, 1]))
        for a in range(env.n_agents):
            j = assigned[a]
            if own[a]:
                d.line((ax[a], ay[a], tx[j], ty[j]), fill=C["detected"])
            else:
                _dotted(d, ax[a], ay[a], tx[j], ty[j], C["dim"])

        # targets: tracking ring; diamond filled with its depth colour and outlined yellow when detected
        ring = max(self.margin / mpp, 3.0)
        px, py = _pin(tx), _pin(ty)  # markers outside the view sit on its edge
        for j in range(env.n_targets):
            colour = C["tracked"] if tracked[j] else C["ring"]
            d.ellipse((tx[j] - ring, ty[j] - ring, tx[j] + ring, ty[j] + ring), outline=colour)
            if seen[j]:
                _diamond(d, px[j], py[j], r_tgt, DEPTH0 + depth_tgt[j], C["detected"], 2)
            else:
                _diamond(d, px[j], py[j], r_tgt, None, DEPTH0 + depth_tgt[j], 2)

        # AUVs: disc in its depth colour, velocity tick (length grows with speed)
        vel = w["vel"]
        speed = np.linalg.norm(vel[:, :2], axis=-1)
        px, py = _pin(ax), _pin(ay)
        for a in range(env.n_agents):
            if speed[a] > 1e-3:
                length = r_auv + 10 * min(speed[a] / env.top_speed, 1.5)
                ex, ey = px[a] + length * vel[a, 0] / speed[a], py[a] - length * vel[a, 1] / speed[a]
                d.line((px[a], py[a], ex, ey), fill=C["auv_edge"])
            edge = C["focus"] if a == agent_index_focus else C["auv_edge"]
            d.ellipse(
                (px[a] - r_auv, py[a] - r_auv, px[a] + r_auv, py[a] + r_auv),
                fill=DEPTH0 + depth_auv[a],
                outline=edge,
            )

        # side strip: targets and AUVs at their depth
        sx, sy = view.side(tgt[:, 0], tgt[:, 2])
        sx, sy = _pin(sx), sy - TOP
        for j in range(env.n_targets):
            outline = C["detected"] if seen[j] else DEPTH0 + depth_tgt[j]
            _diamond(ds, sx[j], sy[j], 3, DEPTH0 + depth_tgt[j] if seen[j] else None, outline, 1)
        sx, sy = view.side(pos[:, 0], pos[:, 2])
        sx, sy = _pin(sx), sy - TOP
        for a in range(env.n_agents):
            ds.ellipse(
                (sx[a] - 3, sy[a] - 3, sx[a] + 3, sy[a] + 3),
                fill=DEPTH0 + depth_auv[a],
                outline=C["auv_edge"],
            )

        self._scale_bar(d, view)
        img = self.base.copy()
        img.paste(top, (0, 0))
        img.paste(side, (0, TOP))
        # legend: what changes
        x0 = TOP + 12
        t = step * env.cfg.decision_period
        text = f"world {env_index}  step {step}/{env.cfg.max_steps}  t = {t:.0f} s"
        self._text(img, (x0, 30), text, C["text"], self.small)
        text = f"within {self.margin:.0f} m: {int(inside.sum())}/{env.n_agents} AUVs"
        self._text(img, (x0, 50), text, C["text"], self.font)
        self._text(
            img, (x0, 68), f"detected: {int(seen.sum())}/{env.n_targets} targets", C["text"], self.font
        )
        return img

    def rgb(self, env_index: int = 0, agent_index_focus: int | None = None) -> np.ndarray:
        """The frame as a ``HEIGHT x WIDTH x 3`` uint8 array."""
        return np.asarray(self.frame(env_index, agent_index_focus).convert("RGB"))

    def _grid(self, d: ImageDraw.ImageDraw, ds: ImageDraw.ImageDraw, view: View) -> None:
        """Grid lines every 1 km (every 100 m when zoomed in); the strip shares the vertical ones."""
        step = 1000.0 if view.half_width > 1000 else 100.0
        mpp = view.metres_per_pixel
        lo_x, hi_x = view.centre_x - view.half_width, view.centre_x + view.half_width
        for k in range(math.ceil(lo_x / step), math.floor(hi_x / step) + 1):
            col = (k * step - view.centre_x) / mpp + TOP / 2
            d.line((col, 0, col, TOP - 1), fill=C["grid"])
            ds.line((col, SURFACE_ROW - TOP + 1, col, SEABED_ROW - TOP - 1), fill=C["grid"])
        lo_y, hi_y = view.centre_y - view.half_width, view.centre_y + view.half_width
        for k in range(math.ceil(lo_y / step), math.floor(hi_y / step) + 1):
            row = TOP / 2 - (k * step - view.centre_y) / mpp
            d.line((0, row, TOP - 1, row), fill=C["grid"])

    def _scale_bar(self, d: ImageDraw.ImageDraw, view: View) -> None:
        length = 1000.0 if view.half_width > 1000 else 100.0
        px = length / view.metres_per_pixel
        y = TOP - 12
        d.line((8, y, 8 + px, y), fill=C["text"], width=2)
        d.text((12 + px, y - 7), f"{length:.0f} m", C["text"], self.small)


def _depth_index(z: np.ndarray, seabed: float) -> list[int]:
    """Depth-scale colour (0 .. DEPTH_LEVELS - 1) of heights ``z`` (m, z up, surface at 0)."""
    return np.clip(np.round(-z / seabed * (DEPTH_LEVELS - 1)), 0, DEPTH_LEVELS - 1).astype(int).tolist()


def _pin(v: np.ndarray) -> np.ndarray:
    """Pixel coordinates pinned to the top view (markers outside it sit on its edge)."""
    return np.clip(v, 2, TOP - 3)


def _far(v):
    """Pixel coordinates bounded far outside the view (PIL clips the rest)."""
    return np.clip(v, -100 * TOP, 100 * TOP)


def _diamond(d: ImageDraw.ImageDraw, x: float, y: float, r: float, fill, outline, width: int) -> None:
    d.polygon([(x, y - r), (x + r, y), (x, y + r), (x - r, y)], fill=fill, outline=outline, width=width)


def _dotted(d: ImageDraw.ImageDraw, x0: float, y0: float, x1: float, y1: float, fill: int) -> None:
    length = math.hypot(x1 - x0, y1 - y0)
    n = int(length // 6)
    for k in range(n):
        a, b = 6 * k / length, min((6 * k + 3) / length, 1.0)
        d.line((x0 + a * (x1 - x0), y0 + a * (y1 - y0), x0 + b * (x1 - x0), y0 + b * (y1 - y0)), fill=fill)


def _arrows(
    col: np.ndarray, row: np.ndarray, u: np.ndarray, v: np.ndarray, scale: float
) -> list[list[float]]:
    """Polylines of arrows centred on pixels ``(col, row)`` for the velocities ``(u, v)`` (m/s, north
    up) at ``scale`` px per m/s: tail, tip, one barb, tip, the other barb."""
    dx, dy = u * scale, -v * scale
    length = np.hypot(dx, dy)
    ux, uy = dx / np.maximum(length, 1e-9), dy / np.maximum(length, 1e-9)
    h = np.minimum(4.0, 0.4 * length)
    x1, y1 = col + dx / 2, row + dy / 2
    pts = np.stack(
        (
            col - dx / 2,
            row - dy / 2,
            x1,
            y1,
            x1 - h * (ux - 0.5 * uy),
            y1 - h * (uy + 0.5 * ux),
            x1,
            y1,
            x1 - h * (ux + 0.5 * uy),
            y1 - h * (uy - 0.5 * ux),
        ),
        -1,
    )
    return pts[length >= 1.0].tolist()


def _arrow(d: ImageDraw.ImageDraw, x0: float, y0: float, x1: float, y1: float, fill: int) -> None:
    """A line with a two-stroke head at ``(x1, y1)``, as one polyline."""
    dx, dy = x1 - x0, y1 - y0
    length = math.hypot(dx, dy)
    if length < 1.0:
        d.point((x1, y1), fill=fill)
        return
    h = min(4.0, 0.4 * length)
    ux, uy = dx / length, dy / length
    left = (x1 - h * (ux - 0.5 * uy), y1 - h * (uy + 0.5 * ux))
    right = (x1 - h * (ux + 0.5 * uy), y1 - h * (uy - 0.5 * ux))
    d.line([(x0, y0), (x1, y1), left, (x1, y1), right], fill=fill)
