"""DDPG actors and twin centralised critics built on TorchRL's ``MultiAgentMLP`` (as
:class:`~sdamarl.multiagent_mlp.StackedMultiAgentMLP`: same parameters, cheaper forward).

Key layout (one agent group ``"agents"``): observations ``("agents", "observation")``
``[*B, N, obs_dim]``, actions ``("agents", "action")`` ``[*B, N, act_dim]`` in [-1, 1], twin Q
values ``("agents", "state_action_value")`` ``[*B, N, K]`` (last dim = Q_1 … Q_K: K = 1 for MADDPG's
single critic, K = 2 for the twin critics of MATD3 and eq27).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn

from sdamarl.multiagent_mlp import StackedMultiAgentMLP

OBS_KEY: tuple[str, str] = ("agents", "observation")
ACTION_KEY: tuple[str, str] = ("agents", "action")
Q_KEY: tuple[str, str] = ("agents", "state_action_value")
VALUE_KEY: tuple[str, str] = ("agents", "state_value")

__all__ = [
    "ACTION_KEY",
    "OBS_KEY",
    "Q_KEY",
    "VALUE_KEY",
    "StateValueNet",
    "TwinQNet",
    "critic_view",
    "ego_first",
    "make_critic",
    "make_ddpg_actor",
    "make_twin_critic",
    "make_value_network",
    "q_values",
    "trained_q_values",
]


def _check_sizes(**sizes: int) -> None:
    for name, val in sizes.items():
        if isinstance(val, bool) or not isinstance(val, int) or val <= 0:
            raise ValueError(f"{name} must be a positive int, got {val!r}")


def make_ddpg_actor(
    n_agents: int,
    obs_dim: int,
    act_dim: int = 3,
    hidden: int = 256,
    depth: int = 2,
    share_params: bool = False,
    device: torch.device | str | None = None,
    activation_class: type[nn.Module] = nn.ReLU,
    observation_key: NestedKey = OBS_KEY,
    action_key: NestedKey = ACTION_KEY,
) -> TensorDictModule:
    """Deterministic decentralised actors μ_i(o_i) = tanh(MLP_i(o_i)), one per agent.

    >>> actor = make_ddpg_actor(n_agents=2, obs_dim=4, hidden=8)
    >>> td = TensorDict({("agents", "observation"): torch.zeros(5, 2, 4)}, batch_size=[5])
    >>> actor(td)["agents", "action"].shape
    torch.Size([5, 2, 3])
    """
    _check_sizes(n_agents=n_agents, obs_dim=obs_dim, act_dim=act_dim, hidden=hidden, depth=depth)
    mlp = StackedMultiAgentMLP(
        n_agent_inputs=obs_dim,
        n_agent_outputs=act_dim,
        n_agents=n_agents,
        centralised=False,
        share_params=share_params,
        depth=depth,
        num_cells=hidden,
        activation_class=activation_class,
        device=device,
    )
    return TensorDictModule(nn.Sequential(mlp, nn.Tanh()), in_keys=[observation_key], out_keys=[action_key])


def ego_first(x: Tensor) -> Tensor:
    """``[*B, N, D] → [*B, N, N·D]``: row k is the joint input ordered k, k+1, ..., k−1 (cyclic), so
    a network shared by all agents still knows whose value it computes.

    >>> ego_first(torch.tensor([[1.0], [2.0], [3.0]])).tolist()
    [[1.0, 2.0, 3.0], [2.0, 3.0, 1.0], [3.0, 1.0, 2.0]]
    """
    n = x.shape[-2]
    ar = torch.arange(n, device=x.device)
    idx = (ar[:, None] + ar[None, :]) % n
    return x[..., idx, :].flatten(-2)


class TwinQNet(nn.Module):
    """``num_q`` independent Q networks (Q_1, Q_2 by default), ``(obs [*B,N,O], action [*B,N,A]) →
    [*B,N,num_q]``; ``num_q=1`` is MADDPG's single centralised critic.

    ``centralised=True``: Q_k of agent k sees every agent's (o, a). With ``ego_first`` (default)
    the joint input of agent k is ordered k, k+1, ..., k−1 (cyclic) and fed to a decentralised
    MultiAgentMLP, so even shared parameters give agent-specific values (TorchRL's
    ``centralised=True, share_params=True`` returns the same Q for every agent, which cannot fit
    per-agent rewards). ``ego_first=False`` uses TorchRL's centralised MultiAgentMLP as is.
    ``centralised=False``: each agent's Q sees only its own (o_k, a_k).
    """

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        act_dim: int = 3,
        hidden: int = 256,
        depth: int = 2,
        share_params: bool = True,
        centralised: bool = True,
        ego_first: bool = True,
        activation_class: type[nn.Module] = nn.ReLU,
        device: torch.device | str | None = None,
        num_q: int = 2,
    ) -> None:
        super().__init__()
        _check_sizes(n_agents=n_agents, obs_dim=obs_dim, act_dim=act_dim, hidden=hidden, depth=depth)
        if num_q not in (1, 2):
            raise ValueError(f"num_q must be 1 (MADDPG) or 2 (twin critics), got {num_q!r}")
        self.n_agents, self.centralised, self.ego_first, self.num_q = n_agents, centralised, ego_first, num_q
        d = obs_dim + act_dim
        rolled = centralised and ego_first
        kwargs = dict(
            n_agent_inputs=n_agents * d if rolled else d,
            n_agent_outputs=1,
            n_agents=n_agents,
            centralised=centralised and not ego_first,
            share_params=share_params,
            depth=depth,
            num_cells=hidden,
            activation_class=activation_class,
            device=device,
        )
        self.q1 = StackedMultiAgentMLP(**kwargs)
        self.q2 = StackedMultiAgentMLP(**kwargs) if num_q == 2 else None

    def forward(self, obs: Tensor, action: Tensor) -> Tensor:
        x = torch.cat([obs, action], dim=-1)
        if self.centralised and self.ego_first:
            x = ego_first(x)  # [*B, N, N*(O+A)]
        if self.q2 is None:
            return self.q1(x)
        return torch.cat([self.q1(x), self.q2(x)], dim=-1)


def make_critic(
    n_agents: int,
    obs_dim: int,
    act_dim: int = 3,
    hidden: int = 256,
    depth: int = 2,
    share_params: bool = True,
    centralised: bool = True,
    device: torch.device | str | None = None,
    ego_first: bool = True,
    activation_class: type[nn.Module] = nn.ReLU,
    observation_key: NestedKey = OBS_KEY,
    action_key: NestedKey = ACTION_KEY,
    value_key: NestedKey = Q_KEY,
    num_q: int = 2,
) -> TensorDictModule:
    """Centralised critics with ``num_q`` heads as a TensorDictModule, see :class:`TwinQNet`:
    ``num_q=2`` twin (clipped double-Q, eq27) critics, ``num_q=1`` MADDPG's single critic.

    >>> critic = make_critic(n_agents=2, obs_dim=4, hidden=8, num_q=1)
    >>> q_values(critic, torch.zeros(5, 2, 4), torch.zeros(5, 2, 3)).shape
    torch.Size([5, 2, 1])
    """
    net = TwinQNet(
        n_agents,
        obs_dim,
        act_dim,
        hidden=hidden,
        depth=depth,
        share_params=share_params,
        centralised=centralised,
        ego_first=ego_first,
        activation_class=activation_class,
        device=device,
        num_q=num_q,
    )
    return TensorDictModule(net, in_keys=[observation_key, action_key], out_keys=[value_key])


class StateValueNet(nn.Module):
    """State values ``V_i`` of every agent, ``obs [*B, N, O] → [*B, N, 1]`` (on-policy critics).

    ``centralised=True`` (MAPPO, MA-A3C): V_i sees every agent's observation, ego-first ordered
    (:func:`ego_first`), so shared parameters still give per-agent values for per-agent rewards;
    ``centralised=False`` (IPPO): V_i sees o_i only.
    """

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        hidden: int = 256,
        depth: int = 2,
        share_params: bool = True,
        centralised: bool = True,
        activation_class: type[nn.Module] = nn.ReLU,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        _check_sizes(n_agents=n_agents, obs_dim=obs_dim, hidden=hidden, depth=depth)
        self.centralised = centralised
        self.mlp = StackedMultiAgentMLP(
            n_agent_inputs=n_agents * obs_dim if centralised else obs_dim,
            n_agent_outputs=1,
            n_agents=n_agents,
            centralised=False,
            share_params=share_params,
            depth=depth,
            num_cells=hidden,
            activation_class=activation_class,
            device=device,
        )

    def forward(self, obs: Tensor) -> Tensor:
        return self.mlp(ego_first(obs) if self.centralised else obs)


def make_value_network(
    n_agents: int,
    obs_dim: int,
    hidden: int = 256,
    depth: int = 2,
    share_params: bool = True,
    centralised: bool = True,
    device: torch.device | str | None = None,
    observation_key: NestedKey = OBS_KEY,
    value_key: NestedKey = VALUE_KEY,
) -> TensorDictModule:
    """:class:`StateValueNet` as a TensorDictModule writing ``("agents", "state_value")``.

    >>> v = make_value_network(n_agents=2, obs_dim=4, hidden=8)
    >>> v(TensorDict({("agents", "observation"): torch.zeros(5, 2, 4)}, [5]))["agents", "state_value"].shape
    torch.Size([5, 2, 1])
    """
    net = StateValueNet(
        n_agents,
        obs_dim,
        hidden=hidden,
        depth=depth,
        share_params=share_params,
        centralised=centralised,
        device=device,
    )
    return TensorDictModule(net, in_keys=[observation_key], out_keys=[value_key])


def make_twin_critic(n_agents: int, obs_dim: int, *args, **kwargs) -> TensorDictModule:
    """Twin (clipped double-Q, eq27) critics: :func:`make_critic` with ``num_q=2``.

    >>> critic = make_twin_critic(n_agents=2, obs_dim=4, hidden=8)
    >>> q_values(critic, torch.zeros(5, 2, 4), torch.zeros(5, 2, 3)).shape
    torch.Size([5, 2, 2])
    """
    return make_critic(n_agents, obs_dim, *args, num_q=2, **kwargs)


def q_values(critic: TensorDictModule, observation: Tensor, action: Tensor) -> Tensor:
    """Q(s, a) for arbitrary tensors ``[*B, N, O]``, ``[*B, N, A]`` (any leading dims, e.g. a
    candidate dim ``[K, B, N, A]`` with the observation expanded) → ``[*B, N, num_q]``.

    Uses the critic's own in/out keys, so parameters swapped in with ``params.to_module(critic)``
    are honoured.
    """
    obs_key, act_key = critic.in_keys[0], critic.in_keys[1]
    if observation.shape[:-1] != action.shape[:-1]:
        raise ValueError(
            f"observation {tuple(observation.shape)} and action {tuple(action.shape)} must share "
            "all dims but the last"
        )
    td = TensorDict({obs_key: observation, act_key: action}, batch_size=observation.shape[:-2])
    return critic(td).get(critic.out_keys[0])


def _trained_copies(loss: nn.Module, network: str) -> tuple[nn.Module, list]:
    """``(module, [params of each copy])`` of the critic ``loss`` trains as ``<network>_params``:
    one copy, or the stacked copies of TorchRL's ``TD3Loss``/``SACLoss`` (a leading batch dim)."""
    p = getattr(loss, f"{network}_params", None)
    if p is None:
        raise ValueError(f"{type(loss).__name__} has no {network}_params (is {network!r} its critic?)")
    return getattr(loss, network), [p[i] for i in range(p.batch_size[0])] if p.batch_dims else [p]


