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
