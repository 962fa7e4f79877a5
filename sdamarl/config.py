"""Recipe configuration: a YAML file beside the recipe plus ``key=value`` command-line overrides.

Unknown keys and badly typed values are errors that name the key and what is allowed; every run
writes its resolved config into its own folder.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, ValidationError


def _allowed_keys(cfg: DictConfig, prefix: str = "") -> list[str]:
    keys = []
    for key, value in cfg.items():
        name = f"{prefix}{key}"
        keys.append(name)
        if isinstance(value, DictConfig):
            keys += _allowed_keys(value, f"{name}.")
    return keys


def load_config(
    default: str | Path,
    argv: Sequence[str] = (),
    open_sections: Sequence[str] = ("env",),
    defaults: str | Path | None = None,
) -> DictConfig:
    """Load ``default`` and apply ``argv`` overrides (``a.b=value``), rejecting unknown keys.

    ``defaults`` (a file name beside ``default``, or a path; ``recipes/defaults.yaml`` is shared by
    every recipe) is loaded first when it exists and ``default`` (the recipe's own yaml, holding what
    differs and the recipe's own keys) merged over it; ``None`` loads ``default`` alone.
    ``open_sections`` accept new keys from the command line (the world validates its own keywords).

    ``preset=<name>`` (first) merges ``<default stem>_<name>.yaml`` from the same folder before the
    other overrides, e.g. ``python recipes/sdamarl.py preset=paper``.
    """
    default = Path(default)
    base = OmegaConf.load(default)
    if defaults is not None:
        shared = default.parent / defaults if not Path(defaults).is_absolute() else Path(defaults)
        if shared.exists() and shared.resolve() != default.resolve():
            base = OmegaConf.merge(OmegaConf.load(shared), base)
    argv = list(argv)
    for arg in argv:
        if "=" not in arg:
            raise ValueError(f"bad argument {arg!r}: overrides look like key=value (e.g. seed=3)")
    preset = [a.split("=", 1)[1] for a in argv if a.startswith("preset=")]
    argv = [a for a in argv if not a.startswith("preset=")]
    OmegaConf.set_struct(base, True)
    for section in open_sections:
        if section in base:
            OmegaConf.set_struct(base[section], False)
    if preset:
        path = default.with_name(f"{default.stem}_{preset[-1]}.yaml")
        if not path.exists():
            found = default.parent.glob(f"{default.stem}_*.yaml")
            options = sorted(p.stem.removeprefix(default.stem + "_") for p in found)
            raise ValueError(f"unknown preset {preset[-1]!r}; allowed: {options}")
        base = _merge(base, OmegaConf.load(path), f"preset {path.name}")
    return _merge(base, OmegaConf.from_dotlist(argv), "command line")


_TYPE_NAMES = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _check_types(base: DictConfig, extra: DictConfig, origin: str, prefix: str = "") -> None:
    """A value must have the type of the default it replaces (an int where a float is expected is
    fine, ``null`` always is); open sections and keys whose default is ``null`` take anything."""
    for key, value in extra.items_ex(resolve=False) if isinstance(extra, DictConfig) else ():
        name = f"{prefix}{key}"
        if key not in base or base._get_node(key)._is_missing():
            continue
        default = base[key]
        if isinstance(default, DictConfig):
            if isinstance(value, DictConfig) and OmegaConf.is_struct(default):
                _check_types(default, value, origin, f"{name}.")
            continue
        if default is None or value is None:
            continue
        kind = type(default)
        if kind is bool:
            ok = isinstance(value, bool)
        elif kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif kind is float:
            ok = isinstance(value, int | float) and not isinstance(value, bool)
        elif kind is str:
            ok = isinstance(value, str)
        else:  # lists: a single string stands for a one-element list (logger.backend=csv)
            ok = isinstance(value, str | ListConfig | list)
        if not ok:
            expected = _TYPE_NAMES.get(kind, "a list")
            raise ValueError(
                f"bad value for {name!r} ({origin}): {value!r} is not {expected} (default: {default!r})"
            )


def _merge(base: DictConfig, extra: DictConfig, origin: str) -> DictConfig:
    _check_types(base, extra, origin)
    try:
        merged = OmegaConf.merge(base, extra)
    except (ConfigKeyError, ConfigAttributeError) as err:
        key = getattr(err, "full_key", None) or str(err)
        raise ValueError(
            f"unknown config key {key!r} ({origin}); allowed: {', '.join(_allowed_keys(base))}"
        ) from None
    except ValidationError as err:
        raise ValueError(f"bad value for {err.full_key!r} ({origin}): {err.msg}") from None
    return merged


def run_dir(root: str | Path | None, recipe: str, scenario: str) -> Path:
    """A fresh folder ``<root or runs>/<recipe>-<scenario>-<time>`` (suffixed if it exists)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(root) if root else Path("runs") / f"{recipe}-{scenario}-{stamp}"
    path, k = base, 1
    while path.exists() and any(path.iterdir()):
        path, k = base.with_name(f"{base.name}-{k}"), k + 1
    path.mkdir(parents=True, exist_ok=True)
    return path


def save_config(cfg: DictConfig, folder: Path) -> Path:
    path = Path(folder) / "config.yaml"
    OmegaConf.save(cfg, path, resolve=True)
    return path


def check_choices(cfg: DictConfig, choices: Mapping[str, Sequence[Any]]) -> None:
    """Raise ``ValueError`` naming the key and the allowed values for every enum-like option.

    ``choices`` maps dotted keys to allowed values; a list-valued option (e.g. a list of logger
    backends) is checked element by element.
    """
    for key, allowed in choices.items():
        value = OmegaConf.select(cfg, key)
        values = list(value) if isinstance(value, Sequence) and not isinstance(value, str) else [value]
        for v in values:
            if v not in allowed:
                raise ValueError(f"bad value for {key!r}: {v!r}; allowed: {list(allowed)}")


#: For each run-config key added to the recipes after runs had been saved, the value that runs what
#: the code did before the key existed: a saved config that lacks the key ran this value. Each is
#: the key's default when it was added, which kept the earlier behaviour (the rule for new
#: switches; where ledger cells were adopted across the change, a same-seed run on both commits
#: gave identical metrics). A run resumed or loaded from before the key takes this value, and the
#: results ledger reads its cells so (``sdamarl.benchmark.ledger.config_changes``). When you add a
#: key to a recipe, add it here with the value that keeps the old behaviour.
BEFORE_IT_EXISTED: dict[str, Any] = {
    "algo": {
        "actor_batch_priorities": False,  # 98b728c
        "bc_ratio": None,  # a fixed λ (the default became 0.33 later: e6b124b)
        "bc_ratio_horizon": 10,  # only read with a bc_ratio
        "bc_ratio_interval": 4,  # f039687: the rule ran in the diagnostics' rounds, every 4th batch
        "bc_ratio_batch": 256,  # f039687: on the diagnostics' batch
        "critic_batch": "replay",  # 0facc1b
        "diffusion_batch": None,  # the paper's pairing with algo.supervised
        "lr_scale": 1.0,  # d0425d1
    },
    "harvest": {"store": "labelled"},  # 9798913
    "eval": {"video": False, "video_fps": 20},  # filming off: no metric reads it
    "precision": "fp32",  # every update ran in fp32 before bf16 autocast was a choice
    # the module path ran then, and the fast path gives it bit for bit (the same ops in the same
    # order, fp32 or bf16: tests/test_tensor_losses.py) for every algorithm it covers, eager
    # (compile=false, as every ledger cell ran); the other algorithms do not read update_path
    "update_path": "fast",
}
