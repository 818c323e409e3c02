"""Rebuild the pretrained estimator shipped in ``src/gripstate/models/pretrained/``.

Two steps, both seeded (same data and same weights for the same seeds on the same versions):

1. the corpus, every grasp its own world of the ``wide`` randomisation: 2,000 closing grasps
   (the paper's motion, 100 of each of the 20 objects) and 300 whole grasp cycles (issue 12:
   partial closes, holds, openings, re-closes; 15 per object)::

       gripstate simulate --out out/corpus/wide_close --randomize wide \
           --grasps-per-object 100 --seed 21 --workers 2
       gripstate simulate --out out/corpus/wide_cycles --randomize wide --episodes cycles \
           --grasps-per-object 15 --seed 22 --workers 2

   (Both runs name their grasps OBJECT-N; joined here, each grasp id gets its folder's name
   as a prefix. The network shipped before this one was trained on 700 closing grasps only.)

2. this script: trains the ``pretrained`` preset (``gripstate.training.config``) on the
   corpus's grasps (several ``--corpus`` folders are joined),
   10 % of them held out for validation, checkpoint choice and the std's calibration;
   then copies the run folder's small files into the package folder with ``corpus.json``:
   the corpus's simulator config (randomisation ranges included), seed, size, fingerprint,
   build time, and the training time.

Run: python benchmarks/pretrain.py --corpus out/corpus/wide_close --corpus-seconds S1 \
         --corpus out/corpus/wide_cycles --corpus-seconds S2 [--model pretrained] \
         [--epochs N] [--run runs/pretrained] [--ship]

3. the std's calibration on the development worlds: ``--ship`` copies the run's calibration,
   fitted on the corpus's validation grasps; the shipped one is refitted on the development
   worlds afterwards by ``benchmarks/calibrate_pretrained.py --write`` (see its docstring).

Without ``--ship`` only the run folder is written (for choosing between variants on
validation data; see ``benchmarks/fewshot.py --choose``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import shutil
import sys
import time
from pathlib import Path

from _corpus import join_corpora, machine_free

from gripstate.dataset.io import Dataset
from gripstate.estimators.pretrained import CORPUS_FILE, PRETRAINED_DIR
from gripstate.provenance import versions
from gripstate.training import preset, train
from gripstate.training.train import dataset_fingerprint

SHIPPED = (
    "config.json",
    "model.safetensors",
    "normalisation.json",
    "calibration.json",
    "versions.json",
    "split.json",
    "history.json",
    "metrics.json",
)


def corpus_provenance(ds, corpus: Path, seconds: float | None) -> dict:
    """What the shipped network was trained on (small: no per-grasp draws)."""
    prov = ds.metadata.provenance
    return {
        "path": corpus.name,
        "generator": prov.get("generator"),
        "status": prov.get("status"),
        "seed": prov.get("seed"),
        "grasps": len(ds.grasp_ids),
        "rows": len(ds.frame),
        "objects": sorted(set(ds.grasp_objects().values())),
        "fingerprint": dataset_fingerprint(ds),
        "sample_rate_hz": ds.metadata.sensor_rate_hz,
        "build_seconds": seconds,
        "planned_grasps": prov.get("planned_grasps"),
        "config": prov.get("config"),
        "versions": prov.get("versions"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", type=Path, action="append", required=True)
    ap.add_argument(
        "--corpus-seconds", type=float, action="append", default=None,
        help="measured build time of each --corpus (same order)",
    )
    ap.add_argument("--model", default="pretrained", help="preset (pretrained, pretrained-plain)")
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--run", type=Path, default=None, help="run folder (default runs/MODEL)")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--ship", action="store_true", help="copy the result into the package")
    ap.add_argument(
        "--ship-only", action="store_true",
        help="no training: ship the run folder as it is (an interrupted run: its best "
        "checkpoint so far, calibrated here on its validation grasps)",
    )
    args = ap.parse_args()

    ds, parts = join_corpora(args.corpus)
    secs = args.corpus_seconds or [None] * len(parts)
    provs = [corpus_provenance(d, c, s) for d, c, s in zip(parts, args.corpus, secs, strict=True)]
    if len(parts) > 1:
        ds = Dataset(
            ds.frame,
            dataclasses.replace(
                ds.metadata, provenance={"generator": "benchmarks/pretrain.py", "parts": provs}
            ),
            ds.source,
        )
    cfg = preset(args.model, epochs=args.epochs, threads=args.threads)
    run = args.run or Path("runs") / args.model
    print(f"training {cfg.name} on {len(ds.grasp_ids)} grasps of {ds.source}", flush=True)
    t0 = time.perf_counter()
    if not args.ship_only:
        train(ds, cfg, run, progress=True, resume=args.resume, overwrite=not args.resume)
    seconds = time.perf_counter() - t0
    metrics = json.loads((run / "metrics.json").read_text())
    print(f"{run}: {metrics}; wall {seconds:.0f} s", flush=True)
    if not (args.ship or args.ship_only):
        return
    if not (run / "calibration.json").is_file():  # interrupted before train() calibrated
        from gripstate.estimators.networks.run import load_run, write_json
        from gripstate.training.calibrate import calibrate

        val = json.loads((run / "split.json").read_text())["validation"]
        write_json(run / "calibration.json", calibrate(load_run(run), ds, val).to_dict())
    PRETRAINED_DIR.mkdir(parents=True, exist_ok=True)
    for name in SHIPPED:
        if (run / name).is_file():
            shutil.copyfile(run / name, PRETRAINED_DIR / name)
    # the run records its data as given (absolute paths of this machine): the package names
    # the corpus's parts instead, as corpus.json lists them; the fingerprint stays
    shipped_config = json.loads((PRETRAINED_DIR / "config.json").read_text())
    shipped_config["training"]["dataset"]["source"] = "+".join(p["path"] for p in provs)
    (PRETRAINED_DIR / "config.json").write_text(json.dumps(shipped_config, indent=2) + "\n")
    # the split lists 1,000 ids: keep only what identifies it
    split = json.loads((run / "split.json").read_text())
    (PRETRAINED_DIR / "split.json").write_text(
        json.dumps(
            {
                "fingerprint": split["fingerprint"],
                "seed": split["seed"],
                "val_fraction": split["val_fraction"],
                "n_fit": len(split["fit"]),
                "validation": split["validation"],
            },
            indent=1,
        )
        + "\n"
    )
    prov = {
        "corpus": {
            "grasps": len(ds.grasp_ids),
            "rows": len(ds.frame),
            "fingerprint": dataset_fingerprint(ds),
            "build_seconds": None if None in secs else sum(secs),
            "parts": provs,
        },
        "training": {
            "preset": args.model,
            "seconds": metrics["seconds"],
            "epochs": metrics["epochs_done"],
            "epochs_planned": cfg.train.epochs,
            "best_epoch": metrics["best_epoch"],
            "best_val_mae_rad": metrics["best_val_mae_rad"],
            "threads": args.threads,
            # the command line as run (with --ship-only: the training run's, with --ship-only
            # in place of --ship, since that run trained with these same arguments)
            "command": shlex.join(
                ["python", "benchmarks/pretrain.py", *machine_free(sys.argv[1:])]
            ),
        },
        "versions": versions(),
    }
    (PRETRAINED_DIR / CORPUS_FILE).write_text(json.dumps(prov, indent=1) + "\n")
    size = sum(p.stat().st_size for p in PRETRAINED_DIR.iterdir())
    print(f"shipped into {PRETRAINED_DIR}: {size / 1e6:.2f} MB", flush=True)


if __name__ == "__main__":
    main()
