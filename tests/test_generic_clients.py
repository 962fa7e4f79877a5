"""Generic TorchRL client code runs on the world unchanged.

TorchRL's multi-agent examples (``sota-implementations/multiagent/mappo_ippo.py`` and
``maddpg_iddpg.py``, with ``utils/logging.py::log_training``) build a ``Collector`` over
``TransformedEnv(env, RewardSum(...))`` with a ``MultiAgentMLP`` policy and log ``value.mean().item()``
of every ``("agents", "info", *)`` entry, the mean reward over agents and the episode reward at done
steps. ``_log_training`` below does the same operations (written here, not copied).

Their evaluation rolls out ``env_test`` with a callback that appends
``env.render(mode="rgb_array", agent_index_focus=None)`` to ``env.frames`` after each step, stacks the
frames of the first episode into a ``[1, T, 3, H, W]`` uint8 video and logs it
(``logger.log_video``, or ``wandb.Video(vid, fps=1 / env_test.world.dt)``): ``_evaluation_video``
below does the same.
"""

import importlib.util
import math

import numpy as np
import pytest
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor, TanhDelta, TanhNormal
from torchrl.modules.models.multiagent import MultiAgentMLP
from torchrl.record.loggers import CSVLogger

from envs import AUVTrackingEnv


def _log_training(batch) -> dict[str, float]:
    """The info and reward part of TorchRL's multi-agent ``log_training``."""
    metrics = {f"train/info/{k}": v.mean().item() for k, v in batch.get(("agents", "info")).items()}
    reward = batch.get(("next", "agents", "reward")).mean(-2)  # mean over agents
    done = batch.get(("next", "done"))
    if done.ndim > reward.ndim:
        done = done[..., 0, :]
    episode_reward = batch.get(("next", "agents", "episode_reward")).mean(-2)[done]
    for name, x in (("reward", reward), ("episode_reward", episode_reward)):
        metrics.update({f"train/reward/{name}_{f}": getattr(x, f)().item() for f in ("min", "mean", "max")})
    return metrics


def _expand_done(batch, env) -> None:
    """What the examples' ``DoneTransform`` postproc does: done keys shaped like the agents' reward."""
    shape = batch.get(("next", "agents", "reward")).shape
    for key in env.done_keys:
        batch.set(("next", "agents", key), batch.get(("next", key)).unsqueeze(-1).expand(shape))


def test_every_info_entry_is_floating_point():
    env = AUVTrackingEnv(scenario="4v2", num_envs=2, seed=0)
    for name, spec in env.observation_spec["agents", "info"].items():
        assert spec.dtype.is_floating_point, name
    td = env.rollout(2)
    for source in (td, td["next"]):
        for name, value in source["agents", "info"].items():
            assert value.dtype.is_floating_point, name
    # the integer meanings survive: assigned target indices and 0/1 detections
    assigned = td["agents", "info", "assigned_target"]
    assert torch.equal(assigned, assigned.round()) and assigned.min() >= 0 and assigned.max() <= 1
    detected = td["next", "agents", "info", "detected"]
    assert ((detected == 0) | (detected == 1)).all()


@pytest.mark.parametrize("scenario", ["2v1", "4v2"])
def test_collector_with_reward_sum_and_multiagent_mlp_logs_every_info_entry(scenario):
    steps, num_envs = 5, 3
    base = AUVTrackingEnv(scenario=scenario, num_envs=num_envs, seed=0, max_steps=steps)
    env = TransformedEnv(base, RewardSum(in_keys=[base.reward_key], out_keys=[("agents", "episode_reward")]))
    torch.manual_seed(0)
    net = MultiAgentMLP(
        n_agent_inputs=env.observation_spec["agents", "observation"].shape[-1],
        n_agent_outputs=env.full_action_spec_unbatched[env.action_key].shape[-1],
        n_agents=base.n_agents,
        centralised=False,
        share_params=True,
        depth=1,
        num_cells=16,
    )
    policy = ProbabilisticActor(  # as in maddpg_iddpg.py: a deterministic tanh-squashed actor
        module=TensorDictModule(net, in_keys=[("agents", "observation")], out_keys=[("agents", "param")]),
        spec=env.full_action_spec_unbatched,
        in_keys=[("agents", "param")],
        out_keys=[env.action_key],
        distribution_class=TanhDelta,
        distribution_kwargs={
            "low": env.full_action_spec_unbatched[env.action_key].space.low,
            "high": env.full_action_spec_unbatched[env.action_key].space.high,
        },
        return_log_prob=False,
    )
    frames = num_envs * steps  # one episode of every world per batch
    collector = Collector(env, policy, frames_per_batch=frames, total_frames=3 * frames)
    batches = 0
    for batch in collector:
        _expand_done(batch, env)
        metrics = _log_training(batch)
        info_keys = [k for k in metrics if k.startswith("train/info/")]
        assert len(info_keys) == len(base.observation_spec["agents", "info"].keys())
        assert all(math.isfinite(v) for v in metrics.values()), metrics
        # RewardSum: at the last step of each episode the sum of that episode's rewards
        rewards = batch["next", "agents", "reward"]
        assert batch["next", "done"][:, -1].all() and not batch["next", "done"][:, :-1].any()
        summed = rewards.sum(1)
        assert torch.allclose(batch["next", "agents", "episode_reward"][:, -1], summed, atol=1e-5)
        assert metrics["train/reward/episode_reward_mean"] == pytest.approx(summed.mean().item(), rel=1e-5)
        batches += 1
    collector.shutdown()
    assert batches == 3


