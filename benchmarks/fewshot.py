"""Few-shot learning curves on the held-out worlds, and the fine-tuning schedule's choice.

Per held-out world (``benchmarks/worlds/heldout/``, simulated into ``--worlds``), the 60 grasps
are cut into ``--folds`` folds (seeded); for each fold used, the fold's grasps are the test
grasps and the others the pool, shuffled (seeded) so that the first k of it are the k labelled
grasps (nested: the 12 contain the 6). On the test grasps, whole-motion mean absolute error
(every observed sample, joint and finger pooled):

* ``analytical``: Franchi & Hauser's model (no labels);
* ``pretrained``: the shipped network, k = 0 (no labels), then fine-tuned on k grasps
  (``finetune`` preset, :func:`gripstate.training.train` with ``init``);
* ``scratch``: the same network trained from random weights on the k grasps;
* ``equal-finger`` / ``entire-hand``: the seed paper's networks trained on the whole pool
  (48 grasps with 5 folds), their presets' schedules (``--paper-epochs`` overrides).

Means are pooled over the test grasps of all folds used; the interval is a 95 % bootstrap over
those grasps (whole grasps resampled); the per-fold means are kept too. The coverage of the
pretrained (k = 0) and fine-tuned stds' 68 % / 95 % intervals is kept per world, pooled and
per joint, with a reliability curve. Held-out worlds are for reporting only: nothing here is
chosen on them.

``--choose`` picks the fine-tuning schedule instead, on development data only (the default
simulated world and, with ``--choose-dev``, the development worlds; never a held-out one): for
k in (3, 12) labelled grasps and each learning rate, fine-tune and record the error every 10
epochs on the other grasps of the default experiment's training split (its 80/20 split, seed
0: the 12 test grasps are never used) and of each development world; prints the best (lr,
epochs) by mean error over the worlds and the ks, which the ``finetune`` preset then holds.

Run (one world per process, then merge):
  python benchmarks/fewshot.py --world sensor_capacitive --worlds out/heldout --part P.json
  python benchmarks/fewshot.py --merge P1.json P2.json P3.json \\
      --json benchmarks/results/fewshot.json --plot docs/images/fewshot.png
  python benchmarks/fewshot.py --table benchmarks/results/fewshot.json   # the docs table
  python benchmarks/fewshot.py --choose out/default --choose-dev out/dev/free \\
      --choose-dev out/dev/fixed --choose-dev out/dev/shifted              # the schedule
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from gripstate.dataset import load_dataset, split_grasps
from gripstate.estimators import AnalyticalEstimator, load_estimator
from gripstate.estimators.networks.run import load_run
from gripstate.estimators.pretrained import pretrained_provenance
from gripstate.evaluation import metrics as M
from gripstate.evaluation.calibration import plot_reliability, z_of
from gripstate.provenance import versions
from gripstate.training import preset, train
from gripstate.training.config import RunConfig, TrainConfig

KS = (0, 3, 6, 12, 24, 48)
PAPER = ("equal-finger", "entire-hand")
LEVELS = (0.6827, 0.95)
REL_LEVELS = tuple(np.round(np.r_[np.arange(0.1, 0.91, 0.1), 0.95, 0.99], 4))


def _scores(q: np.ndarray, batch) -> tuple[np.ndarray, np.ndarray]:
    """Per test grasp: sum and count of the whole-motion absolute errors (all joints)."""
    err = M.abs_errors(q, batch.q, batch.mask)
    s, c = M.grasp_sums(err)
    return s.sum(axis=1), c.sum(axis=1)


class _Coverage:
    """Running counts of samples inside the nominal intervals, per joint and level."""

    def __init__(self, F: int, J: int) -> None:
        self.n = np.zeros((F, J))
        self.hit = np.zeros((len(LEVELS), F, J))
        self.rel = np.zeros(len(REL_LEVELS))
        self.total = 0

    def add(self, q: np.ndarray, std: np.ndarray, batch, nu: float | None = None) -> None:
        """One test batch; ``nu``: the intervals' tail shape (the calibration's)."""
        truth = np.where(batch.mask, batch.q, np.nan)
        with np.errstate(invalid="ignore", divide="ignore"):
            z = np.abs(truth - q) / std
        ok = np.isfinite(z)
        self.n += ok.sum(axis=(0, 1))
        for i, p in enumerate(LEVELS):
            self.hit[i] += ((z <= z_of(p, nu)) & ok).sum(axis=(0, 1))
        zs = z[ok]
        self.total += zs.size
        self.rel += np.array([(zs <= z_of(p, nu)).sum() for p in REL_LEVELS])

    @classmethod
    def merged(cls, results: list[dict]) -> _Coverage:
        """The counts of several :meth:`result` outputs added up."""
        c0 = results[0]["counts"]
        out = cls(*np.asarray(c0["n"]).shape)
        for r in results:
            c = r["counts"]
            out.n += np.asarray(c["n"])
            out.hit += np.asarray(c["hit"])
            out.rel += np.asarray(c["rel"])
            out.total += c["total"]
        return out

    def result(self) -> dict:
        with np.errstate(invalid="ignore", divide="ignore"):
            per = self.hit / self.n
            pooled = self.hit.sum(axis=(1, 2)) / self.n.sum()
        return {
            "samples": int(self.n.sum()),
            "counts": {"n": self.n.tolist(), "hit": self.hit.tolist(), "rel": self.rel.tolist(),
                       "total": self.total},
            "levels": list(LEVELS),
            "pooled": pooled.tolist(),
            "per_joint": per.tolist(),
            "reliability": {
                "nominal": [float(p) for p in REL_LEVELS],
                "observed": (self.rel / max(self.total, 1)).tolist(),
            },
        }


def _scratch_config(pre, epochs: int) -> RunConfig:
    tr = TrainConfig(
        epochs=epochs,
        lr=0.003,
        weight_decay=1e-5,
        batch_size=16,
        val_fraction=0.0,
        eval_every=epochs,
        checkpoint_every=epochs,
        lr_final_fraction=0.05,
        grad_clip=1.0,
        contact_noise=0.02,
        sensor_dropout=0.03,
        threads=1,
    )
    return RunConfig(name="scratch", network=pre.config, train=tr)


def _finetune_config() -> RunConfig:
    cfg = preset("finetune", threads=1)
    return cfg.replace(eval_every=cfg.train.epochs, checkpoint_every=cfg.train.epochs)


def run_world(
    path: Path, ks: tuple[int, ...], n_folds: int, use_folds: int, paper_epochs: int | None,
    scratch_epochs: int, seed: int = 0, fold_start: int = 0,
    paper: tuple[str, ...] = PAPER, scratch: bool = True, finetune: bool = True,
) -> dict:
    """Every method's per-grasp scores on every fold used of one world."""
    ds = load_dataset(path)
    hand = ds.hand
    pre = load_estimator("pretrained", hand)
    ana = AnalyticalEstimator(hand)
    ids = sorted(ds.grasp_ids)
    rng = np.random.default_rng(seed)
    folds = np.array_split(rng.permutation(ids), n_folds)
    scores: dict[str, dict] = {}
    cov = {"pretrained k=0": _Coverage(hand.n_fingers, hand.n_joints)}
    timing: dict[str, float] = {}
    fold_means: dict[str, list[float]] = {}

    def add(key: str, q: np.ndarray, batch) -> None:
        s, c = _scores(q, batch)
        d = scores.setdefault(key, {"sums": [], "counts": []})
        d["sums"] += s.tolist()
        d["counts"] += c.tolist()
        fold_means.setdefault(key, []).append(float(s.sum() / c.sum()))

    def timed(key: str, fn):
        t = time.perf_counter()
        out = fn()
        timing[key] = timing.get(key, 0.0) + time.perf_counter() - t
        return out

    with tempfile.TemporaryDirectory() as tmp:
        for f in range(fold_start, fold_start + use_folds):
            test = sorted(folds[f].tolist())
            pool = [g for g in ids if g not in set(test)]
            pool = list(np.random.default_rng(seed + 1 + f).permutation(pool))
            batch = ds.batch(test)
            add("analytical", ana.predict(batch), batch)
            q, std = pre.predict_with_std(batch)
            add("pretrained k=0", q, batch)
            nu = None if pre.calibration is None else pre.calibration.nu
            cov["pretrained k=0"].add(q, std, batch, nu)
            for k in ks:
                if k == 0 or k > len(pool):
                    continue
                sub = pool[:k]
                run = Path(tmp) / f"ft{f}_{k}"
                if finetune:
                    timed(f"finetune k={k}", lambda sub=sub, run=run: train(
                        ds, dataclasses.replace(_finetune_config(), network=pre.config), run,
                        train_grasps=sub, progress=False, init=pre, calibrate_std=False))
                    est = load_run(run, hand)
                    q, std = est.predict_with_std(batch)
                    add(f"pretrained k={k}", q, batch)
                    cov.setdefault(f"pretrained k={k}", _Coverage(hand.n_fingers, hand.n_joints))
                    cal = est.calibration  # the initial network's, kept by fine-tuning
                    cov[f"pretrained k={k}"].add(q, std, batch, None if cal is None else cal.nu)
                if not scratch:
                    continue
                run = Path(tmp) / f"sc{f}_{k}"
                timed(f"scratch k={k}", lambda sub=sub, run=run: train(
                    ds, _scratch_config(pre, scratch_epochs), run, train_grasps=sub,
                    progress=False, calibrate_std=False))
                add(f"scratch k={k}", load_run(run, hand).predict(batch), batch)
            for name in paper:
                run = Path(tmp) / f"{name}{f}"
                cfg = preset(name, epochs=paper_epochs, threads=1)
                timed(name, lambda cfg=cfg, run=run, pool=pool: train(
                    ds, cfg, run, train_grasps=pool, progress=False, calibrate_std=False))
                add(f"{name} k={len(pool)}", load_run(run, hand).predict(batch), batch)
            print(f"{path.name}: fold {f} done; {json.dumps(timing)}", flush=True)
    return {
        "world": path.name,
        "pretrained": {"corpus_fingerprint": pretrained_provenance().get("corpus", {}).get(
            "fingerprint"), "weights_sha256": _weights_sha256(), "network": _shipped_network()},
        "grasps": len(ids),
        "folds": n_folds,
        "folds_used": use_folds,
        "pool": len(ids) - len(folds[0]),
        "paper_epochs": paper_epochs,
        "scratch_epochs": scratch_epochs,
        "finetune": dataclasses.asdict(_finetune_config().train),
        "scores": scores,
        "fold_means": fold_means,
        "coverage": {k: v.result() for k, v in cov.items()},
        "seconds": timing,
    }


