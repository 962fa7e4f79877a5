"""The attention critic of MAAC (Iqbal & Sha, ICML 2019, eq. 5-6), for continuous actions.

For every agent i, with e = state-action and s = observation-only encodings (LeakyReLU MLPs):

    e_i = g_i(o_i, a_i)                                   encoder of (o_i, a_i)
    s_i = f^s_i(o_i)                                      encoder of o_i (the query, ``query="state"``)
    α_ij^h = softmax_{j≠i}( (W_q^h s_i)ᵀ (W_k^h e_j) / √d )   per head h, d = hidden / heads   # eq6
    x_i = ‖_h Σ_{j≠i} α_ij^h LeakyReLU(V^h e_j + b^h)     heads concatenated                 # eq6
    Q_i(o, a) = f_i([e_i, x_i])                           Linear(2H, H), LeakyReLU, Linear(H, 1) # eq5

``W_q, W_k, V`` are shared by every agent (as in the paper); ``g_i``, ``f^s_i`` and ``f_i`` are
one network for all agents (``share_params=True``) or one per agent. The self pair is masked, so
α_ii = 0 and the weights of agent i sum to one over the others; with a single agent there are no
others and x_i = 0. ``query="state_action"`` takes the query from e_i instead (the paper's text:
``e_jᵀ W_kᵀ W_q e_i``). Agent i's own action always enters through e_i in the output MLP: Q_i is one
scalar for the given a_i (the original's discrete critic outputs one Q per action of i from
``[s_i, x_i]`` and gathers the taken one). See ``docs/algorithms.md`` ("MAAC").

Everything is batched over agents (no Python loop) and works under ``torch.vmap`` over parameter
copies, as TorchRL's ``SACLoss(num_qvalue_nets=2)`` calls it.
"""

from __future__ import annotations

import math
from itertools import pairwise

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn

from sdamarl.networks import ACTION_KEY, OBS_KEY, Q_KEY

__all__ = ["QUERY_CHOICES", "AgentLinear", "AttentionCritic", "make_attention_critic"]

#: which encoding of agent i forms its attention query
QUERY_CHOICES = ("state", "state_action")


def _check_int(name: str, val: object, low: int) -> None:
    if isinstance(val, bool) or not isinstance(val, int) or val < low:
        raise ValueError(f"{name} must be an int >= {low}, got {val!r}")


