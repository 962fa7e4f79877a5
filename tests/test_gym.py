"""Gymnasium views of the world: the single-world ``gymnasium.Env`` passes gymnasium's own
``check_env``; the ``VectorEnv`` is driven with random actions (spaces, dtypes, autoreset, seeding)."""

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, VectorEnv

from envs import AUVTrackingEnv, AUVTrackingGymEnv, AUVTrackingVectorEnv

_INFO_KEYS = set(AUVTrackingEnv(scenario="2v1").observation_spec["agents", "info"].keys())


def test_single_world_view_passes_gymnasium_check_env():
    env = AUVTrackingGymEnv("2v1", max_steps=5, seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    # the only complaints allowed: the observation Box is unbounded (positions are not clipped)
    others = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert not others, others


def test_single_world_view_spaces_and_episode_end():
    env = AUVTrackingGymEnv("4v2", max_steps=3, seed=0, reward_mode="sum")
    n, d = 4, env.env.obs_dim
    assert env.observation_space.shape == (n * d,) and env.action_space.shape == (n * 3,)
    assert env.action_space.low.min() == -1 and env.action_space.high.max() == 1
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float32 and set(info) == _INFO_KEYS
    ends = []
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert isinstance(reward, float) and reward == pytest.approx(info["agent_reward"].sum(), rel=1e-6)
        assert info["position"].shape == (n, 3) and info["detected"].shape == (n, 2)
        ends.append((terminated, truncated))
    assert ends == [(False, False), (False, False), (False, True)]


def _drive(envs: AUVTrackingVectorEnv, steps: int, seed: int):
    envs.action_space.seed(seed)
    obs, info = envs.reset(seed=seed)
    out = [(obs, None, None, None, info)]
    for _ in range(steps):
        out.append(envs.step(envs.action_space.sample()))
    return out


def test_vector_view_spaces_dtypes_and_next_step_autoreset():
    b, n, steps = 3, 2, 4
    envs = AUVTrackingVectorEnv("2v1", num_envs=b, max_steps=steps, seed=0)
    assert isinstance(envs, VectorEnv) and envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    d = envs.env.obs_dim
    assert envs.single_observation_space.shape == (n * d,) and envs.observation_space.shape == (b, n * d)
    assert envs.single_action_space.shape == (n * 3,) and envs.action_space.shape == (b, n * 3)
    run = _drive(envs, 2 * steps + 2, seed=5)
    for t, (obs, reward, terminated, truncated, info) in enumerate(run):
        assert obs.dtype == np.float32 and obs in envs.observation_space, t
        assert _INFO_KEYS <= set(info) and all(info[f"_{k}"].all() for k in _INFO_KEYS)
        assert all(info[k].dtype == np.float32 and info[k].shape[:2] == (b, n) for k in _INFO_KEYS)
        if t == 0:
            continue
        assert reward.shape == (b,) and reward.dtype == np.float64
        assert terminated.dtype == np.bool_ and not terminated.any()
        # truncated at steps 4 and 9 (4 steps, then the reset step 5, then 4 more)
        assert truncated.all() == (t in (steps, 2 * steps + 1)) and truncated.any() == truncated.all()
        if t in (steps + 1, 2 * steps + 2):  # the step after: a reset, reward 0, first observation
            assert (reward == 0).all() and (info["agent_reward"] == 0).all()
            assert np.allclose(obs.reshape(b, n, d)[..., -1], 0.0)  # time feature 0 after a reset
            assert (info["distance_to_target"] > 1000).all()  # back on the 2 km ring
        else:
            assert np.allclose(reward, info["agent_reward"].mean(-1), rtol=1e-6)
            assert np.allclose(obs.reshape(b, n, d)[..., -1], ((t - 1) % (steps + 1) + 1) / steps)


def test_vector_view_same_step_autoreset():
    b, steps = 2, 3
    envs = AUVTrackingVectorEnv("2v1", num_envs=b, max_steps=steps, seed=0, autoreset_mode="SameStep")
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    run = _drive(envs, steps + 1, seed=0)
    obs, reward, _, truncated, info = run[steps]
    assert truncated.all() and info["_final_obs"].all()
    assert np.allclose(obs.reshape(b, 2, -1)[..., -1], 0.0)  # the returned observation is the reset one
    final = np.stack(info["final_obs"]).reshape(b, 2, -1)
    assert np.allclose(final[..., -1], 1.0)  # the last observation of the episode: t = max_steps
    assert np.allclose(info["final_info"]["agent_reward"].mean(-1), reward, rtol=1e-6)
    _, _, _, truncated, info = run[steps + 1]
    assert not truncated.any() and "final_obs" not in info


def test_vector_view_same_seed_same_data():
    a = _drive(AUVTrackingVectorEnv("4v2", num_envs=2, max_steps=3), 5, seed=11)
    b = _drive(AUVTrackingVectorEnv("4v2", num_envs=2, max_steps=3), 5, seed=11)
    c = _drive(AUVTrackingVectorEnv("4v2", num_envs=2, max_steps=3), 5, seed=12)
    for x, y in zip(a, b):
        assert np.array_equal(x[0], y[0])
        assert all(np.array_equal(x[4][k], y[4][k]) for k in x[4])
        if x[1] is not None:
            assert np.array_equal(x[1], y[1]) and np.array_equal(x[3], y[3])
    assert not np.array_equal(a[1][0], c[1][0])


def test_vector_view_partial_reset_and_bad_input():
    envs = AUVTrackingVectorEnv("2v1", num_envs=3, max_steps=10, seed=0)
    with pytest.raises(ValueError, match="before reset"):
        envs.step(envs.action_space.sample())
    envs.reset(seed=0)
    obs, *_ = envs.step(envs.action_space.sample())
    obs2, _ = envs.reset(options={"reset_mask": np.array([False, True, False])})
    assert np.array_equal(obs2[[0, 2]], obs[[0, 2]]) and not np.array_equal(obs2[1], obs[1])
    with pytest.raises(ValueError, match=r"action shape \(3, 5\) is not allowed: expected \(3, 6\)"):
        envs.step(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="reward_mode='median' is not allowed"):
        AUVTrackingVectorEnv("2v1", reward_mode="median")
    with pytest.raises(ValueError, match="autoreset_mode='Disabled' is not allowed"):
        AUVTrackingVectorEnv("2v1", autoreset_mode="Disabled")
    with pytest.raises(ValueError, match="seed=\\[1, 2\\] is not allowed"):
        envs.reset(seed=[1, 2])


def test_single_world_view_renders_rgb_frames_and_passes_the_render_check():
    env = AUVTrackingGymEnv("2v1", max_steps=5, seed=0, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)  # with gymnasium's render check
    # besides the unbounded Box: no spec to try other render modes with (not built by gymnasium.make)
    others = [str(w.message) for w in caught if not any(s in str(w.message) for s in ("infinity", "spec"))]
    assert not others, others
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    assert np.array_equal(frame, env.env.render())  # the world's own frame
    assert env.metadata["render_modes"] == ["rgb_array"] and env.metadata["render_fps"] == 20
    assert AUVTrackingGymEnv("2v1", seed=0).render() is None  # no render mode, no frame


def test_vector_view_renders_one_frame_per_world():
    envs = AUVTrackingVectorEnv("2v1", num_envs=3, max_steps=5, seed=0, render_mode="rgb_array")
    with pytest.raises(ValueError, match="before reset"):
        envs.render()
    envs.reset(seed=0)
    frames = envs.render()
    assert isinstance(frames, tuple) and len(frames) == 3
    assert all(f.shape == (480, 640, 3) and f.dtype == np.uint8 for f in frames)
    assert np.array_equal(frames[2], envs.env.render(env_index=2)) and not np.array_equal(
        frames[0], frames[2]
    )


@pytest.mark.parametrize("view", [AUVTrackingGymEnv, AUVTrackingVectorEnv])
def test_views_refuse_unknown_render_modes(view):
    with pytest.raises(
        ValueError, match=r"render_mode='human' is not supported: None or one of \['rgb_array'\]"
    ):
        view("2v1", render_mode="human")
