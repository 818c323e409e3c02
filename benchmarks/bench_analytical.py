"""Throughput of the analytical (Franchi & Hauser) estimator: vectorised vs step-by-step.

Prints samples per second (one sample = one finger at one time step) of ``fh_predict`` over
many sequences at once, and of the live scalar form ``fh_step_scalar``, measured in the same
run, and their ratio. Goal (issue 2): at least one million samples per second on one core.

    python benchmarks/bench_analytical.py [--lanes 3000] [--steps 300] [--json PATH]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _meta import run_meta, write_json  # noqa: E402

from gripstate.estimators.analytical import fh_initial_state, fh_predict, fh_step_scalar  # noqa: E402
from gripstate.estimators.openloop import FHConstants  # noqa: E402
from gripstate.hand import ROBOTIQ_3F  # noqa: E402

GOAL_SAMPLES_PER_S = 1e6  # issue 2: vectorised, one core


def make(lanes: int, steps: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    g = np.clip(6 + np.cumsum(rng.uniform(0, 1.6, (lanes, steps)), axis=1), 0, 255)
    onset = rng.uniform(0, steps * 1.3, (lanes, 1, 3))
    c = (np.arange(steps)[None, :, None] > onset) * rng.uniform(0.5, 1.0, (lanes, 1, 3))
    return g, c


def best_of(fn, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lanes", type=int, default=3000, help="sequences (fingers) at once")
    ap.add_argument("--steps", type=int, default=300, help="time steps per sequence")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = ap.parse_args()
    meta = run_meta(("gripstate", "numpy"), lanes=args.lanes, steps=args.steps, repeats=3)
    k = FHConstants.for_finger(ROBOTIQ_3F.fingers[0])
    g, c = make(args.lanes, args.steps)

    t_vec = best_of(lambda: fh_predict(g, c, k))
    vec_rate = g.size / t_vec

    n_live = min(args.lanes, 50)

    def live() -> None:
        for i in range(n_live):
            s = fh_initial_state(g[i, 0], k)
            for t in range(1, args.steps):
                fh_step_scalar(s, g[i, t], (c[i, t, 0], c[i, t, 1], c[i, t, 2]), k, 0.7)

    t_live = best_of(live)
    live_rate = n_live * args.steps / t_live
    print(
        f"vectorised fh_predict: {args.lanes} sequences x {args.steps} steps in {t_vec:.3f} s"
        f" -> {vec_rate / 1e6:.2f} M samples/s (goal >= {GOAL_SAMPLES_PER_S / 1e6:.1f})"
    )
    print(
        f"step-by-step fh_step_scalar: {live_rate / 1e3:.0f} k samples/s "
        f"({1e6 / live_rate:.1f} us per finger-sample; a 50 Hz hand needs 150 samples/s)"
    )
    print(f"ratio vectorised / step-by-step: {vec_rate / live_rate:.1f}x")
    if args.json is not None:
        results = {
            "vectorised": {"sequences": args.lanes, "seconds": t_vec, "samples_per_s": vec_rate},
            "step_by_step": {
                "sequences": n_live,
                "seconds": t_live,
                "samples_per_s": live_rate,
                "us_per_sample": 1e6 / live_rate,
            },
            "ratio": vec_rate / live_rate,
            "goal_samples_per_s": GOAL_SAMPLES_PER_S,
        }
        write_json(args.json, meta, results)


if __name__ == "__main__":
    main()
