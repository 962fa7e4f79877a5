"""Interactive 3-D replay of one world of a rollout: a self-contained plotly HTML file.

    rollout = env.rollout(400, PursuitExpert(env), break_when_any_done=False)
    replay_html(rollout, "replay.html", world=0, title="2v1 expert")   # open it in a browser

The file inlines plotly.js (about 4.8 MB) and fetches nothing, so it opens offline. It shows the AUVs
(circles coloured by assigned target, squares while within ``threshold``) with their trails so far,
the targets (diamonds, dashed trails), the obstacles (spheres), the sonar detections (a thin line
AUV -> target while ``("agents", "info", "detected")`` is set) and a time slider with play/pause.
Step 0 is the reset (root keys), step s >= 1 the state after decision s (``"next"`` keys).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import plotly.graph_objects as go
from plotly.colors import qualitative
from tensordict import TensorDictBase

__all__ = ["replay_figure", "replay_html", "sphere_mesh"]

_INFO = ("agents", "info")
_REQUIRED = (
    (*_INFO, "position"),
    ("next", *_INFO, "position"),
    ("next", *_INFO, "distance_to_target"),
    ("next", *_INFO, "velocity"),
    (*_INFO, "assigned_target"),
    ("next", *_INFO, "assigned_target"),
    ("targets", "position"),
    ("next", "targets", "position"),
)
_PALETTE = qualitative.Plotly
_FRAME = "frame-{}"


def replay_html(
    rollout: TensorDictBase,
    path: str | Path,
    world: int = 0,
    title: str = "",
    threshold: float = 0.08,
    max_frames: int = 200,
) -> Path:
    """Write the replay of ``rollout[world]`` (batch ``[worlds, T]``) to ``path`` (one HTML file).

    At most ``max_frames`` frames (evenly spaced steps, the first and the last included).

    Example:
        >>> replay_html(env.rollout(40, PursuitExpert(env)), "replay.html")  # doctest: +SKIP
        PosixPath('replay.html')
    """
    fig = replay_figure(rollout, world, title, threshold, max_frames)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.write_html(path, include_plotlyjs=True, full_html=True, auto_play=False, div_id="replay")
    return path


def replay_figure(
    rollout: TensorDictBase,
    world: int = 0,
    title: str = "",
    threshold: float = 0.08,
    max_frames: int = 200,
) -> go.Figure:
    """The plotly figure of :func:`replay_html`: dynamic traces first, the obstacles last."""
    _check(rollout, world, threshold, max_frames)
    ro = rollout[world]
    auv = _series(ro, (*_INFO, "position"))  # [T+1, N, 3]
    tgt = _series(ro, ("targets", "position"))  # [T+1, K, 3]
    dist = _series(ro, (*_INFO, "distance_to_target"))[..., 0]  # [T+1, N]
    speed = np.linalg.norm(_series(ro, (*_INFO, "velocity")), axis=-1)
    assigned = _series(ro, (*_INFO, "assigned_target")).round().astype(int)
    norm_d = _series(ro, (*_INFO, "normalized_distance"))  # optional: the tracking flag
    detected = _series(ro, (*_INFO, "detected"))  # optional: [T+1, N, K] sonar detections by target index
    n_steps, n, k = auv.shape[0] - 1, auv.shape[1], tgt.shape[1]
    steps = np.unique(np.linspace(0, n_steps, min(max_frames, n_steps + 1)).round().astype(int))

    def traces(j: int) -> list[go.Scatter3d]:
        s, past = steps[j], steps[: j + 1]
        colour = [_PALETTE[a % len(_PALETTE)] for a in assigned[s]]
        out = [
            go.Scatter3d(
                x=auv[past, i, 0],
                y=auv[past, i, 1],
                z=auv[past, i, 2],
                mode="lines",
                line={"color": colour[i], "width": 3},
                name=f"AUV {i} trail",
                legendgroup="auv",
                showlegend=False,
                hoverinfo="skip",
            )
            for i in range(n)
        ]
        out += [
            go.Scatter3d(
                x=tgt[past, t, 0],
                y=tgt[past, t, 1],
                z=tgt[past, t, 2],
                mode="lines",
                line={"color": _PALETTE[t % len(_PALETTE)], "width": 3, "dash": "dash"},
                name=f"target {t} trail",
                legendgroup="targets",
                showlegend=False,
                hoverinfo="skip",
            )
            for t in range(k)
        ]
        tracking = norm_d[s, :, 0] < threshold if norm_d is not None else np.zeros(n, bool)
        text = [
            f"AUV {i}<br>target {assigned[s, i]}<br>distance {dist[s, i]:.0f} m"
            f"<br>speed {speed[s, i]:.2f} m/s" + ("<br>tracking" if tracking[i] else "")
            for i in range(n)
        ]
        out.append(
            go.Scatter3d(
                x=auv[s, :, 0],
                y=auv[s, :, 1],
                z=auv[s, :, 2],
                mode="markers",
                name="AUVs",
                marker={
                    "size": 6,
                    "color": colour,
                    "symbol": np.where(tracking, "square", "circle").tolist(),
                    "line": {"color": "black", "width": 1},
                },
                text=text,
                hoverinfo="text",
                legendgroup="auv",
            )
        )
        out.append(
            go.Scatter3d(
                x=tgt[s, :, 0],
                y=tgt[s, :, 1],
                z=tgt[s, :, 2],
                mode="markers",
                name="targets",
                marker={
                    "size": 9,
                    "color": [_PALETTE[t % len(_PALETTE)] for t in range(k)],
                    "symbol": "diamond",
                },
                text=[f"target {t}" for t in range(k)],
                hoverinfo="text",
                legendgroup="targets",
            )
        )
        if detected is not None:
            seg: list[list[float | None]] = [[], [], []]
            for i, t in zip(*np.nonzero(detected[s] > 0.5)):
                for c in range(3):
                    seg[c] += [round(float(auv[s, i, c]), 1), round(float(tgt[s, t, c]), 1), None]
            out.append(
                go.Scatter3d(
                    x=seg[0],
                    y=seg[1],
                    z=seg[2],
                    mode="lines",
                    name="sonar detections",
                    line={"color": "rgba(40,40,40,0.6)", "width": 1},
                    hoverinfo="skip",
                )
            )
        return out

    dynamic = traces(0)
    static = _obstacle_traces(ro)
    ids = list(range(len(dynamic)))
    head = title or f"world {world}: {n} AUVs, {k} targets"
    frames = [
        go.Frame(
            data=traces(j),
            traces=ids,
            name=_FRAME.format(s),
            layout={"title": {"text": f"{head} | step {s} of {n_steps}"}},
        )
        for j, s in enumerate(steps)
    ]
    every = -(-len(steps) // 10)  # about 10 slider labels; the title names the step
    labels = [str(s) if j % every == 0 or j == len(steps) - 1 else "" for j, s in enumerate(steps)]
    fig = go.Figure(data=dynamic + static, frames=frames)
    still = {"mode": "immediate", "frame": {"duration": 0, "redraw": True}, "transition": {"duration": 0}}
    play = {"frame": {"duration": 80, "redraw": True}, "fromcurrent": True, "transition": {"duration": 0}}
    pause = {"mode": "immediate", "frame": {"duration": 0, "redraw": False}, "transition": {"duration": 0}}
    lo, hi = _bounds(auv, tgt, ro)
    axis = {
        c: {"range": [lo[d], hi[d]], "autorange": False, "title": f"{c[0]} (m)"} for d, c in enumerate("xyz")
    }
    fig.update_layout(
        title={"text": f"{head} | step 0 of {n_steps}"},
        scene={
            "aspectmode": "data",
            "xaxis": axis["x"],
            "yaxis": axis["y"],
            "zaxis": axis["z"],
            "camera": {"eye": {"x": 2.3, "y": -2.3, "z": 1.6}},  # far enough to show the whole arena
        },
        margin={"l": 0, "r": 0, "t": 40, "b": 0},
        legend={"x": 0.01, "y": 0.99},
        updatemenus=[
            {
                "type": "buttons",
                "direction": "left",
                "x": 0.02,
                "y": 0.02,
                "xanchor": "left",
                "yanchor": "bottom",
                "pad": {"r": 10, "t": 10},
                "showactive": False,
                "buttons": [
                    {"label": "play", "method": "animate", "args": [None, play]},
                    {"label": "pause", "method": "animate", "args": [[None], pause]},
                ],
            }
        ],
        sliders=[
            {
                "active": 0,
                "x": 0.15,
                "y": 0.02,
                "len": 0.83,
                "yanchor": "bottom",
                "currentvalue": {"visible": False},
                "steps": [
                    {"label": lab, "value": str(s), "method": "animate", "args": [[_FRAME.format(s)], still]}
                    for s, lab in zip(steps, labels)
                ],
            }
        ],
    )
    return fig


def _check(rollout: TensorDictBase, world: int, threshold: float, max_frames: int) -> None:
    if rollout.batch_dims != 2:
        raise ValueError(f"rollout must have batch [worlds, T], got batch_size {list(rollout.batch_size)}")
    worlds = rollout.batch_size[0]
    if isinstance(world, bool) or not isinstance(world, int | np.integer) or not 0 <= world < worlds:
        raise ValueError(f"bad world {world!r}: allowed 0..{worlds - 1} (the rollout has {worlds} worlds)")
    if isinstance(threshold, bool) or not isinstance(threshold, int | float) or not threshold > 0:
        raise ValueError(f"threshold must be a positive number (paper: 0.08), got {threshold!r}")
    if isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 2:
        raise ValueError(f"max_frames must be an integer >= 2, got {max_frames!r}")
    keys = set(rollout.keys(include_nested=True))
    missing = [k for k in _REQUIRED if k not in keys]
    if missing:
        raise ValueError(f"rollout lacks the keys {missing} (an AUVTrackingEnv rollout has them)")


def _series(ro: TensorDictBase, key: tuple[str, ...]) -> np.ndarray | None:
    """``key`` at the reset (root, step 0; the first ``"next"`` value if the root lacks it) followed by
    its ``"next"`` values: ``[T+1, ...]`` float32; None if the rollout has no ``("next", *key)``."""
    keys = ro.keys(include_nested=True)
    nxt = ("next", *key)
    if nxt not in keys:
        return None
    first = ro[key][:1] if key in keys else ro[nxt][:1]
    return np.concatenate([first.detach().cpu().float().numpy(), ro[nxt].detach().cpu().float().numpy()], 0)


def _obstacles(ro: TensorDictBase) -> tuple[np.ndarray, np.ndarray] | None:
    if ("obstacles", "position") not in ro.keys(include_nested=True):
        return None
    first = ro[0]
    centres = first["obstacles", "position"].detach().cpu().double().numpy()
    radii = first["obstacles", "radius"].detach().cpu().double().numpy().reshape(-1)
    return centres, radii


def _bounds(auv: np.ndarray, tgt: np.ndarray, ro: TensorDictBase) -> tuple[np.ndarray, np.ndarray]:
    """Axis ranges holding every AUV, target and obstacle of the episode, 5 % margin (fixed per frame)."""
    pts = [auv.reshape(-1, 3), tgt.reshape(-1, 3)]
    obs = _obstacles(ro)
    if obs is not None:
        pts += [obs[0] - obs[1][:, None], obs[0] + obs[1][:, None]]
    allp = np.concatenate(pts)
    lo, hi = allp.min(0), allp.max(0)
    pad = 0.05 * np.maximum(hi - lo, 1.0)
    return lo - pad, hi + pad


def _obstacle_traces(ro: TensorDictBase) -> list[go.Mesh3d]:
    obs = _obstacles(ro)
    if obs is None or len(obs[1]) == 0:
        return []
    x, y, z, i, j, k = sphere_mesh(*obs)
    text = [f"obstacle, radius {r:.0f} m" for r in obs[1]]
    return [
        go.Mesh3d(
            x=x,
            y=y,
            z=z,
            i=i,
            j=j,
            k=k,
            color="grey",
            opacity=0.45,
            name="obstacles",
            showlegend=True,
            hoverinfo="text",
            hovertext=np.repeat(text, len(x) // len(text)).tolist(),
            flatshading=True,
        )
    ]


def sphere_mesh(centres: np.ndarray, radii: np.ndarray, n_lon: int = 16, n_lat: int = 9):
    """Triangulated spheres (``centres [M, 3]``, ``radii [M]``) as ``x, y, z, i, j, k`` of one Mesh3d.

    >>> x, y, z, i, j, k = sphere_mesh(np.zeros((1, 3)), np.ones(1), n_lon=4, n_lat=3)
    >>> len(x), len(i)  # 3 rings of 4 vertices, 2 bands of 4 quads (2 triangles each)
    (12, 16)
    """
    lat = np.linspace(0.0, np.pi, n_lat)[:, None]
    lon = np.linspace(0.0, 2 * np.pi, n_lon, endpoint=False)[None, :]
    unit = np.stack([np.sin(lat) * np.cos(lon), np.sin(lat) * np.sin(lon), np.cos(lat) + 0 * lon], -1)
    unit = unit.reshape(-1, 3)  # [n_lat * n_lon, 3]
    r, c = np.meshgrid(np.arange(n_lat - 1), np.arange(n_lon), indexing="ij")
    a, b = r * n_lon + c, r * n_lon + (c + 1) % n_lon
    tri = np.concatenate([np.stack([a, b, b + n_lon], -1), np.stack([a, b + n_lon, a + n_lon], -1)])
    tri = tri.reshape(-1, 3)
    verts = (centres[:, None, :] + radii[:, None, None] * unit[None]).reshape(-1, 3)
    faces = (tri[None] + len(unit) * np.arange(len(radii))[:, None, None]).reshape(-1, 3)
    return (*verts.T, *faces.T)
