"""``train(dataset, config, out_dir)``: from a dataset to a run folder, resumable.

The run folder (see :mod:`gripstate.estimators.networks.run`) is written at every checkpoint
with the best weights so far, so an interrupted run is already usable, and ``resume=True``
continues it exactly where it stopped (same weights as an uninterrupted run, tested).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from gripstate.dataset.io import Dataset
from gripstate.dataset.sequences import split_grasps
from gripstate.estimators.networks.estimator import NetworkEstimator, input_names, network_arrays
from gripstate.estimators.networks.model import Normalisation
from gripstate.estimators.networks.run import (
    CALIBRATION_FILE,
    CONFIG_FILE,
    NORMALISATION_FILE,
    VERSIONS_FILE,
    WEIGHTS_FILE,
    RunError,
    save_run,
    save_tensors,
    write_json,
)
from gripstate.estimators.networks.uncertainty import Calibration
from gripstate.training.config import AUTO_THREADS, RunConfig
from gripstate.training.loop import (
    FitState,
    SplitTensors,
    fit,
    load_optimizer,
    make_augment,
    optimizer_tensors,
)

__all__ = ["train", "resolve_device", "dataset_fingerprint", "prepare", "training_rate_hz"]

CHECKPOINT_DIR = "checkpoint"
STATE_FILE = "state.json"
LAST_FILE = "last.safetensors"
BEST_FILE = "best.safetensors"
SPLIT_FILE = "split.json"
HISTORY_FILE = "history.json"
METRICS_FILE = "metrics.json"
PLOT_FILE = "loss.png"


def resolve_device(name: str) -> torch.device:
    """``"auto"`` -> CUDA when present, else CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("train.device is 'cuda' but no CUDA device is available")
    return torch.device(name)


def dataset_fingerprint(dataset: Dataset) -> str:
    """A short hash of the dataset's rows (detects training on other data when resuming)."""
    cols = ["grasp", "t", *dataset.hand.g_columns, *dataset.hand.c_columns]
    cols += [c for c in dataset.hand.q_columns if c in dataset.frame]
    h = pd.util.hash_pandas_object(dataset.frame[cols], index=False).to_numpy()
    return hashlib.sha256(h.tobytes()).hexdigest()[:16]


def training_rate_hz(dataset: Dataset) -> float | None:
    """The sample rate a run is trained at: the dataset metadata's, else measured from ``t``."""
    from gripstate.dataset.summary import measured_rate_hz

    rate = dataset.metadata.sensor_rate_hz
    return float(rate) if rate is not None else measured_rate_hz(dataset)


