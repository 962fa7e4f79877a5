"""StackedMultiAgentMLP: TorchRL's MultiAgentMLP with a bmm forward — same function, same
parameters, gradients and state_dict, parameters swapped in by TorchRL losses honoured; and
the learner's fused Adam."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.modules import MultiAgentMLP

from sdamarl.learner import make_adam
from sdamarl.multiagent_mlp import StackedMultiAgentMLP

MODES = [(False, False), (False, True), (True, False), (True, True)]  # (shared, centralised)


def _pair(shared: bool, centralised: bool, **kw):
    args = dict(
        n_agent_inputs=5,
        n_agent_outputs=3,
        n_agents=3,
        centralised=centralised,
        share_params=shared,
        depth=2,
        num_cells=16,
    )
    args.update(kw)
    torch.manual_seed(0)
    ref = MultiAgentMLP(**args)
    new = StackedMultiAgentMLP(**args)
    new.load_state_dict(ref.state_dict())  # same keys and shapes as TorchRL's
    return ref, new


@pytest.mark.parametrize(("shared", "centralised"), MODES)
def test_same_outputs_and_gradients_as_torchrl(shared, centralised):
    ref, new = _pair(shared, centralised)
    assert new._plan is not None  # the stacked forward, not the fallback
    x = torch.randn(2, 7, 3, 5, requires_grad=True)  # two batch dims
    x2 = x.detach().clone().requires_grad_(True)
    a, b = ref(x), new(x2)
    assert b.shape == a.shape == (2, 7, 3, 3)
    torch.testing.assert_close(b, a, rtol=1e-6, atol=1e-6)
    w = torch.randn_like(a)
    (a * w).sum().backward()
    (b * w).sum().backward()
    torch.testing.assert_close(x2.grad, x.grad, rtol=1e-6, atol=1e-6)
    for (k, p), q in zip(ref.named_parameters(), new.parameters(), strict=True):
        torch.testing.assert_close(q.grad, p.grad, rtol=1e-6, atol=1e-6, msg=k)


def test_agent_k_uses_its_own_weights():
    """Unshared: agent k's output is agent k's MLP by hand (the agents-first bmm layout; Tanh
    is MultiAgentMLP's default activation)."""
    _, net = _pair(False, False, depth=1)
    x = torch.randn(4, 3, 5)
    y = net(x)
    p = net.params
    for k in range(3):
        h = torch.tanh(x[:, k] @ p["0", "weight"][k].T + p["0", "bias"][k])
        torch.testing.assert_close(y[:, k], h @ p["2", "weight"][k].T + p["2", "bias"][k])


@pytest.mark.parametrize("shared", [False, True])
def test_parameters_swapped_in_are_used(shared):
    """TorchRL losses call networks with target/functional parameters via ``to_module``."""
    ref, new = _pair(shared, False)
    other = TensorDict.from_module(ref).data.apply(torch.randn_like)
    x = torch.randn(6, 3, 5)
    with other.to_module(ref):
        a = ref(x)
    with other.to_module(new):
        b = new(x)
    torch.testing.assert_close(b, a, rtol=1e-6, atol=1e-6)
    assert not torch.allclose(b, new(x))  # and the module's own parameters are back


def test_layers_with_state_fall_back_to_torchrl():
    ref, new = _pair(False, False, norm_class=nn.LayerNorm, norm_kwargs={"normalized_shape": 16})
    assert new._plan is None
    x = torch.randn(4, 3, 5)
    torch.testing.assert_close(new(x), ref(x))


def test_wrong_agent_count_is_refused():
    _, net = _pair(False, False)
    with pytest.raises(ValueError, match="shape\\[-2\\]=3"):
        net(torch.randn(4, 2, 5))


def _adam_run(fused: bool) -> list[torch.Tensor]:
    torch.manual_seed(0)
    ps = [torch.randn(16, 5, requires_grad=True), torch.randn(16, requires_grad=True)]
    opt = make_adam(ps, 1e-2) if fused else torch.optim.Adam(ps, lr=1e-2, foreach=False)
    for i in range(20):
        for p in ps:
            p.grad = torch.sin(p.detach() * (i + 1))
        opt.step()
    return ps


def test_make_adam_is_fused_and_equals_the_loop_adam():
    assert make_adam([torch.zeros(2, requires_grad=True)], 1e-3).defaults["fused"] is True
    for a, b in zip(_adam_run(True), _adam_run(False), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    # a parameter the fused kernel cannot take (integer): the default implementation
    assert make_adam([torch.zeros(2, dtype=torch.long)], 1e-3).defaults["fused"] is None


def test_learner_fused_adam_on_non_contiguous_gradients_equals_the_loop_adam():
    """The stacked networks' weight gradients (``autograd.grad`` of a weight used transposed) are
    not laid out like their parameters; the fused CPU kernel would misread them. The learner
    hands them over contiguous: its updates equal the loop Adam's."""
    from torchrl.objectives import LossModule

    from sdamarl.learner import Learner, Objective, UpdateStep

    class Square(LossModule):
        def __init__(self, net):
            super().__init__()
            self.net = net

        def forward(self, td):
            return TensorDict({"loss_sq": self.net(td["x"]).square().mean()}, [])

    def run(loop: bool) -> list[torch.Tensor]:
        _, net = _pair(False, False)
        params = list(net.parameters())
        step = UpdateStep("fit", Square(net), {"net": Objective(params, 1e-2)}, batch="b")
        learner = Learner([step], tau=0.0)
        if loop:
            learner.optimisers["net"] = torch.optim.Adam(params, lr=1e-2, foreach=False)
        torch.manual_seed(1)
        xs = [torch.randn(8, 3, 5) for _ in range(5)]
        grads = torch.autograd.grad(net(xs[0]).square().mean(), params)
        assert any(not g.is_contiguous() for g in grads)  # what the test is about
        for x in xs:
            learner.update({"b": lambda x=x: TensorDict({"x": x}, [8])})
        return [p.detach().clone() for p in params]

    for a, b in zip(run(loop=False), run(loop=True), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
