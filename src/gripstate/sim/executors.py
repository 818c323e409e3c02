"""Where grasps run: in this process, in local worker processes, or as Ray tasks.

:func:`run_grasps` yields each :class:`~gripstate.sim.experiment.GraspResult` as it finishes
(any order; callers put them in plan order by ``result.index``). A grasp's result depends only
on the configuration and its plan (:func:`~gripstate.sim.experiment.simulate_grasp` is pure), so
every executor gives the same data for the same seed.

* ``local``, 1 worker: in this process.
* ``local``, N workers: a process pool; at most ``2 N`` grasps are queued at once, and the
  workers die with this process (Linux ``PR_SET_PDEATHSIG``), so killing a run leaves no
  orphans.
* ``ray``: one Ray task per grasp (1 CPU each). With no ``address`` a local Ray is started on
  ``workers`` CPUs (no dashboard) and shut down afterwards; ``address`` connects to a running
  cluster, whose nodes need the same gripstate installed. Ray is an optional extra
  (``pip install 'gripstate[ray]'``), imported only when asked for; starting, joining and
  leaving Ray is :mod:`gripstate.ray_tasks`'s, shared with the cross-validation sweep.
"""

from __future__ import annotations

import concurrent.futures as cf
from collections.abc import Iterator
from typing import TYPE_CHECKING

from gripstate.hand import Hand
from gripstate.ray_tasks import EXECUTORS, import_ray
from gripstate.ray_tasks import check_executor as check_choice

if TYPE_CHECKING:
    from gripstate.sim.experiment import ExperimentConfig, GraspPlan, GraspResult

__all__ = ["EXECUTORS", "check_executor", "run_grasps"]


def _die_with_parent() -> None:
    """Pool initializer: end this worker when its parent dies (Linux; elsewhere a no-op).

    The worker gets SIGTERM with the default action (a forked worker would otherwise inherit
    the parent's Python handler and wait for bytecode to run it); Ctrl-C is left to the parent.
    """
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _call(args: tuple) -> GraspResult:
    return _grasp(*args)


def _grasp(config: ExperimentConfig, hand: Hand, plan: GraspPlan) -> GraspResult:
    from gripstate.sim.experiment import simulate_grasp

    return simulate_grasp(config, hand, plan)


def _local(
    config: ExperimentConfig, hand: Hand, plans: list[GraspPlan], workers: int
) -> Iterator[GraspResult]:
    if workers == 1 or len(plans) <= 1:
        for p in plans:
            yield _call((config, hand, p))
        return
    pool = cf.ProcessPoolExecutor(
        max_workers=min(workers, len(plans)), initializer=_die_with_parent
    )
    try:
        todo = iter(plans)
        running: set[cf.Future] = set()
        for p in todo:
            running.add(pool.submit(_call, (config, hand, p)))
            if len(running) >= 2 * workers:
                break
        while running:
            done, running = cf.wait(running, return_when=cf.FIRST_COMPLETED)
            for f in done:
                nxt = next(todo, None)
                if nxt is not None:
                    running.add(pool.submit(_call, (config, hand, nxt)))
                yield f.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _ray(
    config: ExperimentConfig,
    hand: Hand,
    plans: list[GraspPlan],
    workers: int,
    address: str | None,
) -> Iterator[GraspResult]:
    from gripstate.ray_tasks import cancel, ray_result, ray_session

    with ray_session(address, workers) as ray:
        task = ray.remote(num_cpus=1)(_grasp)  # top-level object refs are resolved
        cfg_ref, hand_ref = ray.put(config), ray.put(hand)
        window = 2 * max(1, int(ray.available_resources().get("CPU", workers)))
        todo = iter(plans)
        running = [task.remote(cfg_ref, hand_ref, p) for p in _take(todo, window)]
        try:
            while running:
                done, running = ray.wait(running, num_returns=1)
                running += [task.remote(cfg_ref, hand_ref, p) for p in _take(todo, len(done))]
                for ref in done:
                    yield ray_result(ray, ref)
        finally:
            cancel(ray, running)  # stopped early: a cluster's tasks do not outlive the run


def _take(it: Iterator, n: int) -> list:
    out = []
    for x in it:
        out.append(x)
        if len(out) >= n:
            break
    return out


def check_executor(executor: str, workers: int, address: str | None) -> None:
    """Refuse a bad executor choice before anything is simulated or written."""
    check_choice(executor, address, need_ray=False)
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers: expected an integer >= 1, got {workers!r}")
    if executor == "ray":
        import_ray()


def run_grasps(
    config: ExperimentConfig,
    hand: Hand,
    plans: list[GraspPlan],
    executor: str = "local",
    workers: int = 1,
    address: str | None = None,
) -> Iterator[GraspResult]:
    """Simulate ``plans``, yielding each result as it finishes (any order).

    Args:
        config: the experiment.
        hand: the simulated hand.
        plans: the grasps to run (see :func:`~gripstate.sim.experiment.plan_grasps`).
        executor: ``"local"`` or ``"ray"``.
        workers: local worker processes, or the CPUs of a local Ray.
        address: Ray cluster address (``ray`` only; None starts a local Ray).
    """
    check_executor(executor, workers, address)
    if not plans:
        return iter(())
    if executor == "ray":
        return _ray(config, hand, plans, workers, address)
    return _local(config, hand, plans, workers)
