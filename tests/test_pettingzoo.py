"""The PettingZoo view of one world: PettingZoo's own parallel API and seed tests, a random rollout
against the TorchRL world, rendering, and bad input."""

import warnings

import numpy as np
import pytest
import torch
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
from pettingzoo.utils import parallel_to_aec

from envs import AUVTrackingEnv, AUVTrackingParallelEnv

STEPS = 25


def _env(**kw) -> AUVTrackingParallelEnv:
    return AUVTrackingParallelEnv("4v2", max_steps=STEPS, seed=0, compile_physics=False, **kw)


def test_passes_pettingzoo_parallel_api_test():
    env = _env()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # PettingZoo reports API slips as warnings
        parallel_api_test(env, num_cycles=2 * STEPS)


def test_passes_pettingzoo_parallel_seed_test():
    parallel_seed_test(_env, num_cycles=STEPS)


def test_the_aec_conversion_passes_pettingzoo_api_test():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")  # unbounded observation boxes
        api_test(parallel_to_aec(_env()), num_cycles=STEPS)


def test_a_random_rollout_matches_the_torchrl_world_and_ends_at_max_steps():
    env = _env()
    world = AUVTrackingEnv("4v2", max_steps=STEPS, seed=0, compile_physics=False)
    assert env.possible_agents == ["auv_0", "auv_1", "auv_2", "auv_3"]
    assert env.observation_space("auv_1").shape == (world.obs_dim,)
    assert env.action_space("auv_1").shape == (3,) and env.state_space.shape == (4 * world.obs_dim,)
    obs, infos = env.reset(seed=3)
    world.set_seed(3)
    td = world.reset()
    assert np.array_equal(obs["auv_2"], td["agents", "observation"][0, 2].numpy())
    assert set(infos["auv_0"]) == set(td["agents", "info"].keys())
    rng = np.random.default_rng(0)
    for k in range(STEPS):
        assert env.agents == env.possible_agents
        actions = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        joint = torch.as_tensor(np.stack([actions[a] for a in env.possible_agents]))[None]
        td["agents", "action"] = joint
        nxt = world.step(td)["next"]
        td = nxt
        for i, a in enumerate(env.possible_agents):
            assert obs[a].dtype == np.float32 and obs[a].shape == (world.obs_dim,)
            assert np.array_equal(obs[a], nxt["agents", "observation"][0, i].numpy())
            assert rewards[a] == pytest.approx(nxt["agents", "reward"][0, i, 0].item())
            assert np.array_equal(infos[a]["position"], nxt["agents", "info", "position"][0, i].numpy())
            assert terms[a] is False and truncs[a] is (k == STEPS - 1)
        assert np.array_equal(env.state(), nxt["agents", "observation"][0].reshape(-1).numpy())
    assert env.agents == []  # truncated together, then gone
    with pytest.raises(ValueError, match="episode has ended"):
        env.step({})
    env.reset()
    assert env.agents == env.possible_agents


def test_render_returns_the_world_frame():
    env = _env(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    assert np.array_equal(frame, env.env.render())
    assert env.metadata["render_modes"] == ["rgb_array"]
    quiet = _env()
    quiet.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert quiet.render() is None  # no render mode: a warning, no frame


def test_bad_input_raises_clear_errors():
    with pytest.raises(
        ValueError, match=r"render_mode='human' is not supported: None or one of \['rgb_array'\]"
    ):
        _env(render_mode="human")
    env = _env()
    with pytest.raises(ValueError, match="no live agent"):
        env.step({})
    with pytest.raises(ValueError, match=r"agent 'auv_9' is not allowed: one of \['auv_0'"):
        env.action_space("auv_9")
    env.reset(seed=0)
    good = {a: np.zeros(3, np.float32) for a in env.agents}
    with pytest.raises(ValueError, match=r"missing \['auv_3'\], unknown \[\]"):
        env.step({a: v for a, v in good.items() if a != "auv_3"})
    with pytest.raises(ValueError, match=r"unknown \['auv_7'\]"):
        env.step({**good, "auv_7": np.zeros(3)})
    with pytest.raises(ValueError, match=r"action of 'auv_1' has shape \(2,\): expected \(3,\)"):
        env.step({**good, "auv_1": np.zeros(2)})
    with pytest.raises(ValueError, match="seed='0' is not allowed"):
        env.reset(seed="0")
