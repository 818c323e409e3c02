"""Is the pretrained network's std honest, which source is best, and is the physics a better prior?

No training here, only predictions of the shipped network (``load_estimator("pretrained")``):

1. **Coverage** of the calibrated std's 68 % and 95 % intervals, pooled and per joint, on the
   default simulated world's test split (``gripstate train``'s split: 20 %, split seed 0) and
   on each held-out world (all 60 grasps; reporting only), with a reliability plot.
2. **Which source**: the same for each std source before calibration (variance head, ensemble
   spread, both) and after its own fitted scale, on development data (the pretraining
   corpus's validation grasps, the default world's training grasps and the development worlds
   given with ``--dev``; the shipped scale was fitted on the last two by
   ``benchmarks/calibrate_pretrained.py``) and on the held-out worlds.
3. **The analytical model as a prior** (issue 9 item 6), chosen on development data only
   (the default world's training split): the network as trained (it reads the analytical
   estimate as an input; the residual variant predicted a correction of it) against an
   inverse-variance blend of the network and the analytical estimate, the analytical std
   being one constant per joint fitted on the corpus's validation grasps. The held-out
   worlds' numbers are reported, never used to choose.
4. **The blend's own intervals**: its std, ``(1 / s_net^2 + 1 / s_ana^2) ** -0.5``, treats the
   two errors as independent, so its coverage is measured here, as it is (Gaussian) and after
   a per-joint scale and tail shape fitted on the sets the network's calibration was fitted
   on (``fit_std_shape``); ``--write-prior`` puts that fit into ``prior.json``, which
   ``pretrained:blend`` applies.

Run: python benchmarks/uncertainty.py --corpus out/corpus/wide_close \\
         --corpus out/corpus/wide_cycles --default out/default \\
         --worlds out/heldout --dev out/dev/free --dev out/dev/fixed --dev out/dev/shifted \\
         --json benchmarks/results/uncertainty.json \\
         --plot docs/images/reliability.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from _corpus import join_corpora

from gripstate.dataset import load_dataset, split_grasps
from gripstate.estimators import AnalyticalEstimator, load_estimator
from gripstate.estimators.pretrained import PRETRAINED_DIR
from gripstate.estimators.prior import blend
from gripstate.evaluation import metrics as M
from gripstate.evaluation.calibration import (
    coverage,
    fit_std_scale,
    fit_std_shape,
    plot_reliability,
    reliability,
)
from gripstate.provenance import versions

WORLDS = ("sensor_capacitive", "mechanism_stiff_linkage", "objects_unseen")


def _truth(batch) -> np.ndarray:
    return np.where(batch.mask, batch.q, np.nan)


def _mae(q, batch) -> dict:
    err = M.abs_errors(q, batch.q, batch.mask)
    s, c = M.grasp_sums(err)
    s, c = s.sum(1), c.sum(1)
    lo, hi = M.bootstrap_mean_ci(s[:, None], c[:, None], seed=0)
    return {"mae_rad": float(s.sum() / c.sum()), "ci": [float(lo[0]), float(hi[0])],
            "_sums": s, "_counts": c}


def evaluate_set(name, ds, ids, pre, ana, s_ana, joint_names) -> dict:
    batch = ds.batch(ids)
    truth = _truth(batch)
    q, std = pre.predict_with_std(batch)
    _, raws = pre.predict_raw_stds(batch)
    qa = ana.predict(batch)
    nu = None if pre.calibration is None else pre.calibration.nu  # the intervals' tail shape
    cov = coverage(truth, q, std, nu=nu)
    sources = {}
    for src, raw in raws.items():
        if src == "constant":
            continue
        sources[src] = {
            "raw": coverage(truth, q, raw)["pooled"],
            "own_scale_here": coverage(truth, q, raw * fit_std_scale(truth, q, raw))["pooled"],
        }
    net, an = _mae(q, batch), _mae(qa, batch)
    q_bl, s_bl = blend(q, std, qa, s_ana)
    bl = _mae(q_bl, batch)
    diff = M.paired_bootstrap_difference(net["_sums"], net["_counts"], an["_sums"], an["_counts"])
    diff_bl = M.paired_bootstrap_difference(bl["_sums"], bl["_counts"], net["_sums"],
                                            net["_counts"])
    diff_bl_an = M.paired_bootstrap_difference(bl["_sums"], bl["_counts"], an["_sums"],
                                               an["_counts"])
    strip = lambda d: {k: v for k, v in d.items() if not k.startswith("_")}  # noqa: E731
    return {
        "set": name,
        "grasps": len(ids),
        "coverage": {**cov, "joints": joint_names},
        "reliability": reliability(truth, q, std, nu=nu),
        "sources": sources,
        "mae": {"pretrained": strip(net), "analytical": strip(an), "blend": strip(bl)},
        "pretrained_minus_analytical": diff,
        "blend_minus_pretrained": diff_bl,
        "blend_minus_analytical": diff_bl_an,
        "blend_coverage": {"as_is_gaussian": coverage(truth, q_bl, s_bl)["pooled"]},
        "_blend": (truth, q_bl, s_bl),
    }


def _pooled(parts) -> tuple[np.ndarray, ...]:
    """(N, T, F, J) arrays of several sets as one (1, sum N * T, F, J) array each."""
    F, J = parts[0][0].shape[-2:]
    return tuple(
        np.concatenate([p[i].reshape(1, -1, F, J) for p in parts], axis=1) for i in range(3)
    )


def blend_calibration(results: dict, fit_sets: list[str]) -> dict:
    """The blend's scale and tail shape fitted on ``fit_sets`` (pooled), and every set's
    coverage with it (written into each result's ``blend_coverage``)."""
    truth, q, s = _pooled([results[n]["_blend"] for n in fit_sets])
    nu, scale, losses = fit_std_shape(truth, q, s)
    for r in results.values():
        t, qb, sb = r.pop("_blend")
        cov = coverage(t, qb, sb * scale, nu=nu)
        r["blend_coverage"]["calibrated"] = cov["pooled"]
        r["blend_coverage"]["calibrated_per_joint"] = cov["per_joint"]
    return {"scale": scale.tolist(), "nu": nu, "coverage_loss": losses, "fitted_on": fit_sets}


def table(path: Path) -> str:
    """The docs tables, from the metrics file."""
    doc = json.loads(path.read_text())
    sets = doc["sets"]
    joints = next(iter(sets.values()))["coverage"]["joints"]
    out = ["| data | grasps | 68 % interval covers | 95 % covers | "
           + " | ".join(f"{j} 68/95" for j in joints) + " |",
           "|---|---|---|---|" + "---|" * len(joints)]
    for name, r in sets.items():
        c = r["coverage"]
        per68 = np.asarray(c["per_joint"][0]).reshape(-1)
        per95 = np.asarray(c["per_joint"][1]).reshape(-1)
        cells = " | ".join(f"{100 * a:.0f}/{100 * b:.0f}" for a, b in zip(per68, per95,
                                                                          strict=True))
        out.append(f"| {name} | {r['grasps']} | {100 * c['pooled'][0]:.1f} % | "
                   f"{100 * c['pooled'][1]:.1f} % | {cells} |")
    out += ["", "| data | source | raw 68 / 95 % | with a scale fitted on this data 68 / 95 % |",
            "|---|---|---|---|"]
    for name, r in sets.items():
        for src, v in r["sources"].items():
            out.append(f"| {name} | {src} | {100 * v['raw'][0]:.1f} / {100 * v['raw'][1]:.1f} | "
                       f"{100 * v['own_scale_here'][0]:.1f} / "
                       f"{100 * v['own_scale_here'][1]:.1f} |")
    cal = doc["calibration"]
    tail = "Gaussian" if cal.get("nu") is None else f"Student-t, nu = {cal['nu']:g}"
    out += ["", f"Calibrated source: **{cal['source']}**, intervals {tail}, fitted on "
            f"{cal['fitted_on']} (Gaussian NLL there after scaling: "
            + ", ".join(f"{k} {v['nll']:.3f}" for k, v in cal["sources"].items()) + ").", "",
            "| data | pretrained MAE (rad) | analytical | blend | pretrained - analytical "
            "[95 %] | blend - pretrained [95 %] | blend - analytical [95 %] |",
            "|---|---|---|---|---|---|---|"]
    for name, r in sets.items():
        m, d, b = r["mae"], r["pretrained_minus_analytical"], r["blend_minus_pretrained"]
        ba = r.get("blend_minus_analytical")
        cell = f"{ba['difference']:+.3f} [{ba['ci'][0]:+.3f}, {ba['ci'][1]:+.3f}]" if ba else ""
        out.append(f"| {name} | {m['pretrained']['mae_rad']:.3f} | "
                   f"{m['analytical']['mae_rad']:.3f} | {m['blend']['mae_rad']:.3f} | "
                   f"{d['difference']:+.3f} [{d['ci'][0]:+.3f}, {d['ci'][1]:+.3f}] | "
                   f"{b['difference']:+.3f} [{b['ci'][0]:+.3f}, {b['ci'][1]:+.3f}] | {cell} |")
    bc = doc.get("blend_calibration")
    if bc is not None:
        tail = "Gaussian" if bc["nu"] is None else f"Student-t, nu = {bc['nu']:g}"
        out += ["", f"The blend's own intervals (scale and tail shape, {tail}, fitted on "
                + ", ".join(bc["fitted_on"]) + "):", "",
                "| data | blend as it is (Gaussian) 68 / 95 % | blend calibrated 68 / 95 % |",
                "|---|---|---|"]
        for name, r in sets.items():
            a, c = r["blend_coverage"]["as_is_gaussian"], r["blend_coverage"]["calibrated"]
            out.append(f"| {name} | {100 * a[0]:.1f} / {100 * a[1]:.1f} | "
                       f"{100 * c[0]:.1f} / {100 * c[1]:.1f} |")
    pc = doc["prior_choice"]
    out += ["", f"Prior chosen on {pc['chosen_on']} ({pc['rule']}): **{pc['choice']}**."]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", type=Path, help="print the docs tables of this metrics file")
    ap.add_argument(
        "--corpus", type=Path, action="append", required=False,
        help="the pretraining corpus's folders, as given to pretrain.py (repeat)",
    )
    ap.add_argument("--default", type=Path, default=Path("out/default"))
    ap.add_argument("--worlds", type=Path, default=Path("out/heldout"))
    ap.add_argument(
        "--dev", type=Path, action="append", default=[],
        help="a development world (benchmarks/worlds/dev/), reported beside the others",
    )  # fmt: skip
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/uncertainty.json"))
    ap.add_argument("--plot", type=Path, default=Path("docs/images/reliability.png"))
    ap.add_argument(
        "--replaced-calibration", action="store_true",
        help="score the shipped network with the calibration its calibration.json keeps under "
        "'replaced' (the fit before calibrate_pretrained.py's refit), e.g. for "
        "benchmarks/results/uncertainty_corpus_calibration.json",
    )
    ap.add_argument(
        "--write-prior", type=Path, default=None,
        help="write this metrics file's analytical std into the pretrained folder's prior.json",
    )
    args = ap.parse_args()
    if args.table:
        print(table(args.table))
        return
    if args.write_prior:
        from gripstate.estimators.prior import PRIOR_FILE

        doc = json.loads(args.write_prior.read_text())
        prior = {"analytical_std_rad": doc["analytical_std_rad"], "analytical_threshold": 0.7,
                 "fitted_on": "the pretraining corpus's validation grasps",
                 "generated_by": "python benchmarks/uncertainty.py --write-prior "
                 f"{args.write_prior}",
                 "choice": doc["prior_choice"]}
        bc = doc.get("blend_calibration")
        if bc is not None:
            prior.update({"std_scale": bc["scale"], "nu": bc["nu"],
                          "std_fitted_on": ", ".join(bc["fitted_on"])})
        (PRETRAINED_DIR / PRIOR_FILE).write_text(json.dumps(prior, indent=1) + "\n")
        print(f"wrote {PRETRAINED_DIR / PRIOR_FILE}")
        return

    pre = load_estimator("pretrained")
    if args.replaced_calibration:
        from gripstate.estimators.networks.uncertainty import Calibration

        shipped = json.loads((PRETRAINED_DIR / "calibration.json").read_text())
        if "replaced" not in shipped:
            raise SystemExit(f"{PRETRAINED_DIR / 'calibration.json'}: no 'replaced' fit kept")
        pre.calibration = Calibration.from_dict(shipped["replaced"], "calibration.json: replaced")
    hand = pre.hand
    ana = AnalyticalEstimator(hand)
    joint_names = [c.removeprefix("q_") for c in hand.q_columns]
    # the analytical std: one constant per joint, fitted on the corpus's validation grasps
    if not args.corpus:
        raise SystemExit("--corpus: the pretraining corpus's folders, as given to pretrain.py")
    corpus, _ = join_corpora(args.corpus)
    val = json.loads((PRETRAINED_DIR / "split.json").read_text())["validation"]
    vb = corpus.batch(val)
    s_ana = fit_std_scale(_truth(vb), ana.predict(vb), np.ones(vb.q.shape))  # (F, J) rad

    # where the shipped scale was fitted: the corpus's validation grasps (pretrain.py) or the
    # development worlds (calibrate_pretrained.py, the default world's training split with them)
    on_dev = str(pre.calibration.info.get("fitted_on", "")).startswith("development worlds")
    here = "; the scale was fitted here"
    sets = {f"corpus validation (dev{'' if on_dev else here})": (corpus, val)}
    default = load_dataset(args.default)
    objects = [default.grasp_objects()[g] for g in default.grasp_ids]
    tr, te = split_grasps(default.grasp_ids, objects, 0.2, 0)
    sets[f"default world, training split (dev{here if on_dev else ''})"] = (default, tr)
    sets["default world, test split"] = (default, te)
    for path in args.dev:
        ds = load_dataset(path)
        sets[f"dev world {path.name} (dev{here if on_dev else ''})"] = (ds, ds.grasp_ids)
    for w in WORLDS:
        if (args.worlds / w).exists():
            ds = load_dataset(args.worlds / w)
            sets[f"held-out: {w}"] = (ds, ds.grasp_ids)
    results = {}
    for name, (ds, ids) in sets.items():
        results[name] = evaluate_set(name, ds, list(ids), pre, ana, s_ana, joint_names)
        r = results[name]
        print(f"{name}: cov68 {r['coverage']['pooled'][0]:.3f} cov95 "
              f"{r['coverage']['pooled'][1]:.3f}; MAE pre {r['mae']['pretrained']['mae_rad']:.4f}"
              f" ana {r['mae']['analytical']['mae_rad']:.4f} "
              f"blend {r['mae']['blend']['mae_rad']:.4f}", flush=True)
    # the blend's intervals: fitted where the network's calibration was fitted
    fit_sets = [n for n in results if n.endswith("the scale was fitted here)")]
    blend_cal = blend_calibration(results, fit_sets)
    print(f"blend calibration on {fit_sets}: nu {blend_cal['nu']}", flush=True)
    dev_name = next(n for n in results if n.startswith("default world, training split"))
    dev = results[dev_name]
    choice = "blend" if dev["blend_minus_pretrained"]["ci"][1] < 0 else "network"
    doc = {
        "benchmark": "benchmarks/uncertainty.py",
        "estimator": "pretrained",
        "calibration": pre.calibration.to_dict(),
        "analytical_std_rad": s_ana.tolist(),
        "blend_calibration": blend_cal,
        "prior_choice": {
            "chosen_on": dev_name,
            "rule": "blend only if its paired 95 % interval against the network lies below 0",
            "choice": choice,
        },
        "sets": results,
        "versions": versions(),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(doc, indent=1) + "\n")
    curves = {n.replace("held-out: ", ""): r["reliability"] for n, r in results.items()
              if "training split" not in n and not n.startswith("dev world")}
    plot_reliability(curves, args.plot, "pretrained network: calibrated std")
    print(f"wrote {args.json}, {args.plot}; prior: {choice}")


if __name__ == "__main__":
    main()