class AgentLinear(nn.Module):
    """``y_i = x_i W_i + b_i`` for every agent i at once: ``[*B, N, in] → [*B, N, out]``.

    ``share_params=True`` holds one ``W`` ``[1, in, out]`` for all agents, else one per agent
    ``[N, in, out]``. Initialised like ``nn.Linear`` (uniform in ±1/√in).
    """

    def __init__(
        self,
        n_agents: int,
        in_features: int,
        out_features: int,
        share_params: bool = True,
        bias: bool = True,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        g = 1 if share_params else n_agents
        self.n_agents, self.share_params = n_agents, share_params
        self.weight = nn.Parameter(torch.empty(g, in_features, out_features, device=device))
        self.bias = nn.Parameter(torch.empty(g, out_features, device=device)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        bound = 1.0 / math.sqrt(self.weight.shape[1])
        nn.init.uniform_(self.weight, -bound, bound)
        if self.bias is not None:
            nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: Tensor) -> Tensor:
        if self.share_params:
            y = x @ self.weight[0]
            return y if self.bias is None else y + self.bias[0]
        y = torch.einsum("...ni,nio->...no", x, self.weight)
        return y if self.bias is None else y + self.bias


class AttentionCritic(nn.Module):
    """MAAC's attention critic (module docstring): ``(obs [*B,N,O], action [*B,N,A]) → Q [*B,N,1]``.

    Args:
        n_agents, obs_dim, act_dim: sizes of the agent group.
        hidden: width H of every encoding and hidden layer; a multiple of ``heads``.
        heads: attention heads (each of dimension H / heads).
        share_params: one g, f^s, f for all agents (True) or one per agent.
        encoder_depth: Linear + LeakyReLU layers of g and f^s (the paper's g_i has one).
        query: ``"state"`` (query from s_i, the original code) or ``"state_action"`` (from e_i).
        negative_slope: of every LeakyReLU.
    """

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        act_dim: int = 3,
        hidden: int = 128,
        heads: int = 4,
        share_params: bool = True,
        encoder_depth: int = 1,
        query: str = "state",
        negative_slope: float = 0.01,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        for name, val in dict(n_agents=n_agents, obs_dim=obs_dim, act_dim=act_dim, hidden=hidden).items():
            _check_int(name, val, 1)
        _check_int("heads", heads, 1)
        _check_int("encoder_depth", encoder_depth, 1)
        if hidden % heads:
            raise ValueError(f"hidden={hidden} must be a multiple of heads={heads}")
        if query not in QUERY_CHOICES:
            raise ValueError(f"query must be one of {QUERY_CHOICES}, got {query!r}")
        self.n_agents, self.hidden, self.heads, self.query = n_agents, hidden, heads, query
        self.act = nn.LeakyReLU(negative_slope)

        def encoder(in_dim: int) -> nn.ModuleList:
            dims = [in_dim] + [hidden] * encoder_depth
            return nn.ModuleList(
                AgentLinear(n_agents, i, o, share_params, device=device) for i, o in pairwise(dims)
            )

        self.sa_encoder = encoder(obs_dim + act_dim)  # g_i
        self.s_encoder = encoder(obs_dim) if query == "state" else None  # f^s_i
        # shared by every agent: queries, keys (no bias) and values of all heads at once   # eq6
        self.w_q = nn.Linear(hidden, hidden, bias=False, device=device)
        self.w_k = nn.Linear(hidden, hidden, bias=False, device=device)
        self.w_v = nn.Linear(hidden, hidden, device=device)
        self.f1 = AgentLinear(n_agents, 2 * hidden, hidden, share_params, device=device)  # f_i  # eq5
        self.f2 = AgentLinear(n_agents, hidden, 1, share_params, device=device)

    def _encode(self, layers: nn.ModuleList, x: Tensor) -> Tensor:
        for layer in layers:
            x = self.act(layer(x))
        return x

    def encodings(self, obs: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        """``(e, query input)``, both ``[*B, N, H]``: e_i = g_i(o_i, a_i) and s_i (or e_i)."""
        if obs.shape[:-1] != action.shape[:-1] or obs.shape[-2] != self.n_agents:
            raise ValueError(
                f"obs {tuple(obs.shape)} and action {tuple(action.shape)} must be [*B, {self.n_agents}, dim]"
            )
        e = self._encode(self.sa_encoder, torch.cat([obs, action], dim=-1))
        s = e if self.s_encoder is None else self._encode(self.s_encoder, obs)
        return e, s

    def attend(self, s: Tensor, e: Tensor) -> tuple[Tensor, Tensor]:
        """``x`` ``[*B, N, H]`` and α ``[*B, N, heads, N]`` (α[..., i, h, j], zero on j = i) from the
        query inputs ``s`` and the state-action encodings ``e``."""
        n, h = self.n_agents, self.heads
        d = self.hidden // h
        if n == 1:  # no other agent to attend to: x_i = 0
            return torch.zeros_like(e), e.new_zeros(*e.shape[:-1], h, 1)
        q = self.w_q(s).unflatten(-1, (h, d))  # [*B, N, heads, d]
        k = self.w_k(e).unflatten(-1, (h, d))
        v = self.act(self.w_v(e)).unflatten(-1, (h, d))  # h(V e_j)
        logits = torch.einsum("...ihd,...jhd->...ihj", q, k) / math.sqrt(d)  # eq6
        self_pair = torch.eye(n, dtype=torch.bool, device=e.device).unsqueeze(-2)  # [N, 1, N]
        alpha = torch.softmax(logits.masked_fill(self_pair, float("-inf")), dim=-1)  # over j ≠ i
        x = torch.einsum("...ihj,...jhd->...ihd", alpha, v).flatten(-2)  # heads concatenated
        return x, alpha

    def attention_weights(self, obs: Tensor, action: Tensor) -> Tensor:
        """α ``[*B, N, heads, N]``: row (i, h) sums to one over j ≠ i, α_ii = 0 (all zero for N = 1)."""
        e, s = self.encodings(obs, action)
        return self.attend(s, e)[1]

    def forward(self, obs: Tensor, action: Tensor) -> Tensor:
        e, s = self.encodings(obs, action)
        x, _ = self.attend(s, e)
        return self.f2(self.act(self.f1(torch.cat([e, x], dim=-1))))  # eq5: Q_i = f_i(e_i, x_i)


def make_attention_critic(
    n_agents: int,
    obs_dim: int,
    act_dim: int = 3,
    hidden: int = 128,
    heads: int = 4,
    share_params: bool = True,
    encoder_depth: int = 1,
    query: str = "state",
    device: torch.device | str | None = None,
    observation_key: NestedKey = OBS_KEY,
    action_key: NestedKey = ACTION_KEY,
    value_key: NestedKey = Q_KEY,
) -> TensorDictModule:
    """:class:`AttentionCritic` as a TensorDictModule (obs, action → Q ``[*B, N, 1]``).

    >>> from sdamarl.networks import q_values
    >>> critic = make_attention_critic(n_agents=3, obs_dim=4, hidden=8, heads=2)
    >>> q_values(critic, torch.zeros(5, 3, 4), torch.zeros(5, 3, 3)).shape
    torch.Size([5, 3, 1])
    """
    net = AttentionCritic(
        n_agents,
        obs_dim,
        act_dim,
        hidden=hidden,
        heads=heads,
        share_params=share_params,
        encoder_depth=encoder_depth,
        query=query,
        device=device,
    )
    return TensorDictModule(net, in_keys=[observation_key, action_key], out_keys=[value_key])