def summarise(world: dict) -> dict:
    """Pooled means, bootstrap intervals and the goals' paired differences of one world."""
    out = {}
    for key, d in world["scores"].items():
        s, c = np.asarray(d["sums"]), np.asarray(d["counts"])
        lo, hi = M.bootstrap_mean_ci(s[:, None], c[:, None], seed=0)
        out[key] = {
            "mae_rad": float(s.sum() / c.sum()),
            "ci": [float(lo[0]), float(hi[0])],
            "fold_means": world["fold_means"][key],
            "test_grasps": int(len(s)),
        }

    def diff(a: str, b: str) -> dict | None:
        if a not in world["scores"] or b not in world["scores"]:
            return None
        A, B = world["scores"][a], world["scores"][b]
        return M.paired_bootstrap_difference(
            np.asarray(A["sums"]), np.asarray(A["counts"]),
            np.asarray(B["sums"]), np.asarray(B["counts"]), seed=0,
        )

    pool = world["pool"]
    paper = [f"{n} k={pool}" for n in PAPER if f"{n} k={pool}" in out]
    best_paper = min(paper, key=lambda k: out[k]["mae_rad"]) if paper else None
    goals = {
        "k0_vs_analytical": diff("pretrained k=0", "analytical"),
        "k12_vs_best_paper48": diff("pretrained k=12", best_paper) if best_paper else None,
        "best_paper": best_paper,
        # does pretraining help? fine-tuned minus from scratch on the same k grasps, per k
        "vs_scratch": {
            k.split("=")[1]: diff(k, "scratch k=" + k.split("=")[1])
            for k in world["scores"]
            if k.startswith("pretrained k=") and "scratch k=" + k.split("=")[1] in world["scores"]
        },
    }
    return {"methods": out, "goals": goals}


