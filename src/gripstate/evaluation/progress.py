"""Progress of an evaluation: a callback, so the computing code never knows about the display.

``Ticker(total, enabled)`` is a context manager with ``tick(description)``; enabled, it draws a
rich progress bar on :data:`gripstate.console.console` (stderr), else it does nothing. Code
that does the work takes any ``Callable[[str], None]``.
"""

from __future__ import annotations

from types import TracebackType

__all__ = ["Ticker"]


class Ticker:
    """One progress bar of ``total`` steps; ``tick(text)`` advances it by one."""

    def __init__(self, total: int, enabled: bool = True, label: str = "evaluate") -> None:
        self.total, self.enabled, self.label = total, enabled, label
        self._bar = None
        self._task = None

    def __enter__(self) -> Ticker:
        if self.enabled:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            from gripstate.console import console

            self._bar = Progress(
                TextColumn(f"[bold]{self.label}[/] {{task.description}}"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TimeElapsedColumn(),
                console=console,
                transient=False,
            )
            self._bar.start()
            self._task = self._bar.add_task("", total=self.total)
        return self

    def tick(self, description: str = "") -> None:
        if self._bar is not None and self._task is not None:
            done = self._bar.tasks[0].completed + 1
            if done > self.total:  # a step the estimate left out (a figure drawn only when
                self.total = int(done)  # the estimators give a std): never "14/13"
            self._bar.update(self._task, advance=1, description=description, total=self.total)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._bar is not None:
            self._bar.stop()