def prepare(
    dataset: Dataset,
    config: RunConfig,
    train_grasps: list[str],
    device: torch.device,
    init: NetworkEstimator | None = None,
) -> tuple[NetworkEstimator, SplitTensors, SplitTensors | None, dict[str, list[str]]]:
    """Split off validation grasps, fit the normalisation, build tensors and a fresh model.

    With ``init`` (fine-tuning) the model starts from a copy of ``init``'s weights and keeps
    its normalisation (and calibration until recalibrated); ``config.network`` must be its.

    Returns (estimator, fit tensors, validation tensors or None, split ids).
    """
    cfg, hand = config.train, dataset.hand
    fit_ids, val_ids = list(train_grasps), []
    if cfg.val_fraction > 0 and len(train_grasps) >= 4:
        fit_ids, val_ids = split_grasps(
            list(train_grasps), test_fraction=cfg.val_fraction, seed=cfg.seed
        )
    x, y, valid, _ = network_arrays(dataset.batch(fit_ids), config.network, hand)
    if init is None:
        norm = Normalisation.fit(x, valid, y, input_names(config.network, hand))
        est = NetworkEstimator.build(config.network, hand, norm, seed=cfg.seed)
    else:
        if init.config != config.network:
            raise ValueError(
                f"--init {init.name}: its network {init.config.to_dict()} differs from the "
                f"config's {config.network.to_dict()}; fine-tuning keeps the initial network"
            )
        norm = init.norm
        est = NetworkEstimator(init.config, hand, copy.deepcopy(init.model), norm)
        est.calibration = init.calibration
        if init.calibration is not None and cfg.std_inflation != 1.0:
            # kept (no validation grasps), widened by the factor: from the calibrated scale,
            # not from an earlier fine-tuning's widened one (the factors do not compound)
            cal = init.calibration
            before = float((cal.info.get("fine_tuned") or {}).get("std_inflation", 1.0))
            est.calibration = Calibration(
                cal.source, cal.scale / before * cfg.std_inflation,
                {**cal.info, "fine_tuned": {"std_inflation": cfg.std_inflation}}, cal.nu,
            )  # fmt: skip
    est.name, est.kind = config.name, config.kind
    fit_t = SplitTensors.build(
        norm.x(x), (y - norm.y_mean) / norm.y_std, norm.y_std, device, cfg.buckets
    )
    if fit_t.x.shape[0] == 0:
        raise ValueError("no ground truth in the training grasps: nothing to learn from")
    val_t = None
    if val_ids:
        xv, yv, _, _ = network_arrays(dataset.batch(val_ids), config.network, hand)
        val_t = SplitTensors.build(
            norm.x(xv), (yv - norm.y_mean) / norm.y_std, norm.y_std, device, cfg.buckets
        )
        if val_t.x.shape[0] == 0:
            val_t = None
    return est, fit_t, val_t, {"fit": fit_ids, "validation": val_ids}


RUN_FILES = frozenset(
    {
        CONFIG_FILE,
        WEIGHTS_FILE,
        NORMALISATION_FILE,
        VERSIONS_FILE,
        SPLIT_FILE,
        HISTORY_FILE,
        CALIBRATION_FILE,
        METRICS_FILE,
        PLOT_FILE,
        CHECKPOINT_DIR,
        f"{CHECKPOINT_DIR}/{STATE_FILE}",
        f"{CHECKPOINT_DIR}/{LAST_FILE}",
        f"{CHECKPOINT_DIR}/{BEST_FILE}",
    }
)


def _foreign_entry(out: Path) -> str | None:
    """The first entry of ``out`` that training does not write (None: a run folder's files only).

    Leftover temporary files of an interrupted atomic write (``.NAME.*.tmp``) count as ours.
    """
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out).as_posix()
        if rel in RUN_FILES or (p.name.startswith(".") and p.name.endswith(".tmp")):
            continue
        return rel
    return None


