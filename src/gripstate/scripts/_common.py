"""Helpers shared by the command modules: error reporting and console."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import typer
from rich.markup import escape

from gripstate.console import console
from gripstate.redact import redact

#: ``--address`` help of the cross-validation commands (evaluate and reproduce ``--folds``).
RAY_ADDRESS_HELP = (
    "With --executor ray: a running Ray cluster's address (default: start a local Ray). Its "
    "nodes need the same gripstate and must see --out at the same path (a shared filesystem): "
    "the run folders are written there."
)

__all__ = ["console", "user_errors", "redact", "check_data_rate"]


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Turn expected errors (bad input) into a one-message exit with status 2."""
    from gripstate.dataset.schema import DatasetError
    from gripstate.hand import HandError

    try:
        yield
    except (DatasetError, HandError, FileNotFoundError, ValueError) as e:
        console.print(f"[bold red]error:[/] {escape(redact(e))}", highlight=False)
        raise typer.Exit(2) from None


def check_data_rate(estimator, dataset) -> None:
    """Refuse a dataset whose rate (metadata, and as measured from ``t``) is not the one the
    estimator was trained at (see :func:`gripstate.estimators.base.check_sample_rate`)."""
    from gripstate.dataset.summary import measured_rate_hz
    from gripstate.estimators.base import check_sample_rate

    check_sample_rate(estimator, dataset.metadata.sensor_rate_hz, f"{dataset.source} (metadata)")
    check_sample_rate(estimator, measured_rate_hz(dataset), f"{dataset.source} (its t column)")
