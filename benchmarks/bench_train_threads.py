"""Training wall time against torch's CPU thread count, quiet and beside a busy process.

Trains one preset (default the entire-hand network) for ``--epochs`` epochs with each thread
count of ``--threads`` (default 1 and 2), each in a fresh process, once on the machine as it is
and once with ``--burners`` CPU-burning processes (a busy loop each) started by the script;
the runs alternate so drift in the machine's load hits every setting alike. Prints the wall
time of each, the ratio to the quickest setting, and the slow-down the burner causes. This is
what chose ``train.threads``'s default (docs/networks.md).

    python benchmarks/bench_train_threads.py DATA [--model entire-hand] [--epochs 100]
        [--threads 1,2] [--repeats 2] [--json benchmarks/results/bench_train_threads.json]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from _meta import burning, run_meta, write_json

CHILD = """
import sys, time
import torch
from gripstate.dataset import load_dataset
from gripstate.training import preset, train
data, model, epochs, threads, out = sys.argv[1:6]
ds = load_dataset(data)
cfg = preset(model, epochs=int(epochs), threads=int(threads), device="cpu")
t0 = time.perf_counter()
train(ds, cfg, out, progress=False, overwrite=True)
print(time.perf_counter() - t0, torch.get_num_threads())
"""


def run_once(data: str, model: str, epochs: int, threads: int, out: str) -> float:
    done = subprocess.run(
        [sys.executable, "-c", CHILD, data, model, str(epochs), str(threads), out],
        capture_output=True,
        text=True,
        check=True,
    )
    seconds, used = done.stdout.split()[-2:]
    assert int(used) == threads, (used, threads)
    return float(seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", help="dataset (e.g. from gripstate simulate)")
    ap.add_argument("--model", default="entire-hand")
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each setting (min kept)")
    ap.add_argument("--burners", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    counts = [int(t) for t in args.threads.split(",")]
    meta = run_meta(("gripstate", "torch"), repeats=args.repeats, burners=args.burners)
    times: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            for load in ("quiet", "burner"):
                with burning(args.burners if load == "burner" else 0):
                    for n in counts:
                        s = run_once(args.data, args.model, args.epochs, n, f"{tmp}/run")
                        times.setdefault(f"{load}/{n}", []).append(s)
                        print(f"  {load}, {n} thread(s): {s:.2f} s", flush=True)
                        if args.json is not None:  # what was measured survives an interrupt
                            report(times, args, meta, table=False)
    report(times, args, meta)


def report(
    times: dict[str, list[float]],
    args: argparse.Namespace,
    meta: dict[str, Any],
    table: bool = True,
) -> None:
    """Print the table of what was measured so far and write the JSON (if asked): every run's
    seconds per setting ``LOAD/THREADS`` and the best of each; ``complete`` is false while the
    runs are still going (or were interrupted)."""
    best = {k: min(v) for k, v in times.items()}
    quickest = min(best.values())
    rows = best.items() if table else []
    if table:
        print(
            f"{args.model}, {args.epochs} epochs, {os.cpu_count()} cores, best of "
            f"{max(len(v) for v in times.values())}, {os.getloadavg()[0]:.1f} load average"
        )
        print(f"{'load':<10}{'threads':>8}{'seconds':>10}{'/ quickest':>12}{'burner / quiet':>16}")
    for key, s in rows:
        load, n = key.split("/")
        quiet = best.get(f"quiet/{n}")
        slow = f"{s / quiet:>15.2f}x" if quiet else ""
        print(f"{load:<10}{n:>8}{s:>10.2f}{s / quickest:>11.2f}x{slow}")
    if args.json is not None:
        results = {
            "model": args.model,
            "epochs": args.epochs,
            "threads": [int(t) for t in args.threads.split(",")],
            "complete": table,
            "seconds": times,
            "best_seconds": best,
        }
        write_json(args.json, meta, results, say=table)


if __name__ == "__main__":
    main()
