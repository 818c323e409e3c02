"""Randomised corpus throughput: grasps/s as `gripstate simulate --randomize wide` writes a folder.

Measured side by side in one run, each on a fresh seed so no run reuses another's grasps:
  * default world (no randomisation) and the ``wide`` randomisation, quiet;
  * ``wide`` with a CPU-burning process on one core (what a user's other work does);
  * ``wide`` in this process alone: CPU seconds per grasp (``time.process_time``), which
    depends little on what else runs, so ``5000 x cpu / cores`` is the corpus time on idle cores;
and from each the time for a 5,000-grasp corpus, extrapolated linearly (grasps are independent,
and parts are written as they go, so the rate does not fall with the corpus size; the
metadata rewrite per part grows with the corpus and is measured separately below).
The load average before and after is printed: on a shared machine "quiet" is only as quiet as
the other users.

Run: python benchmarks/bench_corpus.py [--grasps 200] [--workers 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import shutil
import tempfile
import time
from pathlib import Path

from _meta import run_meta, write_json

from gripstate.hand import ROBOTIQ_3F
from gripstate.sim.corpus import write_corpus
from gripstate.sim.experiment import ExperimentConfig, plan_grasps, provenance
from gripstate.sim.objects import object_names
from gripstate.sim.randomize import WIDE


def _burn() -> None:  # pragma: no cover - a busy loop in its own process
    while True:
        pass


def _run(cfg: ExperimentConfig, workers: int, folder: Path) -> dict:
    out = folder / f"seed{cfg.seed}"
    start = time.perf_counter()
    write_corpus(cfg, out, workers=workers, progress=False, part_grasps=100)
    wall = time.perf_counter() - start
    rate = cfg.n_grasps / wall
    shutil.rmtree(out, ignore_errors=True)
    return {
        "grasps": cfg.n_grasps,
        "wall_s": round(wall, 2),
        "grasps_per_s": round(rate, 3),
        "corpus_5000_min": round(5000 / rate / 60, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grasps", type=int, default=200, help="grasps per measurement")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None, help="write the metrics here")
    args = ap.parse_args()
    per_object = max(1, args.grasps // len(object_names()))
    meta = run_meta(("gripstate", "numpy", "mujoco", "pandas", "pyarrow"), workers=args.workers)
    metrics: dict = {"workers": args.workers}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        base = ExperimentConfig(grasps_per_object=per_object, seed=1000)
        wide = ExperimentConfig(grasps_per_object=per_object, seed=2000, randomize=WIDE)
        metrics["default_quiet"] = _run(base, args.workers, folder)
        print("default world, quiet:", metrics["default_quiet"], flush=True)
        metrics["wide_quiet"] = _run(wide, args.workers, folder)
        print("wide, quiet:", metrics["wide_quiet"], flush=True)
        burner = mp.get_context("spawn").Process(target=_burn, daemon=True)
        burner.start()
        try:
            loaded = ExperimentConfig(grasps_per_object=per_object, seed=3000, randomize=WIDE)
            metrics["wide_one_core_busy"] = _run(loaded, args.workers, folder)
        finally:
            burner.terminate()
            burner.join()
        print("wide, one core busy:", metrics["wide_one_core_busy"], flush=True)
        one = ExperimentConfig(grasps_per_object=max(1, per_object // 4), seed=4000, randomize=WIDE)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        write_corpus(one, folder / "one", workers=1, progress=False)
        cpu = (time.process_time() - cpu0) / one.n_grasps
        metrics["wide_cpu_per_grasp"] = {
            "grasps": one.n_grasps,
            "cpu_s_per_grasp": round(cpu, 4),
            "wall_s": round(time.perf_counter() - wall0, 2),
            "corpus_5000_min_on_idle_2_cores": round(5000 * cpu / 2 / 60, 1),
        }
        print("wide, CPU time per grasp (1 worker):", metrics["wide_cpu_per_grasp"], flush=True)
    # the metadata of a 5,000-grasp corpus: size and time of the complete one (written once) and
    # of the light one rewritten after each of its 50 parts
    cfg = ExperimentConfig(grasps_per_object=250, seed=2000, randomize=WIDE)
    plans = plan_grasps(cfg)
    fake = {
        "object": plans[0].obj.to_dict(),
        "rows": 200,
        "object_moved_mm": 10.0,
        "object_turned_deg": 3.0,
        "mujoco_warnings": 0,
        "world": plans[0].world.record(),
    }
    start = time.perf_counter()
    text = json.dumps(provenance(cfg, ROBOTIQ_3F, [fake] * 5000), indent=1)
    full_s = time.perf_counter() - start
    start = time.perf_counter()
    prov = provenance(cfg, ROBOTIQ_3F, [fake] * 5000, complete=False)
    prov["grasps"] = []  # what write_corpus writes after each part while running
    partial = json.dumps(prov, indent=1)
    partial_s = time.perf_counter() - start
    metrics["metadata_5000"] = {
        "complete_mb": round(len(text) / 1e6, 1),
        "complete_write_s": round(full_s, 2),
        "per_part_mb": round(len(partial) / 1e6, 3),
        "per_part_write_s": round(partial_s, 3),
        "parts": 50,
    }
    print("metadata of 5,000 grasps:", metrics["metadata_5000"])
    now = [round(x, 2) for x in os.getloadavg()]
    print("load average before", meta["load_average_1_5_15_before"], "after", now)
    if args.json:
        write_json(args.json, meta, metrics)


if __name__ == "__main__":
    main()
