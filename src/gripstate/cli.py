"""The ``gripstate`` command line: one typer app, one subcommand per stage.

Each module in :mod:`gripstate.scripts` owns its commands and exposes ``register(app)``; this
file only collects them, so ``gripstate --help`` lists every stage. Commands import their heavy
dependencies (MuJoCo, PyTorch) inside the function, so ``--help`` stays fast.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from typing import Any

import typer
from typer.core import TyperGroup

try:  # typer >= 0.22 carries its own copy of click, whose exceptions its commands raise
    from typer._click import exceptions as _click_errors
except ImportError:  # pragma: no cover - an older typer runs on click itself
    from click import exceptions as _click_errors

import gripstate.scripts as _scripts


class _OneLineErrors(TyperGroup):
    """The app's group: a usage error (an option that is not an integer, a file that cannot be
    read, an unknown option) is one line naming the option and what was expected, with exit
    status 2, like every other bad input; typer's framed box is kept for the help pages."""

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> Any:
        if not standalone_mode:  # a caller that handles click's exceptions itself
            return super().main(*args, standalone_mode=False, **kwargs)
        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)
        except _click_errors.NoArgsIsHelpError as e:  # bare `gripstate`: typer printed help
            sys.exit(e.exit_code)
        except _click_errors.UsageError as e:
            where = f"{e.ctx.command_path}: " if e.ctx is not None else ""
            hint = f" (see '{e.ctx.command_path} --help')" if e.ctx is not None else ""
            text = " ".join(e.format_message().split())  # click may wrap a long message
            typer.echo(f"error: {where}{text}{hint}", err=True)
            sys.exit(2)
        except _click_errors.ClickException as e:
            typer.echo(f"error: {' '.join(e.format_message().split())}", err=True)
            sys.exit(e.exit_code)
        except typer.Abort:
            typer.echo("aborted", err=True)
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    cls=_OneLineErrors,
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
