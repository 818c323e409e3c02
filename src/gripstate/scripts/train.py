"""``gripstate train``, ``gripstate predict`` and ``gripstate tune``: the learned estimators."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from gripstate.scripts._common import (
    check_data_rate,
    check_resume_overwrite,
    console,
    fraction_below_one,
    sigterm_interrupts,
    user_errors,
)

PREDICT_GENERATOR = "gripstate predict"

MODEL_HELP = (
    "Preset: equal-finger, entire-hand (the seed paper's networks), equal-finger-gru, "
    "entire-hand-gru, gripstate (gripstate's own, see docs/networks.md), pretrained, "
    "pretrained-plain (the shipped network's recipe); with --init the default is finetune."
)


def _train_split(dataset, test_fraction: float, split_seed: int, by_object: bool):
    from gripstate.dataset import split_grasps

    ids = dataset.grasp_ids
    if test_fraction <= 0:
        return ids, []
    objects = [dataset.grasp_objects()[g] for g in ids]
    return split_grasps(ids, objects, test_fraction, split_seed, by_object)


def train(
    dataset: Path = typer.Argument(..., help="Dataset folder, .parquet or .csv file."),
    model: str = typer.Option(None, "--model", "-m", help=MODEL_HELP),
    out: Path = typer.Option(..., "--out", "-o", help="Run folder to write."),
    init: str = typer.Option(
        None,
        "--init",
        help="Fine-tune: start from 'pretrained' (the shipped network) or a run folder; its "
        "network, weights and normalisation are kept (schedule: the finetune preset).",
    ),
    config: Path = typer.Option(
        None,
        "--config",
        help="JSON RunConfig (or a run folder / tune best.json) instead of a preset.",
    ),
    epochs: int = typer.Option(None, "--epochs", min=1, help="Override the number of epochs."),
    seed: int = typer.Option(None, "--seed", min=0, help="Override the training seed."),
    device: str = typer.Option(None, "--device", help="auto (GPU when present), cpu or cuda."),
    threads: int = typer.Option(
        None, "--threads", min=1, help="torch CPU threads (default 1: robust when other jobs run)."
    ),
    test_fraction: float = typer.Option(
        0.2,
        "--test-fraction",
        callback=fraction_below_one,
        help="Grasps held out for testing (not trained on); 0 = none.",
    ),
    split_seed: int = typer.Option(0, "--split-seed", min=0, help="Seed of the train/test split."),
    by_object: bool = typer.Option(False, "--by-object", help="Test on unseen objects."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run in --out."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Delete an existing run in --out."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Train a network on the training grasps of DATASET and write a run folder."""
    from gripstate.dataset import load_dataset
    from gripstate.training import load_config, preset
    from gripstate.training import train as run_training

    with user_errors():
        check_resume_overwrite(resume, overwrite)
        init_est = None
        if init is not None:
            from gripstate.estimators import load_estimator
            from gripstate.estimators.networks import NetworkEstimator

            init_est = load_estimator(init)
            if not isinstance(init_est, NetworkEstimator):
                raise ValueError(f"--init {init}: expected 'pretrained' or a run folder")
        if config is not None:
            cfg = load_config(config)
        else:
            cfg = preset(model or ("finetune" if init_est is not None else "entire-hand"))
        if init_est is not None:  # fine-tuning keeps the initial network
            import dataclasses

            # --model / --config give only the schedule: the network is the initial one's, and
            # so is the run's name (a run's name is read as its kind)
            name = f"{init_est.name}-finetuned"
            if (model or config) and model != "finetune" and cfg.network != init_est.config:
                console.print(
                    f"note: --init {init}: the network is {init_est.name}'s; {model or config} "
                    f"gives the training schedule only; the run is {name}",
                    highlight=False,
                )
            cfg = dataclasses.replace(cfg, name=name, network=init_est.config)
        overrides = {
            k: v
            for k, v in {"seed": seed, "device": device, "threads": threads}.items()
            if v is not None
        }
        cfg = cfg.replace(epochs=epochs, **overrides)
        ds = load_dataset(dataset)
        if init_est is not None:
            from gripstate.estimators.networks.run import RunError, load_run

            if init_est.hand.c_columns != ds.hand.c_columns or (
                init_est.hand.q_columns != ds.hand.q_columns
            ):
                raise RunError(f"--init {init}: trained for another hand than {dataset}'s")
            check_data_rate(init_est, ds)
            del load_run
        train_ids, test_ids = _train_split(ds, test_fraction, split_seed, by_object)
        console.print(
            f"training [bold]{cfg.name}[/] on {len(train_ids)} grasps "
            f"({len(test_ids)} held out for testing), {cfg.train.epochs} epochs"
        )
        run = run_training(
            ds,
            cfg,
            out,
            train_grasps=train_ids,
            test_grasps=test_ids,
            progress=not quiet,
            resume=resume,
            overwrite=overwrite,
            init=init_est,
        )
    metrics = json.loads((run / "metrics.json").read_text())
    console.print(
        f"[green]{run}[/]: best validation MAE {metrics['best_val_mae_rad']:.4f} rad at epoch "
        f"{metrics['best_epoch']}, {metrics['seconds']:.1f} s"
    )


