"""Hyperparameter search with Optuna, as the seed paper did: layers, units, learning rate,
weight decay (and the width of the head for the entire-hand layout), with pruning of bad trials.

One worker is one process calling :func:`tune`. Several workers share one study through its
storage: the default is a SQLite file in the tune folder (workers on one machine); with a
PostgreSQL URL (``postgresql://user@host:port/db``) workers on several machines join the same
study. Each trial trains on the training grasps and is scored on held-out validation grasps
(never on the test grasps); a trial whose validation error is worse than the median of earlier
trials at the same epoch is pruned.

The tune folder holds ``study.db`` (default storage), ``best.json`` (the best trial's full
:class:`RunConfig`, usable as ``gripstate train --config``) and ``trials.csv``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from gripstate.dataset.io import Dataset
from gripstate.estimators.networks.run import write_json
from gripstate.redact import redact
from gripstate.training.config import AUTO_THREADS, RunConfig, preset
from gripstate.training.loop import FitState, fit, make_augment
from gripstate.training.train import prepare, resolve_device

__all__ = ["TuneConfig", "TuneError", "tune", "sample_config", "open_study", "check_tune_folder"]


class TuneError(ValueError):
    """The study cannot be opened (bad or unreachable storage); the message has no secrets."""


@dataclass(frozen=True)
class TuneConfig:
    """The search (validated on creation).

    Attributes:
        model: the preset the search starts from (layout, features, other settings).
        trials: trials run by this worker.
        epochs: epochs per trial (the paper's 1000 are costly; the ranking settles earlier).
        layers: (min, max) recurrent layers.
        hidden: (min, max) units per recurrent layer (log scale).
        head: (min, max) units of the Linear+ReLU head, hand layout only; (0, 0) = keep the
            preset's head.
        lr: (min, max) learning rate (log scale).
        weight_decay: (min, max) weight decay (log scale).
        study: study name (workers with the same name and storage share it).
        storage: Optuna storage URL; None = SQLite file ``study.db`` in the tune folder.
        prune_warmup_epochs: no pruning before this epoch.
        seed: sampler seed; None = a different one per worker (workers must not repeat each
            other's random start-up trials).
    """

    model: str = "entire-hand"
    trials: int = 20
    epochs: int = 200
    layers: tuple[int, int] = (1, 3)
    hidden: tuple[int, int] = (16, 256)
    head: tuple[int, int] = (16, 256)
    lr: tuple[float, float] = (1e-4, 1e-2)
    weight_decay: tuple[float, float] = (1e-7, 1e-3)
    study: str = "gripstate"
    storage: str | None = None
    prune_warmup_epochs: int = 20
    seed: int | None = None

    def __post_init__(self) -> None:
        preset(self.model)  # raises on an unknown model
        if self.trials < 1 or self.epochs < 1:
            raise ValueError("tune: trials and epochs must be positive")
        for name in ("layers", "hidden", "head", "lr", "weight_decay"):
            lo, hi = getattr(self, name)
            if not (0 <= lo <= hi):
                raise ValueError(f"tune.{name}: expected 0 <= min <= max, got ({lo}, {hi})")
        if self.layers[0] < 1 or self.hidden[0] < 1 or self.lr[0] <= 0 or self.weight_decay[0] <= 0:
            raise ValueError("tune: layers, hidden, lr and weight_decay minima must be positive")


def sample_config(trial: Any, tc: TuneConfig) -> RunConfig:
    """The RunConfig of one trial: the preset with sampled sizes and optimiser settings."""
    base = preset(tc.model, epochs=tc.epochs)
    net = base.network
    layers = trial.suggest_int("layers", tc.layers[0], tc.layers[1])
    hidden = trial.suggest_int("hidden", tc.hidden[0], tc.hidden[1], log=True)
    head = net.head
    if net.layout == "hand" and tc.head[1] > 0:
        head = (trial.suggest_int("head", max(1, tc.head[0]), tc.head[1], log=True),)
    lr = trial.suggest_float("lr", tc.lr[0], tc.lr[1], log=True)
    wd = trial.suggest_float("weight_decay", tc.weight_decay[0], tc.weight_decay[1], log=True)
    net = dataclasses.replace(net, layers=layers, hidden=hidden, head=head)
    train = dataclasses.replace(base.train, lr=lr, weight_decay=wd, checkpoint_every=10**9)
    return RunConfig(
        name=f"{tc.model}-trial{trial.number}", network=net, train=train, kind=base.kind
    )


def storage_url(storage: str | None, out_dir: Path) -> str:
    """The SQLAlchemy URL of a storage option (default: SQLite file in ``out_dir``).

    A bare ``postgresql://`` URL means psycopg 3 to SQLAlchemy 2.1; when only psycopg2 is
    installed (gripstate's ``postgres`` extra), the URL is pointed at the psycopg2 driver.
    """
    if storage is None:
        return f"sqlite:///{(out_dir / 'study.db').resolve()}"
    for bare in ("postgresql://", "postgres://"):
        if storage.startswith(bare):
            import importlib.util

            if importlib.util.find_spec("psycopg") is None and importlib.util.find_spec("psycopg2"):
                return "postgresql+psycopg2://" + storage[len(bare) :]
            return "postgresql://" + storage[len(bare) :]
    return storage


def open_study(tc: TuneConfig, out_dir: Path, seed: int) -> Any:
    """Create or join the study; retried, since two workers may create it at the same time."""
    import optuna

    url = storage_url(tc.storage, out_dir)
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=5)
    pruner = optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=tc.prune_warmup_epochs)
    last: Exception | None = None
    for attempt in range(8):
        try:
            storage = optuna.storages.RDBStorage(url, engine_kwargs={"pool_pre_ping": True})
            return optuna.create_study(
                study_name=tc.study,
                storage=storage,
                sampler=sampler,
                pruner=pruner,
                direction="minimize",
                load_if_exists=True,
            )
        except ImportError as e:
            raise TuneError(redact(f"tune: storage {url!r}: {e}")) from None
        except Exception as e:  # noqa: BLE001 - races on table/study creation; retried
            last = e
            time.sleep(0.2 + random.random() * 0.5 * (attempt + 1))
    # The URL and the driver's message may both quote the password: redact both, and do not
    # chain the original exception (its text would reach a traceback unredacted).
    raise TuneError(redact(f"tune: cannot open study {tc.study!r} at {url} ({last})")) from None


#: What a tune folder holds: its own outputs and SQLite's files beside the study.
TUNE_FILES = frozenset(
    {"study.db", "study.db-journal", "study.db-wal", "study.db-shm", "best.json", "trials.csv"}
)


def check_tune_folder(out: Path) -> None:
    """Raise ``ValueError`` unless ``out`` is free, an empty folder or a tune folder (only
    :data:`TUNE_FILES`, a ``best.json`` with tune's ``"tune"`` record): workers share a tune
    folder and a second run continues its study, but nothing else is written into."""
    if not (out.exists() or out.is_symlink()):
        return
    if not out.is_dir() or out.is_symlink():
        raise ValueError(f"{out}: exists and is not a folder; --out takes a tune folder")
    names = {p.name for p in out.iterdir()}
    others = sorted(n for n in names - TUNE_FILES if not (n.startswith(".") and n.endswith(".tmp")))
    if others:
        raise ValueError(
            f"{out}: not a tune folder (it holds {', '.join(others[:3])}"
            f"{', ...' if len(others) > 3 else ''}); refusing to write into it (nothing was "
            "changed: choose a new --out, or the folder of an earlier tune to continue its study)"
        )
    if "best.json" in names:
        try:
            best = json.loads((out / "best.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            best = None
        if not (isinstance(best, dict) and "tune" in best):
            raise ValueError(
                f"{out / 'best.json'}: not a tune result; refusing to write into {out} "
                "(nothing was changed)"
            )


def tune(
    dataset: Dataset,
    tc: TuneConfig,
    out_dir: str | Path,
    train_grasps: list[str] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run ``tc.trials`` trials of this worker; returns the study's best so far.

    Returns:
        ``{"value": best validation MAE (rad), "params": ..., "config": RunConfig dict,
        "trials": number of trials in the study, "worker": this worker's id}``.
    """
    import optuna

    out = Path(out_dir)
    check_tune_folder(out)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    seed = tc.seed if tc.seed is not None else random.SystemRandom().randrange(2**31)
    if tc.storage is not None:  # a server's study: the folder only once it is open
        study = open_study(tc, out, seed)
        out.mkdir(parents=True, exist_ok=True)
    else:  # the SQLite file lives in the folder; a failure leaves no empty folders behind
        made = [p for p in (out, *out.parents) if not p.exists()]
        out.mkdir(parents=True, exist_ok=True)
        try:
            study = open_study(tc, out, seed)
        except TuneError:
            for folder in made:  # innermost first
                if any(folder.iterdir()):
                    break
                folder.rmdir()
            raise
    ids = list(train_grasps) if train_grasps is not None else dataset.grasp_ids
    base = preset(tc.model, epochs=tc.epochs)
    device = resolve_device(base.train.device)
    torch.set_num_threads(base.train.threads or AUTO_THREADS)  # 0 = automatic (one)

    def objective(trial: optuna.Trial) -> float:
        cfg = sample_config(trial, tc)
        trial.set_user_attr("worker", worker)
        trial.set_user_attr("config", cfg.to_dict())
        torch.manual_seed(cfg.train.seed)
        est, fit_t, val_t, _ = prepare(dataset, cfg, ids, device)
        model = est.model.to(device)
        opt = torch.optim.Adam(
            model.parameters(), lr=cfg.train.lr, weight_decay=cfg.train.weight_decay
        )
        gen = torch.Generator().manual_seed(cfg.train.seed)
        aug = make_augment(est.norm.x_names, est.norm.x_mean, est.norm.x_std, cfg.train, device)

        def report(s: FitState) -> None:
            trial.report(s.history["val_mae_rad"][-1], step=s.epoch)
            if trial.should_prune():
                raise optuna.TrialPruned()

        state = fit(model, opt, fit_t, val_t, cfg.train, FitState(), aug, gen, on_eval=report)
        return state.best_mae_rad

    if progress:
        from gripstate.console import console

        def log(study: optuna.Study, t: optuna.trial.FrozenTrial) -> None:
            console.print(
                f"trial {t.number} {t.state.name.lower()}: value {t.value} params {t.params}",
                highlight=False,
            )

        callbacks = [log]
    else:
        callbacks = []
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study.optimize(objective, n_trials=tc.trials, callbacks=callbacks)

    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    result: dict[str, Any] = {"worker": worker, "trials": len(study.trials), "study": tc.study}
    if complete:
        best = min(complete, key=lambda t: t.value)
        result.update(
            value=best.value,
            params=best.params,
            trial=best.number,
            config=best.user_attrs.get("config"),
        )
        cfg = RunConfig.from_dict(best.user_attrs["config"])
        result["config"] = dataclasses.replace(
            cfg, name=f"{tc.model}-tuned", train=dataclasses.replace(cfg.train, checkpoint_every=50)
        ).to_dict()
    write_json(
        out / "best.json",
        {**result, "tune": dataclasses.asdict(tc) | {"storage": None}, "train_grasps": ids},
    )
    frame = study.trials_dataframe()
    from gripstate.dataset.io import atomic_output

    with atomic_output(out / "trials.csv") as tmp:
        frame.to_csv(tmp, index=False)
    return result
