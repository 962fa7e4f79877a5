"""What code a benchmark cell ran on, and which cells ran on older code than the newest.

    code_version(repo)                    # {"commit", "commit_time", "code", "dirty"} of HEAD
    code_version(repo, commit="1a2b3c4")  # an earlier commit's (``action=publish commit=...``)
    is_older(record.code, newest(r.code for r in records))

A cell's ``cell.json`` records :func:`code_version` of the repository its recipe runs from, taken
when its training process starts:

- ``commit``: ``git rev-parse HEAD``; ``commit_time``: its committer time (UTC, ISO 8601).
- ``code``: a fingerprint of what decides a cell's numbers: the git trees of :data:`CODE_PATHS`
  (``sdamarl/``, ``envs/``, ``recipes/``) at that commit. Docs, tests and the results ledger are
  left out, so a commit that only adds ledger entries or docs keeps the fingerprint.
- ``dirty``: the working tree had uncommitted changes to tracked files under those folders (the
  fingerprint then does not say exactly what ran); ``None`` where unknown (a commit given by hand).
- ``earlier``: the commits of earlier pieces of a cell resumed on other code (absent otherwise).

**A frozen campaign.** ``action=freeze`` writes :data:`FROZEN_FILE` into a preset's ledger
(:func:`freeze_record`: the fingerprint, commit and lock of a clean tree on the lock's builds); from
then on the benchmark refuses to train a cell of that preset on any other code or lock, and its
report scores only the cells of that code and lock, listing any other apart (:func:`apart_reason`).

Beside ``code``, ``cell.json`` records :func:`platform_info`: the CPU model, the Python and
library builds, and the lock (``requirements.lock``, the exact versions runs install): its hash
(``lock``) and whether the installed torch, torchrl and tensordict are the ones it pins
(``lock_installed``). The same code and seed repeat a cell bit for bit on one machine, not across
machines (docs/benchmark.md, "The code a cell ran on"): this says whether two cells could.

**Older code.** Among a set of cells (a preset's ledger), the newest code is that of the cell whose
commit has the latest commit time (ties: the larger sha, so every clone picks the same one). A cell
ran on older code when its fingerprint differs from the newest one's, or when part of it was trained
on other code (``earlier``). Both are read from the cells' own ``cell.json``: a report marks the same
cells on any clone, whatever commit that clone has checked out.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import platform
import subprocess
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "CODE_PATHS",
    "FROZEN_FILE",
    "LOCK_FILE",
    "apart_reason",
    "code_version",
    "freeze_record",
    "is_older",
    "lock_hash",
    "lock_pins",
    "newest",
    "platform_info",
    "read_frozen",
    "resumed_on",
]

#: the folders whose content decides a cell's numbers (their git trees make the fingerprint)
CODE_PATHS = ("sdamarl", "envs", "recipes")
#: the exact versions every run, CI and the benchmark install (made by uv from pyproject.toml)
LOCK_FILE = "requirements.lock"
#: the builds that decide a cell's floating-point results, checked against the lock's pins
LOCKED_BUILDS = ("torch", "torchrl", "tensordict")
#: in a preset's ledger: the code and lock its campaign is frozen at (``action=freeze``)
FROZEN_FILE = "frozen.json"


def _git(repo: Path, *args: str) -> str | None:
    """``git -C repo args`` stdout (stripped), None when git fails or is missing."""
    try:
        proc = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, check=False)
    except OSError:
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def code_version(repo: str | Path, commit: str = "HEAD") -> dict[str, Any] | None:
    """The code of ``repo`` at ``commit`` (see the module docstring); None when ``repo`` is not a
    git checkout or ``commit`` is not one of its commits. ``dirty`` is measured for ``HEAD`` only."""
    repo = Path(repo)
    sha = _git(repo, "rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}")
    if not sha:
        return None
    trees = [_git(repo, "rev-parse", f"{sha}:{p}") or "-" for p in CODE_PATHS]
    listing = "\n".join(f"{p} {t}" for p, t in zip(CODE_PATHS, trees))
    seconds = _git(repo, "show", "-s", "--format=%ct", sha)
    when = _dt.datetime.fromtimestamp(int(seconds), _dt.timezone.utc).isoformat() if seconds else None
    dirty = None
    if commit == "HEAD":
        status = _git(repo, "status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS)
        dirty = None if status is None else bool(status)
    return {
        "commit": sha,
        "commit_time": when,
        "code": hashlib.sha1(listing.encode()).hexdigest()[:12],
        "dirty": dirty,
    }


def _cpu_model() -> str:
    """The CPU's model name (Linux ``/proc/cpuinfo``; else :func:`platform.processor`)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def lock_hash(repo: str | Path) -> str | None:
    """The first 12 hex digits of the SHA-256 of ``repo``'s :data:`LOCK_FILE`; None without one."""
    path = Path(repo) / LOCK_FILE
    return hashlib.sha256(path.read_bytes()).hexdigest()[:12] if path.is_file() else None


def lock_pins(repo: str | Path) -> dict[str, str]:
    """``{package: version}`` of every ``name==version`` line of ``repo``'s :data:`LOCK_FILE`."""
    path = Path(repo) / LOCK_FILE
    if not path.is_file():
        return {}
    pins = {}
    for line in path.read_text().splitlines():
        head = line.split("\\")[0].split(";")[0].strip()
        if "==" in head and not head.startswith("#"):
            name, version = head.split("==", 1)
            pins[name.strip().lower().replace("_", "-")] = version.strip()
    return pins


