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

# Commands are listed in the order data flows; modules not named here come last.
_ORDER = ("reproduce", "simulate", "dataset", "train", "evaluate", "hardware", "groundtruth")
_modules = [m.name for m in pkgutil.iter_modules(_scripts.__path__) if not m.name.startswith("_")]
for _name in sorted(_modules, key=lambda n: (_ORDER.index(n) if n in _ORDER else len(_ORDER), n)):
    importlib.import_module(f"gripstate.scripts.{_name}").register(app)


def main() -> None:  # pragma: no cover - entry point
    app()


if __name__ == "__main__":  # python -m gripstate.cli
    main()
