"""TorchRL's :class:`~torchrl.modules.MultiAgentMLP` with a cheaper forward.

TorchRL computes unshared per-agent networks with ``torch.vmap`` over a function that swaps the
stacked parameters into an empty network (``TensorDict.to_module``) on every call; for the small
networks of this project (2–8 agents, 128–256 units) that bookkeeping costs more than the matrix
products (docs/performance.md). :class:`StackedMultiAgentMLP` keeps TorchRL's class, parameters,
``state_dict`` and checks, and computes the same function layer by layer on the stacked
parameters: one batched product per layer (``baddbmm`` with the agents as its batch) for unshared
networks, one ``linear`` for shared ones. Networks whose layers are not ``Linear`` + parameter-free
activations (or an export trace) take TorchRL's own forward.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchrl.modules import MultiAgentMLP

__all__ = ["StackedMultiAgentMLP"]


class StackedMultiAgentMLP(MultiAgentMLP):
    """:class:`torchrl.modules.MultiAgentMLP` (same arguments, parameters and ``state_dict``)
    whose forward is one batched matrix product per layer instead of ``vmap`` + ``to_module``.

    Unshared layer ``l`` of agent ``n``: ``y[n] = x[n] @ W_l[n].T + b_l[n]`` (one ``baddbmm`` on
    activations kept agents-first, ``[N, B, ·]``); a centralised first layer reads the joint input
    ``x[..., N·D]`` for every agent. Shared layers are one ``F.linear``; a shared centralised
    network's output is expanded over the agents, as TorchRL does.

    >>> net = StackedMultiAgentMLP(n_agent_inputs=4, n_agent_outputs=2, n_agents=3,
    ...                            centralised=False, share_params=False, depth=1, num_cells=8)
    >>> net(torch.zeros(5, 3, 4)).shape
    torch.Size([5, 3, 2])
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        #: ``(key of a Linear, None)`` or ``(None, activation)`` per layer; None: TorchRL's forward
        self._plan: list[tuple[str | None, nn.Module | None]] | None = []
        stateful = set(self.params.keys())  # layers with parameters (the empty net's are stripped)
        for name, layer in self._empty_net.named_children():
            if isinstance(layer, nn.Linear) and name in stateful:
                self._plan.append((name, None))
            elif name not in stateful and next(layer.buffers(), None) is None:
                self._plan.append((None, layer))  # a parameter-free activation
            else:  # a layer with its own state (norms, PReLU, ...): let TorchRL handle it
                self._plan = None
                break
        if self.agent_dim not in (-2, None) or not self.initialized:
            self._plan = None

    def forward(self, *inputs: Tensor) -> Tensor:
        if self._plan is None or torch.compiler.is_exporting():
            return super().forward(*inputs)
        x = torch.cat([*inputs], -1) if len(inputs) > 1 else inputs[0]
        x = self._pre_forward_check(x)  # checks N; centralised: [*B, N*D]
        lead = x.shape[:-1] if self.centralized else x.shape[:-2]
        params, n = self.params, self.n_agents
        if not self.share_params and self.centralized:  # agents first: [N, B, D] through every
            x = x.reshape(1, -1, x.shape[-1]).expand(n, -1, -1)  # layer (one bmm each)
        elif not self.share_params:
            x = x.reshape(-1, n, x.shape[-1]).transpose(0, 1)
        for key, activation in self._plan:
            if key is None:
                x = activation(x)
                continue
            w, b = params.get((key, "weight")), params.get((key, "bias"), None)
            if self.share_params:
                x = F.linear(x, w, b)
            elif b is None:
                x = torch.bmm(x, w.transpose(1, 2))
            else:
                x = torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2))
        if not self.share_params:
            return x.transpose(0, 1).reshape(*lead, n, x.shape[-1])
        if self.centralized:  # one output for all agents, as TorchRL
            x = x.unsqueeze(-2).expand(*x.shape[:-1], n, x.shape[-1])
        return x
