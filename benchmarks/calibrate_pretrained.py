"""Calibrate the shipped pretrained network's std on the development worlds (issue 9 item 5).

``benchmarks/pretrain.py`` fits the std's source and per-joint scale on the corpus's own
validation grasps: grasps of the randomised worlds the network was trained on. Used on a world
it has not seen, that std was too wide: on the default world's training split and on each
development world its 68 % interval covered far more than 68 %
(``benchmarks/results/calibrate_pretrained.json``, "before"). A lab uses the network on its
own hand, which is such a world, so the scale that matters is the one fitted on worlds
outside the corpus.

This script fits it there, with the same rule as training (``gripstate.training.calibrate``:
per joint, the scale whose 68 % and 95 % intervals cover best; the source with the lowest
Gaussian NLL after scaling), on development data only, pooled:

* the default simulated world's training split (``gripstate reproduce``'s 80/20 split, seed 0;
  its 12 test grasps are never used here), and
* every grasp of each development world given (``benchmarks/worlds/dev/``: free, fixed,
  shifted; simulated by ``benchmarks/ablation.py``).

The held-out worlds (``benchmarks/worlds/heldout/``) are never read. Prints the coverage on
each set before and after (``--json``: into a file); with ``--write`` replaces the shipped
``calibration.json`` (atomically), keeping the corpus-validation fit it replaces under
``replaced``.

Run: python benchmarks/calibrate_pretrained.py --default out/default \\
         --dev out/dev/free --dev out/dev/fixed --dev out/dev/shifted [--write] \\
         [--json benchmarks/results/calibrate_pretrained.json]
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import numpy as np
from _corpus import join_corpora, joined_ids, machine_free

from gripstate.dataset import split_grasps
from gripstate.dataset.io import Dataset, atomic_write_text
from gripstate.estimators import load_estimator
from gripstate.estimators.networks.uncertainty import CALIBRATION_FILE, Calibration
from gripstate.estimators.pretrained import PRETRAINED_DIR
from gripstate.evaluation.calibration import coverage
from gripstate.training.calibrate import calibrate


def development_pool(default: Path, dev: list[Path]) -> tuple[Dataset, dict[str, list[str]]]:
    """The default world and the development worlds joined (:func:`_corpus.join_corpora`),
    and the grasp ids in it of each set used: the default world's training split and every
    grasp of each development world."""
    folders = [default, *dev]
    pool, parts = join_corpora(folders)
    ids = joined_ids(folders, parts)
    d = parts[0]
    objects = d.grasp_objects()
    train, _ = split_grasps(d.grasp_ids, [objects[g] for g in d.grasp_ids], 0.2, 0)
    own = dict(zip(d.grasp_ids, ids[0], strict=True))
    sets = {"default world, training split": [own[g] for g in train]}
    for path, part in zip(dev, ids[1:], strict=True):
        sets[f"dev world {path.name}"] = part
    return pool, sets


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--default", type=Path, required=True, help="the default simulated world")
    ap.add_argument("--dev", type=Path, action="append", default=[], help="a development world")
    ap.add_argument("--write", action="store_true", help="replace the shipped calibration.json")
    ap.add_argument(
        "--shape", action="store_true",
        help="also fit the errors' tail shape (Student-t nu; gripstate.training.calibrate)",
    )  # fmt: skip
    ap.add_argument("--json", type=Path, default=None, help="coverage before and after, per set")
    args = ap.parse_args()

    pre = load_estimator("pretrained")
    old = pre.calibration
    if old is not None and str(old.info.get("fitted_on", "")).startswith("development worlds"):
        # already refitted here: "before" is the corpus fit that the refit replaced
        replaced = old.info.get("replaced")
        old = Calibration.from_dict(replaced) if replaced else None
    pool, sets = development_pool(args.default, args.dev)
    every = [g for ids in sets.values() for g in ids]
    cal = calibrate(pre, pool, every, shape=args.shape)
    tail = "Gaussian" if cal.nu is None else f"Student-t, nu {cal.nu:g}"
    print(f"source {cal.source}, {tail}; scale per joint:\n{np.round(cal.scale, 3)}")
    report: dict = {"command": shlex.join(["python", *sys.argv]), "source": cal.source,
                    "scale": cal.scale.tolist(), "nu": cal.nu,
                    "shape": cal.info.get("shape"), "sets": {}}  # fmt: skip
    for name, ids in sets.items():
        b = pool.batch(ids)
        truth = np.where(b.mask, b.q, np.nan)
        q, raws = pre.predict_raw_stds(b)
        row = {"grasps": len(ids)}
        for key, label, c in (("before", "the fit it replaces", old), ("after", "this fit", cal)):
            if c is None:
                continue
            cov = coverage(truth, q, raws[c.source] * c.scale, nu=c.nu)["pooled"]
            row[key] = cov
            print(f"{name} ({len(ids)} grasps), {label}: 68 % covers {100 * cov[0]:.1f} %, "
                  f"95 % covers {100 * cov[1]:.1f} %")  # fmt: skip
        report["sets"][name] = row
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(report, indent=1) + "\n")
        print(f"wrote {args.json}")
    if args.write:
        info = {
            **cal.info,
            "fitted_on": "development worlds: "
            + ", ".join(f"{n} ({len(ids)} grasps)" for n, ids in sets.items()),
            "sets": {n: len(ids) for n, ids in sets.items()},
            "generated_by": shlex.join(["python", *machine_free(sys.argv)]),
            "replaced": old.to_dict() if old is not None else None,
        }
        path = PRETRAINED_DIR / CALIBRATION_FILE
        text = json.dumps(Calibration(cal.source, cal.scale, info, cal.nu).to_dict(), indent=2)
        atomic_write_text(path, text + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
