"""The learner's update loop: a step with nothing to step builds no graph but still writes priorities."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from sdamarl.learner import Learner, Objective, UpdateStep, params
from sdamarl.losses import TwinQLoss
from sdamarl.networks import make_critic, make_ddpg_actor


def _batch() -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            ("agents", "observation"): torch.randn(6, 2, 4, generator=g),
            ("agents", "action"): torch.rand(6, 2, 3, generator=g) * 2 - 1,
            ("next", "agents", "observation"): torch.randn(6, 2, 4, generator=g),
            ("next", "agents", "reward"): torch.randn(6, 2, 1, generator=g),
            ("next", "terminated"): torch.zeros(6, 1, dtype=torch.bool),
        },
        [6],
    )


def test_a_step_without_due_objectives_runs_its_loss_without_a_graph_and_writes_priorities():
    torch.manual_seed(0)
    loss = TwinQLoss(make_critic(2, 4, hidden=8, num_q=1), actor_network=make_ddpg_actor(2, 4, hidden=8))
    seen: dict[str, bool] = {}

    def grad_of(name: str):
        return lambda out: seen.__setitem__(name, out["loss_qvalue"].requires_grad)

    critic = Objective(params(loss, "qvalue_network"), lr=1e-3)
    steps = [
        UpdateStep("td_only", loss, {}, priorities=True, after=grad_of("td_only")),
        UpdateStep("critic", loss, {"critic": critic}, priorities=True, after=grad_of("critic")),
    ]
    written: list[torch.Tensor] = []
    learner = Learner(steps, tau=0.0, on_priorities=lambda td: written.append(td["td_error"].clone()))
    before = [p.detach().clone() for p in critic.params]
    learner.update({"replay": _batch})
    assert seen == {"td_only": False, "critic": True}
    # both wrote TD errors of the shared batch, from the same critic (each forward runs before its
    # optimiser step): without a graph the values are the same
    assert len(written) == 2 and written[0].shape == (6,) and torch.equal(written[0], written[1])
    assert any(not torch.equal(b, p) for b, p in zip(before, critic.params, strict=True))


def _critic_learner(precision: str) -> tuple[Learner, TwinQLoss]:
    torch.manual_seed(0)
    loss = TwinQLoss(make_critic(2, 4, hidden=8, num_q=1), actor_network=make_ddpg_actor(2, 4, hidden=8))
    step = UpdateStep("critic", loss, {"critic": Objective(params(loss, "qvalue_network"), lr=1e-3)})
    return Learner([step], tau=0.01, precision=precision), loss


def test_bf16_precision_runs_the_forward_in_bf16_over_fp32_weights_and_adam():
    fp32, loss32 = _critic_learner("fp32")
    bf16, loss16 = _critic_learner("bf16")
    log32, log16 = fp32.update({"replay": _batch}), bf16.update({"replay": _batch})
    # the same update up to bf16 rounding (8 bits of mantissa), not the same bits: the flag acts
    assert torch.allclose(log16["critic/loss_qvalue"], log32["critic/loss_qvalue"], rtol=5e-2)
    assert not torch.equal(log16["critic/loss_qvalue"], log32["critic/loss_qvalue"])
    for p in params(loss16, "qvalue_network"):  # master weights and Adam's moments stay fp32
        assert p.dtype == torch.float32
        assert bf16.optimisers["critic"].state[p]["exp_avg"].dtype == torch.float32
    moved = [
        (a - b).abs().max()
        for a, b in zip(params(loss16, "qvalue_network"), params(loss32, "qvalue_network"))
    ]
    assert max(moved) < 1e-2  # one Adam step of lr 1e-3 from the same start either way


def test_an_unknown_precision_is_refused_with_the_allowed_ones():
    import pytest

    with pytest.raises(ValueError, match=r"precision 'fp16' is not allowed.*'fp32', 'bf16'"):
        _critic_learner("fp16")