def _is_run_folder(out: Path) -> bool:
    """``out`` holds a run (its config.json says so) or an interrupted one (a checkpoint)."""
    from gripstate.estimators.networks.run import read_run_config

    try:
        read_run_config(out)
        return True
    except RunError:
        pass
    try:
        state = json.loads((out / CHECKPOINT_DIR / STATE_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(state, dict) and "resolved" in state


def _check_out_dir(out: Path, resume: bool, overwrite: bool) -> None:
    """Refuse anything but a fresh folder, or (with resume / overwrite) a run folder's own files.

    ``overwrite`` deletes only a folder that holds nothing but what training writes.
    """
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder; refusing to use it as a run folder")
    if not out.exists() or not any(out.iterdir()):
        return
    if not resume and not overwrite:
        raise ValueError(
            f"{out}: already exists (pass --resume to continue, --overwrite to restart)"
        )
    if not _is_run_folder(out):
        raise ValueError(
            f"{out}: exists and is not a gripstate run folder (no valid {CONFIG_FILE} or "
            "checkpoint); refusing to touch it (nothing was changed)"
        )
    foreign = _foreign_entry(out)
    if foreign is not None:
        raise ValueError(
            f"{out}: holds {foreign!r}, which training did not write; refusing to "
            f"{'overwrite' if overwrite else 'resume into'} it (nothing was changed)"
        )
    if overwrite:
        shutil.rmtree(out)


def train(
    dataset: Dataset,
    config: RunConfig,
    out_dir: str | Path,
    train_grasps: list[str] | None = None,
    test_grasps: list[str] | None = None,
    progress: bool = True,
    resume: bool = False,
    overwrite: bool = False,
    on_eval: Callable[[FitState], None] | None = None,
    on_epoch: Callable[[int, float], None] | None = None,
    init: NetworkEstimator | None = None,
    calibrate_std: bool = True,
) -> Path:
    """Train a network and write its run folder.

    Args:
        dataset: the data (ground truth where ``q`` is finite).
        config: a preset (:func:`gripstate.training.preset`) or a custom :class:`RunConfig`.
        out_dir: the run folder to write.
        train_grasps: grasps to learn from (default: all); a share ``val_fraction`` of them
            is held out for validation and checkpoint selection.
        test_grasps: recorded in ``split.json`` only (the grasps kept for evaluation).
        progress: show a progress bar with the loss.
        resume: continue an interrupted run in ``out_dir`` (same config and data required).
        overwrite: delete an existing run in ``out_dir`` first.
        on_eval: called after each validation with the :class:`FitState` (may raise).
        on_epoch: called after each epoch with (epoch, training loss).
        init: start from this trained network (fine-tuning: its weights, normalisation and
            calibration; ``config.network`` must be its network).
        calibrate_std: fit the std's source and scale on the validation grasps at the end
            and write ``calibration.json`` (without validation grasps a fine-tuned run keeps
            its initial network's calibration).
    Returns:
        the run folder.
    """
    out = Path(out_dir)
    cfg = config.train
    _check_out_dir(out, resume, overwrite)
    ids = list(train_grasps) if train_grasps is not None else dataset.grasp_ids
    unknown = sorted(set(ids) - set(dataset.grasp_ids))
    if unknown:
        raise ValueError(f"{dataset.source}: unknown training grasp ids {unknown[:5]}")
    torch.set_num_threads(cfg.threads or AUTO_THREADS)  # 0 = automatic (one thread)
    device = resolve_device(cfg.device)
    torch.manual_seed(cfg.seed)
    est, fit_t, val_t, split = prepare(dataset, config, ids, device, init=init)
    model = est.model.to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator(device="cpu").manual_seed(cfg.seed)
    augment = make_augment(est.norm.x_names, est.norm.x_mean, est.norm.x_std, cfg, device)
    fingerprint = dataset_fingerprint(dataset)
    resolved = {
        "config": config.to_dict(),
        "dataset": {"source": str(dataset.source), "fingerprint": fingerprint},
        "sample_rate_hz": training_rate_hz(dataset),
        "device": str(device),
        "threads": torch.get_num_threads(),
        "sensor_rate_hz": dataset.metadata.sensor_rate_hz,  # read by the ONNX export
    }
    if init is not None:
        resolved["init"] = {"name": init.name, "run": str(init.info.get("run", ""))}
    split_info = {
        "dataset": str(dataset.source),
        "fingerprint": fingerprint,
        "train": ids,
        "fit": split["fit"],
        "validation": split["validation"],
        "test": list(test_grasps or []),
        "val_fraction": cfg.val_fraction,
        "seed": cfg.seed,
    }

    if resume:
        _check_resumed_split(out, split_info)
    state = FitState()
    state_path = out / CHECKPOINT_DIR / STATE_FILE
    if resume and state_path.is_file():
        state = _load_checkpoint(out, model, opt, gen, resolved)
        if state.epoch >= cfg.epochs:
            return out
    out.mkdir(parents=True, exist_ok=True)

    def checkpoint(s: FitState) -> None:
        _save_checkpoint(out, model, opt, gen, s, resolved)
        _write_run(out, est, model, s, resolved, split_info, device)

    bar = _Progress(cfg.epochs, state.epoch, config.name) if progress else None
    try:
        fit(
            model,
            opt,
            fit_t,
            val_t,
            cfg,
            state,
            augment,
            gen,
            on_epoch=lambda e, loss: (
                bar.update(e, loss, state) if bar else None,
                on_epoch(e, loss) if on_epoch else None,
            ),
            on_eval=on_eval,
            on_checkpoint=checkpoint,
        )
    finally:
        if bar:
            bar.close()
    if calibrate_std and split["validation"]:
        # a fine-tuned network whose initial calibration had a tail shape refits one too
        shape = init is not None and getattr(init.calibration, "nu", None) is not None
        _calibrate_run(out, dataset, split["validation"], shape=shape)
    return out


def _calibrate_run(out: Path, dataset: Dataset, val_ids: list[str], shape: bool = False) -> None:
    """Fit the std on the validation grasps with the best weights; write calibration.json."""
    from gripstate.estimators.networks.run import load_run
    from gripstate.training.calibrate import calibrate

    est = load_run(out)
    try:
        cal = calibrate(est, dataset, val_ids, shape=shape)
    except ValueError:
        return  # no ground truth in the validation grasps: nothing to fit
    write_json(out / CALIBRATION_FILE, cal.to_dict())


def _check_resumed_split(out: Path, split_info: dict[str, Any]) -> None:
    """A resumed run must train on the grasps it started with (and keep its test grasps)."""
    path = out / SPLIT_FILE
    if not path.is_file():
        return
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except ValueError:
        raise RunError(f"{path}: not valid JSON; cannot resume") from None
    for key in ("train", "validation", "test"):
        if sorted(old.get(key) or []) != sorted(split_info[key]):
            raise RunError(
                f"{out}: cannot resume, its {key} grasps differ from this call's (see {path}); "
                "use --overwrite to start again"
            )


def _write_run(out: Path, est, model, s: FitState, resolved, split_info, device) -> None:
    weights = s.best_weights if s.best_weights is not None else model.state_dict()
    est_cpu = est
    training = {
        **resolved,
        "epochs_done": s.epoch,
        "best_epoch": s.best_epoch,
        "best_val_mae_rad": s.best_mae_rad if np.isfinite(s.best_mae_rad) else None,
        "seconds": round(s.seconds, 3),
        "finished": s.epoch >= resolved_epochs(resolved),
    }
    save_run(out, est_cpu, training=training, weights={k: v.cpu() for k, v in weights.items()})
    write_json(out / SPLIT_FILE, split_info)
    write_json(out / HISTORY_FILE, s.history)
    write_json(
        out / METRICS_FILE,
        {k: training[k] for k in ("epochs_done", "best_epoch", "best_val_mae_rad", "seconds")},
    )
    _plot(out / PLOT_FILE, s.history, resolved["config"]["name"])


def resolved_epochs(resolved: dict) -> int:
    return int(resolved["config"]["train"]["epochs"])


def _save_checkpoint(out: Path, model, opt, gen, s: FitState, resolved) -> None:
    tensors, rest = optimizer_tensors(opt)
    tensors = {**{f"model.{k}": v for k, v in model.state_dict().items()}, **tensors}
    tensors["rng.torch"] = torch.get_rng_state()
    tensors["rng.gen"] = gen.get_state()
    save_tensors(out / CHECKPOINT_DIR / LAST_FILE, tensors, {"format": "gripstate-checkpoint"})
    if s.best_weights is not None:
        save_tensors(
            out / CHECKPOINT_DIR / BEST_FILE, s.best_weights, {"format": "gripstate-checkpoint"}
        )
    write_json(
        out / CHECKPOINT_DIR / STATE_FILE,
        {
            "resolved": resolved,
            "epoch": s.epoch,
            "history": s.history,
            "best_mae_rad": s.best_mae_rad if np.isfinite(s.best_mae_rad) else None,
            "best_epoch": s.best_epoch,
            "seconds": s.seconds,
            "optimizer": rest,
        },
    )


def _load_checkpoint(out: Path, model, opt, gen, resolved) -> FitState:
    from safetensors.torch import load_file

    path = out / CHECKPOINT_DIR / STATE_FILE
    try:
        st = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise RunError(f"{path}: not valid JSON ({e.msg}); cannot resume") from None
    old = st.get("resolved", {})
    for key, what in (("config", "config"), ("dataset", "dataset")):
        if json.dumps(old.get(key), sort_keys=True) != json.dumps(resolved[key], sort_keys=True):
            raise RunError(
                f"{out}: cannot resume, the {what} differs from the interrupted run's "
                f"(see {path}); use --overwrite to start again"
            )
    try:
        tensors = load_file(str(out / CHECKPOINT_DIR / LAST_FILE))
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
        raise RunError(f"{out / CHECKPOINT_DIR / LAST_FILE}: unreadable checkpoint ({e})") from None
    dev = next(model.parameters()).device
    model.load_state_dict({k[6:]: v.to(dev) for k, v in tensors.items() if k.startswith("model.")})
    load_optimizer(
        opt, {k: v.to(dev) for k, v in tensors.items() if k.startswith("opt.")}, st["optimizer"]
    )
    torch.set_rng_state(tensors["rng.torch"])
    gen.set_state(tensors["rng.gen"])
    s = FitState(
        epoch=int(st["epoch"]),
        history=st["history"],
        best_epoch=int(st["best_epoch"]),
        seconds=float(st["seconds"]),
    )
    s.best_mae_rad = float(st["best_mae_rad"]) if st["best_mae_rad"] is not None else np.inf
    best = out / CHECKPOINT_DIR / BEST_FILE
    if best.is_file():
        s.best_weights = {k: v.to(dev) for k, v in load_file(str(best)).items()}
    return s


def loss_axis(losses: list[float]) -> tuple[str, str]:
    """(y scale, label) of the loss plot: log while every loss is positive; linear once one
    is not (a variance head's Gaussian negative log-likelihood goes below zero, and a log
    axis would drop those epochs)."""
    a = np.asarray(losses, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size and np.all(a > 0):
        return "log", "loss (normalised)"
    return "linear", "loss (normalised; NLL, can be < 0)"


def _plot(path: Path, history: dict[str, list], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.4))
    ax[0].plot(history["epoch"], history["train_loss"], label="training", lw=1)
    if history["eval_epoch"]:
        ax[0].plot(history["eval_epoch"], history["val_loss"], label="validation", lw=1)
        ax[1].plot(history["eval_epoch"], history["val_mae_rad"], color="C1", lw=1)
    scale, label = loss_axis(history["train_loss"] + history["val_loss"])
    ax[0].set(xlabel="epoch", ylabel=label, yscale=scale, title=title)
    ax[1].set(xlabel="epoch", ylabel="validation MAE (rad)", yscale="log")
    ax[0].legend()
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    from gripstate.dataset.io import atomic_output

    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


class _Progress:
    """A rich progress bar with the loss and the validation error."""

    def __init__(self, total: int, done: int, name: str) -> None:
        from rich.progress import (
            BarColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        from gripstate.console import console

        self.p = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total}"),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
            transient=False,
        )
        self.p.start()
        self.task = self.p.add_task(name, total=total, completed=done, info="")
        self._t = 0.0

    def update(self, epoch: int, loss: float, s: FitState) -> None:
        now = time.perf_counter()
        if now - self._t < 0.1 and epoch % 50:
            self.p.update(self.task, completed=epoch)
            return
        self._t = now
        vals = s.history["val_mae_rad"]
        info = f"loss {loss:.4g}"
        if vals and math.isfinite(vals[-1]):  # nothing to show before the first validation
            info += f"  val MAE {vals[-1]:.4f} rad"
        if s.best_epoch >= 0 and math.isfinite(s.best_mae_rad):
            info += f"  best {s.best_mae_rad:.4f}@{s.best_epoch}"
        self.p.update(self.task, completed=epoch, info=info)

    def close(self) -> None:
        self.p.stop()


def summary(run_dir: str | Path) -> dict[str, Any]:
    """metrics.json of a run folder."""
    return json.loads((Path(run_dir) / METRICS_FILE).read_text(encoding="utf-8"))