def _combine(parts: list[dict]) -> dict:
    """Parts of one world (other folds) as one."""
    out = dict(parts[0])
    if len(parts) == 1:
        return out
    out["folds_used"] = sum(p["folds_used"] for p in parts)
    out["scores"] = {k: {"sums": sum((p["scores"][k]["sums"] for p in parts), []),
                         "counts": sum((p["scores"][k]["counts"] for p in parts), [])}
                     for k in parts[0]["scores"]}
    out["fold_means"] = {k: sum((p["fold_means"][k] for p in parts), [])
                         for k in parts[0]["fold_means"]}
    out["coverage"] = {k: _Coverage.merged([p["coverage"][k] for p in parts]).result()
                       for k in parts[0]["coverage"]}
    out["seconds"] = {k: sum(p["seconds"].get(k, 0.0) for p in parts)
                      for k in parts[0]["seconds"]}
    return out


def _unpaired(a: dict, b: dict) -> dict:
    """A - B from two summary rows only (mean and 95 % interval each, no per-grasp scores):
    each interval's half-width / 1.96 as its standard error, the difference's interval by the
    normal approximation. Ignores the pairing over the same test grasps, which narrows the
    interval when the two methods' per-grasp errors are positively correlated (as they are
    here: hard grasps are hard for both), so it is conservative then."""
    se = [(r["ci"][1] - r["ci"][0]) / (2 * 1.96) for r in (a, b)]
    d = a["mae_rad"] - b["mae_rad"]
    h = 1.96 * float(np.hypot(*se))
    return {"difference": d, "ci": [d - h, d + h], "mean_a": a["mae_rad"],
            "mean_b": b["mae_rad"], "paired": False}