def platform_info(repo: str | Path | None = None) -> dict[str, Any]:
    """What besides the code decides a cell's floating-point results: ``cpu`` (model name),
    ``machine`` (architecture), ``python``, ``torch``, ``torchrl``, ``tensordict`` (versions, the
    build's tag included); with ``repo``, also ``lock`` (:func:`lock_hash`) and
    ``lock_installed`` (whether each of :data:`LOCKED_BUILDS` is the version the lock pins; None
    without a lock). No host name or path: it goes into the committed ledger."""
    import tensordict
    import torch
    import torchrl

    info: dict[str, Any] = {
        "cpu": _cpu_model(),
        "machine": platform.machine(),
        "python": platform.python_version(),
        "torch": str(torch.__version__),
        "torchrl": str(torchrl.__version__),
        "tensordict": str(tensordict.__version__),
    }
    if repo is not None:
        pins = lock_pins(repo)
        info["lock"] = lock_hash(repo)
        info["lock_installed"] = (
            all(info[name].split("+")[0] == pins.get(name) for name in LOCKED_BUILDS) if pins else None
        )
    return info


def resumed_on(previous: Mapping[str, Any] | None, current: dict[str, Any] | None) -> dict[str, Any] | None:
    """``current`` for a cell resumed from a piece that ran on ``previous``: other code there adds
    its commit to ``earlier``, and a dirty piece makes the cell dirty."""
    if not previous or current is None:
        return current
    out = dict(current)
    earlier = list(previous.get("earlier") or ())
    if previous.get("code") != current.get("code"):
        earlier.append(previous.get("commit"))
    if earlier:
        out["earlier"] = earlier
    if previous.get("dirty"):
        out["dirty"] = True
    return out


def newest(versions: Iterable[Mapping[str, Any] | None]) -> dict[str, Any] | None:
    """The version with the latest ``commit_time`` (ties: the larger ``commit``); None if none has one."""
    known = [dict(v) for v in versions if v and v.get("commit_time") and v.get("code")]
    return max(known, key=lambda v: (v["commit_time"], v["commit"]), default=None)


def is_older(version: Mapping[str, Any] | None, newest_version: Mapping[str, Any] | None) -> bool:
    """Whether a cell that ran on ``version`` ran on older code than ``newest_version``: another
    fingerprint, or pieces trained on other code. Unknown versions are not marked."""
    if not version or not newest_version:
        return False
    return version.get("code") != newest_version.get("code") or bool(version.get("earlier"))


def freeze_record(repo: str | Path) -> dict[str, Any]:
    """What a campaign is frozen at: ``code``, ``commit``, ``commit_time`` (:func:`code_version` of
    ``repo``'s HEAD), ``lock`` (:func:`lock_hash`) and the ``platform`` it is frozen on
    (:func:`platform_info`, for the report's header). Refused (ValueError naming what is wrong)
    unless the tree is clean under :data:`CODE_PATHS`, has a lock, and runs the lock's builds."""
    code = code_version(repo)
    if code is None:
        raise ValueError(f"{str(repo)!r} is not a git checkout: a campaign is frozen at a commit")
    if code["dirty"] is not False:
        raise ValueError(
            f"the tree has uncommitted changes under {', '.join(f'{p}/' for p in CODE_PATHS)} "
            f"(dirty={code['dirty']!r}): commit them first, a campaign is frozen at a commit"
        )
    info = platform_info(repo)
    if info["lock"] is None:
        raise ValueError(f"no {LOCK_FILE} in {str(repo)!r}: a campaign is frozen at a lock")
    if info["lock_installed"] is not True:
        found = ", ".join(f"{b} {info[b]}" for b in LOCKED_BUILDS)
        pins = lock_pins(repo)
        wanted = ", ".join(f"{b} {pins.get(b)}" for b in LOCKED_BUILDS)
        raise ValueError(f"installed {found}; {LOCK_FILE} pins {wanted}: install from the lock first")
    platform_keys = ("cpu", "machine", "python", *LOCKED_BUILDS)
    return {
        "code": code["code"],
        "commit": code["commit"],
        "commit_time": code["commit_time"],
        "lock": info["lock"],
        "platform": {k: info[k] for k in platform_keys},
    }


def read_frozen(ledger: str | Path | None) -> dict[str, Any] | None:
    """The :data:`FROZEN_FILE` of a preset's ledger, None when it has none (or no ledger)."""
    if ledger is None:
        return None
    path = Path(ledger) / FROZEN_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def apart_reason(
    code: Mapping[str, Any] | None, platform: Mapping[str, Any] | None, frozen: Mapping[str, Any]
) -> str | None:
    """Why a cell that ran on ``code`` and ``platform`` (its ``cell.json``'s) is not of the campaign
    ``frozen`` (:func:`freeze_record`), or None when it is: the same fingerprint, no piece trained
    on other code (``earlier``), no uncommitted changes, the same lock, the lock's builds.

    >>> frozen = {"code": "aaa", "lock": "111"}
    >>> apart_reason({"code": "aaa", "dirty": False}, {"lock": "111", "lock_installed": True}, frozen)
    >>> apart_reason({"code": "bbb", "dirty": False}, {"lock": "111", "lock_installed": True}, frozen)
    "code bbb, not the campaign's aaa"
    >>> apart_reason({"code": "aaa", "dirty": False}, {"lock": "222", "lock_installed": True}, frozen)
    "lock 222, not the campaign's 111"
    """
    if not code:
        return "no recorded code"
    if code.get("code") != frozen["code"]:
        return f"code {code.get('code')}, not the campaign's {frozen['code']}"
    if code.get("earlier"):
        return "partly trained on other code (resumed)"
    if code.get("dirty") is not False:
        return "uncommitted changes"
    platform = platform or {}
    if platform.get("lock") != frozen["lock"]:
        return f"lock {platform.get('lock')}, not the campaign's {frozen['lock']}"
    if platform.get("lock_installed") is not True:
        return "builds other than the lock's"
    return None
