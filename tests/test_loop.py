"""End-to-end tests of the training loop (sdamarl.loop) through the SDA-MARL recipe, and its pieces
(collection, the update schedule, evaluation)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from recipe_runs import SHORT, flat, load_recipe, loss_params
from recipe_runs import TINY as TINY_RUN

from sdamarl.algorithms.base import UpdateSchedule
from sdamarl.checkpoint import load_checkpoint
from sdamarl.collect import ResumableCollector, make_env, make_exploration_policy
from sdamarl.evaluation import METRIC_KEYS, evaluate

sdamarl_recipe = load_recipe("sdamarl")
evaluate_recipe = load_recipe("evaluate")

TINY = [
    *TINY_RUN,
    "network.eps_hidden=16",
    "network.eps_depth=2",
    "algo.diffusion_steps=3",
    "algo.num_candidates=3",
    "algo.ema_start=3",
    "algo.ema_interval=2",
    "harvest.num_envs=2",
    "harvest.frames_per_batch=20",
]
RUN_KEYS = {*METRIC_KEYS, "mean_last_3"}


def _run(tmp_path: Path, name: str, *extra: str) -> tuple[dict, Path]:
    out = tmp_path / name
    metrics = sdamarl_recipe.main([*TINY, f"out_dir={out}", *extra])
    return metrics, out


def test_smoke_run_writes_run_folder(tmp_path, capsys):
    metrics, out = _run(tmp_path, "smoke")
    assert set(metrics) == RUN_KEYS and set(metrics["mean_last_3"]) >= set(METRIC_KEYS)
    assert flat(json.loads((out / "metrics.json").read_text())) == pytest.approx(flat(metrics), nan_ok=True)
    assert (out / "config.yaml").exists() and (out / "checkpoint.pt").exists()
    assert list((out / "logs").rglob("*.csv"))
    state = load_checkpoint(out)
    c = state["counters"]  # the budget counts behaviour and harvest frames; one round may overshoot
    assert c["frames"] == c["behaviour_frames"] + c["extra_frames"] and 400 <= c["frames"] < 460
    assert c["extra_frames"] == 20 * c["batches"] and state["learner"]["updates"] > 0
    assert state["algorithm"]["diffusion_updates"] > 0
    assert "track acc" in capsys.readouterr().out
    table = evaluate_recipe.main([f"run={out}", "episodes=2", "baselines=false"])
    assert set(next(iter(table["2v1"].values()))) == set(METRIC_KEYS)


@pytest.mark.parametrize("swap", [[], ["algo.critic_loss=td3", "algo.actor_loss=ddpg"]])
def test_resume_equals_uninterrupted(tmp_path, swap):
    straight, a = _run(tmp_path, "straight", *swap)
    stopped, b = _run(tmp_path, "stopped", "stop_at=200", *swap)
    assert stopped == {} and not (b / "metrics.json").exists()
    resumed = sdamarl_recipe.main([f"resume={b}", "logger.progress=false"])
    assert flat(resumed) == pytest.approx(flat(straight), nan_ok=True, rel=0, abs=0)
    pa, pb = loss_params(a), loss_params(b)
    assert pa.keys() == pb.keys()
    for k in pa:
        assert torch.equal(pa[k], pb[k]), k


def test_a_run_saved_before_a_key_existed_resumes_with_its_earlier_value(tmp_path, capsys):
    """A checkpointed run whose config.yaml predates keys added since (algo.critic_batch,
    algo.lr_scale and algo.bc_ratio, removed from it) resumes with each at the value that runs what
    the code did before it existed (BEFORE_IT_EXISTED), not at today's default where that has moved
    (bc_ratio: a fixed λ then, 0.33 now), says so, and equals the uninterrupted run; a key the run
    saved keeps the run's value; a key with no recorded earlier value takes its default."""
    from omegaconf import OmegaConf

    straight, _ = _run(tmp_path, "straight", "algo.bc_target=diffusion", "algo.bc_ratio=null")
    _, b = _run(tmp_path, "stopped", "stop_at=200", "algo.bc_target=diffusion", "algo.bc_ratio=null")
    saved = OmegaConf.load(b / "config.yaml")
    del saved.algo["critic_batch"], saved.algo["lr_scale"], saved.algo["bc_ratio"]
    del saved.algo["tau"]  # no earlier value recorded: its default, which this run had anyway
    OmegaConf.save(saved, b / "config.yaml")
    cfg = sdamarl_recipe.configure([f"resume={b}"])
    assert cfg.algo.critic_batch == "replay" and cfg.algo.lr_scale == 1.0
    assert cfg.algo.bc_ratio is None  # the recipe's default is 0.33
    assert cfg.algo.bc_target == "diffusion"  # the run's own value, not the recipe's default (stored)
    out = capsys.readouterr().out
    assert (
        "keys added since it started take their values before they existed: {'algo.bc_ratio': None, "
        "'algo.critic_batch': 'replay', 'algo.lr_scale': 1.0}; their defaults: ['algo.tau']"
    ) in out
    resumed = sdamarl_recipe.main([f"resume={b}", "logger.progress=false"])
    assert flat(resumed) == pytest.approx(flat(straight), nan_ok=True, rel=0, abs=0)


@pytest.mark.parametrize(
    "extra",
    [
        ["algo.diffusion=false"],
        ["algo.supervised=false"],
        ["algo.bc_weight=0"],
        ["algo.harvest=behaviour"],
        ["algo.base=matd3"],
        ["replay.alpha=0"],
    ],
)
def test_ablation_switches_run(tmp_path, extra):
    metrics, out = _run(tmp_path, "ablation", "collector.total_frames=160", *extra)
    assert set(metrics) == RUN_KEYS
    state = load_checkpoint(out)
    if extra == ["algo.diffusion=false"]:
        assert "diffusion" not in state["learner"]["losses"] and state["algorithm"]["diffusion_updates"] == 0
        assert state["counters"]["extra_frames"] == 0  # no harvest without diffusion agents


