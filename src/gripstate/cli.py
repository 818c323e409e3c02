"""The ``gripstate`` command line: one typer app, one subcommand per stage.

Each module in :mod:`gripstate.scripts` owns its commands and exposes ``register(app)``; this
file only collects them, so ``gripstate --help`` lists every stage. Commands import their heavy
dependencies (MuJoCo, PyTorch) inside the function, so ``--help`` stays fast.
"""

from __future__ import annotations

import importlib
import pkgutil

import typer

import gripstate.scripts as _scripts

app = typer.Typer(
    name="gripstate",
    help="Estimate the nine joint angles of a Robotiq 3-Finger gripper from motor positions "
    "and contact sensors: simulate, validate, train, evaluate, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for _info in sorted(pkgutil.iter_modules(_scripts.__path__), key=lambda m: m.name):
    if _info.name.startswith("_"):
        continue
    importlib.import_module(f"gripstate.scripts.{_info.name}").register(app)


def main() -> None:  # pragma: no cover - entry point
    app()