def carry_baselines(doc: dict, old_path: Path) -> None:
    """Rows that do not depend on the pretrained network (the seed paper's networks trained on
    the pool) and the from-scratch rows, copied from an earlier fewshot.json into ``doc``
    where ``doc`` lacks them, each marked with where it came from; the k = 12 goal against a
    carried paper network becomes an unpaired comparison (:func:`_unpaired`)."""
    old = json.loads(old_path.read_text())
    src = {"file": str(old_path), "pretrained": old.get("pretrained")}
    for name, w in doc["worlds"].items():
        ow = old["worlds"].get(name)
        if ow is None:
            continue
        m = w["summary"]["methods"]
        carried = []
        for key, row in ow["summary"]["methods"].items():
            if key not in m and not key.startswith("pretrained"):
                # a row the earlier file had itself carried keeps the run it came from
                m[key] = {**row, "carried_from": row.get("carried_from", src)}
                carried.append(key)
        w["carried"] = [*w.get("carried", []), *carried]
        w["carried_from"] = src
        old_seconds = {**ow.get("carried_seconds", {}), **ow["seconds"]}
        w["carried_seconds"] = {**{k: v for k, v in old_seconds.items()
                                   if k.split(" k=")[0] in PAPER or k.startswith("scratch")},
                                **w.get("carried_seconds", {})}
        if any(k.split(" k=")[0] in PAPER for k in carried):
            w["paper_epochs"] = ow["paper_epochs"]
        if any(k.startswith("scratch") for k in carried):
            w["scratch_epochs"] = ow["scratch_epochs"]
        g = w["summary"]["goals"]
        paper = [k for k in m if k.split(" k=")[0] in PAPER and k.endswith(f"k={w['pool']}")]
        if paper and "pretrained k=12" in m:
            best = min(paper, key=lambda k: m[k]["mae_rad"])
            if best in carried:  # the better paper network is a summary-only row: unpaired
                g["best_paper"] = best
                g["k12_vs_best_paper48"] = _unpaired(m["pretrained k=12"], m[best])


def carry_parts(world: dict, old: dict, source: str) -> list[str]:
    """Per-grasp scores of rows that do not depend on the pretrained network (the seed paper's
    networks trained on the pool, the from-scratch networks) copied from an earlier part of
    the same world into ``world`` where it lacks them, so that goals against them stay paired
    over the same test grasps. The pairing is checked, not assumed: the analytical model is
    deterministic, so its per-grasp sums and counts are equal only when both parts scored the
    same grasps in the same order (same world, folds and fold order). Returns the keys copied
    (recorded in ``world["carried_paired"]``); raises SystemExit on a mismatch."""
    if old["world"] != world["world"]:
        raise SystemExit(f"--carry-parts {source}: world {old['world']!r}, expected "
                         f"{world['world']!r}")
    a, b = world["scores"]["analytical"], old["scores"]["analytical"]
    if a["counts"] != b["counts"] or not np.allclose(a["sums"], b["sums"], rtol=1e-9, atol=0):
        raise SystemExit(f"--carry-parts {source}: its analytical per-grasp errors differ from "
                         f"this run's on {world['world']}: not the same test grasps in the same "
                         "order, so its rows cannot be paired")
    keys = [k for k in old["scores"] if k not in world["scores"]
            and (k.split(" k=")[0] in PAPER or k.startswith("scratch"))]
    mine, theirs = (world.get("pretrained") or {}), (old.get("pretrained") or {})
    if any(k.startswith("scratch") for k in keys) and mine.get("network") and (
        theirs.get("network") and theirs["network"] != mine["network"]
    ):
        raise SystemExit(f"--carry-parts {source}: its from-scratch rows trained another "
                         "network's config than this run's shipped network")
    for family, field in (("scratch", "scratch_epochs"), ("paper", "paper_epochs")):
        def is_family(k: str, family: str = family) -> bool:
            return k.startswith("scratch") if family == "scratch" else k.split(" k=")[0] in PAPER

        mixed = any(is_family(k) for k in keys) and any(is_family(k) for k in world["scores"])
        if mixed and world.get(field) != old.get(field):
            raise SystemExit(f"--carry-parts {source}: {family} rows of {old.get(field)} epochs "
                             f"beside this run's of {world.get(field)}: one header cannot say both")
    for k in keys:
        world["scores"][k] = old["scores"][k]
        world["fold_means"][k] = old["fold_means"][k]
    world["carried_seconds"] = {
        **world.get("carried_seconds", {}),
        **{k: v for k, v in old["seconds"].items()
           if k in {key.split(" k=")[0] for key in keys} or k in keys},
    }  # fmt: skip
    if any(k.split(" k=")[0] in PAPER for k in keys):
        world["paper_epochs"] = old["paper_epochs"]
    if any(k.startswith("scratch") for k in keys):
        world["scratch_epochs"] = old["scratch_epochs"]
    world.setdefault("carried_paired", []).append(
        {"keys": keys, "from": source, "pretrained": old.get("pretrained")}
    )
    return keys


