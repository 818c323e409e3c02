"""A learned correction of the physics, or the physics as one more input? (issue 9 item 6)

The preset ``pretrained`` predicts a correction of the analytical estimate (``residual =
"analytical"``). Its variant ``pretrained-plain`` is the same recipe (layout, sizes, inputs,
the analytical estimate among them, corpus, schedule, seed) predicting the angles themselves.
The residual network was shipped when this comparison was run; by the rule below the plain
one replaced it (``benchmarks/results/residual_choice.json``; a test holds the shipped
network to that choice). To run the comparison again, pass the residual run folder with
``--residual`` (``pretrain.py --model pretrained --run runs/pretrained``). Both are scored
here on development data only, never on a held-out world or the default world's test split:

* the default simulated world's training split (``gripstate reproduce``'s 80/20, seed 0), and
* every grasp of each development world given (``benchmarks/worlds/dev/``).

Whole-motion MAE per set and pooled over the sets, with the paired bootstrap of the
difference over whole grasps (plain minus residual; negative: the plain network is better),
and the verdict under the findings rule. The rule for the choice, fixed before the run: the
plain network replaces the residual one only if the pooled interval lies below 0.

Train the variant first (the same corpus and command as the shipped network, another preset)::

    python benchmarks/pretrain.py --corpus out/corpus/wide_close --corpus-seconds S1 \\
        --corpus out/corpus/wide_cycles --corpus-seconds S2 --model pretrained-plain \\
        --threads 1 --run runs/pretrained-plain

Run: python benchmarks/compare_residual.py --plain runs/pretrained-plain \\
         [--residual runs/pretrained] --default out/default \\
         --dev out/dev/free --dev out/dev/fixed --dev out/dev/shifted \\
         --json benchmarks/results/residual_choice.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import numpy as np

from gripstate.dataset import load_dataset, split_grasps
from gripstate.dataset.io import atomic_write_text
from gripstate.estimators import load_estimator
from gripstate.estimators.networks.run import load_run
from gripstate.evaluation import metrics as M
from gripstate.evaluation.findings import verdict
from gripstate.provenance import versions


def grasp_errors(est, ds, ids: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Per grasp: the sum of absolute errors (rad) and the count of observed angles, (N,)."""
    batch = ds.batch(ids)
    pred = est.predict(batch)
    missing = M.missing_predictions(pred, batch.mask)
    if missing:
        raise SystemExit(f"{est.name}: {missing} observed angles without a prediction")
    err = M.abs_errors(pred, batch.q, batch.mask)
    s, c = M.grasp_sums(err)
    return s.sum(1), c.sum(1)


def compare(a: tuple, b: tuple) -> dict:
    """MAE of each and the paired bootstrap of a - b over grasps."""
    d = M.paired_bootstrap_difference(a[0], a[1], b[0], b[1])
    return {"plain_mae_rad": float(a[0].sum() / a[1].sum()),
            "residual_mae_rad": float(b[0].sum() / b[1].sum()),
            "grasps": len(a[0]), "plain_minus_residual": d,
            "verdict_plain_better": verdict(d["ci"], -1)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plain", type=Path, required=True, help="the pretrained-plain run folder")
    ap.add_argument("--residual", default="pretrained",
                    help="the residual network: a run folder, or 'pretrained' (the shipped one)")
    ap.add_argument("--default", type=Path, required=True, help="the default simulated world")
    ap.add_argument("--dev", type=Path, action="append", default=[], help="a development world")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()

    residual = load_estimator(args.residual)
    plain = load_run(args.plain, residual.hand)
    for name, est, want in (("--residual", residual, "analytical"), ("--plain", plain, None)):
        if getattr(est, "config", None) is None or est.config.residual != want:
            raise SystemExit(f"{name} {getattr(est, 'name', '?')}: expected a network with "
                             f"residual = {want!r}")
    d = load_dataset(args.default)
    objects = d.grasp_objects()
    train, _ = split_grasps(d.grasp_ids, [objects[g] for g in d.grasp_ids], 0.2, 0)
    sets = {"default world, training split": (d, train)}
    for path in args.dev:
        ds = load_dataset(path)
        sets[f"dev world {path.name}"] = (ds, list(ds.grasp_ids))
    rows, pa, pb = {}, [], []
    for name, (ds, ids) in sets.items():
        a, b = grasp_errors(plain, ds, ids), grasp_errors(residual, ds, ids)
        pa.append(a)
        pb.append(b)
        rows[name] = compare(a, b)
        r = rows[name]
        print(f"{name}: plain {r['plain_mae_rad']:.4f}, residual {r['residual_mae_rad']:.4f}, "
              f"difference {r['plain_minus_residual']['difference']:+.4f} "
              f"{np.round(r['plain_minus_residual']['ci'], 4)}", flush=True)  # fmt: skip
    pooled = compare(tuple(np.concatenate(x) for x in zip(*pa, strict=True)),
                     tuple(np.concatenate(x) for x in zip(*pb, strict=True)))  # fmt: skip
    better = pooled["verdict_plain_better"] == "holds"  # the findings rule's "excludes 0"
    choice = "plain" if better else "residual (shipped)"
    print(f"pooled: difference {pooled['plain_minus_residual']['difference']:+.4f} "
          f"{np.round(pooled['plain_minus_residual']['ci'], 4)}; choice: {choice}")  # fmt: skip
    if args.json is not None:
        hist = json.loads((args.plain / "metrics.json").read_text())
        doc = {
            "benchmark": "benchmarks/compare_residual.py",
            "command": shlex.join(["python", *sys.argv]),
            "rule": "plain replaces the residual network only if the pooled paired 95 % "
            "interval of plain minus residual lies below 0",
            "plain_run": {k: hist.get(k) for k in ("epochs_done", "best_epoch",
                                                    "best_val_mae_rad", "seconds")},
            "sets": rows,
            "pooled": pooled,
            "choice": choice,
            "versions": versions(),
        }  # fmt: skip
        atomic_write_text(args.json, json.dumps(doc, indent=1) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