class _CriticView(nn.Module):
    """Q_1 of the (possibly copied) critic parameters a loss module trains; no parameters of its own."""

    def __init__(self, loss: nn.Module, network: str, index: int) -> None:
        super().__init__()
        self.__dict__["_loss"] = loss  # not registered: the parameters stay the critic loss's
        self.network, self.index = network, index

    def forward(self, observation: Tensor, action: Tensor) -> Tensor:
        net, copies = _trained_copies(self.__dict__["_loss"], self.network)
        with copies[self.index].to_module(net):
            return q_values(net, observation, action)[..., :1]


def trained_q_values(
    loss: nn.Module, observation: Tensor, action: Tensor, network: str | None = None
) -> Tensor:
    """Every head of every copy of the critic a loss module trains, ``[*B, N, K]`` (K = heads ×
    copies, copy-major): Q of :class:`~sdamarl.losses.TwinQLoss` (its heads), of TorchRL's
    ``DDPGLoss`` (``value_network``, one head) and of ``TD3Loss``/``SACLoss`` (their stacked
    copies). ``network`` defaults to ``"qvalue_network"`` when the loss has one, else
    ``"value_network"``. A state-value critic (no action input) is refused."""
    if network is None:
        network = "qvalue_network" if hasattr(loss, "qvalue_network_params") else "value_network"
    net, copies = _trained_copies(loss, network)
    if len(net.in_keys) < 2:
        raise ValueError(f"{type(loss).__name__}.{network} reads {net.in_keys}: a state value, not Q(s, a)")
    out = []
    for params in copies:
        with params.to_module(net):
            out.append(q_values(net, observation, action))
    return torch.cat(out, dim=-1)


def critic_view(
    loss: nn.Module,
    network: str = "qvalue_network",
    index: int = 0,
    observation_key: NestedKey = OBS_KEY,
    action_key: NestedKey = ACTION_KEY,
    value_key: NestedKey = Q_KEY,
) -> TensorDictModule:
    """A value network that evaluates the critic *as another loss module trains it*: the first head
    of copy ``index`` of ``loss.<network>_params`` (TorchRL's ``TD3Loss``/``SACLoss`` train stacked
    copies, not the module they were given). An actor loss built on it (e.g. TorchRL's
    ``DDPGLoss``) maximises the critic the critic step trains; it has no parameters of its own, so
    the actor's optimiser never touches the critic."""
    return TensorDictModule(
        _CriticView(loss, network, index), in_keys=[observation_key, action_key], out_keys=[value_key]
    )
