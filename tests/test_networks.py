"""Tests for sdamarl.networks: per-agent DDPG actors, twin centralised critics, q_values."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from sdamarl.networks import make_ddpg_actor, make_twin_critic, q_values

B, N, OD, A = 4, 3, 5, 3


def _td(obs):
    return TensorDict({("agents", "observation"): obs}, batch_size=obs.shape[:-2])


def test_actor_shapes_bounds_and_per_agent_params():
    obs = torch.ones(B, N, OD)  # identical input for every agent
    actor = make_ddpg_actor(N, OD, hidden=8)
    a = actor(_td(obs))["agents", "action"]
    assert a.shape == (B, N, A) and a.abs().max() <= 1.0
    assert not torch.allclose(a[:, 0], a[:, 1])  # one network per agent
    shared = make_ddpg_actor(N, OD, hidden=8, share_params=True)
    a = shared(_td(obs * 100))["agents", "action"]
    torch.testing.assert_close(a[:, 0], a[:, 1])
    assert a.abs().max() <= 1.0  # tanh output


def test_actor_decentralised():
    actor = make_ddpg_actor(N, OD, hidden=8)
    obs = torch.randn(B, N, OD)
    obs2 = obs.clone()
    obs2[:, 1] += 5.0
    a, a2 = actor(_td(obs))["agents", "action"], actor(_td(obs2))["agents", "action"]
    torch.testing.assert_close(a[:, 0], a2[:, 0])
    assert not torch.allclose(a[:, 1], a2[:, 1])


def test_twin_critic_shape_and_centralisation():
    critic = make_twin_critic(N, OD, hidden=8)
    obs, act = torch.randn(B, N, OD), torch.rand(B, N, A) * 2 - 1
    q = q_values(critic, obs, act)
    assert q.shape == (B, N, 2)
    assert not torch.allclose(q[..., 0], q[..., 1])  # two independent heads
    act2 = act.clone()
    act2[:, 1] = -act2[:, 1]
    q2 = q_values(critic, obs, act2)
    assert not torch.allclose(q[:, 0], q2[:, 0])  # agent 0's Q sees agent 1's action
    local = make_twin_critic(N, OD, hidden=8, centralised=False)
    torch.testing.assert_close(q_values(local, obs, act)[:, 0], q_values(local, obs, act2)[:, 0])


def test_shared_centralised_critic_is_agent_specific_and_equivariant():
    critic = make_twin_critic(N, OD, hidden=8, share_params=True)
    obs, act = torch.randn(B, N, OD), torch.rand(B, N, A) * 2 - 1
    q = q_values(critic, obs, act)
    assert not torch.allclose(q[:, 0], q[:, 1])  # ego-first input: agents differ
    # relabelling agents cyclically relabels their Q values
    q_roll = q_values(critic, obs.roll(1, dims=1), act.roll(1, dims=1))
    torch.testing.assert_close(q_roll, q.roll(1, dims=1), rtol=1e-5, atol=1e-6)
    # TorchRL's plain centralised + shared MLP gives every agent the same value
    plain = make_twin_critic(N, OD, hidden=8, share_params=True, ego_first=False)
    qp = q_values(plain, obs, act)
    torch.testing.assert_close(qp[:, 0], qp[:, 1])


def test_per_agent_critic_and_candidate_dim():
    critic = make_twin_critic(N, OD, hidden=8, share_params=False)
    obs, cand = torch.randn(B, N, OD), torch.rand(7, B, N, A) * 2 - 1
    q = q_values(critic, obs.expand(7, *obs.shape), cand)
    assert q.shape == (7, B, N, 2)
    torch.testing.assert_close(q[2], q_values(critic, obs, cand[2]))


def test_bad_args():
    with pytest.raises(ValueError, match="n_agents must be a positive int, got 0"):
        make_ddpg_actor(0, OD)
    with pytest.raises(ValueError, match="hidden must be a positive int, got -1"):
        make_twin_critic(N, OD, hidden=-1)
    critic = make_twin_critic(N, OD, hidden=8)
    with pytest.raises(ValueError, match="must share all dims but the last"):
        q_values(critic, torch.zeros(B, N, OD), torch.zeros(B, N + 1, A))
