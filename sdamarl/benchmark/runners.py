"""Run the benchmark's cells: worker processes on this machine, or a Ray task per cell.

    results = run_cells(cells, root, cfg)            # cfg.runner.kind: local | ray

Both run every cell through :func:`sdamarl.benchmark.cells.run_cell` (a child process per
training run), report each cell as it finishes, and never stop for a failed cell. ``local``:
``runner.workers`` cells at once (one per core, ``runner.threads`` torch threads each: two
one-thread runs side by side do 1.7-2.8x the work of one two-thread run, docs/performance.md).
``ray``: ``runner.address`` of an existing cluster (every node needs this repository at the same
path and the benchmark folder on a shared file system), or a local Ray instance when null; each
cell asks for ``runner.threads`` CPUs.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from sdamarl.benchmark.cells import Cell, run_cell, stop_live_cells

__all__ = ["RUNNERS", "print_report", "run_cells"]

RUNNERS = ("local", "ray")

Report = Callable[[dict[str, Any], int, int], None]


def print_report(result: dict[str, Any], done: int, total: int) -> None:
    extra = f" ({result['wall_s'] / 60:.1f} min)" if "wall_s" in result else ""
    skipped = " (already done)" if result.get("skipped") else ""
    print(f"[{done}/{total}] {result['cell']}: {result['status']}{skipped}{extra}", flush=True)
    if result["status"] == "failed" and result.get("log_tail"):
        print("    " + result["log_tail"].replace("\n", "\n    "), flush=True)


def run_cells(
    cells: Sequence[Cell], root: str | Path, cfg: DictConfig, report: Report = print_report
) -> list[dict[str, Any]]:
    """Run ``cells`` with ``cfg.runner.kind``; returns one result dict per cell (in finish order)."""
    kind = cfg.runner.kind
    if kind not in RUNNERS:
        raise ValueError(f"bad value for 'runner.kind': {kind!r}; allowed: {list(RUNNERS)}")
    workers = cfg.runner.workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"bad value for 'runner.workers': {workers!r}; must be an integer >= 1")
    if kind == "ray":
        return _run_ray(cells, root, cfg, report)
    return _run_local(cells, root, cfg, report)


def _run_local(cells, root, cfg, report) -> list[dict[str, Any]]:
    results: list[dict[str, Any]] = []
    stop = threading.Event()
    previous = {}

    def on_signal(signum, _frame):  # finish nothing new; running cells checkpoint and exit
        stop.set()
        stop_live_cells(signum)

    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            previous[s] = signal.signal(s, on_signal)

    def task(cell: Cell) -> dict[str, Any]:
        if stop.is_set():
            return {"cell": cell.name, "status": "not started (stopped)"}
        return run_cell(cell, root, cfg)

    try:
        with ThreadPoolExecutor(max_workers=cfg.runner.workers) as pool:
            futures = [pool.submit(task, c) for c in cells]
            for fut in as_completed(futures):
                results.append(fut.result())
                report(results[-1], len(results), len(cells))
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    return results


def _run_ray(cells, root, cfg, report) -> list[dict[str, Any]]:
    try:
        import ray
    except ImportError as e:  # an optional extra
        raise ValueError("runner.kind=ray needs Ray: pip install -e '.[bench]' (or pip install ray)") from e
    started = not ray.is_initialized()
    if started:
        address = cfg.runner.get("address")
        kwargs = {"address": address} if address else {"num_cpus": cfg.runner.workers}
        ray.init(include_dashboard=False, log_to_driver=False, **kwargs)
    plain = OmegaConf.to_container(cfg, resolve=True)  # a plain dict travels to the workers
    remote = ray.remote(num_cpus=cfg.runner.get("threads") or 1)(run_cell)
    pending = {remote.remote(c, str(root), plain): c for c in cells}
    results: list[dict[str, Any]] = []
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            cell = pending.pop(ready[0])
            try:
                result = ray.get(ready[0])
            except Exception as e:  # the task itself died (node lost, ...): report, go on
                result = {"cell": cell.name, "status": "failed", "log_tail": f"Ray task failed: {e}"}
            results.append(result)
            report(result, len(results), len(cells))
    finally:
        if started:
            ray.shutdown()
    return results
