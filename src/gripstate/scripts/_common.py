"""Helpers shared by the command modules: error reporting and console."""

from __future__ import annotations

import contextlib
import errno
import math
import re
from collections.abc import Iterator
from pathlib import Path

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

__all__ = [
    "console",
    "user_errors",
    "redact",
    "check_data_rate",
    "os_error_line",
    "check_resume_overwrite",
    "fraction_below_one",
    "finite_float",
    "positive_float",
    "non_negative_float",
    "error_line",
    "sigterm_interrupts",
]

# the temporary names the atomic writers use beside an output: ".NAME.tmp" and mkstemp's
# ".NAME.XXXXXXXX.tmp"
_TMP_NAME = re.compile(r"^\.(?P<name>.+?)(?:\.[A-Za-z0-9_]{8})?\.tmp$")
_TMP_IN_TEXT = re.compile(r"(?P<dir>/)\.(?P<name>[^/\s'\"]+?)(?:\.[A-Za-z0-9_]{8})?\.tmp\b")


def os_error_line(e: OSError) -> str:
    """One line for an operating-system error: the path it is about (the output's own name
    where the error names the temporary file written beside it), then what the OS said
    (``perm/ro/x.parquet: Permission denied``); without a path, the error as it is."""
    if e.filename is None:  # e.g. pyarrow's: the path is in the text
        return _TMP_IN_TEXT.sub(lambda m: m["dir"] + m["name"], str(e))
    path = Path(str(e.filename))
    m = _TMP_NAME.match(path.name)
    if m:
        path = path.with_name(m["name"])
    what = e.strerror or str(e)
    if e.errno in (errno.EEXIST, errno.ENOTDIR):
        # an output under a regular file (foo.txt/out): name that file, not "File exists"
        blocker = next((a for a in (path, *path.parents) if a.is_file()), None)
        if blocker == path:
            return f"{path}: is a file, where a folder is needed (the output goes under it)"
        if blocker is not None:
            return f"{blocker}: is a file, where the output {path} needs a folder"
    if e.filename2 is not None:
        return f"{path} -> {e.filename2}: {what}"
    return f"{path}: {what}"


# SQLAlchemy's pointer to its error pages, appended to every database error it raises
_SQLA_BACKGROUND = re.compile(r"\s*\(Background on this error at: [^)]*\)")


def error_line(e: BaseException | str) -> str:
    """The one line shown for an expected error: secrets redacted (:func:`redact`), the
    OS error's path named (:func:`os_error_line`), and a library's multi-line text (a
    database driver's hint, a subprocess's output) folded onto one line."""
    text = os_error_line(e) if isinstance(e, OSError) else str(e)
    text = _SQLA_BACKGROUND.sub("", text)
    return " ".join(redact(text).split())


@contextlib.contextmanager
def user_errors(*also: type[BaseException]) -> Iterator[None]:
    """Turn expected errors (bad input; an OS error: unreadable input, unwritable output, a
    folder where a file goes; and the types in ``also``) into one line with exit status 2."""
    from gripstate.dataset.schema import DatasetError
    from gripstate.hand import HandError

    try:
        yield
    except (DatasetError, HandError, ValueError, OSError, *also) as e:
        console.print(f"[bold red]error:[/] {escape(error_line(e))}", highlight=False)
        raise typer.Exit(2) from None


def check_data_rate(estimator, dataset) -> None:
    """Refuse a dataset whose rate (metadata, and as measured from ``t``) is not the one the
    estimator was trained at (see :func:`gripstate.estimators.base.check_sample_rate`)."""
    from gripstate.dataset.summary import measured_rate_hz
    from gripstate.estimators.base import check_sample_rate

    check_sample_rate(estimator, dataset.metadata.sensor_rate_hz, f"{dataset.source} (metadata)")
    check_sample_rate(estimator, measured_rate_hz(dataset), f"{dataset.source} (its t column)")


def check_resume_overwrite(resume: bool, overwrite: bool) -> None:
    """Refuse ``--resume`` with ``--overwrite``: one continues what is in ``--out``, the other
    deletes it, and neither may be guessed."""
    if resume and overwrite:
        raise ValueError(
            "pass --resume (continue what --out holds) or --overwrite (replace it), not both"
        )


def fraction_below_one(value: float) -> float:
    """Option callback: a finite fraction in [0, 1) (``--test-fraction``)."""
    if value is not None and not (math.isfinite(value) and 0.0 <= value < 1.0):
        raise typer.BadParameter(f"{value} is not a fraction in [0, 1)")
    return value


def finite_float(value: float | None) -> float | None:
    """Option callback: refuse NaN and infinity (click's ranges let NaN through)."""
    if value is not None and not math.isfinite(value):
        raise typer.BadParameter(f"{value} is not a finite number")
    return value


def positive_float(value: float | None) -> float | None:
    """Option callback: a finite number above 0 (a timeout, a rate)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise typer.BadParameter(f"{value} is not a number above 0")
    return value


def non_negative_float(value: float | None) -> float | None:
    """Option callback: a finite number of at least 0 (a time that may be zero)."""
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise typer.BadParameter(f"{value} is not a number >= 0")
    return value


@contextlib.contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """While inside, SIGTERM ends the command like Ctrl-C (``timeout``, systemd and ROS 2
    launch send it): the command's own clean-up runs (finished work kept, partial outputs
    removed), and the exit status is 143 (128 + SIGTERM), as a stop, not 130 (Ctrl-C)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []

    def stop(signum: int, frame: object) -> None:
        got.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    except KeyboardInterrupt:
        if got:
            raise typer.Exit(128 + signal.SIGTERM) from None
        raise
    except typer.Exit as e:  # a command that ended its Ctrl-C path with exit 130 itself
        if got and e.exit_code == 130:
            raise typer.Exit(128 + signal.SIGTERM) from None
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
