"""The registries: algorithms by name, and loss factories by update-step kind and name.

- :func:`register_algorithm` (a class decorator): ``ALGORITHMS[cls.name] = cls``; the recipe of an
  algorithm is ``recipes/<name>.py`` and its config ``recipes/<name>.yaml`` (found by the name);
- :func:`register_loss` (a function decorator): a loss factory ``(algorithm, algo_cfg) ->
  LossModule`` selectable by ``algo.<kind>_loss=<name>`` (SDA-MARL's four steps) or ``algo.loss``
  (a baseline's one update step); :func:`resolve_loss` also accepts ``"package.module:factory"``.

User code registers its own the same way (``recipes/custom_loss_example.py``)::

    from sdamarl.algorithms import register_loss

    @register_loss("actor", "bc_min_q")
    def bc_min_q(algorithm, algo): ...
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING, TypeVar

from torchrl.objectives import LossModule

if TYPE_CHECKING:
    from sdamarl.algorithms.base import Algorithm

__all__ = [
    "ALGORITHMS",
    "LOSS_KEYS",
    "LOSS_REGISTRIES",
    "get_algorithm",
    "register_algorithm",
    "register_loss",
    "resolve_loss",
]

A = TypeVar("A", bound="type[Algorithm]")

#: Registered algorithms by name (``cls.name``), in registration order.
ALGORITHMS: dict[str, type[Algorithm]] = {}


def register_algorithm(cls: A) -> A:
    """Register ``cls`` under ``cls.name`` (a class decorator; user code too)."""
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    ALGORITHMS[cls.name] = cls
    return cls


def get_algorithm(name: str) -> type[Algorithm]:
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; allowed: {sorted(ALGORITHMS)}")
    return ALGORITHMS[name]


#: Loss factories by config name. Each takes ``(algorithm, algo_cfg)`` and returns a LossModule;
#: ``algorithm`` is the built :class:`~sdamarl.algorithms.SDAMARL` (its ``actor``, ``critic``,
#: ``policy``, ``ema_policy``, ``d_critic``, ``bc_weight``, ``base``).
ACTOR_LOSSES: dict[str, Callable[..., LossModule]] = {}
CRITIC_LOSSES: dict[str, Callable[..., LossModule]] = {}
DIFFUSION_LOSSES: dict[str, Callable[..., LossModule]] = {}
DIFFUSION_CRITIC_LOSSES: dict[str, Callable[..., LossModule]] = {}
#: Losses of a baseline's single update step (``algo.loss``), e.g. a variant of TorchRL's DDPGLoss.
STEP_LOSSES: dict[str, Callable[..., LossModule]] = {}
LOSS_REGISTRIES = {
    "step": STEP_LOSSES,
    "actor": ACTOR_LOSSES,
    "critic": CRITIC_LOSSES,
    "diffusion": DIFFUSION_LOSSES,
    "diffusion_critic": DIFFUSION_CRITIC_LOSSES,
}


def register_loss(kind: str, name: str, factory: Callable[..., LossModule] | None = None):
    """Register a loss factory ``(algorithm, algo_cfg) -> LossModule`` under ``algo.<kind>_loss=name``.

    ``kind`` is ``"actor"``, ``"critic"``, ``"diffusion"`` or ``"diffusion_critic"`` (SDA-MARL's
    steps), or ``"step"`` (the one update step of a baseline, ``algo.loss``). Usable as a
    decorator: ``@register_loss("actor", "td3_bc")``.
    """
    if kind not in LOSS_REGISTRIES:
        raise ValueError(f"unknown loss kind {kind!r}; allowed: {list(LOSS_REGISTRIES)}")

    def deco(fn):
        LOSS_REGISTRIES[kind][name] = fn
        return fn

    return deco if factory is None else deco(factory)


LOSS_KEYS = {
    "step": "loss",
    "actor": "actor_loss",
    "critic": "critic_loss",
    "diffusion": "diffusion_loss",
    "diffusion_critic": "diffusion_critic_loss",
}


def resolve_loss(kind: str, name: str) -> Callable[..., LossModule]:
    """The factory registered as ``name`` for ``kind``, or ``"package.module:function"``."""
    if name in LOSS_REGISTRIES[kind]:
        return LOSS_REGISTRIES[kind][name]
    key, allowed = f"algo.{LOSS_KEYS[kind]}", [*LOSS_REGISTRIES[kind], "<package.module>:<factory>"]
    if isinstance(name, str) and ":" in name:
        module, _, attr = name.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as err:
            msg = f"bad value for {key!r}: cannot import {name!r} ({err}); allowed: {allowed}"
            raise ValueError(msg) from None
    raise ValueError(f"bad value for {key!r}: {name!r}; allowed: {allowed}")
