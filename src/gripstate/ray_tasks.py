"""Ray, shared by every command that can run its jobs as Ray tasks (``--executor ray``).

The simulator (:mod:`gripstate.sim.executors`) and the cross-validation sweep
(:mod:`gripstate.crossval`) both use it: the choice of executor is checked with
:func:`check_executor`, Ray is started or joined with :func:`ray_session` (and shut down again
only if it was started here), and a task's result is read with :func:`ray_result`, which hands
back a task's ``ValueError`` (bad input) as itself rather than wrapped in Ray's error.

Ray is an optional extra (``pip install 'gripstate[ray]'``): it is imported only here, and only
when asked for; without it every entry point raises one ``ValueError`` (:data:`RAY_MISSING`).
A cluster address may hold a password (``ray://user:secret@head:10001``): every message that
quotes it goes through :func:`gripstate.redact.redact`. A neutral module: the library and the
CLI both use it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator
from types import ModuleType
from typing import Any

from gripstate.redact import redact

__all__ = [
    "EXECUTORS",
    "RAY_MISSING",
    "check_executor",
    "cancel",
    "import_ray",
    "largest_node_cpus",
    "ray_result",
    "ray_session",
    "where",
]

EXECUTORS = ("local", "ray")

RAY_MISSING = "--executor ray: Ray is not installed here (pip install 'gripstate[ray]')"


def import_ray() -> ModuleType:
    """The ``ray`` module, or ``ValueError(RAY_MISSING)`` where it is not installed."""
    try:
        import ray
    except ImportError:
        raise ValueError(RAY_MISSING) from None
    return ray


def check_executor(executor: str, address: str | None, need_ray: bool = True) -> None:
    """Refuse a bad executor choice before anything runs or is written.

    Args:
        executor: ``"local"`` or ``"ray"``.
        address: a Ray cluster address (only with ``"ray"``; None: a local Ray).
        need_ray: also check that Ray can be imported (``"ray"`` only).
    Raises:
        ValueError: an unknown executor, an address without ``"ray"``, or Ray missing.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"--executor: expected one of {EXECUTORS}, got {executor!r}")
    if address is not None and not isinstance(address, str):
        raise ValueError(f"--address: expected a string, got {type(address).__name__}")
    if address and executor != "ray":
        raise ValueError("--address: only with --executor ray")
    if executor == "ray" and need_ray:
        import_ray()


def where(address: str | None) -> str:
    """Where the tasks run, for messages (the address's password masked)."""
    return f"the Ray cluster at {redact(address)}" if address else "a local Ray"


@contextlib.contextmanager
def ray_session(address: str | None, num_cpus: int) -> Iterator[ModuleType]:
    """Ray, initialised for the duration of the ``with`` block; yields the ``ray`` module.

    An already initialised Ray (a test's, a notebook's) is used as it is and left running.
    Otherwise ``address`` connects to a running cluster, and None starts a local Ray on
    ``num_cpus`` CPUs (no dashboard, workers' output not echoed, Ray's own log at warnings
    only); either is shut down when the block ends, which also ends its running tasks.

    Raises:
        ValueError: Ray is not installed, or it could not be started or reached (the message
            names the address with its password masked).
    """
    import logging

    ray = import_ray()
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "logging_level": logging.WARNING,
        }
        try:
            if address:
                ray.init(address=address, **kwargs)
            else:
                ray.init(num_cpus=max(1, int(num_cpus)), **kwargs)
        except Exception as e:  # connection refused, a timeout, a malformed address, ...
            with contextlib.suppress(Exception):
                ray.shutdown()
            what = f"cannot connect to {where(address)}" if address else "cannot start Ray"
            raise ValueError(redact(f"--executor ray: {what}: {type(e).__name__}: {e}")) from None
        started = True
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def ray_result(ray: ModuleType, ref: Any) -> Any:
    """``ray.get(ref)``; a task that raised ``ValueError`` (bad input) raises it here as is."""
    from ray.exceptions import RayTaskError

    try:
        return ray.get(ref)
    except RayTaskError as e:
        cause = getattr(e, "cause", None)
        if isinstance(cause, ValueError):
            raise cause from None
        raise


def cancel(ray: ModuleType, refs: Iterable[Any]) -> None:
    """Cancel tasks that are still queued or running (best effort: errors are ignored)."""
    for ref in refs:
        with contextlib.suppress(Exception):
            ray.cancel(ref, force=True)


def largest_node_cpus(ray: ModuleType) -> float:
    """The CPUs of the largest live node: a task asking for more never starts."""
    cpus = [n.get("Resources", {}).get("CPU", 0.0) for n in ray.nodes() if n.get("Alive")]
    return max(cpus, default=0.0)
