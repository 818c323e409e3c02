"""The main job: the seed paper's experiment end to end, on the embedded defaults.

    data (simulated, or the user's) -> split 80/20 by whole grasps -> train every network
    -> evaluate every estimator on the test grasps -> report

Output folder::

    OUT/
      reproduce.json   resolved config, versions, timings and the outcome of every stage
      data/            the simulated dataset (absent with --data)
      split.json       train / test grasp ids and how they were drawn
      runs/<model>/    one run folder per network (weights, config, split, loss curve)
      tune/            the Optuna study (with --tune)
      report/          metrics.json, report.html, report.md, figures/*.png

With ``resume`` an interrupted job picks up where it stopped: the dataset and finished runs are
reused, an interrupted run continues from its last checkpoint. ``reproduce.json`` then times
this call's stages and keeps the earlier calls' timings under ``earlier_calls``, so the cost of
a job done in several calls is the sum, not the last call's. With ``overwrite`` an earlier
job's folder is deleted and the job starts again; only a folder this job wrote (its
``reproduce.json``, and nothing but the files above) is ever deleted or resumed into
(:func:`gripstate.crossval.check_output_folder`), with or without ``folds``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gripstate.dataset.io import Dataset, atomic_write_text, load_dataset, read_metadata
from gripstate.dataset.sequences import split_grasps
from gripstate.provenance import versions
from gripstate.ray_tasks import check_executor
from gripstate.redact import redact

__all__ = ["ReproduceConfig", "reproduce", "QUICK_OBJECTS"]

DEFAULT_MODELS = ("equal-finger", "entire-hand", "gripstate")
# A smoke run: few objects of different kinds, few grasps, few epochs.
QUICK_OBJECTS = (
    "wooden_block",
    "water_bottle",
    "rubber_ball",
    "paperback",
    "foam_block",
    "soda_can",
)


@dataclass(frozen=True)
class ReproduceConfig:
    """What the main job does (saved in ``reproduce.json``).

    Attributes:
        data: a dataset of the user's instead of the simulator's (folder, Parquet or CSV).
        objects: simulated objects (None: the 20 defaults).
        grasps_per_object: simulated grasps per object (3, as in the paper).
        fixed_objects: weld the simulated objects in place (the analytical model's world).
        seed: seed of the simulation, the split and the training.
        models: network presets to train (see ``gripstate train --help``).
        epochs: epochs per network (None: each preset's own, 1000 for the paper's networks).
        test_fraction: share of whole grasps kept for the test (0.2, as in the paper).
        split_by_object: keep whole objects out of training (unseen test objects).
        workers: simulation worker processes.
        tune_trials: Optuna trials of the entire-hand search before training (0 = no tuning).
        tune_epochs: epochs per tuning trial.
        n_bootstrap: bootstrap resamples of the confidence intervals.
        folds: 0 = the single 80/20 split (the default); K >= 2 = cross-validate with K folds
            of whole grasps (of whole objects with ``split_by_object``) instead
            (:mod:`gripstate.crossval`).
        seeds: with ``folds``: training seeds, each with its own partition.
        train_workers: with ``folds``: networks trained at once, in separate processes.
        executor: with ``folds``: where the networks train, ``"local"`` (processes) or
            ``"ray"`` (one Ray task per network; see :class:`gripstate.crossval.CrossValConfig`).
        address: with ``executor="ray"``: a Ray cluster (None: a local Ray on
            ``train_workers`` x threads CPUs); saved with its password masked.
    """

    data: str | None = None
    objects: tuple[str, ...] | None = None
    grasps_per_object: int = 3
    fixed_objects: bool = False
    seed: int = 0
    models: tuple[str, ...] = DEFAULT_MODELS
    epochs: int | None = None
    test_fraction: float = 0.2
    split_by_object: bool = False
    workers: int = 2
    tune_trials: int = 0
    tune_epochs: int = 150
    n_bootstrap: int = 1000
    folds: int = 0
    seeds: int = 1
    train_workers: int = 1
    executor: str = "local"
    address: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from gripstate.training.config import PRESETS

        unknown = [m for m in self.models if m not in PRESETS]
        if unknown:
            raise ValueError(f"models: unknown {unknown}; expected names from {sorted(PRESETS)}")
        if self.epochs is not None and self.epochs < 1:
            raise ValueError(f"epochs: expected a positive integer, got {self.epochs}")
        if not 0.0 < self.test_fraction < 1.0:
            raise ValueError(
                f"test_fraction: expected a number in (0, 1), got {self.test_fraction}"
            )
        if self.grasps_per_object < 1 or self.workers < 1 or self.tune_trials < 0:
            raise ValueError("grasps_per_object and workers must be >= 1, tune_trials >= 0")
        if self.folds == 1 or self.folds < 0:
            raise ValueError(f"folds: expected 0 (single split) or K >= 2, got {self.folds}")
        if self.seeds < 1 or self.train_workers < 1:
            raise ValueError("seeds and train_workers must be >= 1")
        if not self.folds and (self.seeds != 1 or self.train_workers != 1):
            raise ValueError("seeds and train_workers need folds >= 2 (cross-validation)")
        if self.folds and self.tune_trials:
            raise ValueError("tune_trials: tuning inside cross-validation folds is not supported")
        check_executor(self.executor, self.address, need_ray=False)
        if not self.folds and (self.executor != "local" or self.address):
            raise ValueError("executor and address need folds >= 2 (cross-validation)")

    @classmethod
    def quick(cls, **overrides: Any) -> ReproduceConfig:
        """A smoke run of about a minute: 6 objects x 2 grasps, 30 epochs."""
        base = {"objects": QUICK_OBJECTS, "grasps_per_object": 2, "epochs": 30, "n_bootstrap": 200}
        return cls(**{**base, **overrides})

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["address"] = None if self.address is None else redact(self.address)
        return d


def _say(log: Callable[[str], None] | None, text: str) -> None:
    if log is not None:
        log(text)


def _load_or_simulate(
    cfg: ReproduceConfig, out: Path, resume: bool, progress: bool, log: Callable[[str], None] | None
) -> Dataset:
    if cfg.data is not None:
        _say(log, f"[1/4] data: {cfg.data}")
        return load_dataset(cfg.data)
    from gripstate.sim.experiment import ExperimentConfig, simulate_to

    data_dir = out / "data"
    meta = read_metadata(data_dir) if resume and data_dir.exists() else None
    if meta is not None and meta.provenance.get("status", "complete") == "complete":
        _say(log, f"[1/4] data: reusing {data_dir}")
        return load_dataset(data_dir)
    kwargs: dict[str, Any] = {
        "grasps_per_object": cfg.grasps_per_object,
        "fixed_objects": cfg.fixed_objects,
        "seed": cfg.seed,
    }
    if cfg.objects is not None:
        kwargs["objects"] = tuple(cfg.objects)
    exp = ExperimentConfig(**kwargs)
    _say(
        log,
        f"[1/4] simulate: {exp.n_grasps} grasps "
        f"({len(exp.objects)} objects x {exp.grasps_per_object}), "
        f"{'fixed' if exp.fixed_objects else 'free'} objects, {cfg.workers} workers",
    )
    if meta is not None:  # a simulation stopped part-way: continue it (same configuration)
        _say(log, f"[1/4] data: continuing {data_dir}")
        simulate_to(exp, data_dir, workers=cfg.workers, resume=True, progress=progress)
        return load_dataset(data_dir)
    simulate_to(exp, data_dir, workers=cfg.workers, overwrite=True, progress=progress)
    return load_dataset(data_dir)


#: Config fields that may change on --resume: how, not what, is computed (or only adds work).
RESUME_FREE_FIELDS = frozenset({"workers", "n_bootstrap", "models", "executor", "address"})


def _check_resume(stored: dict[str, Any] | None, new: dict[str, Any], where: Path) -> None:
    """Refuse to resume when a field that decides the data, split or training differs.

    Args:
        stored: the ``config`` of the interrupted job's ``reproduce.json`` (None: none saved).
        new: the config of this call (``ReproduceConfig.to_dict()``).
        where: the job folder, for the message.
    Raises:
        ValueError: naming the first differing option, its stored and its new value.
    """
    if stored is None:
        return
    for key in sorted(set(stored) | set(new)):
        if key in RESUME_FREE_FIELDS:
            continue
        old, cur = stored.get(key), new.get(key)
        if json.dumps(old, sort_keys=True, default=str) != json.dumps(
            cur, sort_keys=True, default=str
        ):
            option = "--" + key.replace("_", "-")
            raise ValueError(
                f"{where}: cannot resume, {option} is {cur!r} but the interrupted job used "
                f"{old!r} (its data, split and runs would not match); rerun with the same "
                "options or use a new --out"
            )


def _stored_record(out: Path) -> dict[str, Any] | None:
    """The reproduce.json an earlier call left in ``out`` (None: none)."""
    path = out / "reproduce.json"
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except ValueError:
        raise ValueError(f"{path}: not valid JSON; cannot resume from it") from None
    if not isinstance(record, dict):
        raise ValueError(f"{path}: expected a JSON object; cannot resume from it")
    return record


def _stored_config(out: Path) -> dict[str, Any] | None:
    record = _stored_record(out)
    return None if record is None else record.get("config")


def _earlier_calls(stored: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The timings of the earlier calls of a resumed job, oldest first: each call's stages (a
    stage it finished has its seconds; what a resumed call reuses costs it almost nothing) and
    its total ``seconds`` where it finished."""
    if stored is None:
        return []
    earlier = list(stored.get("earlier_calls", []))
    earlier.append({k: stored[k] for k in ("stages", "seconds") if k in stored})
    return earlier


#: Files a tuning stage writes at the top of ``tune/`` (trial runs sit in folders below it).
_TUNE_FILES = frozenset({"study.db", "study.db-journal", "best.json", "trials.csv"})


def _owns(out: Path) -> bool:
    """``out`` holds a job of this module: a ``reproduce.json`` with its ``config``."""
    try:
        record = json.loads((out / "reproduce.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(record, dict) and isinstance(record.get("config"), dict)


def _job_entry(out: Path) -> Callable[[str, bool], bool]:
    """Which paths inside the job folder ``out`` the job writes (see the module docstring)."""
    from gripstate.crossval import crossval_entry, report_entry, run_entry
    from gripstate.dataset.schema import DatasetError
    from gripstate.sim.experiment import GENERATOR

    meta = None
    if (out / "data").is_dir():
        try:
            meta = read_metadata(out / "data")
        except DatasetError:  # an unreadable dataset is not the simulator's
            meta = None
    simulated = meta is not None and meta.provenance.get("generator") == GENERATOR

    def entry(rel: str, is_dir: bool) -> bool:
        parts = rel.split("/")
        if rel in ("reproduce.json", "split.json"):
            return not is_dir
        if parts[0] == "data":  # the simulator's dataset, by its metadata
            return simulated
        if parts[0] == "report":
            return is_dir if len(parts) == 1 else report_entry("/".join(parts[1:]), is_dir)
        if parts[0] == "tune" and len(parts) == 2 and parts[1] in _TUNE_FILES:
            return not is_dir
        if parts[0] in ("runs", "tune") and not crossval_entry(rel, is_dir):
            # runs/<model>/ (one split), tune/<trial>/: run folders
            return is_dir if len(parts) <= 2 else run_entry("/".join(parts[2:]), is_dir)
        return crossval_entry(rel, is_dir)

    return entry


def _check_resumed_split(path: Path, split: dict[str, Any], resume: bool) -> None:
    """On resume, the split drawn now must be the stored one (same data, same grasps)."""
    if not (resume and path.is_file()):
        return
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except ValueError:
        raise ValueError(f"{path}: not valid JSON; cannot resume from it") from None
    for key in ("train", "test"):
        if sorted(old.get(key) or []) != sorted(split[key]):
            raise ValueError(
                f"{path}: cannot resume, the {key} grasps differ from the interrupted job's "
                "(the data changed); use a new --out"
            )


def reproduce(
    cfg: ReproduceConfig,
    out_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] | None = print,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Run the main job into ``out_dir``; returns the evaluation metrics.

    Args:
        cfg: what to run.
        out_dir: the output folder (created; an existing one needs ``resume`` or
            ``overwrite``, and must be an earlier job's: anything else is refused untouched).
        resume: reuse what an earlier, interrupted call left in ``out_dir``.
        overwrite: delete an earlier job's ``out_dir`` and start again.
        progress: progress bars for every stage.
        log: receives one line per stage (None: silent).
    """
    from gripstate.crossval import check_output_folder
    from gripstate.estimators import load_estimator
    from gripstate.evaluation.pipeline import EvaluationConfig, evaluate
    from gripstate.training import preset, train

    out = Path(out_dir)
    if cfg.data is not None and not Path(cfg.data).exists():
        raise FileNotFoundError(f"{cfg.data}: no such dataset")
    if cfg.folds:
        check_executor(cfg.executor, cfg.address)  # Ray missing: refused before any stage
    check_output_folder(
        out,
        "gripstate reproduce",
        _owns,
        _job_entry(out),
        resume=resume,
        overwrite=overwrite,
        inputs=() if cfg.data is None else (cfg.data,),
    )
    stored = None
    if resume and out.exists():
        stored = _stored_record(out)
        _check_resume(None if stored is None else stored.get("config"), cfg.to_dict(), out)
    out.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {
        "config": cfg.to_dict(),
        "versions": versions(),
        "stages": {},  # this call's seconds per stage
    }
    if stored is not None:  # a resumed job keeps the timings of the calls before this one
        record["earlier_calls"] = _earlier_calls(stored)
    t_all = time.perf_counter()

    def save_record() -> None:
        atomic_write_text(out / "reproduce.json", json.dumps(record, indent=2, default=str))

    save_record()  # before any stage: a resumed job is checked against this config

    # 1. data
    t0 = time.perf_counter()
    dataset = _load_or_simulate(cfg, out, resume, progress, log)
    ids, objects = dataset.grasp_ids, dataset.grasp_objects()
    record["stages"]["data"] = {
        "seconds": round(time.perf_counter() - t0, 2),
        "source": str(dataset.source),
        "grasps": len(ids),
        "rows": len(dataset.frame),
    }
    save_record()

    if cfg.folds:
        return _cross_validated(
            cfg, dataset, out, record, save_record, t_all, resume, progress, log
        )

    # 2. split (whole grasps, seeded)
    train_ids, test_ids = split_grasps(
        ids, [objects[g] for g in ids], cfg.test_fraction, cfg.seed, cfg.split_by_object
    )
    split = {
        "seed": cfg.seed,
        "test_fraction": cfg.test_fraction,
        "by_object": cfg.split_by_object,
        "train": train_ids,
        "test": test_ids,
    }
    _check_resumed_split(out / "split.json", split, resume)
    atomic_write_text(out / "split.json", json.dumps(split, indent=2))
    _say(log, f"[2/4] split: {len(train_ids)} training grasps, {len(test_ids)} test grasps")

    # 3. networks (optionally tune the entire-hand network first)
    configs = {m: preset(m, epochs=cfg.epochs, seed=cfg.seed) for m in cfg.models}
    if cfg.tune_trials:
        from gripstate.training.config import RunConfig
        from gripstate.training.tune import TuneConfig, tune

        t0 = time.perf_counter()
        _say(log, f"[3/4] tune: {cfg.tune_trials} trials of the entire-hand network")
        best = tune(
            dataset,
            TuneConfig(
                model="entire-hand", trials=cfg.tune_trials, epochs=cfg.tune_epochs, seed=cfg.seed
            ),
            out / "tune",
            train_grasps=train_ids,
            progress=progress,
        )
        tuned = RunConfig.from_dict(best["config"])
        configs["entire-hand-tuned"] = tuned.replace(
            epochs=cfg.epochs or preset("entire-hand").train.epochs
        )
        record["stages"]["tune"] = {"seconds": round(time.perf_counter() - t0, 2), "best": best}
        save_record()
    runs: dict[str, Path] = {}
    record["stages"]["train"] = {}
    for k, (name, rc) in enumerate(configs.items(), 1):
        t0 = time.perf_counter()
        _say(log, f"[3/4] train {k}/{len(configs)}: {name} ({rc.train.epochs} epochs)")
        runs[name] = train(
            dataset,
            dataclasses.replace(rc, name=name),
            out / "runs" / name,
            train_grasps=train_ids,
            test_grasps=test_ids,
            progress=progress,
            resume=resume,
        )
        record["stages"]["train"][name] = {
            "seconds": round(time.perf_counter() - t0, 2),
            "run": str(runs[name]),
        }
        save_record()

    # 4. evaluation and report
    t0 = time.perf_counter()
    _say(log, f"[4/4] evaluate on {len(test_ids)} test grasps and write the report")
    estimators = {
        "openloop": load_estimator("openloop", dataset.hand),
        "analytical": load_estimator("analytical", dataset.hand),
    }
    estimators.update({name: load_estimator(path, dataset.hand) for name, path in runs.items()})
    metrics = evaluate(
        estimators,
        dataset,
        grasps=test_ids,
        out_dir=out / "report",
        config=EvaluationConfig(
            n_bootstrap=cfg.n_bootstrap,
            seed=cfg.seed,
            title="gripstate: the seed paper's experiment reproduced",
        ),
        provenance={"split_file": str(out / "split.json"), **split},
        progress=progress,
    )
    record["stages"]["evaluate"] = {
        "seconds": round(time.perf_counter() - t0, 2),
        "report": str(out / "report" / "report.html"),
    }
    record["seconds"] = round(time.perf_counter() - t_all, 2)
    save_record()
    _say(log, f"done in {record['seconds']:.0f} s: {out / 'report' / 'report.html'}")
    return metrics


def _cross_validated(
    cfg: ReproduceConfig,
    dataset: Dataset,
    out: Path,
    record: dict[str, Any],
    save_record: Callable[[], None],
    t_all: float,
    resume: bool,
    progress: bool,
    log: Callable[[str], None] | None,
) -> dict[str, Any]:
    """Stages 2-4 as a K-fold cross-validation (every grasp a test grasp once per seed)."""
    from gripstate.crossval import CrossValConfig, cross_validate
    from gripstate.estimators import load_estimator
    from gripstate.evaluation.pipeline import EvaluationConfig
    from gripstate.training import preset

    t0 = time.perf_counter()
    cv = CrossValConfig(
        folds=cfg.folds,
        seeds=cfg.seeds,
        by_object=cfg.split_by_object,
        seed=cfg.seed,
        workers=cfg.train_workers,
        executor=cfg.executor,
        address=cfg.address,
    )
    fixed = {n: load_estimator(n, dataset.hand) for n in ("openloop", "analytical")}
    trainable = {m: preset(m, epochs=cfg.epochs) for m in cfg.models}
    _say(log, f"[2/4] cross-validate: {cfg.folds} folds x {cfg.seeds} seed(s)")
    metrics = cross_validate(
        dataset,
        fixed,
        trainable,
        out,
        cv,
        EvaluationConfig(
            n_bootstrap=cfg.n_bootstrap,
            seed=cfg.seed,
            title="gripstate: the seed paper's experiment, cross-validated",
        ),
        resume=resume,
        progress=progress,
        log=log,
    )
    record["stages"]["crossval"] = {
        "seconds": round(time.perf_counter() - t0, 2),
        "train": metrics["protocol"]["train"],
        "train_wall_seconds": round(metrics["protocol"]["train_wall_seconds"], 2),
        "report": str(out / "report" / "report.html"),
    }
    record["seconds"] = round(time.perf_counter() - t_all, 2)
    save_record()
    _say(log, f"done in {record['seconds']:.0f} s: {out / 'report' / 'report.html'}")
    return metrics
