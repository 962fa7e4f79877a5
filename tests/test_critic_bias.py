"""The critic-vs-return instrument: discounted returns, the horizon a cut return needs, the bias
by hand, the trained critic of each loss kind, and ``recipes/critic_bias.py`` on a trained run."""

from __future__ import annotations

import math

import pytest
import torch
from omegaconf import OmegaConf
from recipe_runs import TINY, build_algorithm, load_recipe

from sdamarl.checkpoint import load_checkpoint
from sdamarl.diagnostics import critic_return_bias, discounted_returns, return_horizon
from sdamarl.networks import ACTION_KEY, OBS_KEY, q_values, trained_q_values
from sdamarl.runs import load_run


def test_discounted_returns_by_hand():
    r = torch.tensor([[1.0, 2.0, 4.0, 8.0]])
    # gamma 0.5: G_3 = 8, G_2 = 4 + 4 = 8, G_1 = 2 + 4 = 6, G_0 = 1 + 3 = 4
    assert discounted_returns(r, 0.5).tolist() == [[4.0, 6.0, 8.0, 8.0]]
    assert discounted_returns(r.T, 0.5, dim=0).T.tolist() == [[4.0, 6.0, 8.0, 8.0]]
    assert discounted_returns(r, 0.0).tolist() == r.tolist()
    with pytest.raises(ValueError, match=r"gamma must be a number in \[0, 1\), got 1.0"):
        discounted_returns(r, 1.0)


def test_return_horizon():
    assert 0.95**90 <= 0.01 < 0.95**89
    assert return_horizon(0.95) == 90 and return_horizon(0.5, 0.25) == 2 and return_horizon(0.0) == 0
    with pytest.raises(ValueError, match=r"tol must be a number in \(0, 1\), got 0"):
        return_horizon(0.9, 0)


def test_critic_return_bias_by_hand():
    reward = torch.tensor([1.0, 2.0, 4.0, 8.0]).view(1, 4, 1, 1)  # G = 4, 6, 8, 8
    q = torch.tensor([[5.0, 3.0], [6.0, 7.0], [100.0, 100.0], [100.0, 100.0]]).view(1, 4, 1, 2)
    out = critic_return_bias(q, reward, gamma=0.5, tol=0.25)  # H = 2: rows t = 0, 1 only
    assert out["horizon"] == 2 and out["rows"] == 2
    assert out["q_mean"] == pytest.approx(5.25) and out["q_min_mean"] == pytest.approx(4.5)
    assert out["return_mean"] == pytest.approx(5.0)
    assert out["bias"] == pytest.approx(-0.5)  # min heads 3, 6 against 4, 6
    assert out["bias_mean_head"] == pytest.approx(0.25)  # (1 - 1 + 0 + 1) / 4
    assert out["relative_bias"] == pytest.approx(-0.1)
    assert out["corr"] == pytest.approx(1.0)
    flat = critic_return_bias(torch.ones(1, 4, 1, 1), reward, gamma=0.5, tol=0.25)
    assert math.isnan(flat["corr"]) and flat["bias"] == pytest.approx(-4.0)


def test_critic_return_bias_refuses_bad_shapes_and_short_rollouts():
    with pytest.raises(ValueError, match=r"q must be \[B, T, N, K\] and reward \[B, T, N, 1\]"):
        critic_return_bias(torch.zeros(1, 4, 2, 2), torch.zeros(1, 4, 1, 1), 0.5)
    with pytest.raises(ValueError, match="a rollout of 4 steps has no row 90 steps before its end"):
        critic_return_bias(torch.zeros(1, 4, 1, 2), torch.zeros(1, 4, 1, 1), 0.95)


def _zero_copy(params, index: int | None) -> None:
    with torch.no_grad():
        for v in params.values(include_nested=True, leaves_only=True):
            (v.data if index is None else v.data[index]).zero_()


