"""Training-time output: TorchRL logger backends behind one call, and a quiet progress bar.

- :class:`MultiLogger`: several ``torchrl.record.loggers`` backends behind one
  ``log(scalars, step)``. A backend that raises (disk full, a W&B error) is warned about once
  (``RuntimeWarning`` naming the backend and the error) and disabled for the rest of the run; the
  other backends keep logging and training goes on. Disabled rather than retried: a full disk or
  a dead W&B run rarely recovers within a run, and a retry on every call could stall training
  (a retry that half-wrote a CSV line would also leave a corrupt log).
- :func:`make_logger`: CSV / TensorBoard / W&B (offline) backends from ``logger.backend``.
- :func:`progress_bar`: a tqdm bar that is off when stderr is not a terminal (a redirected
  run writes no bar updates into its log) and redraws at most every
  :data:`PROGRESS_MININTERVAL` seconds, on one line (``dynamic_ncols``) otherwise.

This module is named ``loggers`` (as ``torchrl.record.loggers``), not ``logging``, so that it never
shadows the standard library's ``logging``.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf
from tqdm import tqdm

__all__ = [
    "LOGGER_BACKENDS",
    "PROGRESS_MININTERVAL",
    "MultiLogger",
    "flat_hparams",
    "make_logger",
    "progress_bar",
]

LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")
#: Seconds between two redraws of a progress bar in a terminal.
PROGRESS_MININTERVAL = 3.0


def flat_hparams(cfg: Mapping[str, Any] | DictConfig) -> dict[str, bool | int | float | str]:
    """A (nested) config as ``{"algo.lr": 3e-4, ...}`` with scalar values: TensorBoard's
    ``add_hparams`` rejects nested dicts and lists; lists and ``None`` become strings."""
    if isinstance(cfg, (DictConfig, ListConfig)):
        cfg = OmegaConf.to_container(cfg, resolve=True)
    out: dict[str, bool | int | float | str] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, Mapping):
            for key, value in node.items():
                walk(value, f"{prefix}.{key}" if prefix else str(key))
        elif isinstance(node, (bool, int, float, str)):
            out[prefix] = node
        else:
            out[prefix] = str(node)

    walk(cfg, "")
    return out


class MultiLogger:
    """Several ``torchrl.record.loggers`` backends behind one ``log(dict, step)``.

    Args:
        loggers: the backends, as ``{name: logger}`` or a sequence (named by their class).

    A backend whose ``log_scalar`` or ``log_hparams`` raises an ``Exception`` is disabled after
    one ``RuntimeWarning`` naming it and the error; :attr:`failures` lists them.
    """

    def __init__(self, loggers: Sequence[Any] | Mapping[str, Any]) -> None:
        if isinstance(loggers, Mapping):
            names, backends = [str(k) for k in loggers], list(loggers.values())
        else:
            backends = list(loggers)
            names = []
            for lg in backends:
                name = type(lg).__name__
                names.append(name if name not in names else f"{name}#{names.count(name) + 1}")
        self.loggers = backends
        self.names = names
        self.failures: dict[str, str] = {}  # disabled backend -> the error that disabled it

    @property
    def active(self) -> dict[str, Any]:
        """The backends still logging, by name."""
        return {n: lg for n, lg in zip(self.names, self.loggers) if n not in self.failures}

    def _fail(self, name: str, method: str, err: Exception) -> None:
        self.failures[name] = f"{type(err).__name__}: {err}"
        warnings.warn(
            f"logger backend {name!r} failed in {method} ({self.failures[name]}); it is disabled for "
            "the rest of the run, the other backends keep logging",
            RuntimeWarning,
            stacklevel=3,
        )

    def log(self, scalars: Mapping[str, Any], step: int) -> None:
        """``log_scalar`` of every value that is not ``None`` / NaN, on every active backend."""
        values = {}
        for key, value in scalars.items():
            if value is None:
                continue
            value = float(value)
            if not math.isnan(value):
                values[key] = value
        for name, lg in self.active.items():
            try:
                for key, value in values.items():
                    lg.log_scalar(key, value, step=step)
            except Exception as err:  # disk full, network, W&B: warn once, disable, go on
                self._fail(name, "log_scalar", err)

    def each(self, method: str, fn: Callable[[str, Any], None]) -> None:
        """``fn(name, backend)`` on every active backend (e.g. :func:`sdamarl.video.log_video`); a
        backend for which it raises is disabled as in :meth:`log` (``method`` names the call)."""
        for name, lg in self.active.items():
            try:
                fn(name, lg)
            except Exception as err:
                self._fail(name, method, err)

    def log_hparams(self, cfg: Mapping[str, Any] | DictConfig) -> None:
        """The config, flattened (:func:`flat_hparams`), on every active backend."""
        flat = flat_hparams(cfg)
        for name, lg in self.active.items():
            try:
                lg.log_hparams(flat)
            except Exception as err:
                self._fail(name, "log_hparams", err)


def make_logger(
    backends: str | Sequence[str], exp_name: str, folder: str | Path, project: str = "sdamarl"
) -> MultiLogger:
    """CSV / TensorBoard / W&B (offline) backends writing under ``folder/logs``; ``"none"`` adds none.

    A backend that cannot be built (W&B not installed) raises; one that fails later is disabled
    by :class:`MultiLogger`."""
    from torchrl.record.loggers import CSVLogger, TensorboardLogger

    names = [backends] if isinstance(backends, str) else list(backends)
    bad = [b for b in names if b not in LOGGER_BACKENDS]
    if bad:
        raise ValueError(f"bad value for 'logger.backend': {bad}; allowed: {list(LOGGER_BACKENDS)}")
    log_dir = str(Path(folder) / "logs")
    loggers: dict[str, Any] = {}
    for b in dict.fromkeys(names):  # each backend once, in the given order
        if b == "csv":
            loggers[b] = CSVLogger(exp_name, log_dir=log_dir)
        elif b == "tensorboard":
            loggers[b] = TensorboardLogger(exp_name, log_dir=log_dir)
        elif b == "wandb":
            from torchrl.record.loggers import WandbLogger

            os.environ.setdefault("WANDB_MODE", "offline")
            loggers[b] = WandbLogger(exp_name, offline=True, save_dir=log_dir, project=project)
    return MultiLogger(loggers)


class _Bar(tqdm):
    """tqdm whose ``set_postfix`` / ``set_description`` do not force a redraw by default (tqdm's
    ``refresh=True`` redraws on every call, bypassing ``mininterval``): the next ``update`` past
    ``mininterval`` (or ``close``) shows them."""

    def set_postfix(self, ordered_dict=None, refresh: bool = False, **kwargs: Any) -> None:
        super().set_postfix(ordered_dict, refresh=refresh, **kwargs)

    def set_postfix_str(self, s: str = "", refresh: bool = False) -> None:
        super().set_postfix_str(s, refresh=refresh)

    def set_description(self, desc: str | None = None, refresh: bool = False) -> None:
        super().set_description(desc, refresh=refresh)

    def set_description_str(self, desc: str | None = None, refresh: bool = False) -> None:
        super().set_description_str(desc, refresh=refresh)


def progress_bar(total: int | None, enabled: bool = True, **kw: Any) -> tqdm:
    """A tqdm bar: disabled when ``enabled`` is false or its stream (``file``, default stderr) is
    not a terminal (tqdm's ``disable=None``), else redrawn on one line at most every
    :data:`PROGRESS_MININTERVAL` seconds, also by ``set_postfix`` (whose ``refresh`` defaults to
    False here). ``kw`` goes to ``tqdm`` (``unit``, ``initial``, ``desc``, ...)."""
    kw.setdefault("mininterval", PROGRESS_MININTERVAL)
    kw.setdefault("dynamic_ncols", True)  # truncated to the terminal width: never wraps
    return _Bar(total=total, disable=None if enabled else True, **kw)