def merge(
    parts: list[Path], json_out: Path, plot: Path | None, baselines: Path | None = None,
    carry: list[Path] | None = None,
) -> None:
    by_world: dict[str, list[dict]] = {}
    for p in parts:
        w = json.loads(p.read_text())
        by_world.setdefault(w["world"], []).append(w)
    worlds = [_combine(v) for v in by_world.values()]
    by_name = {w["world"]: w for w in worlds}
    for p in carry or []:  # each an earlier run's part of one world over the same folds
        old = json.loads(p.read_text())
        if old["world"] in by_name:
            carry_parts(by_name[old["world"]], old, str(p))
    doc = {
        "benchmark": "benchmarks/fewshot.py",
        "metric": "whole-motion MAE, rad, test grasps of the folds used pooled; 95 % bootstrap "
        "over test grasps; goals: paired bootstrap difference (negative = first is better)",
        "pretrained": {
            "corpus_fingerprint": pretrained_provenance().get("corpus", {}).get("fingerprint"),
            "corpus_grasps": pretrained_provenance().get("corpus", {}).get("grasps"),
            "weights_sha256": _weights_sha256(),
            "network": _shipped_network(),
        },
        "worlds": {w["world"]: {**{k: v for k, v in w.items() if k != "scores"},
                                "summary": summarise(w)} for w in worlds},
        "versions": versions(),
    }
    for w in doc["worlds"].values():  # rows carried with their per-grasp scores (paired)
        for cp in w.get("carried_paired", []):
            for k in cp["keys"]:
                w["summary"]["methods"][k]["carried_from"] = {
                    "file": cp["from"], "paired": True, "pretrained": cp.get("pretrained")
                }
            w["carried"] = [*w.get("carried", []), *cp["keys"]]
    if baselines is not None:
        carry_baselines(doc, baselines)
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {json_out}")
    if plot is not None:
        _plot(doc, plot)


def _plot(doc: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(doc["worlds"])
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.6), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        m = doc["worlds"][name]["summary"]["methods"]
        for label, prefix, color in (("pretrained + fine-tuned", "pretrained", "C0"),
                                     ("from scratch", "scratch", "C1")):
            ks = sorted(int(k.split("=")[1]) for k in m if k.startswith(prefix + " k="))
            y = [m[f"{prefix} k={k}"]["mae_rad"] for k in ks]
            lo = [m[f"{prefix} k={k}"]["ci"][0] for k in ks]
            hi = [m[f"{prefix} k={k}"]["ci"][1] for k in ks]
            ax.plot(ks, y, marker="o", color=color, label=label)
            ax.fill_between(ks, lo, hi, color=color, alpha=0.15)
        a = m["analytical"]
        ax.axhline(a["mae_rad"], color="k", ls="--", lw=1, label="analytical")
        for i, n in enumerate(PAPER):
            key = next((k for k in m if k.startswith(n + " k=")), None)
            if key:
                ax.axhline(m[key]["mae_rad"], color=f"C{2 + i}", ls=":", lw=1.3,
                           label=f"{n} ({key.split('=')[1]} grasps)")
        ax.set(xlabel="labelled grasps k", ylabel="whole-motion MAE (rad)", title=name,
               xscale="symlog", xticks=[0, 3, 6, 12, 24, 48])
        ax.set_xticklabels(["0", "3", "6", "12", "24", "48"])
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    curves = {}
    for name in names:
        c = doc["worlds"][name]["coverage"].get("pretrained k=0")
        if c:
            curves[f"{name} (k=0)"] = c["reliability"]
    plot_reliability(curves, path.with_name("reliability_heldout.png"),
                     "pretrained std on the held-out worlds")


def _scratch_origin(origin: dict, shipped: dict) -> str:
    """What carried from-scratch rows are, against the shipped network of this file."""
    pre = origin.get("pretrained") or {}
    net, this_net = pre.get("network"), shipped.get("network")
    if net is not None and this_net is not None:
        if net == this_net:
            return ("the from-scratch rows take only the shipped network's config, not its "
                    "weights, calibration or the fine-tuning schedule")
        return (f"the from-scratch rows used another network's config (residual = "
                f"{net.get('residual')!r}), not the shipped one's (residual = "
                f"{this_net.get('residual')!r})")
    if pre.get("corpus_fingerprint") == shipped.get("corpus_fingerprint") or (
        origin.get("paired") and not pre
    ):
        return ("the from-scratch rows take only a network config, not the shipped weights, "
                "calibration or the fine-tuning schedule (the file they come from does not "
                "record which network's config; files made since do)")
    return ("the from-scratch rows used the previous network's shape (the old `cmax` rule) "
            "and the analytical estimate of that time as an input, not its weights, so they "
            "would not reproduce exactly today")


