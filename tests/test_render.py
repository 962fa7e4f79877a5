"""``AUVTrackingEnv.render``: frame shape, the pixel scale, what marks detection and tracking,
bad arguments, and that drawing leaves the world and its random stream alone."""

import numpy as np
import pytest
import torch

from envs import AUVTrackingEnv
from envs.render import DEPTH0, HEIGHT, PALETTE, TOP, WIDTH, C


def _lone_auv(**kw) -> AUVTrackingEnv:
    """One AUV, one target, no obstacle, no current, deterministic sonar: a frame we can read."""
    env = AUVTrackingEnv(
        n_agents=1,
        n_targets=1,
        n_obstacles=0,
        current_strength=0.0,
        seed=0,
        sonar={"fluctuation_db": 0.0, "measurement_noise": False},
        **kw,
    )
    env.reset()
    return env


def _place(env, auv, target=(0.0, 0.0, -200.0)) -> None:
    st = env._state
    st["pos"][0, 0] = torch.tensor(auv)
    st["vel"].zero_()
    st["tgt_pos"][0, 0] = torch.tensor(target)
    env._observe(with_reward=False)  # the sonar pings: the detection the frame shows


def _colour(index: int) -> np.ndarray:
    return np.array(PALETTE[index], dtype=np.uint8)


def _centroid(frame: np.ndarray, index: int, rows: slice) -> np.ndarray:
    """Mean (column, row) of the pixels of palette colour ``index`` in ``rows`` of the left panels."""
    part = frame[rows, :TOP]
    r, c = np.nonzero((part == _colour(index)).all(-1))
    assert r.size > 0, f"no pixel of colour {PALETTE[index]}"
    return np.array([c.mean(), r.mean() + (rows.start or 0)])


def _depth_colour(z: float) -> int:
    return DEPTH0 + round(-z / 400.0 * 31)


def test_render_returns_one_uint8_rgb_frame_per_call_and_worlds_differ():
    env = AUVTrackingEnv(scenario="2v1", num_envs=2, seed=0)
    env.reset()
    frame = env.render(mode="rgb_array", agent_index_focus=None)  # the call of TorchRL's examples
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (HEIGHT, WIDTH, 3) == (480, 640, 3) and frame.dtype == np.uint8
    other = env.render(env_index=1)
    assert other.shape == frame.shape and not np.array_equal(frame, other)
    focus = env.render(agent_index_focus=1)
    assert focus.shape == frame.shape and not np.array_equal(frame, focus)


def test_an_auv_moved_by_a_known_distance_moves_by_the_expected_pixels():
    env = _lone_auv()
    z = -150.0
    _place(env, (500.0, 0.0, z))  # the view is centred on the target, 2.6 ring radii = 5200 m wide
    before = env.render()
    _place(env, (500.0 + 700.0, -300.0, z - 100.0))  # 700 m east, 300 m south, 100 m deeper
    after = env.render()
    top = slice(0, TOP)
    # 384 px for 5200 m: 700 m = 51.69 px right, 300 m = 22.15 px down
    shift = _centroid(after, _depth_colour(z - 100), top) - _centroid(before, _depth_colour(z), top)
    assert shift == pytest.approx([700 * 384 / 5200, 300 * 384 / 5200], abs=0.5)
    # side strip: the surface at row 390, the seabed (400 m) at row 470: 5 m per px, 100 m = 20 px
    strip = slice(TOP, HEIGHT)
    shift = _centroid(after, _depth_colour(z - 100), strip) - _centroid(before, _depth_colour(z), strip)
    assert shift == pytest.approx([700 * 384 / 5200, 20.0], abs=0.5)


def test_the_view_is_centred_on_the_targets_or_on_the_focused_auv():
    env = _lone_auv()
    _place(env, (-260.0, 130.0, -150.0), target=(100.0, 200.0, -200.0))
    frame = env.render()
    # the AUV sits 360 m west and 70 m south of the target, which is at the centre (192, 192)
    assert _centroid(frame, _depth_colour(-150.0), slice(0, TOP)) == pytest.approx(
        [192 - 360 * 384 / 5200, 192 + 70 * 384 / 5200], abs=0.5
    )
    focus = env.render(agent_index_focus=0)  # 10 tracking margins = 800 m wide, centred on the AUV
    assert _centroid(focus, _depth_colour(-150.0), slice(0, TOP)) == pytest.approx([192, 192], abs=0.5)
    assert (focus[:TOP, :TOP] == _colour(C["focus"])).all(-1).any()  # the focused AUV's outline


