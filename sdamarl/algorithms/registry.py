"""The registries: algorithms by name, and loss factories by update-step kind and name.

- :func:`register_algorithm` (a class decorator): ``ALGORITHMS[cls.name] = cls``; the recipe of an
  algorithm is ``recipes/<name>.py`` and its config ``recipes/<name>.yaml`` (found by the name);
- :func:`register_loss` (a function decorator): a loss factory ``(algorithm, algo_cfg) ->
  LossModule`` selectable by ``algo.<kind>_loss=<name>`` (SDA-MARL's four steps) or ``algo.loss``
  (a baseline's one update step); :func:`resolve_loss` also accepts ``"package.module:factory"``.

A name is registered once. A second registration under a taken name raises ``ValueError`` naming
the name, what holds it and what was refused, unless it is the same definition run again: the same
``__module__`` and ``__qualname__`` (a module re-imported or reloaded, a test body that defines and
registers a class or factory run twice); the newer object then replaces the older. A class of
another module (a copy, a subclass reusing the name, a script run as ``__main__`` and imported by
name too) is refused and the first registration kept: choose another name, or ``del
ALGORITHMS[name]`` (``LOSS_REGISTRIES[kind][name]``) first to replace it on purpose.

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


def _qualified(obj: object) -> str:
    """``module.qualname`` of a class or function (its ``repr`` for an object without a qualname)."""
    qualname = getattr(obj, "__qualname__", None)
    return repr(obj) if qualname is None else f"{getattr(obj, '__module__', '?')}.{qualname}"


def _check_free(registry: dict[str, object], name: str, new: object, what: str) -> None:
    """Raise ``ValueError`` when ``name`` holds something other than ``new`` or a reload of it (the
    same ``__module__`` and ``__qualname__``; an object without a qualname only as itself)."""
    old = registry.get(name)
    if old is None or old is new:
        return
    if getattr(old, "__qualname__", None) is not None and (old.__module__, old.__qualname__) == (
        getattr(new, "__module__", None),
        getattr(new, "__qualname__", None),
    ):
        return  # the same definition run again (a re-imported module): the newer one replaces it
    raise ValueError(
        f"{what} {name!r} is already registered to {_qualified(old)}; refusing {_qualified(new)} "
        f"(choose another name, or delete the registered one first)"
    )


def register_algorithm(cls: A) -> A:
    """Register ``cls`` under ``cls.name`` (a class decorator; user code too). A name taken by another
    class is refused (``ValueError``); the same class reloaded replaces it (see the module docstring)."""
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    _check_free(ALGORITHMS, cls.name, cls, "algorithm name")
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
    decorator: ``@register_loss("actor", "td3_bc")``. A name of ``kind`` taken by another factory is
    refused (``ValueError``); the same factory reloaded replaces it (see the module docstring).
    """
    if kind not in LOSS_REGISTRIES:
        raise ValueError(f"unknown loss kind {kind!r}; allowed: {list(LOSS_REGISTRIES)}")

    def deco(fn):
        _check_free(LOSS_REGISTRIES[kind], name, fn, f"{kind} loss")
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
