"""Cross-validated evaluation: K folds of whole grasps (or objects), N training seeds.

    for each seed s: partition the grasps into K folds (seeded by ``seed + s``)
        for each fold k: train every trainable estimator on the other folds' grasps (its own
            validation grasps inside them, seed ``seed + s``) and predict the fold's grasps
    -> every grasp is a test grasp exactly once per seed -> one evaluation of all grasps

The networks of one seed are independent jobs; ``workers`` of them train at once in separate
processes, each with ``cores // workers`` torch threads (the recurrent steps of these small
networks use two threads poorly, so two one-thread jobs finish sooner than one after the other;
``benchmarks/bench_crossval.py`` measures it). With ``executor="ray"`` each network is one Ray
task asking for its torch threads as CPUs, on a local Ray (``workers x threads`` CPUs) or on a
cluster (``address``; the run folders must be on a filesystem its nodes share); the results
are the local executor's for the same seed. Fixed estimators (open loop, analytical) have
nothing to train and predict every grasp once.

Output folder::

    OUT/
      folds.json              the fold of every grasp per seed, and how the folds were drawn
      runs/s<S>/f<K>/<name>/  one run folder per seed, fold and network (resumable)
      report/                 metrics.json (with the per-fold table), report, figures

An estimator that gives a standard deviation (``predict_with_std``) gives it out of fold too,
from the same call as its prediction; the report's coverage pools every fold's held-out
grasps and every seed.

Like :mod:`gripstate.reproduce`, this module sits at the top of the package: it is the only
other place that imports both the trainer and the evaluation.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gripstate.dataset.io import Dataset, atomic_write_text
from gripstate.dataset.sequences import fold_grasps
from gripstate.estimators.base import Estimator
from gripstate.ray_tasks import check_executor, where
from gripstate.redact import redact

__all__ = [
    "CrossValConfig",
    "cross_validate",
    "FOLDS_FILE",
    "check_output_folder",
    "crossval_entry",
    "report_entry",
    "run_entry",
]

FOLDS_FILE = "folds.json"

#: What each command's output folder is known by, for the message that refuses another's.
_MARKERS = (
    ("reproduce.json", "gripstate reproduce"),
    (FOLDS_FILE, "gripstate evaluate --folds"),
    ("metrics.json", "gripstate evaluate"),
    ("config.json", "gripstate train"),
    ("metadata.json", "a gripstate dataset command"),
)


def _is_temporary(name: str) -> bool:
    """A leftover of an interrupted atomic write (``.NAME.*.tmp``)."""
    return name.startswith(".") and name.endswith(".tmp")


def report_entry(rel: str, is_dir: bool) -> bool:
    """``rel`` (a POSIX path inside a report folder) is what the evaluation writes there:
    ``*.json``, ``*.csv``, ``*.md``, ``*.html`` and ``figures/*.png``."""
    parts = rel.split("/")
    if rel == "figures":
        return is_dir
    if is_dir:
        return False
    if _is_temporary(parts[-1]):
        return True
    if len(parts) == 1:
        return Path(rel).suffix in (".json", ".csv", ".md", ".html")
    return len(parts) == 2 and parts[0] == "figures" and rel.endswith(".png")


def run_entry(rel: str, is_dir: bool) -> bool:
    """``rel`` (a POSIX path inside one run folder) is what training writes there."""
    from gripstate.training.train import CHECKPOINT_DIR, RUN_FILES

    if is_dir:
        return rel == CHECKPOINT_DIR
    return rel in RUN_FILES or _is_temporary(rel.rsplit("/", 1)[-1])


def crossval_entry(rel: str, is_dir: bool) -> bool:
    """``rel`` belongs to a cross-validation's layout: ``folds.json``,
    ``runs/s<S>/f<K>/<name>/`` (a run folder's files) and ``report/``."""
    parts = rel.split("/")
    if rel == FOLDS_FILE or (_is_temporary(parts[-1]) and len(parts) == 1):
        return not is_dir
    if parts[0] == "report":
        return is_dir if len(parts) == 1 else report_entry("/".join(parts[1:]), is_dir)
    if parts[0] != "runs":
        return False
    seed, fold = (parts[1:3] + ["", ""])[:2]
    if len(parts) >= 2 and not (seed[:1] == "s" and seed[1:].isdigit()):
        return False
    if len(parts) >= 3 and not (fold[:1] == "f" and fold[1:].isdigit()):
        return False
    return is_dir if len(parts) <= 4 else run_entry("/".join(parts[4:]), is_dir)


def check_output_folder(
    out: str | Path,
    command: str,
    owns: Callable[[Path], bool],
    entry: Callable[[str, bool], bool],
    resume: bool = False,
    overwrite: bool = False,
    inputs: tuple[str | Path, ...] = (),
    delete: bool = True,
) -> None:
    """Let a command write into ``out`` only if it is new, empty, or the command's own output.

    The rule of every gripstate command: ``overwrite`` replaces only what the same command
    wrote (known by its metadata, ``owns``, and by holding nothing but the files it writes,
    ``entry``), ``resume`` continues it, and anything else that exists is refused with one
    message and left untouched.

    Args:
        out: the output folder.
        command: the command's name, for the messages (``"gripstate reproduce"``).
        owns: whether an existing, non-empty ``out`` holds this command's output (its metadata).
        entry: whether a path inside ``out`` (POSIX, relative; a folder or not) is one the
            command writes.
        resume: the caller continues the earlier output (checked further by the caller).
        overwrite: delete the earlier output of the same command (after every check passed).
        inputs: paths the command reads (a dataset); none may lie inside an ``out`` to delete.
        delete: False to check only (an early refusal before slower checks of the arguments).
    Raises:
        ValueError: for anything but a new or empty folder, or the command's own output with
            ``resume`` or ``overwrite``; nothing has been changed then.
    """
    import shutil

    out = Path(out)
    nothing = "nothing was changed: choose another --out, or move it away yourself"
    if resume and overwrite:
        raise ValueError("pass --resume (continue) or --overwrite (start again), not both")
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        kind = "a symbolic link" if out.is_symlink() else "not a folder"
        raise ValueError(f"{out}: exists and is {kind}; refusing to write into it ({nothing})")
    if not out.exists() or not any(out.iterdir()):
        return
    if not owns(out):
        by = next(((f, c) for f, c in _MARKERS if (out / f).exists()), None)
        if by is None:
            what = f"is not an output folder of {command}"
        elif by[1] == command:
            what = f"is not a readable output of {command} (its {by[0]} is not valid)"
        else:
            what = f"holds the output of {by[1]}, not of {command}"
        raise ValueError(f"{out}: exists and {what}; refusing to write into it ({nothing})")
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out).as_posix()
        if p.is_symlink() or not entry(rel, p.is_dir()):
            raise ValueError(
                f"{out}: holds {rel!r}, which {command} did not write; refusing to "
                f"{'overwrite' if overwrite else 'write into'} it ({nothing})"
            )
    if not (resume or overwrite):
        raise ValueError(
            f"{out}: already holds the output of {command} (pass --resume to continue it or "
            "--overwrite to replace it)"
        )
    if overwrite:
        root = out.resolve()
        for src in inputs:
            path = Path(src).resolve()
            if path == root or root in path.parents:
                raise ValueError(
                    f"{src}: the input lies inside --out {out}, which --overwrite would delete; "
                    f"refusing ({nothing})"
                )
        if delete:
            shutil.rmtree(out)


@dataclass(frozen=True)
class CrossValConfig:
    """How to cross-validate (saved in ``folds.json`` and ``metrics.json``).

    Attributes:
        folds: K, the number of folds (>= 2).
        seeds: N, training seeds; seed s draws its own partition and initial weights.
        by_object: folds of whole objects (every test object unseen in its fold's training).
        seed: the first seed (partition and training seeds are ``seed .. seed + seeds - 1``).
        workers: networks trained at once, each in its own process (with ``executor="ray"``
            and no ``address``: the local Ray gets ``workers x threads`` CPUs).
        threads: torch threads per network (0: the machine's cores divided by ``workers``; on a
            Ray cluster, ``address`` given: 1).
        executor: ``"local"`` (this machine's processes) or ``"ray"`` (one Ray task per
            network, asking for ``threads`` CPUs; see :mod:`gripstate.ray_tasks`). The results
            do not depend on it.
        address: a Ray cluster to run on (``"ray"`` only; None starts a local Ray). Its nodes
            need the same gripstate installed and must see ``out_dir`` at the same path (a
            shared filesystem): the run folders are written where the local executor writes
            them. Saved with its password masked.
    """

    folds: int = 5
    seeds: int = 1
    by_object: bool = False
    seed: int = 0
    workers: int = 1
    threads: int = 0
    executor: str = "local"
    address: str | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.folds, int) and self.folds >= 2):
            raise ValueError(f"folds: expected an integer >= 2, got {self.folds!r}")
        if not (isinstance(self.seeds, int) and self.seeds >= 1):
            raise ValueError(f"seeds: expected an integer >= 1, got {self.seeds!r}")
        if not (isinstance(self.workers, int) and self.workers >= 1):
            raise ValueError(f"workers: expected an integer >= 1, got {self.workers!r}")
        if not (isinstance(self.threads, int) and self.threads >= 0):
            raise ValueError(f"threads: expected an integer >= 0, got {self.threads!r}")
        check_executor(self.executor, self.address, need_ray=False)

    def to_dict(self) -> dict[str, Any]:
        """The fields as stored in ``folds.json`` (the address with its password masked)."""
        d = dataclasses.asdict(self)
        d["address"] = None if self.address is None else redact(self.address)
        return d

    def torch_threads(self) -> int:
        """Torch threads (and, on Ray, CPUs) of each network's training."""
        if self.threads:
            return self.threads
        if self.executor == "ray" and self.address:
            return 1  # a cluster's nodes are not this machine: one-thread tasks fit any node
        return max(1, (os.cpu_count() or 1) // self.workers)


def _die_with_parent() -> None:
    """Worker initialiser: on Linux, end the worker when the parent process ends."""
    import sys

    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _train_job(
    data_source: str, config: dict[str, Any], run_dir: str, train_ids: list[str],
    test_ids: list[str], threads: int, resume: bool, dataset: Dataset | None = None,
) -> dict[str, Any]:  # fmt: skip
    """One network on one fold (in a worker process, a Ray task, or inline with one worker)."""
    import torch

    from gripstate.dataset.io import load_dataset
    from gripstate.training import train
    from gripstate.training.config import RunConfig

    torch.set_num_threads(threads)
    rc = RunConfig.from_dict(config)
    rc = rc.replace(threads=threads)
    ds = dataset if dataset is not None else load_dataset(data_source)
    t0, c0 = time.perf_counter(), time.process_time()
    train(ds, rc, run_dir, train_grasps=train_ids, test_grasps=test_ids, progress=False,
          resume=resume)  # fmt: skip
    return {
        "run": run_dir,
        "seconds": time.perf_counter() - t0,
        "cpu_seconds": time.process_time() - c0,
    }


def _train_on_ray(
    jobs: list[tuple],
    args: list[tuple],
    dataset: Dataset,
    cv: CrossValConfig,
    threads: int,
    finished: Callable[[tuple, dict[str, Any]], None],
) -> None:
    """Every job as one Ray task of ``threads`` CPUs; ``finished(job, result)`` as each ends.

    The dataset goes into Ray's object store once (the tasks need no copy of its files); the
    run folders are the local executor's, as absolute paths (a cluster's nodes must see them).
    Jobs are submitted longest first; Ray runs as many at once as it has CPUs for. A failure or
    an interrupt cancels the tasks still queued or running.
    """
    from gripstate.ray_tasks import cancel, largest_node_cpus, ray_result, ray_session

    if not jobs:
        return
    with ray_session(cv.address, cv.workers * threads) as ray:
        biggest = largest_node_cpus(ray)
        if biggest < threads:
            raise ValueError(
                f"--executor ray: each network asks for {threads} CPU(s) (its torch threads), "
                f"but the largest node of {where(cv.address)} has {biggest:g}; ask for fewer "
                "threads (CrossValConfig.threads)"
            )
        task = ray.remote(num_cpus=threads, max_retries=0)(_train_job)
        data_ref = ray.put(dataset)  # a top-level argument: Ray hands the task the dataset
        pending: dict[Any, tuple] = {}
        try:
            for j, a in zip(jobs, args, strict=True):
                source, config, run_dir, *rest = a
                run_dir = str(Path(run_dir).resolve())
                pending[task.remote(source, config, run_dir, *rest, dataset=data_ref)] = j
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    finished(pending.pop(ref), ray_result(ray, ref))
        finally:
            cancel(ray, pending)


def cross_validate(
    dataset: Dataset,
    fixed: Mapping[str, Estimator],
    trainable: Mapping[str, Any],
    out_dir: str | Path,
    cv: CrossValConfig,
    eval_config: Any = None,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] | None = print,
) -> dict[str, Any]:
    """Cross-validate estimators on ``dataset``; returns the evaluation metrics.

    Args:
        dataset: the data (every grasp is evaluated once per seed). It must have a
            ``source`` path the worker processes can load (a dataset folder or file).
        fixed: name -> estimator with nothing to train (open loop, analytical).
        trainable: name -> :class:`gripstate.training.config.RunConfig`, trained per fold;
            each seed's training seed replaces the config's.
        out_dir: the output folder (see the module docstring).
        cv: folds, seeds, by object, workers, executor (local processes or Ray tasks).
        eval_config: :class:`gripstate.evaluation.EvaluationConfig` (its seed is the bootstrap's).
        resume: reuse finished runs in ``out_dir`` and continue interrupted ones; the folds
            must be the ones stored in ``folds.json``.
    """
    from gripstate.estimators import load_estimator
    from gripstate.evaluation.pipeline import (
        EvaluationConfig,
        check_hand,
        evaluate_predictions,
        predict_with_std,
        std_info,
    )
    from gripstate.evaluation.progress import Ticker

    check_executor(cv.executor, cv.address)  # Ray missing: refused before anything is written
    out = Path(out_dir)
    say = log or (lambda _s: None)
    ids = dataset.grasp_ids
    objects = dataset.grasp_objects()
    for name, est in fixed.items():
        check_hand(name, est, dataset)
    names = [*fixed, *trainable]
    if len(set(names)) != len(names):
        raise ValueError(f"estimator names must be unique, got {names}")
    if not names:
        raise ValueError("cross-validation needs at least one estimator")

    # 1. folds, per seed
    index = {g: i for i, g in enumerate(ids)}
    partitions = []
    fold_of = np.zeros((cv.seeds, len(ids)), dtype=np.int64)
    for s in range(cv.seeds):
        parts = fold_grasps(ids, [objects[g] for g in ids], cv.folds, cv.seed + s, cv.by_object)
        partitions.append(parts)
        for k, part in enumerate(parts):
            fold_of[s, [index[g] for g in part]] = k
    record = {
        "config": cv.to_dict(),
        "dataset": str(dataset.source),
        "grasps": ids,
        "folds": [[list(p) for p in parts] for parts in partitions],
    }
    folds_path = out / FOLDS_FILE
    if folds_path.is_file():
        old = json.loads(folds_path.read_text(encoding="utf-8"))
        if not resume:
            raise ValueError(f"{out}: already holds a cross-validation (pass --resume)")
        if old.get("folds") != record["folds"] or old.get("grasps") != ids:
            raise ValueError(
                f"{folds_path}: the stored folds differ from these (other data, --folds, "
                "--seeds, --split-by-object or seed); use another --out"
            )
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(folds_path, json.dumps(record, indent=1))
    if cv.executor == "ray":
        how = f"as Ray tasks on {where(cv.address)}, {cv.torch_threads()} CPU(s) each"
    else:
        how = f"{cv.workers} worker(s) x {cv.torch_threads()} thread(s)"
    say(
        f"cross-validation: {cv.folds} folds of whole {'objects' if cv.by_object else 'grasps'}"
        f" x {cv.seeds} seed(s), {len(trainable)} network(s) to train per fold "
        f"({cv.seeds * cv.folds * len(trainable)} runs), {how}"
    )

    # 2. train every network on every fold
    batch = dataset.batch(ids)
    jobs = []
    for s in range(cv.seeds):
        for k, test_ids in enumerate(partitions[s]):
            held = set(test_ids)
            train_ids = [g for g in ids if g not in held]
            for name, rc in trainable.items():
                rc = dataclasses.replace(rc, name=name).replace(seed=cv.seed + s)
                run_dir = out / "runs" / f"s{s}" / f"f{k}" / name
                jobs.append((s, k, name, rc, str(run_dir), train_ids, list(test_ids)))
    # longest first: epochs x a rough per-epoch cost, so workers finish together
    jobs.sort(key=lambda j: -j[3].train.epochs * (5 if j[3].network.layout == "finger" else 1))
    timing: dict[str, dict[str, float]] = {
        n: {"seconds": 0.0, "cpu_seconds": 0.0} for n in trainable
    }
    t_train = time.perf_counter()
    threads = cv.torch_threads()
    args = [(str(dataset.source), j[3].to_dict(), j[4], j[5], j[6], threads, resume) for j in jobs]
    with Ticker(len(jobs), progress and bool(jobs), "cross-validate") as bar:

        def finished(j: tuple, r: dict[str, Any]) -> None:
            timing[j[2]]["seconds"] += r["seconds"]
            timing[j[2]]["cpu_seconds"] += r["cpu_seconds"]
            bar.tick(f"seed {j[0]} fold {j[1]} {j[2]}")

        if cv.executor == "ray":
            _train_on_ray(jobs, args, dataset, cv, threads, finished)
        elif cv.workers == 1 or len(jobs) <= 1:
            for j, a in zip(jobs, args, strict=True):
                finished(j, _train_job(*a, dataset=dataset))
        else:
            import multiprocessing as mp

            ctx = mp.get_context("spawn")  # torch and fork do not mix
            with ProcessPoolExecutor(
                max_workers=cv.workers, mp_context=ctx, initializer=_die_with_parent
            ) as pool:
                futures = {pool.submit(_train_job, *a): j for j, a in zip(jobs, args, strict=True)}
                for fut in as_completed(futures):
                    finished(futures[fut], fut.result())
    train_wall = time.perf_counter() - t_train

    # 3. out-of-fold predictions
    preds: dict[str, np.ndarray] = {}
    stds: dict[str, np.ndarray | None] = {}  # (S, N, T, F, J) rad, NaN where a fold gave none
    std_infos: dict[str, dict[str, Any]] = {}
    kinds: dict[str, str] = {}
    descriptions: dict[str, dict[str, Any]] = {}
    for name, est in fixed.items():
        q, sd = predict_with_std(est, batch)
        preds[name] = np.broadcast_to(q, (cv.seeds, *q.shape)).copy()
        stds[name] = sd  # (N, T, F, J): the same for every seed
        if sd is not None:
            std_infos[name] = std_info(est)
        kinds[name], descriptions[name] = est.kind, est.describe()
    for name in trainable:
        q = np.full((cv.seeds, *batch.q.shape), np.nan)
        sd_all: np.ndarray | None = None
        for s in range(cv.seeds):
            for k, test_ids in enumerate(partitions[s]):
                est = load_estimator(out / "runs" / f"s{s}" / f"f{k}" / name, dataset.hand)
                part = dataset.batch(test_ids)
                qk, sk = predict_with_std(est, part)
                rows = [index[g] for g in test_ids]
                q[s, rows, : qk.shape[1]] = qk
                if sk is not None:
                    if sd_all is None:
                        sd_all = np.full(q.shape, np.nan)
                        std_infos[name] = std_info(est)
                    sd_all[s, rows, : sk.shape[1]] = sk
                if s == 0 and k == 0:
                    kinds[name] = est.kind
                    descriptions[name] = {
                        **est.describe(),
                        "run": f"{out / 'runs'}/s*/f*/{name}",
                        "training": {"config": trainable[name].to_dict()},
                    }
        preds[name], stds[name] = q, sd_all
    protocol = {
        "kind": "cross-validation",
        "folds": cv.folds,
        "seeds": cv.seeds,
        "by_object": cv.by_object,
        "partition_seeds": [cv.seed + s for s in range(cv.seeds)],
        "training_seeds": [cv.seed + s for s in range(cv.seeds)],
        "workers": cv.workers,
        "threads_per_worker": threads,
        "executor": cv.executor,
        "folds_file": str(folds_path),
        "train_wall_seconds": train_wall,
        "train": timing,
    }
    cfg = eval_config or EvaluationConfig()
    metrics = evaluate_predictions(
        preds,
        dataset,
        ids,
        out / "report",
        cfg,
        kinds=kinds,
        descriptions=descriptions,
        folds=fold_of,
        protocol=protocol,
        provenance={"folds_file": str(folds_path), "folds": cv.folds, "by_object": cv.by_object},
        progress=progress,
        stds=stds,
        std_infos=std_infos,
    )
    say(f"cross-validation done: {out / 'report' / 'report.html'}")
    return metrics
