"""``gripstate validate`` and ``gripstate info``: check and summarise a dataset."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from gripstate.scripts._common import console, user_errors


def validate(
    path: Path = typer.Argument(..., help="Dataset folder, .parquet or .csv file."),
) -> None:
    """Check a dataset against the gripstate format; list every violation.

    Exit status 0 for a valid dataset, 2 when there is a violation (as for any bad input).
    """
    from gripstate.dataset.io import iter_issues

    with user_errors():
        issues = list(iter_issues(path))
    if issues:
        for i in issues:
            typer.echo(str(i), err=True)
        console.print(f"[bold red]{path}: {len(issues)} problem(s)[/]")
        raise typer.Exit(2)
    console.print(f"[green]{path}: valid gripstate dataset[/]")
    _note_predictions(path)


def _note_predictions(path: Path) -> None:
    """Say so when the dataset holds predictions, so they are not taken for ground truth."""
    from gripstate.dataset.io import read_metadata

    meta = read_metadata(path)
    prov = meta.provenance if meta is not None else {}
    if "qhat" in (meta.units if meta is not None else {}) or prov.get("predictions"):
        name = (prov.get("estimator") or {}).get("name", "an estimator")
        console.print(
            f"note: it holds predictions of {name} in qhat_* ({prov.get('generator', '?')}); "
            "only q_* is ground truth",
            highlight=False,
        )


def info(
    path: Path = typer.Argument(..., help="Dataset folder, .parquet or .csv file."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Summarise a dataset: grasps, objects, rows, rates, value ranges, missing ground truth."""
    from gripstate.dataset.io import load_dataset
    from gripstate.dataset.summary import summarise

    with user_errors():
        summary = summarise(load_dataset(path))
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
        return
    from rich.console import Console
    from rich.table import Table

    out = Console(soft_wrap=True)  # the summary is the command's output: standard output

    out.print(f"[bold]{path}[/]  hand {summary['hand']}, format v{summary['format_version']}")
    out.print(
        f"{summary['grasps']} grasps, {summary['objects']} objects, {summary['rows']} rows, "
        f"{summary['duration_s']['mean']:.2f} s per grasp on average; sensor rate "
        f"{summary['rates_hz']['sensors']} Hz (measured {summary['rates_hz']['measured']:.1f} Hz), "
        f"ground truth {summary['rates_hz']['ground_truth']} Hz"
    )
    table = Table("column", "min", "max", "missing")
    for col, r in summary["columns"].items():
        table.add_row(col, f"{r['min']:.4g}", f"{r['max']:.4g}", f"{r['missing_fraction']:.1%}")
    out.print(table)
    out.print(f"missing ground truth: {summary['missing_ground_truth_fraction']:.1%} of values")


def register(app: typer.Typer) -> None:
    app.command()(validate)
    app.command()(info)