def predict(
    run_dir: Path = typer.Argument(
        ..., help="Run folder written by gripstate train, or openloop / analytical[:threshold]."
    ),
    dataset: Path = typer.Argument(..., help="Dataset folder, .parquet or .csv file."),
    out: Path = typer.Option(
        ...,
        "--out",
        "-o",
        help="Where to write the predictions: a dataset, or FILE.mcap for ROS 2 joint states.",
    ),
    grasps: str = typer.Option(
        "all", "--grasps", help="all, or test / train: the run's split from split.json."
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out."),
    urdf_limits: str = typer.Option(
        "raw",
        help="FILE.mcap only: 'raw' publishes angles beyond the URDF limits as estimated, "
        "'clamp' onto the limits (docs/ros.md).",
    ),
) -> None:
    """Predict joint angles for DATASET: writes it again with the estimates in ``qhat_*``.

    The ground truth stays in ``q_*`` (NaN where DATASET has none; DATASET needs no ``q_*``).
    """
    from gripstate.dataset import DatasetMetadata, load_dataset, write_dataset
    from gripstate.dataset.io import check_replaceable
    from gripstate.estimators import load_estimator
    from gripstate.estimators.base import predictions_frame
    from gripstate.provenance import versions

    with user_errors():
        if out.suffix.lower() == ".mcap":  # before predicting: what McapSink will refuse
            from gripstate.ros.mcap_out import check_mcap_output

            check_mcap_output(out, overwrite)  # an earlier predict's or live's joint states
        elif overwrite:
            check_replaceable(out, PREDICT_GENERATOR)
        ds = load_dataset(dataset, require_truth=False)
        est = load_estimator(str(run_dir), ds.hand)
        check_data_rate(est, ds)
        if grasps != "all":
            ds = ds.subset(_split_ids(run_dir, grasps, ds.grasp_ids))
        batch = ds.batch()
        if out.suffix.lower() == ".mcap":  # ROS 2 joint states, see gripstate.ros.mcap_out
            with sigterm_interrupts():  # a killed predict leaves no FILE.mcap.part behind
                _predict_mcap(ds, batch, est, out, overwrite, str(dataset), grasps, urdf_limits)
            return
        std = None
        if hasattr(est, "predict_with_std"):
            q, std = est.predict_with_std(batch)
        else:
            q = est.predict(batch)
        frame = predictions_frame(ds, batch, q)
        units = {**ds.metadata.units, "qhat": f"rad, the estimate of {est.name}"}
        if std is not None:  # the std as qstd_* columns, rows matched like qhat_*
            from gripstate.dataset.schema import estimate_columns, std_columns

            sf = predictions_frame(ds, batch, std)
            frame[std_columns(ds.hand)] = sf[estimate_columns(ds.hand)].to_numpy()
            units["qstd"] = f"rad, the standard deviation of {est.name}'s estimate"
        clamped = getattr(est, "last_clamped", None)  # networks: outputs clipped to limits
        meta = DatasetMetadata(
            hand=ds.hand,
            sensor_rate_hz=ds.metadata.sensor_rate_hz,
            ground_truth_rate_hz=ds.metadata.ground_truth_rate_hz,
            units=units,
            provenance={
                "generator": PREDICT_GENERATOR,
                "predictions": "qhat_* (rad); q_* is the input's ground truth, NaN if none",
                "estimator": est.describe(),
                "dataset": str(dataset),
                "grasps": grasps,
                **({"clamped_to_joint_limits": clamped} if clamped else {}),
                "versions": versions(),
            },
        )
        write_dataset(frame, out, meta, overwrite=overwrite)
    note = ""
    if clamped:
        note = (
            f" ({clamped['samples']} of {clamped['of_samples']} finger samples clipped to the "
            "joint limits)"
        )
    console.print(f"[green]{out}[/]: predictions of {est.name} for {len(batch)} grasps{note}")


def _split_ids(run_dir: Path, grasps: str, have: list[str]) -> list[str]:
    """``predict --grasps test|train``: the run's grasp ids of that part, checked (the file,
    its field and the ids the data holds), in one message naming what is wrong."""
    if grasps not in ("test", "train"):
        raise ValueError(f"--grasps: expected all, test or train, got {grasps!r}")
    if not run_dir.is_dir():
        raise ValueError(f"--grasps {grasps}: only a run folder has a split.json")
    path = run_dir / "split.json"
    if not path.is_file():
        raise ValueError(f"{path}: missing (--grasps {grasps} needs the run's split)")
    try:
        split = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
    ids = split.get(grasps) if isinstance(split, dict) else None
    if not isinstance(ids, list) or not all(isinstance(g, str) for g in ids):
        raise ValueError(f"{path}: field {grasps!r} must be a list of grasp ids")
    if not ids:
        raise ValueError(f"{path}: the run has no {grasps} grasps")
    known = set(have)
    missing = [g for g in ids if g not in known]
    if len(missing) == len(ids):
        raise ValueError(
            f"{path}: none of its {len(ids)} {grasps} grasps is in the data (e.g. {ids[0]!r}): "
            "is it the dataset the run was trained on?"
        )
    return ids


def _predict_mcap(  # noqa: ANN001 - dataset, batch, estimator
    ds, batch, est, out: Path, overwrite: bool, source: str, grasps: str, limits: str
) -> None:
    """``predict ... --out FILE.mcap``: joint states (URDF conventions), the uncertainty when
    the estimator gives one, and the contacts."""
    from gripstate.dataset.schema import estimate_columns
    from gripstate.estimators.base import predictions_frame
    from gripstate.ros.mcap_out import write_predictions_mcap

    F, J = ds.hand.n_fingers, ds.hand.n_joints
    qhat = estimate_columns(ds.hand)  # predictions_frame writes the estimate into qhat_*
    if hasattr(est, "predict_with_std"):
        q, std = est.predict_with_std(batch)
    else:
        q, std = est.predict(batch), None
    frame = predictions_frame(ds, batch, q)
    q_rows = frame[qhat].to_numpy().reshape(-1, F, J)
    std_rows = None
    if std is not None:
        std_rows = predictions_frame(ds, batch, std)[qhat].to_numpy()
        std_rows = std_rows.reshape(-1, F, J)
    summary = write_predictions_mcap(
        out,
        frame,
        ds.hand,
        q_rows,
        std_rows,
        grasp_start_ns=ds.metadata.provenance.get("grasp_start_ns"),
        overwrite=overwrite,
        limit_policy=limits,
        provenance={
            "generator": "gripstate predict",
            "estimator": est.describe(),
            "dataset": source,
            "grasps": grasps,
        },
    )
    console.print(
        f"[green]{out}[/]: joint states of {est.name} for {len(batch)} grasps "
        f"({summary['samples']} samples; {summary['values_beyond_urdf_limits']} values beyond "
        f"the URDF limits, policy {limits})",
        highlight=False,
    )


def tune(
    dataset: Path = typer.Argument(..., help="Dataset folder, .parquet or .csv file."),
    out: Path = typer.Option(..., "--out", "-o", help="Tune folder (study.db, best.json)."),
    model: str = typer.Option("entire-hand", "--model", "-m", help="Preset to start from."),
    trials: int = typer.Option(20, "--trials", min=1, help="Trials run by this worker."),
    epochs: int = typer.Option(200, "--epochs", min=1, help="Epochs per trial."),
    storage: str = typer.Option(
        None,
        "--storage",
        help="Optuna storage URL, e.g. postgresql://user@host:5432/db "
        "(shared by workers on several machines); default sqlite in --out.",
    ),
    study: str = typer.Option("gripstate", "--study", help="Study name (shared by workers)."),
    layers: str = typer.Option("1,3", "--layers", help="min,max recurrent layers."),
    hidden: str = typer.Option("16,256", "--hidden", help="min,max units per layer."),
    lr: str = typer.Option("1e-4,1e-2", "--lr", help="min,max learning rate."),
    weight_decay: str = typer.Option("1e-7,1e-3", "--weight-decay", help="min,max weight decay."),
    seed: int = typer.Option(None, "--seed", min=0, help="Sampler seed (default: one per worker)."),
    test_fraction: float = typer.Option(
        0.2, "--test-fraction", callback=fraction_below_one, help="Grasps never tuned on."
    ),
    split_seed: int = typer.Option(0, "--split-seed", min=0, help="Seed of the train/test split."),
    by_object: bool = typer.Option(
        False, "--by-object", help="Keep whole objects out of tuning (train --by-object's split)."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No per-trial log."),
) -> None:
    """Search layers, units, learning rate and weight decay with Optuna (pruning bad trials)."""
    from gripstate.dataset import load_dataset
    from gripstate.training.tune import TuneConfig
    from gripstate.training.tune import tune as run_tune

    def pair(text: str, cast, name: str):
        try:
            lo, hi = (cast(v) for v in text.split(","))
        except ValueError:
            raise ValueError(f"--{name}: expected min,max, got {text!r}") from None
        return (lo, hi)

    with user_errors():
        tc = TuneConfig(
            model=model,
            trials=trials,
            epochs=epochs,
            storage=storage,
            study=study,
            seed=seed,
            layers=pair(layers, int, "layers"),
            hidden=pair(hidden, int, "hidden"),
            lr=pair(lr, float, "lr"),
            weight_decay=pair(weight_decay, float, "weight-decay"),
            prune_warmup_epochs=max(1, epochs // 5),
        )
        ds = load_dataset(dataset)
        train_ids, _ = _train_split(ds, test_fraction, split_seed, by_object)
        result = run_tune(ds, tc, out, train_grasps=train_ids, progress=not quiet)
    if "value" in result:
        console.print(
            f"[green]{out}[/]: best of {result['trials']} trials: validation MAE "
            f"{result['value']:.4f} rad with {result['params']} (config in {out / 'best.json'})"
        )
    else:
        console.print(f"[yellow]{out}[/]: no trial completed yet ({result['trials']} in the study)")


def register(app: typer.Typer) -> None:
    app.command()(train)
    app.command()(predict)
    app.command()(tune)
