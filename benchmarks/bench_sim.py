"""Simulator throughput: grasps per second per core, real-time factor, the default dataset.

Prints ratios measured in this run:
  * bare physics: mj_step rate of one grasp scene (no Python per step);
  * one worker: grasps/s and the real-time factor (simulated seconds per wall second);
  * the default 60-grasp dataset with --workers 2 (goal: under 30 s on 2 cores).

Run: python benchmarks/bench_sim.py [--workers 2] [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import mujoco
import numpy as np
from _meta import run_meta, write_json

from gripstate.hand import ROBOTIQ_3F
from gripstate.sim.experiment import ExperimentConfig, hand_variations, plan_grasps, simulate
from gripstate.sim.grasp import place_clear

GOAL_DATASET_S = 30.0  # the default dataset on 2 cores


def bare_steps_per_s(config: ExperimentConfig) -> float:
    mp, _ = hand_variations(config, ROBOTIQ_3F)
    plan = plan_grasps(config)[0]
    _, model = place_clear(ROBOTIQ_3F, mp, plan.obj, False, config.physics.hand_height_m)
    data = mujoco.MjData(model)
    n = 5000
    start = time.perf_counter()
    mujoco.mj_step(model, data, nstep=n)
    return n / (time.perf_counter() - start)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="20 grasps instead of 60")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = ap.parse_args()
    meta = run_meta(("gripstate", "numpy", "mujoco"), workers=args.workers, quick=args.quick)
    cfg = ExperimentConfig(grasps_per_object=1 if args.quick else 3)
    print(f"cores available: {os.cpu_count()}, mujoco {mujoco.__version__}")
    bare = bare_steps_per_s(cfg)
    print(f"bare mj_step (grasp scene, one core): {bare:,.0f} steps/s")

    one = ExperimentConfig(grasps_per_object=1)
    start = time.perf_counter()
    ds = simulate(one, workers=1, progress=False)
    wall = time.perf_counter() - start
    prov = ds.metadata.provenance["grasps"]
    sim_s = sum(g["duration_s"] + cfg.physics.settle_s + cfg.physics.truth_tail_s for g in prov)
    steps = sum(g["physics_steps"] for g in prov)
    print(
        f"one worker, {one.n_grasps} grasps: {wall:.2f} s -> {one.n_grasps / wall:.2f} grasps/s "
        f"per core, real-time factor {sim_s / wall:.1f}x, {steps / wall:,.0f} steps/s "
        f"incl. Python, {len(ds.frame) / one.n_grasps:.0f} rows per grasp"
    )
    one_worker = {
        "grasps": one.n_grasps,
        "seconds": wall,
        "grasps_per_s": one.n_grasps / wall,
        "real_time_factor": sim_s / wall,
        "steps_per_s_with_python": steps / wall,
        "rows_per_grasp": len(ds.frame) / one.n_grasps,
    }

    start = time.perf_counter()
    ds = simulate(cfg, workers=args.workers, progress=False)
    wall = time.perf_counter() - start
    rows = ds.frame.groupby("grasp").size()
    moved = ds.metadata.provenance["summary"]["objects_moved_fraction"]
    print(
        f"default dataset, {cfg.n_grasps} grasps, --workers {args.workers}: {wall:.2f} s "
        f"(goal < {GOAL_DATASET_S:.0f} s on 2 cores: "
        f"{'met' if wall < GOAL_DATASET_S else 'NOT met'}); rows per grasp "
        f"{rows.min()}..{rows.max()} (mean {rows.mean():.0f}); objects moved in "
        f"{moved:.0%} of grasps; {np.isnan(ds.frame[ROBOTIQ_3F.q_columns].to_numpy()).mean():.1%}"
        f" of ground truth missing"
    )
    if args.json is not None:
        dataset = {
            "grasps": cfg.n_grasps,
            "workers": args.workers,
            "seconds": wall,
            "goal_seconds": GOAL_DATASET_S,
            "objects_moved_fraction": moved,
        }
        results = {"bare_mj_steps_per_s": bare, "one_worker": one_worker, "dataset": dataset}
        write_json(args.json, meta, results)


if __name__ == "__main__":
    main()
