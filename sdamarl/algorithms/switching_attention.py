"""DSBM's dynamic-switching attention actor (our reading of Wang et al., arXiv 2404.13654).

A decentralised deterministic actor per AUV that mixes two encodings of its own observation o_i:

    p_i = MLP_i(o_i)                                   plain branch (``network.actor_depth`` layers)
    u_i = ReLU(W_u^i [ego_i, time_i]),  z_is = ReLU(W_z^i [slot_is, type_s])   query and entity slots
    β_ish = softmax_s over present slots of (W_q^h u_i + b_q^h)ᵀ W_k^h z_is / √d  multi-head pooling
    x_i = ‖_h Σ_s β_ish (W_v^h z_is + b_v^h)           heads concatenated
    c_i = ReLU(W_c^i [u_i, x_i])                       attention branch
    f_i = g_i · c_i + (1 − g_i) · p_i                  the switch (:func:`gated_mix`)
    a_i = tanh(W_a^i f_i) ∈ [-1, 1]³

The entity slots are the observation's own (``envs.auv_tracking.AUVTrackingEnv._observe``, table in
``docs/environment.md``): the assigned target, the T−1 other targets (masked out of the softmax when
their detected flag is 0: the env writes zeros there), the K nearest neighbours and the M nearest
obstacles. Each slot is gathered as ``[rel. position (3), rel. velocity (3), flag, extra (2)]``
(zero-padded; see :class:`ObservationSlots`) plus a one-hot of its type. The gate g_i
(``GATE_MODES``): ``learned`` σ(w_iᵀ o_i + b_i), one small input-dependent layer per AUV (w = 0 and
b = logit(``gate_init``) at the start); ``scheduled`` a ramp over frames (:func:`ramp`) set from
outside through :attr:`SwitchingAttentionActor.scheduled_gate`; ``attention`` g = 1 (attention only);
``plain`` g = 0 (a plain MLP actor; no attention parameters are built). Every layer is batched over
the AUVs (``AgentLinear``: one weight per AUV, or one for all with ``share_params``).

>>> actor = SwitchingAttentionActor(ObservationSlots(n_targets=2, n_neighbours=1, n_obstacles=1),
...                                 n_agents=2, hidden=8, heads=2)
>>> actor(torch.zeros(5, 2, 38)).shape
torch.Size([5, 2, 3])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import pairwise

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn

from sdamarl.algorithms.attention import AgentLinear
from sdamarl.networks import ACTION_KEY, OBS_KEY

__all__ = [
    "ENTITY_FEATURES",
    "GATE_MODES",
    "ObservationSlots",
    "SwitchingAttentionActor",
    "gated_mix",
    "make_switching_actor",
    "ramp",
]

#: ``algo.attention.gate``: how g of f = g·attention + (1 − g)·plain is set
GATE_MODES = ("learned", "scheduled", "attention", "plain")
#: features of one gathered entity slot: rel. position (3), rel. velocity (3), flag, extra (2)
ENTITY_FEATURES = 9
#: entity types, in slot order (the one-hot appended to every slot)
ENTITY_TYPES = ("assigned_target", "other_target", "neighbour", "obstacle")
EGO_SIZE, ASSIGNED_SIZE = 10, 9  # the observation's leading blocks (docs/environment.md)


@dataclass(frozen=True)
class ObservationSlots:
    """Where every entity of the flat observation sits (``AUVTrackingEnv._observe``).

    Layout (sizes): ego 10 | assigned target 9 = rel. pos 3, rel. vel 3, sonar flag, EM, fix age |
    other targets: rel. pos 3(T−1), then rel. vel 3(T−1), then detected flags (T−1) | neighbours:
    rel. pos 3K, rel. vel 3K, exp(−d/80 m) K | obstacles: rel. centre 3M, exp(−gap/80 m) M | time 1.
    The per-entity features are interleaved by block, so a slot is a gather, not a slice.

    >>> s = ObservationSlots(n_targets=1, n_neighbours=1, n_obstacles=1)
    >>> s.obs_dim, s.entity_index()[1].tolist()  # the neighbour: rel. pos, rel. vel, proximity, pad
    (31, [19, 20, 21, 22, 23, 24, 25, 31, 31])
    """

    n_targets: int
    n_neighbours: int
    n_obstacles: int

    def __post_init__(self) -> None:
        for name, low in (("n_targets", 1), ("n_neighbours", 0), ("n_obstacles", 0)):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < low:
                raise ValueError(f"{name} must be an int >= {low}, got {val!r}")

    @classmethod
    def from_env(cls, env) -> ObservationSlots:
        """The slots of ``env`` (its observed neighbour and obstacle counts), checked against
        ``env.obs_dim`` so a change of the env's layout fails here, not silently."""
        slots = cls(int(env.n_targets), int(env.n_neighbours), int(env.n_obstacles_observed))
        if slots.obs_dim != env.obs_dim:
            raise ValueError(
                f"observation layout mismatch: slots of T={slots.n_targets}, K={slots.n_neighbours}, "
                f"M={slots.n_obstacles} give obs_dim={slots.obs_dim}, env.obs_dim={env.obs_dim}"
            )
        return slots

    @property
    def obs_dim(self) -> int:
        t, k, m = self.n_targets - 1, self.n_neighbours, self.n_obstacles
        return EGO_SIZE + ASSIGNED_SIZE + 7 * t + 7 * k + 4 * m + 1

    @property
    def n_slots(self) -> int:
        return self.n_targets + self.n_neighbours + self.n_obstacles

    @property
    def target_position(self) -> slice:
        """The assigned target's believed relative position (/ ring radius) in the observation."""
        return slice(EGO_SIZE, EGO_SIZE + 3)

    def ego_index(self) -> Tensor:
        """The query's inputs: the ego block and the time feature (``[11]``)."""
        return torch.tensor([*range(EGO_SIZE), self.obs_dim - 1])

    def entity_index(self) -> Tensor:
        """``[S, 9]`` observation columns of every slot (``obs_dim`` = the zero pad column)."""
        pad = self.obs_dim
        t, k, m = self.n_targets - 1, self.n_neighbours, self.n_obstacles
        rows = [list(range(EGO_SIZE, EGO_SIZE + ASSIGNED_SIZE))]  # all 9 features of the assigned one
        base = EGO_SIZE + ASSIGNED_SIZE
        for j in range(t):  # other targets: position, velocity, detected flag
            pos, vel = base + 3 * j, base + 3 * t + 3 * j
            rows.append([pos, pos + 1, pos + 2, vel, vel + 1, vel + 2, base + 6 * t + j, pad, pad])
        base += 7 * t
        for j in range(k):  # neighbours: position, velocity, exp(-d / 80 m)
            pos, vel = base + 3 * j, base + 3 * k + 3 * j
            rows.append([pos, pos + 1, pos + 2, vel, vel + 1, vel + 2, base + 6 * k + j, pad, pad])
        base += 7 * k
        for j in range(m):  # obstacles: centre position, no velocity, exp(-gap / 80 m)
            pos = base + 3 * j
            rows.append([pos, pos + 1, pos + 2, pad, pad, pad, base + 3 * m + j, pad, pad])
        return torch.tensor(rows)

    def entity_type(self) -> Tensor:
        """``[S]`` index into ``ENTITY_TYPES`` of every slot."""
        counts = (1, self.n_targets - 1, self.n_neighbours, self.n_obstacles)
        return torch.repeat_interleave(torch.arange(4), torch.tensor(counts))

    def presence_index(self) -> Tensor:
        """``[S]`` observation column of the flag that says a slot is filled, −1 when always filled
        (only the other targets' detected flags: the env zeroes undetected targets' slots)."""
        out = torch.full((self.n_slots,), -1)
        t = self.n_targets - 1
        out[1 : 1 + t] = EGO_SIZE + ASSIGNED_SIZE + 6 * t + torch.arange(t)
        return out