def test_a_detected_target_is_drawn_differently_from_an_undetected_one():
    env = _lone_auv()
    yellow = _colour(C["detected"])
    box = slice(192 - 8, 192 + 9)  # around the target, at the view's centre (off the 1 km grid lines)
    target = (130.0, 70.0, -200.0)
    _place(env, (430.0, 70.0, -200.0), target)  # 300 m east: detected (noise-free range 1.02 km)
    assert env._state["detected"].all()
    seen = env.render()
    _place(env, (1630.0, 70.0, -200.0), target)  # 1.5 km: out of sonar range
    assert not env._state["detected"].any()
    unseen = env.render()
    # detected: filled with its depth colour, outlined yellow; undetected: hollow, no yellow
    assert (seen[192, 192] == _colour(_depth_colour(-200.0))).all()
    assert (unseen[192, 192] == _colour(C["water"])).all()
    assert (seen[box, box] == yellow).all(-1).sum() > 10
    assert (unseen[box, box] == yellow).all(-1).sum() == 0
    # the AUV's line to its target: solid yellow (sonar lock) only when detected
    assert (seen[192, 200:210] == yellow).all(-1).all()
    assert not (unseen[192, 200:300] == yellow).all(-1).any()


def test_the_tracking_ring_turns_green_while_the_assigned_auv_is_inside():
    env = _lone_auv()
    green = _colour(C["tracked"])
    _place(env, (50.0, 0.0, -200.0))  # within the 80 m margin
    assert (env.render()[:TOP, :TOP] == green).all(-1).sum() > 10
    _place(env, (150.0, 0.0, -200.0))  # outside it
    assert (env.render()[:TOP, :TOP] == green).all(-1).sum() == 0


def test_rendering_draws_no_random_number_and_changes_no_state():
    env = AUVTrackingEnv(scenario="4v2", num_envs=2, seed=0)
    env.reset()
    gen = env._generator.get_state()
    state = {k: v.clone() for k, v in env._state.items()}
    env.render()
    env.render(env_index=1, agent_index_focus=3)
    assert torch.equal(env._generator.get_state(), gen)
    assert all(torch.equal(state[k], env._state[k]) for k in state)


def test_paths_are_drawn_from_earlier_frames_and_restart_at_a_reset():
    env = AUVTrackingEnv(scenario="2v1", seed=0, n_obstacles=0, current_strength=0.0)
    env.reset()
    trail = _colour(C["trail"])
    assert (env.render()[:TOP, :TOP] == trail).all(-1).sum() == 0  # one frame: no path yet
    action = env.full_action_spec.zero()
    action["agents", "action"][..., 0] = 1.0  # full thrust east
    for _ in range(10):  # 80 s: about 150 m, 11 px
        env.step(action)
        frame = env.render()
    assert (frame[:TOP, :TOP] == trail).all(-1).sum() > 0
    env.reset()
    assert (env.render()[:TOP, :TOP] == trail).all(-1).sum() == 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "human"}, r"mode='human' is not supported: one of \['rgb_array'\]"),
        ({"env_index": 2}, r"env_index=2 is not allowed: an integer in \[0, 1\]"),
        ({"env_index": -1}, r"env_index=-1 is not allowed"),
        ({"env_index": True}, r"env_index=True is not allowed"),
        ({"agent_index_focus": 2}, r"agent_index_focus=2 is not allowed: an integer in \[0, 1\] or None"),
        ({"visualize_when_rgb": True}, "visualize_when_rgb=True is not supported"),
    ],
)
def test_bad_render_arguments_raise_clear_errors(kwargs, match):
    env = AUVTrackingEnv(scenario="2v1", num_envs=2, seed=0)
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.render(**kwargs)


def test_render_before_reset_raises():
    env = AUVTrackingEnv(scenario="2v1", seed=0)
    env._state = {}
    with pytest.raises(RuntimeError, match="before reset"):
        env.render()


def test_vmas_world_dt_is_the_physics_step():
    env = AUVTrackingEnv(scenario="2v1", seed=0, dt=0.05, substeps=160)
    assert env.world.dt == 0.05  # TorchRL's examples play their evaluation video at 1 / dt fps