def table(json_path: Path) -> str:
    """The docs table, from the metrics file."""
    doc = json.loads(json_path.read_text())
    lines = []
    for name, w in doc["worlds"].items():
        m = w["summary"]["methods"]
        pe = w["paper_epochs"] or "the presets' 1000"
        lines.append(f"**{name}** ({w['folds_used']} of {w['folds']} folds, "
                     f"{m['analytical']['test_grasps']} test grasps; paper networks trained "
                     f"{pe} epochs, from scratch {w['scratch_epochs']}, fine-tuning "
                     f"{w['finetune']['epochs']})\n")
        lines.append("| method | k | MAE (rad) | 95 % interval |")
        lines.append("|---|---|---|---|")
        order = sorted(m, key=lambda k: (k.split(" k=")[0] != "analytical",
                                         k.split(" k=")[0],
                                         int(k.split("=")[1]) if "=" in k else 0))
        for key in order:
            meth, _, k = key.partition(" k=")
            v = m[key]
            mark = " (carried)" if "carried_from" in v else ""
            lines.append(f"| {meth}{mark} | {k or '-'} | {v['mae_rad']:.3f} | "
                         f"{v['ci'][0]:.3f}-{v['ci'][1]:.3f} |")
        by_source: dict[str, list[str]] = {}
        for key in w.get("carried", []):
            by_source.setdefault(json.dumps(m[key]["carried_from"], sort_keys=True), []).append(key)
        for source, keys in by_source.items():
            origin = json.loads(source)
            fp = (origin.get("pretrained") or {}).get("corpus_fingerprint")
            why = []
            if any(k.split(" k=")[0] in PAPER for k in keys):
                why.append("the paper networks' rows do not depend on the shipped network")
            if any(k.startswith("scratch") for k in keys):
                why.append(_scratch_origin(origin, doc.get("pretrained") or {}))
            if origin.get("paired"):
                why.append("copied with their per-grasp errors, so the goals against them stay "
                           "paired (checked: both runs' analytical per-grasp errors are equal)")
            names = sorted({k.split(" k=")[0] for k in keys})
            what = f", pretrained corpus {fp}" if fp else ""
            lines.append(f"\n(carried): {' and '.join(names)} copied from an earlier run "
                         f"(`{origin['file']}`{what}): " + "; ".join(why))
        g = w["summary"]["goals"]
        for gk, label in (("k0_vs_analytical", "pretrained k=0 minus analytical"),
                          ("k12_vs_best_paper48", f"pretrained k=12 minus {g.get('best_paper')}")):
            d = g.get(gk)
            if d:
                how = "" if d.get("paired", True) else " (unpaired, from the two intervals)"
                lines.append(f"\n{label}: {d['difference']:+.3f} rad "
                             f"[{d['ci'][0]:+.3f}, {d['ci'][1]:+.3f}]{how}")
        vs = g.get("vs_scratch") or {}
        if vs:
            cells = ", ".join(
                f"k={k} {d['difference']:+.3f} [{d['ci'][0]:+.3f}, {d['ci'][1]:+.3f}]"
                for k, d in sorted(vs.items(), key=lambda kv: int(kv[0]))
            )
            lines.append(f"\npretrained (fine-tuned) minus scratch, same k grasps: {cells}")
        for ck in ("pretrained k=0", "pretrained k=12", "pretrained k=48"):
            c = w["coverage"].get(ck)
            if c:
                lines.append(f"\ncoverage of the {ck} std: 68 %: "
                             f"{100 * c['pooled'][0]:.1f} %, 95 %: {100 * c['pooled'][1]:.1f} %")
        lines.append("")
    return "\n".join(lines)


def _shipped_network() -> dict:
    """The shipped pretrained network's config (``config.json``'s ``network``)."""
    from gripstate.estimators.pretrained import PRETRAINED_DIR

    return json.loads((PRETRAINED_DIR / "config.json").read_text())["network"]


def _weights_sha256() -> str:
    """SHA-256 of the shipped pretrained network's weights file (which network was tuned)."""
    import hashlib

    from gripstate.estimators.pretrained import PRETRAINED_DIR

    return hashlib.sha256((PRETRAINED_DIR / "model.safetensors").read_bytes()).hexdigest()


def _default_training_split(ds) -> tuple[list[str], list[str]]:
    """The default experiment's 80/20 split (`gripstate reproduce`'s, seed 0): (training
    grasps, test grasps). The schedule and the std inflation only ever look at the first."""
    objects = ds.grasp_objects()
    return split_grasps(ds.grasp_ids, [objects[g] for g in ds.grasp_ids], 0.2, 0)


def _nested(ids: list[str], ks) -> tuple[list[str], list[str]]:
    """``ids`` shuffled (seed 0), so that the k labelled grasps are its first k (nested), and
    the validation grasps: every grasp after the largest k, never labelled."""
    perm = list(np.random.default_rng(0).permutation(sorted(ids)))
    return perm, perm[max(ks):]


def _choose_curves(ds, ids: list[str], pre, lrs, ks, epochs: int) -> dict:
    """Validation MAE every 10 epochs of fine-tuning on the first k of ``ids`` (shuffled,
    seed 0; nested), scored on the rest of ``ids``, per lr and k; and the MAE without."""
    import torch

    from gripstate.estimators.networks.estimator import network_arrays
    from gripstate.training.loop import FitState, SplitTensors, fit, make_augment
    from gripstate.training.train import prepare

    perm, val_ids = _nested(ids, ks)
    base = _finetune_config()
    curves = {}
    for lr in lrs:
        for k in ks:
            cfg = dataclasses.replace(base, network=pre.config).replace(
                epochs=epochs, lr=lr, eval_every=10)
            est, fit_t, _, _ = prepare(ds, cfg, perm[:k], torch.device("cpu"), init=pre)
            x, y, _, _ = network_arrays(ds.batch(val_ids), pre.config, ds.hand)
            n = est.norm
            val_t = SplitTensors.build(n.x(x), (y - n.y_mean) / n.y_std, n.y_std,
                                       torch.device("cpu"))
            opt = torch.optim.Adam(est.model.parameters(), lr=lr,
                                   weight_decay=cfg.train.weight_decay)
            gen = torch.Generator().manual_seed(0)
            aug = make_augment(n.x_names, n.x_mean, n.x_std, cfg.train, "cpu")
            st = fit(est.model, opt, fit_t, val_t, cfg.train, FitState(), aug, gen)
            curves[f"lr={lr} k={k}"] = dict(zip(st.history["eval_epoch"],
                                                st.history["val_mae_rad"], strict=True))
            print(f"{ds.source}: lr={lr} k={k}: {curves[f'lr={lr} k={k}']}", flush=True)
    b = ds.batch(val_ids)
    k0 = float(np.nanmean(M.abs_errors(pre.predict(b), b.q, b.mask)))
    return {"validation_grasps": len(val_ids), "k0_mae_rad": k0, "curves": curves}


