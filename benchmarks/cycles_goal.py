"""Issue 12's goals on whole grasp cycles, measured side by side on the same test grasps.

A cycles dataset and the closing-only dataset of the same seed share their grasp ids (same
objects, hand and noise streams; ``docs/simulator.md``), so one grasp split is the split of
both. For each network pair (trained on closing, trained on cycles) this prints and writes:

* its per-phase MAE on the cycles test grasps over its whole-motion MAE on the closing-only test
  grasps, with a BCa bootstrap interval resampling the same test grasps' objects in both (an
  object's grasps are not independent; with ``--clusters grasps``, whole grasps)
  (goal: at most 1.2 in every phase);
* its per-phase MAE minus the analytical model's, paired by grasp (goal: below 0 in every phase,
  conclusively when the interval excludes 0).

Usage::

    python benchmarks/cycles_goal.py --closing DATA_CLOSING --cycles DATA_CYCLES \\
        --closing-run RUN_C --cycles-run RUN_Y [--out goal.json]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from gripstate.dataset import load_dataset
from gripstate.estimators import load_estimator
from gripstate.evaluation import metrics as M
from gripstate.evaluation.phases import phase_labels
from gripstate.provenance import versions

PHASES = ("closing", "holding", "opening", "reclosing")


def _grasp_sums(est, ds, ids, phases: bool):  # noqa: ANN001, ANN202
    b = ds.batch(ids)
    e = M.abs_errors(np.asarray(est.predict(b), dtype=np.float64), b.q, b.mask)
    if not phases:
        s, c = M.grasp_sums(e)
        return {"all": (s.sum(1), c.sum(1))}
    lab = phase_labels(ds.frame, b.grasps, b.t.shape[1])
    out = {}
    for p in PHASES:
        s, c = M.grasp_sums(np.where((lab == p)[:, :, None, None], e, np.nan))
        out[p] = (s.sum(1), c.sum(1))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--closing", required=True)
    ap.add_argument("--cycles", required=True)
    ap.add_argument("--closing-run", required=True)
    ap.add_argument("--cycles-run", required=True)
    ap.add_argument("--bootstrap", type=int, default=2000)
    ap.add_argument("--out", default=None)
    ap.add_argument("--clusters", choices=("objects", "grasps"), default="objects")
    a = ap.parse_args()
    closing, cycles = load_dataset(a.closing), load_dataset(a.cycles)
    split = json.loads((Path(a.cycles_run) / "split.json").read_text())
    split_c = json.loads((Path(a.closing_run) / "split.json").read_text())
    if sorted(split["test"]) != sorted(split_c["test"]):
        raise SystemExit("the two runs were not tested on the same grasps")
    test = split["test"]
    net_c = load_estimator(a.closing_run, closing.hand)
    net_y = load_estimator(a.cycles_run, cycles.hand)
    fh = load_estimator("analytical", cycles.hand)
    base_s, base_c = _grasp_sums(net_c, closing, test, phases=False)["all"]
    net = _grasp_sums(net_y, cycles, test, phases=True)
    ana = _grasp_sums(fh, cycles, test, phases=True)
    base_mae = base_s.sum() / base_c.sum()
    cl = [cycles.grasp_objects()[g] for g in test] if a.clusters == "objects" else None

    def epochs(run: str) -> int:
        cfg = json.loads((Path(run) / "config.json").read_text())
        return int(cfg["training"]["config"]["train"]["epochs"])

    out: dict = {
        "closing_only_mae_rad": float(base_mae),
        "test_grasps": test,
        "phases": {},
        "runs": {"closing": a.closing_run, "cycles": a.cycles_run},
        "epochs": {"closing": epochs(a.closing_run), "cycles": epochs(a.cycles_run)},
        "best_val_mae_rad": {  # the selection metric: each run's validation grasps
            k: json.loads((Path(r) / "metrics.json").read_text()).get("best_val_mae_rad")
            for k, r in (("closing", a.closing_run), ("cycles", a.cycles_run))
        },
        "datasets": {"closing": a.closing, "cycles": a.cycles},
        "bootstrap": a.bootstrap,
        "interval": f"BCa, paired, resampling the test grasps' {a.clusters} (scipy.stats)",
        "versions": versions(("gripstate", "numpy", "scipy", "torch")),
    }
    deg = 180 / math.pi
    print(f"closing-only MAE of the network trained on closing: {base_mae * deg:.2f} deg")
    print(
        f"{'phase':10s} {'net':>7s} {'ratio [95%]':>22s} {'analytical':>10s} {'net-ana [95%]':>26s}"
    )
    n = a.bootstrap
    for p in PHASES:
        s, c = net[p]
        sa, ca = ana[p]
        mae, mae_a = s.sum() / c.sum(), sa.sum() / ca.sum()
        ci = M.bootstrap_mean_ci(s, c, n_resamples=n, clusters=cl)
        ratio = M.paired_bootstrap_ratio(s, c, base_s, base_c, n_resamples=n, clusters=cl)
        diff = M.paired_bootstrap_difference(s, c, sa, ca, n_resamples=n, clusters=cl)
        lo_r, hi_r = ratio["ci"]
        lo_d, hi_d = diff["ci"]
        out["phases"][p] = {
            "mae_rad": float(mae),
            "ci_rad": [float(ci[0]), float(ci[1])],
            "ratio_to_closing_only": float(mae / base_mae),
            "ratio_ci": [lo_r, hi_r],
            "goal_ratio_met": bool(mae / base_mae <= 1.2),  # by the point ratio
            "ratio_below_goal_conclusively": bool(hi_r <= 1.2),  # the interval's upper end
            "analytical_mae_rad": float(mae_a),
            "minus_analytical_rad": float(mae - mae_a),
            "minus_analytical_ci": [lo_d, hi_d],
            "goal_beats_analytical": bool(mae < mae_a),
            "beats_analytical_conclusively": bool(hi_d < 0),
        }
        print(
            f"{p:10s} {mae * deg:7.2f} {mae / base_mae:7.2f} [{lo_r:5.2f}, {hi_r:5.2f}] "
            f"{mae_a * deg:10.2f} {(mae - mae_a) * deg:8.2f} [{lo_d * deg:6.2f}, "
            f"{hi_d * deg:6.2f}]"
        )
    if a.out:
        Path(a.out).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