def gated_mix(gate: Tensor | float, attention: Tensor, plain: Tensor) -> Tensor:
    """``g · attention + (1 − g) · plain`` (the switch of the features).

    >>> gated_mix(0.25, torch.tensor([2.0]), torch.tensor([4.0])).item()
    3.5
    """
    return gate * attention + (1 - gate) * plain


def ramp(frames: float, start: float, length: float, g_from: float = 0.0, g_to: float = 1.0) -> float:
    """The scheduled gate: ``g_from`` until ``start`` frames, linear to ``g_to`` over ``length``.

    >>> ramp(200, start=100, length=200), ramp(400, start=100, length=200)
    (0.5, 1.0)
    """
    if not length > 0:
        raise ValueError(f"ramp length must be > 0 frames, got {length!r}")
    u = min(1.0, max(0.0, (frames - start) / length))
    return g_from + (g_to - g_from) * u


def _per_slot(layer: AgentLinear, x: Tensor) -> Tensor:
    """An AUV's layer on each of its slots: ``[*B, N, S, F] → [*B, N, S, F']``."""
    return layer(x.transpose(-2, -3)).transpose(-2, -3)


class SwitchingAttentionActor(nn.Module):
    """``obs [*B, N, obs_dim] → actions [*B, N, 3]`` in [-1, 1] (module docstring).

    Args:
        slots: the observation layout (:meth:`ObservationSlots.from_env`).
        n_agents: AUVs N.
        hidden: width H of every branch; a multiple of ``heads``.
        depth: Linear + ReLU layers of the plain branch (as ``network.actor_depth``).
        heads: attention heads (each H / heads wide).
        gate: one of ``GATE_MODES``.
        gate_init: ``learned``: σ(b) at the start (0 < gate_init < 1).
        scheduled_gate: ``scheduled``: the gate's value until it is set again.
        share_params: one set of weights for all AUVs (else one per AUV).
    """

    def __init__(
        self,
        slots: ObservationSlots,
        n_agents: int,
        hidden: int = 128,
        depth: int = 2,
        heads: int = 4,
        gate: str = "learned",
        gate_init: float = 0.5,
        scheduled_gate: float = 0.0,
        share_params: bool = False,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        for name, val in (("n_agents", n_agents), ("hidden", hidden), ("depth", depth), ("heads", heads)):
            if isinstance(val, bool) or not isinstance(val, int) or val < 1:
                raise ValueError(f"{name} must be an int >= 1, got {val!r}")
        if gate not in GATE_MODES:
            raise ValueError(f"bad value for 'algo.attention.gate': {gate!r}; allowed: {list(GATE_MODES)}")
        if hidden % heads:
            raise ValueError(f"hidden={hidden} (network.actor_hidden) must be a multiple of heads={heads}")
        if not 0 < gate_init < 1:
            raise ValueError(f"gate_init must be in (0, 1), got {gate_init!r}")
        self.slots, self.n_agents, self.hidden, self.heads, self.mode = slots, n_agents, hidden, heads, gate
        self.scheduled_gate = float(scheduled_gate)
        o, s = slots.obs_dim, share_params

        def lin(i: int, j: int) -> AgentLinear:
            return AgentLinear(n_agents, i, j, s, device=device)

        # layout tensors as plain attributes: no buffers in the parameters DDPGLoss copies to targets
        self._ego, self._entity = slots.ego_index(), slots.entity_index()
        self._presence = slots.presence_index()
        self._type = nn.functional.one_hot(slots.entity_type(), len(ENTITY_TYPES)).float()
        widths = [o] + [hidden] * depth
        self.plain = None if gate == "attention" else nn.ModuleList(lin(i, j) for i, j in pairwise(widths))
        if gate == "plain":
            self.query = self.slot = self.w_q = self.w_k = self.w_v = self.combine = None
        else:
            self.query = lin(len(self._ego), hidden)  # u_i
            self.slot = lin(ENTITY_FEATURES + len(ENTITY_TYPES), hidden)  # z_is
            self.w_q = lin(hidden, hidden)
            self.w_k = AgentLinear(
                n_agents, hidden, hidden, s, bias=False, device=device
            )  # no bias: it cancels
            self.w_v = lin(hidden, hidden)
            self.combine = lin(2 * hidden, hidden)  # c_i = ReLU(W_c [u_i, x_i])
        self.gate_layer = None
        if gate == "learned":  # input-dependent: σ(w_iᵀ o_i + b_i), starting at gate_init everywhere
            self.gate_layer = lin(o, 1)
            with torch.no_grad():
                self.gate_layer.weight.zero_()
                self.gate_layer.bias.fill_(math.log(gate_init / (1 - gate_init)))
        self.head = lin(hidden, 3)

    # ---------------------------------------------------------------- pieces
    def _check(self, obs: Tensor) -> None:
        if obs.ndim < 2 or obs.shape[-2:] != (self.n_agents, self.slots.obs_dim):
            raise ValueError(
                f"observation must be [*B, {self.n_agents}, {self.slots.obs_dim}], got {tuple(obs.shape)}"
            )

    def gate(self, obs: Tensor) -> Tensor:
        """g ``[*B, N, 1]`` for the observation ``obs`` under the gate mode."""
        shape = (*obs.shape[:-1], 1)
        if self.mode == "learned":
            return torch.sigmoid(self.gate_layer(obs))
        value = {"attention": 1.0, "plain": 0.0}.get(self.mode, self.scheduled_gate)
        return obs.new_full(shape, value)

    def entities(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """Slots ``[*B, N, S, 9 + 4]`` (features and type one-hot) and presence ``[*B, N, S]``."""
        dev = obs.device
        padded = torch.cat([obs, obs.new_zeros(*obs.shape[:-1], 1)], dim=-1)
        feats = padded[..., self._entity.to(dev)]  # [*B, N, S, 9]
        kind = self._type.to(dev, obs.dtype).expand(*feats.shape[:-1], len(ENTITY_TYPES))
        flag = padded[..., self._presence.clamp_min(0).to(dev)]
        present = (flag != 0) | (self._presence < 0).to(dev)
        return torch.cat([feats, kind], dim=-1), present

    def _heads(self, layer: AgentLinear) -> tuple[Tensor, Tensor | None, str]:
        """A layer's weight as ``[(N,) H, heads, d]``, its bias as ``[(N,) heads, d]`` and the einsum
        letters of the weight (the agent dim only when every AUV has its own weight)."""
        shape, shared = (self.heads, self.hidden // self.heads), layer.share_params
        w, b = layer.weight.unflatten(-1, shape), layer.bias
        b = None if b is None else b.unflatten(-1, shape)
        return (w[0], None if b is None else b[0], "jhd") if shared else (w, b, "njhd")

    def attend(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """The attention branch c ``[*B, N, H]`` and the weights β ``[*B, N, heads, S]``.

        Computed without projecting every slot (equal to the module docstring's formula by
        linearity): the logits are z_is · (W_k^hᵀ q_ih) and x_ih = W_v^h (Σ_s β_ish z_is) + b_v^h
        (Σ_s β_ish = 1), so only the query and the pooled slots meet an H × H weight."""
        if self.query is None:
            raise ValueError("gate='plain' builds no attention branch")
        d = self.hidden // self.heads
        u = torch.relu(self.query(obs[..., self._ego.to(obs.device)]))  # [*B, N, H]
        slots, present = self.entities(obs)
        z = torch.relu(_per_slot(self.slot, slots))  # [*B, N, S, H]
        q = self.w_q(u).unflatten(-1, (self.heads, d))  # [*B, N, h, d]
        w_k, _, k_letters = self._heads(self.w_k)
        w_v, b_v, v_letters = self._heads(self.w_v)
        qk = torch.einsum(f"...nhd,{k_letters}->...nhj", q, w_k)  # W_kᵀ q per head: [*B, N, h, H]
        logits = torch.einsum("...nsj,...nhj->...nhs", z, qk) / math.sqrt(d)
        logits = logits.masked_fill(~present.unsqueeze(-2), float("-inf"))  # the assigned target: always
        beta = torch.softmax(logits, dim=-1)
        pooled = torch.einsum("...nhs,...nsj->...nhj", beta, z)  # [*B, N, h, H]
        x = (torch.einsum(f"...nhj,{v_letters}->...nhd", pooled, w_v) + b_v).flatten(-2)
        return torch.relu(self.combine(torch.cat([u, x], dim=-1))), beta

    def attention_weights(self, obs: Tensor) -> Tensor:
        """β ``[*B, N, heads, S]``: sums to one over the present slots, 0 on absent ones."""
        return self.attend(obs)[1]

    def plain_features(self, obs: Tensor) -> Tensor:
        if self.plain is None:
            raise ValueError("gate='attention' builds no plain branch")
        x = obs
        for layer in self.plain:
            x = torch.relu(layer(x))
        return x

    def forward(self, obs: Tensor) -> Tensor:
        self._check(obs)
        if self.mode == "plain":
            feats = self.plain_features(obs)
        elif self.mode == "attention":
            feats = self.attend(obs)[0]
        else:
            feats = gated_mix(self.gate(obs), self.attend(obs)[0], self.plain_features(obs))
        return torch.tanh(self.head(feats))


def make_switching_actor(
    slots: ObservationSlots,
    n_agents: int,
    observation_key: NestedKey = OBS_KEY,
    action_key: NestedKey = ACTION_KEY,
    **kwargs,
) -> TensorDictModule:
    """:class:`SwitchingAttentionActor` as a TensorDictModule (obs → action), as TorchRL's
    ``DDPGLoss`` and the exploration wrapper read it.

    >>> from tensordict import TensorDict
    >>> actor = make_switching_actor(ObservationSlots(1, 1, 0), n_agents=2, hidden=8, heads=2)
    >>> actor(TensorDict({OBS_KEY: torch.zeros(4, 2, 27)}, [4]))[ACTION_KEY].shape
    torch.Size([4, 2, 3])
    """
    net = SwitchingAttentionActor(slots, n_agents, **kwargs)
    return TensorDictModule(net, in_keys=[observation_key], out_keys=[action_key])
