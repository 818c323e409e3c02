"""``gripstate reproduce``: the seed paper's experiment end to end (the main job)."""

from __future__ import annotations

from pathlib import Path

import typer

from gripstate.scripts._common import RAY_ADDRESS_HELP, check_resume_overwrite, console, user_errors


def reproduce(
    out: Path = typer.Option(..., "--out", help="Output folder (data, runs, report)."),
    quick: bool = typer.Option(False, "--quick", help="Smoke run of about a minute."),
    data: Path | None = typer.Option(
        None, "--data", help="Your own dataset (folder, .parquet or .csv) instead of simulating."
    ),
    grasps_per_object: int = typer.Option(3, help="Simulated grasps per object."),
    fixed_objects: bool = typer.Option(False, help="Weld simulated objects in place."),
    seed: int = typer.Option(0, min=0, help="Seed of simulation, split and training."),
    models: str = typer.Option(
        "equal-finger,entire-hand,gripstate", help="Comma-separated network presets to train."
    ),
    epochs: int | None = typer.Option(None, min=1, help="Epochs per network (default: 1000)."),
    tune_trials: int = typer.Option(0, "--tune", help="Optuna trials before training (0: none)."),
    split_by_object: bool = typer.Option(False, help="Test on objects unseen in training."),
    workers: int = typer.Option(2, min=1, help="Simulation worker processes."),
    folds: int = typer.Option(
        0,
        "--folds",
        help="Cross-validate with K folds of whole grasps (objects with --split-by-object) "
        "instead of one 80/20 split; 0: the single split.",
    ),
    seeds: int = typer.Option(1, "--seeds", min=1, help="With --folds: training seeds."),
    train_workers: int = typer.Option(
        1, "--train-workers", min=1, help="With --folds: networks trained at once (processes)."
    ),
    executor: str = typer.Option(
        "local",
        help="With --folds: where the networks train: local (--train-workers processes) or ray "
        "(one Ray task per network, as many CPUs as its torch threads; a local Ray on this "
        "machine's cores unless --address). Same results for the same seed.",
    ),
    address: str = typer.Option(None, help=RAY_ADDRESS_HELP),
    resume: bool = typer.Option(False, help="Continue an interrupted job in --out."),
    overwrite: bool = typer.Option(
        False,
        "--overwrite",
        help="Delete an earlier reproduce job in --out and start again (anything else in "
        "--out is refused and left as it is).",
    ),
    no_progress: bool = typer.Option(False, "--no-progress", help="No progress bars."),
) -> None:
    """Simulate the experiment, train every estimator, evaluate and write the report."""
    from gripstate.ray_tasks import check_executor
    from gripstate.reproduce import ReproduceConfig
    from gripstate.reproduce import reproduce as run

    with user_errors():
        check_resume_overwrite(resume, overwrite)
        check_executor(executor, address)  # Ray missing: one line, before any work
        kwargs = dict(
            data=None if data is None else str(data),
            grasps_per_object=grasps_per_object,
            fixed_objects=fixed_objects,
            seed=seed,
            models=tuple(m.strip() for m in models.split(",") if m.strip()),
            epochs=epochs,
            tune_trials=tune_trials,
            split_by_object=split_by_object,
            workers=workers,
            folds=folds,
            seeds=seeds,
            train_workers=train_workers,
            executor=executor,
            address=address,
        )
        if quick:
            kwargs = {k: v for k, v in kwargs.items() if k != "epochs" or v is not None}
            if grasps_per_object == 3:
                kwargs.pop("grasps_per_object")
            cfg = ReproduceConfig.quick(**kwargs)
        else:
            cfg = ReproduceConfig(**kwargs)
        run(
            cfg,
            out,
            resume=resume,
            overwrite=overwrite,
            progress=not no_progress,
            log=lambda line: console.print(f"[bold cyan]{line}[/]", highlight=False),
        )


def register(app: typer.Typer) -> None:
    app.command()(reproduce)
