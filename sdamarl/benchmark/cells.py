"""The benchmark's cells: which (group, scenario, seed) runs a config asks for, the command that
trains one as an ordinary run of its recipe, and running it (fresh, resumed, or skipped if done).

    cells = plan_cells(cfg)                    # every cell of every study, in run order
    result = run_cell(cells[0], root, cfg)     # trains (or resumes) it; writes cell.json

A cell's folder is an ordinary run folder (``config.yaml``, ``checkpoint.pt``, ``curve.json``,
``metrics.json``, ``logs/``) plus ``cell.json`` (status, wall time, return code, command, the code
it ran on: :func:`sdamarl.benchmark.provenance.code_version`) and,
after training, ``robustness.json``; the console output goes to ``seed<k>.log`` beside it. The
training runs in a child process (``python recipes/<algorithm>.py ...``): a crash or a leak stays
in that cell.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from sdamarl.benchmark.provenance import code_version, platform_info, resumed_on
from sdamarl.benchmark.records import budget, cell_folder, group_scenarios, scenario_seeds

__all__ = ["REPO", "Cell", "cell_command", "plan_cells", "read_json", "run_cell", "stop_live_cells"]

REPO = Path(__file__).resolve().parents[2]
#: the training processes running now (a runner stopping on a signal passes it on: they checkpoint)
LIVE: set[subprocess.Popen] = set()


def stop_live_cells(signum: int = signal.SIGTERM) -> None:
    """Send ``signum`` to every running cell: each finishes its batch, checkpoints and exits."""
    for proc in list(LIVE):
        if proc.poll() is None:
            proc.send_signal(signum)


@dataclass(frozen=True)
class Cell:
    group: str
    algorithm: str
    scenario: str
    seed: int
    overrides: tuple[str, ...]  # the group's, the benchmark's, the algorithm's (in that order)

    @property
    def name(self) -> str:
        return f"{self.group}/{self.scenario}/seed{self.seed}"


def plan_cells(cfg: DictConfig) -> list[Cell]:
    """Every cell, in run order: scenario by scenario (the main study's order), seed by seed,
    group by group, so that an interrupted benchmark has whole seeds of every group."""
    per_group = group_scenarios(cfg)
    order = list(cfg.scenarios) + sorted({s for ss in per_group.values() for s in ss} - set(cfg.scenarios))
    common = list(cfg.get("overrides") or [])
    per_algo = cfg.get("algorithm_overrides") or {}
    cells = []
    for scenario in order:
        for seed in scenario_seeds(cfg, scenario):
            for group, scenarios in per_group.items():
                if scenario not in scenarios:
                    continue
                g = cfg.groups[group]
                algorithm = g.get("algorithm", group)
                overrides = (*(g.get("overrides") or ()), *common, *(per_algo.get(algorithm) or ()))
                cells.append(Cell(group, algorithm, scenario, int(seed), tuple(str(o) for o in overrides)))
    return cells


def cell_command(cell: Cell, folder: Path, cfg: DictConfig, resume: bool) -> list[str]:
    """``python recipes/<algorithm>.py ...`` for a fresh cell, or ``resume=<folder>`` for a
    checkpointed one (a resumed run keeps its own config). The frames are the cell's budget
    (:func:`~sdamarl.benchmark.records.budget`), the evaluation and checkpoint intervals that budget
    over ``evaluations`` and ``checkpoints``."""
    script = REPO / "recipes" / f"{cell.algorithm}.py"
    if not script.exists():
        raise ValueError(f"group {cell.group!r}: no recipe {script.name} for algorithm {cell.algorithm!r}")
    quiet = ["logger.backend=[csv]", "logger.progress=false"]
    threads = [f"threads={cfg.runner.threads}"] if cfg.runner.get("threads") else []
    if resume:
        return [sys.executable, str(script), f"resume={folder}", *threads, *quiet]
    frames = budget(cfg, cell.scenario)
    return [
        sys.executable,
        str(script),
        f"out_dir={folder}",
        f"seed={cell.seed}",
        f"env.scenario={cell.scenario}",
        f"collector.total_frames={frames}",
        f"eval.interval={max(1, frames // int(cfg.evaluations))}",
        f"checkpoint.interval={max(1, frames // int(cfg.checkpoints))}",
        *threads,
        "eval.video=false",  # no evaluation videos in benchmark cells (overrides may turn them on)
        *cell.overrides,
        *quiet,
    ]


def cell_state(folder: Path) -> str:
    """``done`` (metrics.json and a done cell.json), ``resumable`` (a checkpoint: interrupted, or
    killed mid-run), ``failed`` (cell.json says so) or ``new``."""
    info = read_json(folder / "cell.json")
    if (folder / "metrics.json").exists() and info.get("status") == "done":
        return "done"
    clean_stop = info.get("returncode") == 0 and (folder / "checkpoint.pt").exists()
    if info.get("status") == "failed" and not clean_stop:  # (older runners marked a signal "failed")
        return "failed"
    if (folder / "checkpoint.pt").exists() and (folder / "config.yaml").exists():
        return "resumable"
    return "new"


def run_cell(cell: Cell, root: str | Path, cfg: DictConfig | dict) -> dict[str, Any]:
    """Train ``cell`` under the benchmark folder ``root`` unless it is done; then its robustness
    evaluation. Never raises for a failing run: the result (and ``cell.json``) says ``failed``."""
    cfg = cfg if isinstance(cfg, DictConfig) else OmegaConf.create(cfg)
    folder = cell_folder(root, cell.group, cell.scenario, cell.seed)
    state = cell_state(folder)
    if state == "done":
        result = {"cell": cell.name, "status": "done", "skipped": True}
        return {**result, **_robustness(folder, cfg)}
    if state == "failed" and not cfg.runner.get("retry_failed", True):
        return {"cell": cell.name, "status": "failed", "skipped": True}
    if state in ("failed", "new") and folder.exists():
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        if state == "failed":  # keep what failed for inspection, start clean
            folder.rename(folder.with_name(f"{folder.name}.failed-{stamp}"))
        else:  # killed before its first checkpoint: nothing to resume
            shutil.rmtree(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)  # the run creates its folder (run_dir: it must be new)
    resume = state == "resumable"
    command = cell_command(cell, folder, cfg, resume)
    timeout = cfg.runner.get("timeout_s")
    before = read_json(folder / "cell.json") if resume else {}
    previous = before.get("wall_s", 0.0)
    version = resumed_on(before.get("code"), code_version(REPO))  # what this piece runs on
    t0 = time.perf_counter()
    code = _run_logged(command, folder, timeout)
    wall = float(previous or 0.0) + time.perf_counter() - t0
    ok = code == 0 and (folder / "metrics.json").exists()
    # stopped by a signal (the run checkpointed and exited cleanly): resumable, not failed
    interrupted = not ok and code == 0 and (folder / "checkpoint.pt").exists()
    info = {
        "status": "done" if ok else "interrupted" if interrupted else "failed",
        "returncode": code,
        "wall_s": wall,
        "resumed": resume,
        "command": command,
        "code": version,
        "platform": platform_info(REPO),  # the same code repeats a run only on the same platform
        "host": socket.gethostname(),
        "finished": _dt.datetime.now().isoformat(timespec="seconds"),
    }
    if not ok and not interrupted:
        info["log_tail"] = _tail(log_path(folder))
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cell.json").write_text(json.dumps(info, indent=2))
    result = {"cell": cell.name, "status": info["status"], "wall_s": wall, "returncode": code}
    if ok:
        result.update(_robustness(folder, cfg))
    elif not interrupted:
        result["log_tail"] = info["log_tail"]
    return result


def _robustness(folder: Path, cfg: DictConfig) -> dict[str, Any]:
    """The robustness evaluation of a trained cell, in a child process (skipped when present)."""
    rob = cfg.get("robustness")
    if not rob or (folder / "robustness.json").exists():
        return {}
    command = [
        sys.executable,
        "-m",
        "sdamarl.benchmark.robustness",
        str(folder),
        f"--current={','.join(str(c) for c in rob.current)}",
        f"--sonar-noise={','.join(str(s) for s in rob.sonar_noise)}",
        f"--episodes={int(rob.episodes)}",
    ]
    if cfg.runner.get("threads"):
        command.append(f"--threads={cfg.runner.threads}")
    code = _run_logged(command, folder)
    return {"robustness": "done" if code == 0 else f"failed (exit {code}, see {log_path(folder).name})"}


def _run_logged(command: list[str], folder: Path, timeout: float | None = None) -> int:
    """Run ``command`` (a child process of the cell) with its output appended to the cell's log;
    it is in :data:`LIVE` meanwhile, so a stopping runner passes its signal on. Returns the exit
    code (-9 when killed for running past ``timeout`` seconds)."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "WANDB_MODE": "offline"}
    with open(log_path(folder), "a") as log:
        log.write(f"\n$ {' '.join(command)}\n")
        log.flush()
        proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, cwd=REPO, env=env)
        LIVE.add(proc)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            log.write(f"\nkilled: ran past runner.timeout_s={timeout}\n")
            return -9
        finally:
            LIVE.discard(proc)


def log_path(folder: Path) -> Path:
    """The cell's console log, beside its run folder (``seed0.log``): the run's folder must be new."""
    return folder.with_name(folder.name + ".log")


def read_json(path: Path) -> dict[str, Any]:
    """The JSON object in ``path``; ``{}`` when the file is missing or not JSON (a cell killed while
    writing it)."""
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


def _tail(path: Path, lines: int = 25) -> str:
    try:
        return "\n".join(path.read_text().splitlines()[-lines:])
    except FileNotFoundError:
        return ""


def summarize_states(
    root: str | Path, cells: Sequence[Cell], ledger: str | Path | None = None
) -> dict[str, list[str]]:
    """Cell names by state: ``ledger`` (in the results ledger ``ledger``: done on some machine),
    else the local folder's done / resumable / failed / new."""
    from sdamarl.benchmark.ledger import in_ledger

    out: dict[str, list[str]] = {"ledger": [], "done": [], "resumable": [], "failed": [], "new": []}
    for c in cells:
        if ledger is not None and in_ledger(ledger, c):
            out["ledger"].append(c.name)
        else:
            out[cell_state(cell_folder(root, c.group, c.scenario, c.seed))].append(c.name)
    return out