def _best(curve_sets: list[dict], lrs, ks, epochs: int) -> tuple[float, int]:
    """The (lr, epochs) of the lowest mean validation MAE over the sets and the ks."""
    return min(((lr, e) for lr in lrs for e in range(10, epochs + 1, 10)),
               key=lambda le: np.mean([c[f"lr={le[0]} k={k}"][le[1]] for c in curve_sets
                                       for k in ks]))  # fmt: skip


def choose(
    dev: Path, lrs=(3e-4, 1e-3, 3e-3), ks=(3, 12), epochs: int = 60,
    others: tuple[Path, ...] = (),
) -> dict:
    """Fine-tuning schedule on development data (error every 10 epochs on the other grasps):
    the default world's training split (``dev``; its test grasps never used) and every grasp
    of each further development world in ``others``, the best (lr, epochs) by the mean over
    all of them and the ks."""
    import torch

    torch.set_num_threads(1)  # tiny batches: more threads only contend
    ds = load_dataset(dev)
    pre = load_estimator("pretrained", ds.hand)
    train_ids, test_ids = _default_training_split(ds)  # its test grasps never looked at
    main = _choose_curves(ds, train_ids, pre, lrs, ks, epochs)
    names = [p.name for p in others]
    if len(set(names)) != len(names) or "default" in names:
        raise SystemExit(f"--choose-dev: folder names must differ, got {names}")
    other = {}
    for path in others:
        d = load_dataset(path)
        other[path.name] = _choose_curves(d, list(d.grasp_ids), pre, lrs, ks, epochs)
    best = _best([main["curves"], *(o["curves"] for o in other.values())], lrs, ks, epochs)
    out = {"dev": str(dev), **main, "excluded_test_grasps": sorted(test_ids),
           "pretrained": {"corpus_fingerprint": pretrained_provenance().get("corpus", {}).get(
               "fingerprint"), "weights_sha256": _weights_sha256()},
           "best": {"lr": best[0], "epochs": best[1]}}  # fmt: skip
    if other:
        alone = _best([main["curves"]], lrs, ks, epochs)
        out["other_dev"] = {n: {"path": str(p), **o}
                            for (n, o), p in zip(other.items(), others, strict=True)}
        out["best_default_world_alone"] = {"lr": alone[0], "epochs": alone[1]}
    return out