@pytest.mark.parametrize(
    ("arg", "needle"),
    [
        ("algo.no_such_key=1", "algo.no_such_key"),
        ("env.scenario=3v3", "env.scenario"),
        ("logger.backend=[csv,mlflow]", "logger.backend"),
        ("algo.schedule=quadratic", "algo.schedule"),
        ("algo.actor_loss=nope", "algo.actor_loss"),
        ("algo.critic_loss=no_such_module:factory", "algo.critic_loss"),
        ("preset=nope", "preset"),
        ("collector.frames_per_batch=41", "frames_per_batch"),
        ("seed", "key=value"),
        ("algo.base=ddpg", "algo.base"),
        ("algo.harvest=expert", "algo.harvest"),
        ("harvest.sampler=euler", "harvest.sampler"),
        ("harvest.frames_per_batch=21", "harvest.frames_per_batch"),
        ("algo.lr=abc", "algo.lr"),
        ("algo.diffusion=maybe", "algo.diffusion"),
        ("collector.num_envs=2.5", "collector.num_envs"),
    ],
)
def test_config_errors_name_the_key(tmp_path, arg, needle):
    with pytest.raises(ValueError, match=needle) as err:
        sdamarl_recipe.configure([*TINY, f"out_dir={tmp_path}", arg])
    if "=" in arg and not arg.startswith("preset"):
        assert any(w in str(err.value) for w in ("allowed", "multiple", "is not"))


def test_collector_state_dict_resumes_mid_episode():
    def build():
        torch.manual_seed(0)
        env = make_env({"scenario": "2v1", "max_steps": 7, "n_obstacles": 0}, 3, seed=5)
        from sdamarl.networks import make_ddpg_actor

        actor = make_ddpg_actor(env.n_agents, env.obs_dim, hidden=8)
        return ResumableCollector(env, make_exploration_policy(actor, env, 0.3, 0.3), 15, 60)

    ref = build()
    batches = [ref.next() for _ in range(4)]
    col = build()
    col.next(), col.next()
    state, rng = col.state_dict(), torch.get_rng_state()
    other = build()
    other.load_state_dict(state)
    torch.set_rng_state(rng)
    for expected in batches[2:]:
        got = other.next()
        assert torch.equal(got["next", "agents", "observation"], expected["next", "agents", "observation"])
        assert torch.equal(got["agents", "action"], expected["agents", "action"])
    ep = torch.cat([b["episode_reward"].reshape(-1) for b in batches])
    assert (~torch.isnan(ep)).sum() == 3 * (60 // (3 * 7))  # one return per finished episode


def test_update_schedule():
    s = UpdateSchedule(min_buffer=100, update_interval=40, updates_per_step=3)
    assert s.due(40, 50) == 0
    assert s.due(80, 120) == 3  # every update_interval frames once the buffer holds min_buffer
    assert s.due(100, 140) == 0
    assert s.due(120, 160) == 3
    assert s.due(200, 240) == 6


@pytest.mark.slow
@pytest.mark.parametrize(
    "variant",
    [["harvest.num_envs=8", "harvest.frames_per_batch=80", "algo.ema_start=50", "algo.diffusion_interval=2"]],
    ids=["sdamarl"],
)
def test_short_run_beats_random_policy(tmp_path, variant):
    """A short seeded SDA-MARL run, diffusion agents and harvest on, tracks closer than a random
    policy (the diffusion-free MADDPG is tests/test_baselines.py's)."""
    out = tmp_path / "learn"
    metrics = sdamarl_recipe.main([*SHORT, f"out_dir={out}", *variant])
    env = make_env({"scenario": "2v1", "max_steps": 100}, 16, seed=1000003)
    rand = evaluate(None, env, 1000003)
    print(f"learned: {metrics}\nrandom: {rand}")
    assert not math.isnan(metrics["mean_distance"])
    assert metrics["mean_distance"] < 0.9 * rand["mean_distance"]
    assert metrics["episode_reward"] > rand["episode_reward"]


def test_a_termination_signal_checkpoints_and_the_run_resumes_exactly(tmp_path, monkeypatch):
    """SIGTERM/SIGINT (TorchRL's StopOnSignal) finishes the batch, checkpoints and stops; resuming
    gives the uninterrupted run. The signal is simulated as arriving during the 4th batch."""
    from torchrl.checkpoint import StopOnSignal

    import sdamarl.loop as loop

    straight, _ = _run(tmp_path, "straight")

    class SignalDuringFourthBatch(StopOnSignal):
        checks = 0

        @property
        def requested(self) -> bool:
            SignalDuringFourthBatch.checks += 1
            if SignalDuringFourthBatch.checks == 5 and self.signal_name is None:
                self.signal_name = "SIGTERM"
            return self.signal_name is not None

    monkeypatch.setattr(loop, "StopOnSignal", SignalDuringFourthBatch)
    stopped, b = _run(tmp_path, "signalled")
    assert stopped == {} and load_checkpoint(b)["counters"]["batches"] == 4
    monkeypatch.setattr(loop, "StopOnSignal", StopOnSignal)
    resumed = sdamarl_recipe.main([f"resume={b}", "logger.progress=false"])
    assert flat(resumed) == pytest.approx(flat(straight), nan_ok=True, rel=0, abs=0)