def _rendering_callback(env, td) -> None:
    """The examples' ``rendering_callback``."""
    env.frames.append(env.render(mode="rgb_array", agent_index_focus=None))


def _evaluation_video(env_test, policy, max_steps: int) -> torch.Tensor:
    """The examples' evaluation: a deterministic rollout filmed by the callback, the first episode's
    frames stacked as ``log_evaluation`` does (``[1, T, 3, H, W]`` uint8)."""
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        env_test.frames = []
        rollouts = env_test.rollout(
            max_steps=max_steps,
            policy=policy,
            callback=_rendering_callback,
            auto_cast_to_device=True,
            break_when_any_done=False,
        )
    rollouts = list(rollouts.unbind(0))
    for k, r in enumerate(rollouts):  # each world up to its first done
        done = r.get(("next", "done")).sum(
            tuple(range(r.batch_dims, r.get(("next", "done")).ndim)), dtype=torch.bool
        )
        rollouts[k] = r[: done.nonzero(as_tuple=True)[0][0] + 1]
    frames = np.transpose(env_test.frames[: rollouts[0].batch_size[0]], (0, 3, 1, 2))
    return torch.tensor(frames, dtype=torch.uint8).unsqueeze(0)


def _mappo_policy(env) -> ProbabilisticActor:
    """mappo_ippo.py's actor: a shared MultiAgentMLP, NormalParamExtractor, TanhNormal."""
    torch.manual_seed(0)
    net = nn.Sequential(
        MultiAgentMLP(
            n_agent_inputs=env.observation_spec["agents", "observation"].shape[-1],
            n_agent_outputs=2 * env.full_action_spec_unbatched[env.action_key].shape[-1],
            n_agents=env.n_agents,
            centralised=False,
            share_params=True,
            depth=1,
            num_cells=16,
            activation_class=nn.Tanh,
        ),
        NormalParamExtractor(),
    )
    return ProbabilisticActor(
        module=TensorDictModule(
            net, in_keys=[("agents", "observation")], out_keys=[("agents", "loc"), ("agents", "scale")]
        ),
        spec=env.full_action_spec_unbatched,
        in_keys=[("agents", "loc"), ("agents", "scale")],
        out_keys=[env.action_key],
        distribution_class=TanhNormal,
        distribution_kwargs={
            "low": env.full_action_spec_unbatched[env.action_key].space.low,
            "high": env.full_action_spec_unbatched[env.action_key].space.high,
        },
        return_log_prob=True,
    )


@pytest.fixture(scope="module")
def evaluation_video():
    steps = 6
    env_test = AUVTrackingEnv(scenario="2v1", num_envs=2, seed=0, max_steps=steps)
    return env_test, _evaluation_video(env_test, _mappo_policy(env_test), steps), steps


def test_the_examples_evaluation_films_one_frame_per_step(evaluation_video):
    env_test, vid, steps = evaluation_video
    # TorchRL's rollout calls the callback after every step but the last
    assert len(env_test.frames) == steps - 1
    assert vid.shape == (1, steps - 1, 3, 480, 640) and vid.dtype == torch.uint8
    assert all(not torch.equal(vid[0, k], vid[0, k + 1]) for k in range(steps - 2))  # the world moves
    assert 1 / env_test.world.dt == pytest.approx(10.0)  # the W&B video's fps in the examples


def test_the_examples_csv_logger_writes_the_video(evaluation_video, tmp_path):
    _, vid, _ = evaluation_video
    logger = CSVLogger("eval", log_dir=str(tmp_path), video_format="pt")
    logger.log_video("eval_video", vid, step=0)
    (path,) = (tmp_path / "eval" / "videos").iterdir()
    assert torch.equal(torch.load(path), vid)


def _has(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


@pytest.mark.skipif(not _has("moviepy.editor"), reason="TensorBoard's add_video needs moviepy 1.x")
def test_the_examples_tensorboard_logger_takes_the_video(evaluation_video, tmp_path):
    from torchrl.record.loggers import TensorboardLogger

    _, vid, _ = evaluation_video
    logger = TensorboardLogger("eval", log_dir=str(tmp_path))
    logger.log_video("eval_video", vid, step=0)
    logger.experiment.flush()
    assert any(tmp_path.rglob("events.out.tfevents*"))


@pytest.mark.skipif(not _has("moviepy"), reason="wandb.Video of raw frames needs moviepy")
def test_the_examples_wandb_video_encodes(evaluation_video):
    import wandb

    env_test, vid, _ = evaluation_video
    video = wandb.Video(vid, fps=1 / env_test.world.dt, format="mp4")
    assert video._path.endswith(".mp4")