def choose_std(choose_json: Path, ks=(3, 12)) -> dict:
    """The fine-tuned networks' std inflation, on the development data ``--choose`` used: on
    each set, fine-tune on its first k grasps (the same shuffle and nesting as ``choose``) with
    the chosen schedule and no inflation, predict the other grasps with the std the network
    keeps (the initial calibration), and fit one factor on that std, pooled over the sets, the
    ks and the joints (:func:`gripstate.evaluation.calibration.fit_std_scale` with the
    calibration's tail shape)."""
    from gripstate.evaluation.calibration import coverage, fit_std_scale

    doc = json.loads(choose_json.read_text())
    best = doc["best"]
    default = load_dataset(Path(doc["dev"]))
    pre = load_estimator("pretrained", default.hand)
    nu = None if pre.calibration is None else pre.calibration.nu
    sets = [(default, _default_training_split(default)[0])]
    for o in (doc.get("other_dev") or {}).values():
        d = load_dataset(Path(o["path"]))
        sets.append((d, list(d.grasp_ids)))
    cfg = dataclasses.replace(_finetune_config(), network=pre.config).replace(
        epochs=best["epochs"], lr=best["lr"], std_inflation=1.0)
    truth, qs, stds = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (ds, ids) in enumerate(sets):
            perm, val_ids = _nested(ids, ks)
            b = ds.batch(val_ids)
            for k in ks:
                run = Path(tmp) / f"s{i}_{k}"
                train(ds, cfg, run, train_grasps=perm[:k], progress=False, init=pre,
                      calibrate_std=False)  # fmt: skip
                q, std = load_run(run, ds.hand).predict_with_std(b)
                F, J = q.shape[2:]
                truth.append(np.where(b.mask, b.q, np.nan).reshape(1, -1, F, J))
                qs.append(q.reshape(1, -1, F, J))
                stds.append(std.reshape(1, -1, F, J))
                print(f"{ds.source} k={k}: coverage "
                      f"{coverage(truth[-1], qs[-1], stds[-1], nu=nu)['pooled']}", flush=True)
    t, q, sd = (np.concatenate(a, axis=1) for a in (truth, qs, stds))
    factor = float(fit_std_scale(t, q, sd, per_joint=False, nu=nu)[0, 0])
    return {
        "factor": round(factor, 3),
        "fitted_on": [str(ds.source) for ds, _ in sets],
        "ks": list(ks),
        "schedule": best,
        "nu": nu,
        "coverage_before": coverage(t, q, sd, nu=nu)["pooled"],
        "coverage_after": coverage(t, q, sd * round(factor, 3), nu=nu)["pooled"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", help="one held-out world's name")
    ap.add_argument("--worlds", type=Path, default=Path("out/heldout"))
    ap.add_argument("--part", type=Path, help="write this world's raw scores here")
    ap.add_argument("--ks", default=",".join(map(str, KS)))
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--use-folds", type=int, default=5)
    ap.add_argument("--fold-start", type=int, default=0)
    ap.add_argument("--paper-epochs", type=int, default=None, help="default: the presets'")
    ap.add_argument("--scratch-epochs", type=int, default=100)
    ap.add_argument("--paper", default=",".join(PAPER),
                    help="the seed paper's networks trained on the pool ('none': skip them)")
    ap.add_argument("--no-scratch", action="store_true",
                    help="skip the from-scratch networks (only the pretrained rows)")
    ap.add_argument("--no-finetune", action="store_true",
                    help="skip the fine-tuned networks (k > 0): e.g. only the from-scratch rows, "
                    "to carry into a merge with --carry-parts")
    ap.add_argument("--merge", type=Path, nargs="+")
    ap.add_argument(
        "--baselines", type=Path,
        help="with --merge: an earlier fewshot.json whose paper-network and from-scratch rows "
        "fill in the rows these parts skipped (--paper none, --no-scratch), marked as carried",
    )
    ap.add_argument(
        "--carry-parts", type=Path, nargs="+",
        help="with --merge: earlier parts (same worlds and folds) whose paper-network and "
        "from-scratch per-grasp scores fill in the rows these parts skipped, paired (checked: "
        "the analytical per-grasp errors must be identical)",
    )
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/fewshot.json"))
    ap.add_argument("--plot", type=Path, default=Path("docs/images/fewshot.png"))
    ap.add_argument("--table", type=Path)
    ap.add_argument("--docs", type=Path, help="with --table: write it between the markers "
                    "<!-- fewshot:begin --> and <!-- fewshot:end --> of this file")
    ap.add_argument("--choose", type=Path, help="development dataset: choose the schedule")
    ap.add_argument("--choose-std", action="store_true",
                    help="with --choose-json: fit the fine-tuned std's inflation on the same "
                    "development data, with the chosen schedule, into that file")
    ap.add_argument("--choose-dev", type=Path, action="append", default=[],
                    help="with --choose: a further development world (every grasp), pooled")
    ap.add_argument(
        "--choose-json", type=Path, default=Path("benchmarks/results/fewshot_choose.json")
    )
    args = ap.parse_args()
    if args.table and args.docs:
        text = args.docs.read_text()
        a, b = "<!-- fewshot:begin -->", "<!-- fewshot:end -->"
        head, _, rest = text.partition(a)
        _, _, tail = rest.partition(b)
        args.docs.write_text(f"{head}{a}\n{table(args.table)}\n{b}{tail}")
        print(f"wrote the table into {args.docs}")
    elif args.table:
        print(table(args.table))
    elif args.choose_std:
        doc = json.loads(args.choose_json.read_text())
        doc["std_inflation"] = choose_std(args.choose_json)
        from gripstate.dataset.io import atomic_write_text

        atomic_write_text(args.choose_json, json.dumps(doc, indent=1) + "\n")
        print(doc["std_inflation"])
    elif args.choose:
        res = choose(args.choose, others=tuple(args.choose_dev))
        args.choose_json.parent.mkdir(parents=True, exist_ok=True)
        args.choose_json.write_text(json.dumps({**res, "versions": versions()}, indent=1) + "\n")
        print(res["best"])
    elif args.merge:
        merge(args.merge, args.json, args.plot, args.baselines, args.carry_parts)
    else:
        ks = tuple(int(k) for k in args.ks.split(","))
        res = run_world(args.worlds / args.world, ks, args.folds, args.use_folds,
                        args.paper_epochs, args.scratch_epochs, fold_start=args.fold_start,
                        paper=() if args.paper == "none" else tuple(args.paper.split(",")),
                        scratch=not args.no_scratch, finetune=not args.no_finetune)
        args.part.parent.mkdir(parents=True, exist_ok=True)
        args.part.write_text(json.dumps(res) + "\n")
        print(f"wrote {args.part}")


if __name__ == "__main__":
    main()
