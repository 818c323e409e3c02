"""Live step time of every estimator and stream backend, side by side in one run.

Times ``stream().step(g, c)`` (one 50 Hz sample of the whole hand) for the open-loop and
analytical estimators and for the equal-finger, entire-hand and gripstate networks on each
backend (torch eager, NumPy, Numba, ONNX Runtime). The streams are stepped in turn on the same
samples (round robin, so a burst of load hits every backend alike), over whole grasps with a
``reset()`` between grasps (not timed); with ``--order both`` (default) also one stream's
steps back to back (``blocked``: issue 10's own protocol, caches warm), the two orders
alternating pass by pass. Prints p50 / p99 in microseconds and the ratio of the
eager torch step to each backend; with ``--load both`` (default) once on the machine as it is
and once with a CPU-burning process started by the script (a busy loop, one per
``--burners``), which is what a live loop meets when a training job shares the machine.
Goals (issue 10): entire hand p99 <= 50 us, gripstate ensemble p99 <= 150 us.

On a machine shared with other jobs, ``nice -n -10 python benchmarks/bench_stream.py``
(root) stands for a machine of one's own: the script and its burner then take the cores and
the other jobs wait.

Networks are the presets at their full sizes with untrained weights (the step's arithmetic
does not depend on the weight values), or run folders given with ``--run NAME=PATH``, and the
shipped pretrained network (its own weights; it has the analytical model inside, which the ONNX
export does not take, so it has no ONNX Runtime row).

    python benchmarks/bench_stream.py [--steps 3000] [--repeats 5] [--load quiet|burner|both]
        [--order interleaved|blocked|both] [--torch-threads 1]
        [--json docs/results/bench_stream.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from _meta import burning

BACKENDS = ("torch", "numpy", "numba", "onnxruntime")
NETWORKS = ("equal-finger", "entire-hand", "gripstate", "pretrained")


def make_inputs(n_grasps: int, T: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """g (N, T, F) counts closing from 6 at random speeds; c (N, T, F, S) contacts that rise
    at random onsets (some never)."""
    rng = np.random.default_rng(seed)
    F, S = 3, 3
    speed = rng.uniform(0.8, 1.6, (n_grasps, 1, F))
    g = np.clip(6 + np.arange(T)[None, :, None] * speed, 0, 240).round()
    onset = rng.uniform(0.2, 1.4, (n_grasps, 1, F, S)) * T
    rise = np.clip((np.arange(T)[None, :, None, None] - onset) / 10.0, 0, None)
    plateau = rng.uniform(0.6, 1.0, (n_grasps, 1, F, S))
    c = np.clip(plateau * (1 - np.exp(-rise)) + rng.normal(0, 0.01, rise.shape), 0, 1)
    return g, c


def preset_estimator(name: str, g: np.ndarray, c: np.ndarray):
    """The preset network with seeded weights and a normalisation fitted to the inputs."""
    from gripstate.dataset.sequences import SequenceBatch
    from gripstate.estimators.networks import NetworkEstimator
    from gripstate.hand import ROBOTIQ_3F
    from gripstate.training import preset

    batch = SequenceBatch.from_arrays(g, c, ROBOTIQ_3F.finger_names)
    est = NetworkEstimator.fitted_to(preset(name).network, ROBOTIQ_3F, batch, seed=0)
    est.name = name
    return est


def measure(streams: dict, g: np.ndarray, c: np.ndarray, steps: int, warmup: int) -> dict:
    """Round-robin timing; returns ``key -> step times (steps,) in us``."""
    N, T = g.shape[:2]
    times = {k: np.empty(steps) for k in streams}
    clock = time.perf_counter_ns
    for i in range(-warmup, steps):
        n, t = divmod(i % (N * T), T)
        if t == 0:
            for s in streams.values():
                s.reset()
        gi, ci = g[n, t], c[n, t]
        for k, s in streams.items():
            t0 = clock()
            s.step(gi, ci)
            dt = clock() - t0
            if i >= 0:
                times[k][i] = dt / 1e3
    return times


def measure_blocked(streams: dict, g: np.ndarray, c: np.ndarray, steps: int, warmup: int) -> dict:
    """Consecutive steps of one stream at a time (issue 10's protocol: ``warmup`` steps, then
    ``steps`` timed, before the next stream), so its code and weights stay in the CPU caches;
    returns ``key -> step times (steps,) in us``."""
    N, T = g.shape[:2]
    times = {k: np.empty(steps) for k in streams}
    clock = time.perf_counter_ns
    for k, s in streams.items():
        out = times[k]
        for i in range(-warmup, steps):
            n, t = divmod(i % (N * T), T)
            if t == 0:
                s.reset()
            gi, ci = g[n, t], c[n, t]
            t0 = clock()
            s.step(gi, ci)
            dt = clock() - t0
            if i >= 0:
                out[i] = dt / 1e3
    return times


def summarise(streams: dict, passes: list[dict], repeats: int) -> dict:
    """Median over passes of each stream's p50 and p99 (us), the p99 range, the ratio of the
    eager step to each backend."""
    res: dict = {"load_average_1min": os.getloadavg()[0], "repeats": repeats}
    for name, b in streams:
        p50 = [float(np.percentile(t[(name, b)], 50)) for t in passes]
        p99 = [float(np.percentile(t[(name, b)], 99)) for t in passes]
        res[f"{name}/{b}"] = {
            "estimator": name,
            "backend": b,
            "p50_us": float(np.median(p50)),
            "p99_us": float(np.median(p99)),
            "p99_us_range": [min(p99), max(p99)],
            "p99_us_passes": p99,
        }
    for r in (r for r in res.values() if isinstance(r, dict)):
        eager = res.get(f"{r['estimator']}/torch")
        if eager is not None:
            r["eager_over_p50"] = eager["p50_us"] / r["p50_us"]
            r["eager_over_p99"] = eager["p99_us"] / r["p99_us"]
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="timed steps per stream")
    ap.add_argument("--warmup", type=int, default=300, help="untimed steps first")
    ap.add_argument("--load", choices=("quiet", "burner", "both"), default="both")
    ap.add_argument("--burners", type=int, default=1, help="CPU-burning processes (--load)")
    ap.add_argument(
        "--repeats", type=int, default=5,
        help="timed passes per load; p50/p99 are the median over passes, with their range",
    )  # fmt: skip
    ap.add_argument("--torch-threads", type=int, default=1, help="torch threads (eager)")
    ap.add_argument(
        "--order", choices=("interleaved", "blocked", "both"), default="both",
        help="interleaved: every stream steps each sample in turn (cold caches, as in a live "
        "loop); blocked: one stream's steps back to back (warm, issue 10's protocol)",
    )  # fmt: skip
    ap.add_argument("--run", action="append", default=[], help="NAME=PATH: a run folder")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = ap.parse_args()

    import torch

    from gripstate.estimators import load_estimator
    from gripstate.estimators.networks import load_run
    from gripstate.estimators.networks.compiled import numba_available
    from gripstate.estimators.networks.streams import onnxruntime_available
    from gripstate.hand import ROBOTIQ_3F
    from gripstate.provenance import versions

    torch.set_num_threads(args.torch_threads)
    g, c = make_inputs(8, 250)
    runs = dict(r.split("=", 1) for r in args.run)
    have = {"onnxruntime": onnxruntime_available(), "numba": numba_available()}
    backends = [b for b in BACKENDS if have.get(b, True)]
    streams = {}
    for name in ("openloop", "analytical"):
        streams[(name, "-")] = load_estimator(name, ROBOTIQ_3F).stream()
    default = {}
    for name in NETWORKS:
        if name in runs:
            est = load_run(runs[name])
        elif name == "pretrained":
            est = load_estimator("pretrained", ROBOTIQ_3F)
        else:
            est = preset_estimator(name, g, c)
        for b in backends:
            if b == "onnxruntime" and est.config.base_estimates:
                continue  # not exportable
            streams[(name, b)] = est.stream(b)
        default[name] = est.stream("auto").backend  # what live and predict use

    loads = ["quiet", "burner"] if args.load == "both" else [args.load]
    orders = ["interleaved", "blocked"] if args.order == "both" else [args.order]
    results: dict = {}
    blocked: dict = {}
    for load in loads:
        passes: dict[str, list] = {o: [] for o in orders}
        with burning(args.burners if load == "burner" else 0):
            for _ in range(args.repeats):  # a p99 of 3000 steps moves by ~20 % between passes
                for o in orders:  # the two orders alternate, so load changes hit both alike
                    fn = measure if o == "interleaved" else measure_blocked
                    passes[o].append(fn(streams, g, c, args.steps, args.warmup))
        for o in orders:
            (results if o == "interleaved" else blocked)[load] = summarise(
                streams, passes[o], args.repeats
            )
        for o in orders:
            report((results if o == "interleaved" else blocked)[load], o, load, args, default)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "command": "python benchmarks/bench_stream.py " + " ".join(sys.argv[1:]),
            "steps": args.steps,
            "repeats": args.repeats,
            "warmup": args.warmup,
            "burners": args.burners,
            "torch_threads": args.torch_threads,
            "orders": orders,
            "cpu_count": os.cpu_count(),
            "nice": os.nice(0),
            "processor": platform.processor() or platform.machine(),
            "default_backend": default,
            "versions": versions(("gripstate", "numpy", "torch", "numba", "onnxruntime")),
        }
        doc: dict = {"meta": meta}
        if results:
            doc["results"] = results
        if blocked:
            doc["results_blocked"] = blocked
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"\nwrote {args.json}")


def report(res: dict, order: str, load: str, args: argparse.Namespace, default: dict) -> None:
    """Print one (order, load) table and the goals."""
    rows = [r for r in res.values() if isinstance(r, dict)]
    label = "quiet" if load == "quiet" else f"{args.burners} CPU burner(s) running"
    how = (
        "every stream in turn at each sample"
        if order == "interleaved"
        else "one stream's steps back to back"
    )
    print(
        f"\nstream().step, {how}: {args.repeats} passes of {args.steps} steps after {args.warmup} "
        f"warm-up (median over passes; p99 range in brackets), {label}, "
        f"{os.cpu_count()} cores (load average {res['load_average_1min']:.1f}), "
        f"torch eager with {args.torch_threads} thread(s)"
    )
    print(
        f"{'estimator':<14}{'backend':<13}{'p50 us':>9}{'p99 us':>9}{'p99 range':>17}"
        f"{'eager/this p50':>16}{'p99':>7}"
    )
    for r in rows:
        ratio = (
            f"{r['eager_over_p50']:>15.1f}x{r['eager_over_p99']:>6.1f}x"
            if "eager_over_p50" in r
            else ""
        )
        lo, hi = r["p99_us_range"]
        print(
            f"{r['estimator']:<14}{r['backend']:<13}{r['p50_us']:>9.1f}"
            f"{r['p99_us']:>9.1f}{f'[{lo:.0f}, {hi:.0f}]':>17}{ratio}"
        )
    goals = [("entire-hand", 50.0), ("gripstate", 150.0)]
    for name, goal in goals:
        best = min(
            (r for r in rows if r["estimator"] == name and r["backend"] != "torch"),
            key=lambda r: r["p99_us"],
        )
        auto = res[f"{name}/{default[name]}"]
        lo, hi = auto["p99_us_range"]
        print(
            f"goal {name} p99 <= {goal:.0f} us: default ({default[name]}) "
            f"{auto['p99_us']:.1f} us (passes {lo:.1f}-{hi:.1f}) "
            f"{'met' if auto['p99_us'] <= goal else 'MISSED'}; best {best['backend']} "
            f"{best['p99_us']:.1f} us"
        )


if __name__ == "__main__":
    main()
