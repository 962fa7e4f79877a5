"""IDDPG (sdamarl.algorithms.iddpg, recipes/iddpg.py): local critics, MADDPG's everything else."""

from __future__ import annotations

import json
import re

import pytest
import torch
from recipe_runs import SHORT, TINY, assert_beats_random, build_algorithm, load_recipe
from tensordict import TensorDict
from torchrl.objectives import DDPGLoss

from sdamarl.algorithms import ALGORITHMS, get_algorithm

iddpg_recipe = load_recipe("iddpg")


def _q(algo, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
    td = TensorDict({("agents", "observation"): obs, ("agents", "action"): act}, obs.shape[:1])
    return algo.critic(td)["agents", "state_action_value"]


def test_iddpg_registers_itself_and_finds_its_yaml():
    assert ALGORITHMS["iddpg"] is get_algorithm("iddpg")
    cls = get_algorithm("iddpg")
    assert cls.label == "IDDPG" and cls.config_path().name == "iddpg.yaml"


def test_the_critic_is_local_and_the_rest_is_maddpg():
    algo, env = build_algorithm("iddpg")
    maddpg, _ = build_algorithm("maddpg")
    assert isinstance(algo.loss, DDPGLoss)
    assert set(algo.steps[0].objectives) == {"critic", "actor"}
    n, od = env.n_agents, env.obs_dim
    g = torch.Generator().manual_seed(0)
    obs, act = torch.randn(5, n, od, generator=g), torch.rand(5, n, 3, generator=g) * 2 - 1
    q = _q(algo, obs, act)
    assert q.shape == (5, n, 1)
    # Q_i depends on (o_i, a_i) only: changing agent 1's observation and action leaves Q_0 unchanged
    obs2, act2 = obs.clone(), act.clone()
    obs2[:, 1] += 1.0
    act2[:, 1] = -act2[:, 1]
    q2 = _q(algo, obs2, act2)
    assert torch.equal(q[:, 0], q2[:, 0]) and not torch.allclose(q[:, 1], q2[:, 1])
    # MADDPG's centralised critic does see the other AUV
    assert not torch.allclose(_q(maddpg, obs, act)[:, 0], _q(maddpg, obs2, act2)[:, 0])


def test_bad_choice_is_refused():
    with pytest.raises(ValueError, match=re.escape("bad value for 'algo.loss_function'")):
        iddpg_recipe.configure([*TINY, "algo.loss_function=l3"])


def test_recipe_runs_and_writes_its_run_folder(tmp_path):
    metrics = iddpg_recipe.main([*TINY, f"out_dir={tmp_path}"])
    assert 0.0 <= metrics["tracking_accuracy"] <= 1.0
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["tracking_accuracy"] == metrics["tracking_accuracy"]
    assert (tmp_path / "config.yaml").read_text().count("algorithm: iddpg") == 1


@pytest.mark.slow
def test_short_run_beats_random_policy(tmp_path):
    """A short seeded run on 2v1 tracks closer than a random policy (figures printed)."""
    assert_beats_random("iddpg", iddpg_recipe.main([*SHORT, f"out_dir={tmp_path}"]))