@pytest.mark.parametrize(("name", "heads"), [("sdamarl", 2), ("maddpg", 1), ("matd3", 2)])
def test_trained_q_values_reads_the_parameters_the_loss_trains(name, heads):
    algo, env = build_algorithm(name)
    loss = algo.critic_loss if name == "sdamarl" else algo.loss
    obs = torch.randn(3, env.n_agents, env.obs_dim)
    act = torch.rand(3, env.n_agents, 3) * 2 - 1
    q = trained_q_values(loss, obs, act)
    assert q.shape == (3, env.n_agents, heads) and (q != 0).all()
    network = "qvalue_network" if hasattr(loss, "qvalue_network_params") else "value_network"
    params = getattr(loss, f"{network}_params")
    if params.batch_dims:  # TD3Loss trains stacked copies, not the module it was given: zero copy 1
        _zero_copy(params, 1)
        q2 = trained_q_values(loss, obs, act)
        assert torch.equal(q2[..., 0], q[..., 0]) and (q2[..., 1] == 0).all()
    else:  # one set of parameters: zeroing the loss's zeroes every head (not the module's own)
        with params.to_module(getattr(loss, network)):
            assert torch.equal(q_values(getattr(loss, network), obs, act), q)
        _zero_copy(params, None)
        assert (trained_q_values(loss, obs, act) == 0).all()


def test_trained_q_values_refuses_a_state_value_critic():
    algo, env = build_algorithm("mappo")
    obs, act = torch.randn(2, env.n_agents, env.obs_dim), torch.zeros(2, env.n_agents, 3)
    with pytest.raises(ValueError, match="has no value_network_params"):
        trained_q_values(algo.loss, obs, act)


def test_the_tool_on_a_trained_run_and_a_run_of_an_older_commit(tmp_path, capsys):
    torch.set_num_threads(1)
    run = tmp_path / "run"
    load_recipe("sdamarl").main([*TINY, f"out_dir={run}"])
    tool = load_recipe("critic_bias")
    rows = tool.main([f"runs={tmp_path}/ru*", "episodes=2", "tol=0.5", "threads=1"])
    (row,) = rows.values()
    # H = 14 at gamma 0.95, tol 0.5: rows t < 20 - 14 of 2 worlds x 2 agents
    assert row["horizon"] == 14 and row["rows"] == 2 * 6 * 2
    assert row["frames"] == load_checkpoint(run)["counters"]["frames"]
    assert row["bias"] == pytest.approx(row["q_min_mean"] - row["return_mean"], abs=1e-5)
    assert "| run | q_mean | q_min_mean | return_mean | bias |" in capsys.readouterr().out
    # a run saved before a key existed loads with that key at its earlier value
    cfg = OmegaConf.load(run / "config.yaml")
    del cfg.algo["critic_batch"]
    OmegaConf.save(cfg, run / "config.yaml")
    loaded = load_run(run, episodes=2)
    assert loaded.cfg.algo.critic_batch == "replay"
    assert (
        "keys added since it started take their values before they existed: {'algo.critic_batch': 'replay'}"
    ) in capsys.readouterr().out
    with pytest.raises(ValueError, match="names no run folder"):
        tool.main([f"runs={tmp_path}/nothing*"])
    with pytest.raises(ValueError, match="missing runs="):
        tool.main([])


def test_the_tool_averages_the_seeds_of_each_benchmark_arm():
    tool = load_recipe("critic_bias")
    rows = {
        f"cells/{g}/2v1/seed{k}": {"bias": b, "relative_bias": b / 4, "corr": 0.9}
        for g, bs in (("a", (-0.2, -0.4)), ("b", (0.3,)))
        for k, b in enumerate(bs)
    }
    rows["runs/sdamarl-2v1-x"] = {"bias": 1.0, "relative_bias": 0.25, "corr": 1.0}
    lines = tool.format_arms(rows).splitlines()
    assert lines[2] == "| a/2v1 | 2 | -0.300 ± 0.141 | -0.075 ± 0.035 | 0.900 ± 0.000 |"
    assert lines[3] == "| b/2v1 | 1 | 0.300 ± – | 0.075 ± – | 0.900 ± – |"
    assert lines[4].startswith("| runs/sdamarl-2v1-x | 1 | 1.000 ± – |")


def test_the_tool_refuses_an_on_policy_run():
    algo, _ = build_algorithm("mappo")
    with pytest.raises(ValueError, match="has no Q critic loss"):
        load_recipe("critic_bias").critic_loss(algo)


def test_rollout_keys_the_tool_reads():
    algo, env = build_algorithm("sdamarl")
    td = env.rollout(3, algo.eval_policy)
    assert td.get(OBS_KEY).shape[-2:] == (env.n_agents, env.obs_dim)
    assert td.get(ACTION_KEY).shape[-1] == 3 and td.get(("next", *env.reward_key)).shape[-1] == 1
