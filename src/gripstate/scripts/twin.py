"""``gripstate twin-join`` and ``gripstate twin-dataset``: the physics twin's truth as datasets.

``gripstate gripper serve-sim --physics --truth TRUTH`` writes the true joint angles of every
control tick with the Unix time each state stands for. ``twin-join RECORDING TRUTH --out DATA``
puts them into a ``live --record`` recording's ``q_*`` columns, by wall-clock time (each row's
``wall_time``, the tick's start), so ``gripstate evaluate --data DATA -e DATA`` scores the live
estimates against the truth and ``-e analytical`` (or a run folder) the same estimator replayed
offline on the recorded inputs. ``twin-dataset TRUTH --out DATA [--like RECORDING]`` writes the
twin's own view of the grasp (no latency, no lost samples; contacts conditioned as the
simulator does) over the recording's time span: the offline reference of the same grasp.
"""

from __future__ import annotations

from pathlib import Path

import typer

from gripstate.scripts._common import console, finite_float, user_errors


def twin_join(
    recording: Path = typer.Argument(..., help="A `gripstate live --record` dataset."),
    truth: Path = typer.Argument(..., help="The twin's truth file (serve-sim --physics --truth)."),
    out: Path = typer.Option(..., "--out", "-o", help="Dataset to write (folder, .parquet, .csv)."),
    offset: float = typer.Option(
        0.0,
        callback=finite_float,
        help="Seconds added to each row's wall_time before the truth is looked up.",
    ),
    overwrite: bool = typer.Option(False, help="Replace a dataset twin-join wrote."),
) -> None:
    """The twin's true joint angles in a live recording's q_* columns (joined by wall time)."""
    import numpy as np

    from gripstate.dataset.io import check_replaceable, load_dataset, write_dataset
    from gripstate.sim.twin import JOIN_GENERATOR, join_truth, read_truth

    with user_errors():
        if overwrite:
            check_replaceable(out, JOIN_GENERATOR)
        ds = load_dataset(recording)
        joined = join_truth(ds, read_truth(truth, ds.hand), offset_s=offset)
        q = joined.frame[ds.hand.q_columns].to_numpy()
        have = int(np.isfinite(q).all(axis=1).sum())
        if have == 0:  # another session's truth, or clocks apart: nothing joined is no dataset
            raise ValueError(
                f"{truth}: no row of {recording} falls within the truth's ticks (by wall "
                "time): is it this session's truth file? (--offset shifts the rows' times)"
            )
        write_dataset(joined.frame, out, joined.metadata, overwrite=overwrite)
        console.print(
            f"[green]{out}[/]: {len(q)} rows, {have} with the twin's truth "
            f"({100.0 * have / max(len(q), 1):.1f} %)",
            highlight=False,
        )


def twin_dataset(
    truth: Path = typer.Argument(..., help="The twin's truth file (serve-sim --physics --truth)."),
    out: Path = typer.Option(..., "--out", "-o", help="Dataset to write (folder, .parquet, .csv)."),
    like: Path | None = typer.Option(
        None, help="A live recording: keep its wall-clock span, grasp id and object."
    ),
    overwrite: bool = typer.Option(False, help="Replace a dataset twin-dataset wrote."),
) -> None:
    """The twin's own view of its grasp at 50 Hz as a dataset (the offline reference)."""
    from gripstate.dataset.io import check_replaceable, load_dataset, write_dataset
    from gripstate.hand import ROBOTIQ_3F
    from gripstate.sim.twin import TRUTH_GENERATOR, read_truth, truth_dataset

    with user_errors():
        if overwrite:
            check_replaceable(out, TRUTH_GENERATOR)
        hand, start, end, grasp, obj = ROBOTIQ_3F, None, None, "twin-000", None
        if like is not None:
            rec = load_dataset(like)
            if "wall_time" not in rec.frame:
                raise ValueError(f"{like}: no wall_time column (not a live recording)")
            if len(rec.grasp_ids) != 1:
                raise ValueError(
                    f"{like}: holds {len(rec.grasp_ids)} grasps; --like needs a recording of one"
                )
            hand, grasp = rec.hand, rec.grasp_ids[0]
            start, end = float(rec.frame["wall_time"].min()), float(rec.frame["wall_time"].max())
            obj = str(rec.frame["object"].iloc[0])
        ds = truth_dataset(read_truth(truth, hand), hand, start, end, grasp, obj)
        write_dataset(ds.frame, out, ds.metadata, overwrite=overwrite)
        console.print(f"[green]{out}[/]: {len(ds.frame)} rows of the twin's truth", highlight=False)


def register(app: typer.Typer) -> None:
    app.command("twin-join")(twin_join)
    app.command("twin-dataset")(twin_dataset)
