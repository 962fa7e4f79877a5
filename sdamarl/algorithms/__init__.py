"""One module per algorithm, each a few hooks over the shared learner and loop.

An algorithm registers itself (``@register_algorithm``, :mod:`sdamarl.algorithms.registry`) under its
``name``; ``ALGORITHMS`` maps names to classes in registration order. Importing this package imports
every module in it, so a new algorithm is one new module (plus its yaml, recipe and tests:
``docs/algorithms.md``, "Adding an algorithm"); ``register_algorithm`` and ``register_loss`` serve
user code too.
"""

from __future__ import annotations

import importlib
import pkgutil

from sdamarl.algorithms.base import Algorithm, OffPolicyAlgorithm
from sdamarl.algorithms.dsbm import DSBM
from sdamarl.algorithms.iddpg import IDDPG
from sdamarl.algorithms.ma_a3c import MAA3C
from sdamarl.algorithms.maac import MAAC
from sdamarl.algorithms.maddpg import MADDPG, MATD3
from sdamarl.algorithms.mappo import MAPPO
from sdamarl.algorithms.masac import MASAC
from sdamarl.algorithms.onpolicy import OnPolicyAlgorithm
from sdamarl.algorithms.registry import (
    ALGORITHMS,
    get_algorithm,
    register_algorithm,
    register_loss,
    resolve_loss,
)
from sdamarl.algorithms.sdamarl import SDAMARL

for _module in pkgutil.iter_modules(__path__):  # every algorithm module registers itself on import
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = [
    "ALGORITHMS",
    "DSBM",
    "IDDPG",
    "MAA3C",
    "MAAC",
    "MADDPG",
    "MAPPO",
    "MASAC",
    "MATD3",
    "SDAMARL",
    "Algorithm",
    "OffPolicyAlgorithm",
    "OnPolicyAlgorithm",
    "get_algorithm",
    "register_algorithm",
    "register_loss",
    "resolve_loss",
]
