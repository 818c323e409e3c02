"""The numbers docs/simulator.md quotes about the simulated hand and the default dataset.

Writes (``--json``, default ``docs/results/sim_characterisation.json``) what
``docs/update_numbers.py`` renders into docs/simulator.md:

  * free closing in the air (no object) at the default speed against the quasistatic
    Franchi & Hauser reference, compared at the reported (integer) motor position g on every
    sensor row: the largest and the mean absolute error per joint, degrees, for nominal fingers
    and for each finger of the seed's dataset hand (its per-finger variations), and the final
    pose;
  * the default dataset (60 grasps) with free objects and the same with fixed objects: grasps
    that move their object (> 3 mm or > 3 deg), the analytical (threshold 0.7) and open-loop
    errors over all grasps (pooled over every observed sample, as ``evaluate``), the mean
    absolute difference between fingers B and C (side by side) and A and B, and the share of
    ground truth lost to occlusion.

The datasets are simulated here (about a minute on 2 cores) unless ``--free`` / ``--fixed``
name dataset folders written by ``gripstate simulate`` with exactly the configuration asked
for (checked against their metadata; another seed or world is refused).

Run: python benchmarks/sim_characterise.py [--seed 0] [--workers 2] [--free DIR] [--fixed DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from _meta import run_meta, write_json

from gripstate.dataset import load_dataset
from gripstate.dataset.io import Dataset
from gripstate.estimators import load_estimator
from gripstate.evaluation.results import score
from gripstate.hand import ROBOTIQ_3F
from gripstate.sim.experiment import ExperimentConfig, hand_variations, simulate
from gripstate.sim.grasp import PhysicsParams, run_grasp
from gripstate.sim.mjcf import ModelParams

MOVED_MM, MOVED_DEG = 3.0, 3.0  # a grasp "moves its object" beyond either (as the provenance)


def fh_reference_deg(g: np.ndarray) -> np.ndarray:
    """Quasistatic F&H free closing, (T,) counts -> (T, 3) deg: g <= 110: th1 = 0.5 g, th2 = 0,
    th3 = -0.5 g; 110..140: th3 = -55; 140..240: th1 = 70, th2 = 0.9 (g - 140); none beyond."""
    g = np.minimum(np.asarray(g, dtype=float), 240.0)
    th1 = np.minimum(0.5 * g, 70.0)
    th2 = np.clip(0.9 * (g - 140.0), 0.0, 90.0)
    th3 = np.maximum(-0.5 * g, -55.0)
    return np.stack([th1, th2, th3], axis=-1)


def free_closing(mp: ModelParams) -> list[dict[str, Any]]:
    """Per finger: max and mean |true - reference| per joint (deg) on the sensor rows, the
    final true pose (deg) and the final reported g."""
    rec = run_grasp(ROBOTIQ_3F, mp, PhysicsParams(), None)
    idx = np.searchsorted(rec.truth_t, rec.t)
    if np.abs(rec.truth_t[idx] - rec.t).max() > 1e-9:
        raise RuntimeError("sensor rows do not fall on physics ticks")
    q = np.degrees(rec.truth_q[idx])  # (T, F, J)
    out = []
    for f, finger in enumerate(ROBOTIQ_3F.fingers):
        err = np.abs(q[:, f] - fh_reference_deg(rec.g[:, f]))
        out.append(
            {
                "finger": finger.name,
                "max_error_deg": err.max(axis=0).tolist(),
                "mean_error_deg": err.mean(axis=0).tolist(),
                "final_deg": np.degrees(rec.truth_q[-1, f]).tolist(),
                "final_g": float(rec.g[-1, f]),
                "rows": int(rec.t.size),
            }
        )
    return out


def _pooled(errors: np.ndarray) -> dict[str, float]:
    """Pooled mean over every observed sample, per joint (pooled over fingers) and overall."""
    flat = errors.reshape(-1, errors.shape[-1])
    ok = np.isfinite(flat)
    s, n = np.where(ok, flat, 0.0).sum(0), ok.sum(0)
    out = {f"joint_{j + 1}": float(s[j] / n[j]) for j in range(flat.shape[1])}
    out["overall"] = float(s.sum() / n.sum())
    return out


def dataset_numbers(ds: Dataset) -> dict[str, Any]:
    grasps = ds.metadata.provenance["grasps"]
    mm = np.array([g["object_moved_mm"] for g in grasps])
    turned = np.array([g["object_turned_deg"] for g in grasps])
    moved = (mm > MOVED_MM) | (turned > MOVED_DEG)
    b = ds.batch()
    names = ("analytical", "openloop")
    sc = score({n: load_estimator(n, ds.hand).predict(b) for n in names}, b)
    q = np.degrees(b.q)  # (N, T, F, J), NaN where no ground truth (or padding)
    q_cols = ds.frame[ds.hand.q_columns].to_numpy(dtype=float)
    return {
        "grasps": len(grasps),
        "rows": int(len(ds.frame)),
        "objects_moved": int(moved.sum()),
        "object_moved_mm_median": float(np.median(mm)),
        "object_turned_deg_median": float(np.median(turned)),
        "ground_truth_missing_fraction": float(np.isnan(q_cols).mean()),
        "estimators": {
            n: {"whole_motion": _pooled(sc.errors[n]), "end_state": _pooled(sc.ends[n])}
            for n in names
        },
        "finger_difference_deg": {
            "B_vs_C": float(np.nanmean(np.abs(q[:, :, 1] - q[:, :, 2]))),
            "A_vs_B": float(np.nanmean(np.abs(q[:, :, 0] - q[:, :, 1]))),
        },
    }


def _dataset(path: Path | None, config: ExperimentConfig, workers: int) -> tuple[Dataset, str]:
    """The dataset of ``config``: read from ``path`` if its metadata says it is that dataset,
    else simulated."""
    if path is None:
        return simulate(config, workers=workers, progress=False), "simulated in this run"
    ds = load_dataset(path)
    prov = ds.metadata.provenance
    want = json.loads(json.dumps(config.to_dict()))
    if prov.get("config") != want or prov.get("status", "complete") != "complete":
        got = prov.get("config") or {}
        diff = sorted(k for k in set(want) | set(got) if want.get(k) != got.get(k))
        sys.exit(f"{path}: not the dataset asked for (differs in {diff or ['status']})")
    return ds, f"read from {path} (its metadata: this configuration, versions {prov['versions']})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--free", type=Path, default=None, help="the free-object dataset folder")
    ap.add_argument("--fixed", type=Path, default=None, help="the fixed-object dataset folder")
    ap.add_argument("--json", type=Path, default=Path("docs/results/sim_characterisation.json"))
    args = ap.parse_args()
    meta = run_meta(("gripstate", "numpy", "mujoco"), seed=args.seed)
    config = ExperimentConfig(seed=args.seed)
    dataset_mp, _ = hand_variations(config, ROBOTIQ_3F)
    closing = {
        "nominal": free_closing(ModelParams(timestep_s=config.timestep_s)),
        "dataset": free_closing(dataset_mp),
        "speed_counts_per_s": PhysicsParams().closing_speed_counts_per_s,
    }
    datasets, sources = {}, {}
    for name, fixed, path in (("free", False, args.free), ("fixed", True, args.fixed)):
        ds, sources[name] = _dataset(
            path, ExperimentConfig(seed=args.seed, fixed_objects=fixed), args.workers
        )
        datasets[name] = dataset_numbers(ds)
        d = datasets[name]
        print(
            f"{name}: moved {d['objects_moved']}/{d['grasps']}, analytical "
            f"{d['estimators']['analytical']['whole_motion']['overall']:.3f} rad whole, "
            f"{d['estimators']['analytical']['end_state']['overall']:.3f} end; open loop "
            f"{d['estimators']['openloop']['whole_motion']['overall']:.3f}"
        )
    for f in closing["nominal"] + closing["dataset"]:
        print(f"free closing {f['finger']}: max {np.round(f['max_error_deg'], 2)} deg")
    meta["datasets"] = sources
    write_json(args.json, meta, {"free_closing": closing, "datasets": datasets})


if __name__ == "__main__":
    main()
