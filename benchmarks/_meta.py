"""The ``meta`` block of a benchmark's JSON: the command, the machine and what else ran on it.

Every benchmark whose numbers the docs quote writes ``{"meta": ..., <its results>}``;
docs/update_numbers.py renders the README's cells from those files. The scripts run as
``python benchmarks/NAME.py``, so this module is importable as ``_meta`` beside them.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from gripstate.provenance import json_default, versions


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _cpu() -> dict[str, float]:
    """CPU seconds the whole machine has been busy (user, nice, system, interrupts; not idle,
    I/O wait or steal), stolen by the host, and used by this process and its waited-for
    children, with a monotonic clock."""
    with open("/proc/stat", encoding="ascii") as fh:
        f = [int(x) for x in fh.readline().split()[1:9]]
    tick = os.sysconf("SC_CLK_TCK")
    t = os.times()
    return {
        "busy": (f[0] + f[1] + f[2] + f[5] + f[6]) / tick,
        "steal": f[7] / tick,
        "own": t.user + t.system + t.children_user + t.children_system,
        "clock": time.monotonic(),
    }


_START: dict[str, float] = {}


def _cpu_since_start() -> dict[str, float]:
    """Wall, own and other processes' CPU seconds since :func:`run_meta` (other = the
    machine's busy time minus this process's and its reaped children's: what else ran)."""
    if not _START or not os.path.exists("/proc/stat"):
        return {}
    now = _cpu()
    d = {k: now[k] - _START[k] for k in now}
    return {
        "wall_seconds": round(d["clock"], 2),
        "cpu_seconds_this_run": round(d["own"], 2),
        "cpu_seconds_other_processes": round(max(0.0, d["busy"] - d["own"]), 2),
        "cpu_seconds_stolen": round(d["steal"], 2),
    }


def run_meta(packages: tuple[str, ...] = ("gripstate", "numpy"), **extra: Any) -> dict[str, Any]:
    """What the docs need to judge a timing: the exact command line (``python`` and the script
    path as run from the repository root, then the arguments as given), cores, the 1/5/15-minute
    load average now (before the measurement), this process's nice value, the processor and the
    versions of ``packages``; ``extra`` adds the benchmark's own settings."""
    if os.path.exists("/proc/stat"):
        _START.update(_cpu())
    script = Path(sys.argv[0])
    try:
        script = script.resolve().relative_to(Path.cwd().resolve())
    except ValueError:
        script = Path("benchmarks") / script.name
    return {
        "command": shlex.join(["python", str(script), *sys.argv[1:]]),
        "cpu_count": os.cpu_count(),
        "load_average_1_5_15_before": _load(),
        "nice": os.nice(0),
        "processor": platform.processor() or platform.machine(),
        "versions": versions(packages),
        **extra,
    }


def write_json(
    path: Path | str, meta: dict[str, Any], results: dict[str, Any], say: bool = True
) -> None:
    """Write ``{"meta": meta, **results}`` to ``path``, with the load average after the run and
    the CPU seconds since :func:`run_meta` of this run and of every other process on the
    machine (a timing beside much of the latter was not taken on a quiet machine); ``say``:
    print where."""
    path = Path(path)
    meta = {**meta, "load_average_1_5_15_after": _load(), **_cpu_since_start()}
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"meta": meta, **results}, indent=2, default=json_default)
    path.write_text(text + "\n", encoding="utf-8")
    if say:
        print(f"wrote {path}")


@contextlib.contextmanager
def burning(n: int, settle_s: float = 0.5) -> Iterator[list[subprocess.Popen]]:
    """``n`` CPU-burning processes (a busy loop each, at this process's priority) for the
    block, what a live loop or a training job meets beside another busy process; waits
    ``settle_s`` after starting them (when there are any), stops them on the way out."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        if procs and settle_s:
            time.sleep(settle_s)
        yield procs
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=10)
