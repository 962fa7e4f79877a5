"""Recipe configuration: a YAML file beside the recipe plus ``key=value`` command-line overrides.

Unknown keys and badly typed values are errors that name the key and what is allowed; every run
writes its resolved config into its own folder.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf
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
    default: str | Path, argv: Sequence[str] = (), open_sections: Sequence[str] = ("env",)
) -> DictConfig:
    """Load ``default`` and apply ``argv`` overrides (``a.b=value``), rejecting unknown keys.

    ``open_sections`` accept new keys here (the world validates its own keywords).

    ``preset=<name>`` (first) merges ``<default stem>_<name>.yaml`` from the same folder before the
    other overrides, e.g. ``python recipes/sdamarl.py preset=paper``.
    """
    default = Path(default)
    base = OmegaConf.load(default)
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


def _merge(base: DictConfig, extra: DictConfig, origin: str) -> DictConfig:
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
