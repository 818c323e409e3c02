"""`gripstate reproduce --quick` wall time, quiet and beside a CPU-burning process.

Issue 10's goal: under the load of one other busy process, ``reproduce --quick`` within 2x
its quiet time (two torch threads that wait on each other at every time step on a loaded
2-core machine made it 4x slower before training's thread default changed). Runs the command
as a user does (a fresh ``python -m gripstate`` process into a new folder each time), once on
the machine as it is and once with ``--burners`` busy loops started by the script, the two
alternating ``--repeats`` times so a drift in the machine's load hits both alike. Prints each
run's seconds, the best of each condition and the ratio; ``--json`` writes them.

    nice -n -10 python benchmarks/bench_reproduce_load.py [--repeats 2] [--burners 1]
        [--json benchmarks/results/reproduce_load.json]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _meta import burning, run_meta, write_json

GOAL_RATIO = 2.0  # issue 10: under load within 2x the quiet time


def run_once(out: Path) -> float:
    """Seconds of one ``gripstate reproduce --quick --out OUT`` in a fresh process."""
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "gripstate", "reproduce", "--quick", "--out", str(out)],
        check=True,
        capture_output=True,
        text=True,
    )
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="runs of each condition (min kept)")
    ap.add_argument("--burners", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    meta = run_meta(("gripstate", "torch", "mujoco"), repeats=args.repeats, burners=args.burners)
    times: dict[str, list[float]] = {"quiet": [], "burner": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            for load in ("quiet", "burner"):
                with burning(args.burners if load == "burner" else 0):
                    s = run_once(Path(tmp) / f"{load}-{r}")
                times[load].append(s)
                print(f"  {load}: {s:.1f} s", flush=True)
    best = {k: min(v) for k, v in times.items()}
    ratio = best["burner"] / best["quiet"]
    verdict = "met" if ratio <= GOAL_RATIO else "missed"
    print(
        f"reproduce --quick, best of {args.repeats}: quiet {best['quiet']:.1f} s, beside "
        f"{args.burners} CPU burner(s) {best['burner']:.1f} s: {ratio:.2f}x "
        f"(goal <= {GOAL_RATIO:g}x, {verdict})"
    )
    if args.json is not None:
        write_json(args.json, meta, {"seconds": times, "best_seconds": best, "ratio": ratio,
                                     "goal_ratio": GOAL_RATIO, "goal": verdict})  # fmt: skip


if __name__ == "__main__":
    main()
