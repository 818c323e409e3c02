"""gripstate's network on the development worlds: nested ablation, cross-validated comparison.

For each development world (``benchmarks/worlds/dev/*.json``, simulated here unless a dataset
folder of that name exists under ``--data``), K-fold cross-validation (``--folds``, 3) by whole
grasps and by whole objects:

* **selection on validation only (nested)**: every network trains on a fold's training grasps,
  which hold out their own validation grasps (``train.val_fraction``); the ablation table ranks
  gripstate's design choices by the error on those *validation* grasps (each run's
  ``best_val_mae_rad``), never on the fold's test grasps;
* **comparison on the held-out folds**: gripstate's preset against the strongest paper networks
  this script can make (the paper's equal-finger and entire-hand networks with gripstate's
  minibatches and cosine schedule, ``-mb``) and the analytical model, each grasp a test grasp once;
  paired differences with BCa intervals over objects, under the findings rule (holds / fails /
  inconclusive).

Every network trains for its own preset's epochs (``--epoch-scale`` of them, 1 by default), or
the same number for all (``--epochs``). Outputs: ``OUT/<world>-<split>/``
(cross-validation folders with reports), ``OUT/ablation.json`` (the numbers, with CPU seconds),
and with ``--results FILE`` a compact copy for ``docs/results/`` (``docs/update_numbers.py``
turns it into the tables of docs/networks.md).

    python benchmarks/ablation.py --out /tmp/abl --epoch-scale 0.25 \
        --results docs/results/ablation.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

WORLDS = Path(__file__).parent / "worlds" / "dev"


def variants(epochs: int | None, scale: float = 1.0) -> dict[str, Any]:
    """name -> RunConfig: gripstate's preset, one choice removed at a time, the paper's
    networks at the paper's settings, and the paper's networks trained like gripstate's
    (minibatches of 32, cosine decay, ``-mb``).

    ``epochs`` gives every network that many epochs; None gives each ``scale`` times its own
    preset's (1000 for the paper's networks, 300 for gripstate's), at least 1."""
    from gripstate.training import preset

    def ep(name: str) -> int:
        return epochs if epochs is not None else max(1, round(scale * preset(name).train.epochs))

    g = preset("gripstate", epochs=ep("gripstate"))
    net = g.network
    like_g = dict(batch_size=32, lr_final_fraction=0.05, grad_clip=1.0)
    return {
        "equal-finger": preset("equal-finger", epochs=ep("equal-finger")),
        "entire-hand": preset("entire-hand", epochs=ep("entire-hand")),
        "gripstate": g,
        "no-ensemble": dataclasses.replace(g, network=dataclasses.replace(net, ensemble=1)),
        "no-hand-context": dataclasses.replace(
            g, network=dataclasses.replace(net, layout="finger")
        ),
        "no-dg-cmax": dataclasses.replace(g, network=dataclasses.replace(net, features=("g", "c"))),
        "no-minibatch": g.replace(batch_size=0),
        "no-augment": g.replace(contact_noise=0.0, sensor_dropout=0.0),
        "entire-hand-mb": preset("entire-hand", epochs=ep("entire-hand"), **like_g),
        "equal-finger-mb": preset("equal-finger", epochs=ep("equal-finger"), **like_g),
    }


def world_data(name: str, data_root: Path | None, out: Path):
    from gripstate.dataset.io import load_dataset
    from gripstate.sim.experiment import ExperimentConfig, simulate_to

    if data_root is not None and (data_root / name).exists():
        return load_dataset(data_root / name)
    path = out / "data" / name
    if not path.exists():
        cfg = ExperimentConfig.from_dict(json.loads((WORLDS / f"{name}.json").read_text()))
        simulate_to(cfg, path, workers=2, progress=False)
    return load_dataset(path)


def run_world(
    ds, name: str, by_object: bool, models: dict, k: int, out: Path, n_boot: int, workers: int
):
    from gripstate.crossval import CrossValConfig, cross_validate
    from gripstate.estimators import load_estimator
    from gripstate.evaluation import EvaluationConfig

    t0, c0 = time.perf_counter(), time.process_time()
    folder = out / f"{name}-{'object' if by_object else 'grasp'}"
    m = cross_validate(
        ds,
        {"analytical": load_estimator("analytical", ds.hand)},
        models,
        folder,
        CrossValConfig(folds=k, by_object=by_object, workers=workers, threads=1),
        EvaluationConfig(n_bootstrap=n_boot, figures=False),
        resume=True,
        progress=False,
        log=None,
    )
    val = {}  # name -> mean over folds of the runs' validation MAE (selection metric)
    for n in models:
        v = []
        for f in range(k):
            run = folder / "runs" / "s0" / f"f{f}" / n / "metrics.json"
            v.append(json.loads(run.read_text())["best_val_mae_rad"])
        val[n] = sum(v) / len(v)
    del c0  # the training CPU time is measured inside each training call (any worker)
    return m, val, time.perf_counter() - t0, train_cpu(m)


def train_cpu(m: dict) -> float:
    """CPU seconds of every network's training in a cross-validation's metrics."""
    return float(sum(t["cpu_seconds"] for t in m["protocol"]["train"].values()))


def refresh(out: Path, record: dict, k: int) -> None:
    """Rebuild the record from the finished cross-validation folders (no training)."""
    from gripstate.evaluation.findings import verdict

    for rep in sorted(out.glob("*-*/report/metrics.json")):
        world, split = rep.parent.parent.name.rsplit("-", 1)
        m = json.loads(rep.read_text())
        names = [n for n, e in m["estimators"].items() if e["kind"] != "analytical"]
        val = {}
        for n in names:
            v = [
                json.loads(
                    (rep.parent.parent / "runs" / "s0" / f"f{f}" / n / "metrics.json").read_text()
                )["best_val_mae_rad"]
                for f in range(k)
            ]
            val[n] = sum(v) / len(v)
        s = summarise(m, val, m["protocol"]["train_wall_seconds"], train_cpu(m))
        for parts in s["differences"].values():
            for d in parts.values():
                d["verdict"] = verdict(d["ci"], -1)
        record["worlds"].setdefault(world, {})[split] = s


def summarise(m: dict, val: dict, wall: float, cpu: float) -> dict[str, Any]:
    est = m["estimators"]
    out = {
        "wall_seconds": wall,  # training wall time (with --refresh) or the whole world's
        "cpu_seconds": cpu,  # CPU seconds of the networks' training
        "validation_mae": val,
        "test": {
            n: {
                p: {"mean": e["stats"][p]["overall"]["mean"], "ci": e["stats"][p]["overall"]["ci"]}
                for p in ("whole_motion", "end_state")
            }
            for n, e in est.items()
        },
        "differences": {},
    }
    for p in ("whole_motion", "end_state"):
        for c in m["comparisons"][p]:
            if c["a"] == "gripstate":
                out["differences"].setdefault(c["b"], {})[p] = {
                    "difference": c["difference"],
                    "ci": c["ci"],
                }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--data", type=Path, default=None, help="folder with <world>/ datasets")
    ap.add_argument("--worlds", default="free,fixed,shifted")
    ap.add_argument("--folds", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=None, help="the same epochs for every network")
    ap.add_argument(
        "--epoch-scale",
        type=float,
        default=1.0,
        help="without --epochs: this fraction of each network's preset epochs (default 1)",
    )
    ap.add_argument("--bootstrap", type=int, default=1000)
    ap.add_argument("--results", type=Path, default=None, help="compact JSON for docs/results")
    ap.add_argument(
        "--variants", default="", help="comma-separated subset of the variants (default: all)"
    )
    ap.add_argument(
        "--compare",
        default="gripstate,entire-hand-mb,equal-finger-mb",
        help="networks of the by-object comparison",
    )
    ap.add_argument(
        "--splits", default="grasp,object", help="which cross-validations: grasp, object or both"
    )
    ap.add_argument("--workers", type=int, default=2, help="networks trained at once")
    ap.add_argument(
        "--refresh", action="store_true", help="only rebuild the numbers from finished folders"
    )
    a = ap.parse_args()
    from gripstate.evaluation.findings import verdict
    from gripstate.provenance import versions

    a.out.mkdir(parents=True, exist_ok=True)
    every = variants(a.epochs, a.epoch_scale)
    all_models = {n: every[n] for n in a.variants.split(",")} if a.variants else every
    compare = {n: every[n] for n in a.compare.split(",")}
    budget = f"--epochs {a.epochs}" if a.epochs is not None else f"--epoch-scale {a.epoch_scale:g}"
    record: dict[str, Any] = {
        "command": f"python benchmarks/ablation.py --out OUT --folds {a.folds} "
        f"{budget} --worlds {a.worlds}"
        + (f" --variants {a.variants}" if a.variants else "")
        + f" --compare {a.compare}"
        + (f" --splits {a.splits}" if a.splits != "grasp,object" else ""),
        "epochs": a.epochs,
        "epoch_scale": None if a.epochs is not None else a.epoch_scale,
        "epochs_per_network": {n: rc.train.epochs for n, rc in {**all_models, **compare}.items()},
        "folds": a.folds,
        "variants": {n: rc.to_dict() for n, rc in all_models.items()},
        "worlds": {},
        "versions": versions(),
    }
    if a.refresh:
        refresh(a.out, record, a.folds)
        for path in (a.out / "ablation.json", a.results):
            if path is not None:
                path.write_text(json.dumps(record, indent=1) + "\n")
        return
    for w in a.worlds.split(","):
        ds = world_data(w, a.data, a.out)
        for split in a.splits.split(","):
            if split not in ("grasp", "object"):
                raise SystemExit(f"--splits: expected grasp and/or object, got {split!r}")
            by_object = split == "object"
            models = compare if by_object else all_models
            m, val, wall, cpu = run_world(
                ds, w, by_object, models, a.folds, a.out, a.bootstrap, a.workers
            )
            s = summarise(m, val, wall, cpu)
            for parts in s["differences"].values():
                for d in parts.values():  # the claim: gripstate minus the other < 0
                    d["verdict"] = verdict(d["ci"], -1)
            record["worlds"].setdefault(w, {})[split] = s
            print(
                f"{w} by {split}: {wall:.0f} s wall, {cpu:.0f} s CPU; whole motion "
                + ", ".join(f"{n} {t['whole_motion']['mean']:.3f}" for n, t in s["test"].items())
            )
            (a.out / "ablation.json").write_text(json.dumps(record, indent=1) + "\n")
            if a.results:
                a.results.parent.mkdir(parents=True, exist_ok=True)
                a.results.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
