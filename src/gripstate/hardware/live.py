"""The live loop: gripper motor positions + taxel contacts at 50 Hz -> any estimator -> sinks.

Each tick reads ``g (F,)`` (and the grasp mode gMOD) from a :class:`GripperSource` and
``c (F, S)`` from a :class:`ContactSource`, feeds ``Estimator.stream().step(g, c) -> q (F, J)``
(rad) and hands one record per sample to every **sink**::

    {"grasp": "live-000", "sample": 12, "tick": 12, "t": 0.24, "time": 1767225600.24,
     "late": false, "mode": "basic", "mode_ok": true, "estimator": "analytical",
     "g": {"A": 61.0, "B": 60.0, "C": 61.0},
     "c": {"A1": 0.0, "A2": 0.0, ...},
     "q": {"A1": 0.532, "A2": 0.0, "A3": -0.532, ...}}

* ``sample`` counts the samples of the grasp (the row in the recording); ``tick`` is the index
  on the loop's schedule since the session started (tick k is due at start + k / rate), so
  missing samples show as skipped ticks, never as filled-in values;
* ``t`` is seconds since the grasp started, ``time`` the PC's wall clock (Unix seconds) when
  the tick started; ``late`` is true when the tick started more than half a period after its
  schedule;
* ``mode`` is the gripper's grasp mode (gMOD: basic, pinch, wide, scissor; null when the source
  does not tell) and ``mode_ok`` whether the estimator was trained for it (its
  ``grasp_modes``; every estimator so far is for the basic mode). Outside those modes the
  estimate is wrong (the joints couple differently), so by default ``q`` is withheld (all
  null) on such samples; ``LiveConfig.mode_policy = "flag"`` publishes it flagged, ``"stop"``
  ends the session with an error;
* ``q`` keys are ``<finger><joint>`` (the dataset's ``q_`` column names without the prefix);
  a NaN estimate is written as ``null``.

Sinks: anything with ``write(record: dict) -> None`` and ``close() -> None`` (optionally
``event(info: dict)`` for session events such as a device lost and reconnected).
:func:`run_live` calls ``write`` once per sample, in the order given, and never closes them:
the caller owns them. Built in: :class:`JsonLinesSink` (stdout or a file, flushed per line),
:class:`~gripstate.hardware.recording.RecordingJournal` (``--record``: an append-only
journal, fsynced every second, made into a dataset at the end) and
:class:`~gripstate.hardware.recording.LiveRecorder` (in memory, for tests). ROS outputs plug
in the same way.

Grasps: the first sample starts grasp 0. The estimator keeps running through partial openings,
holds and re-closes (a whole grasp cycle is one grasp). A new grasp starts only when the hand is
back fully open (every ``g <= hand.motor_open + open_margin_counts``) after having closed past
that *and* no contact reads more than ``contact_zero`` (nothing touches the fingers any more), or
when the user asks for it (:meth:`GraspSegmenter.request_reset`; ``gripstate live`` does on
SIGUSR1, :func:`signal_requests_reset`), at the next tick whatever the hand does; at each grasp
start the estimator stream is reset and the taxels are zeroed, as the seed paper zeroes at the
beginning of each grasp. The first sample of a grasp the user started carries
``"reset": SOURCE`` (e.g. ``"SIGUSR1"``) and the sinks that take events (the recording) get
``{"reset": {"source": ..., "grasp": ..., "tick": ..., "time": ...}}``.

Lost devices: an I/O error of the gripper or the taxel board (their messages name the device
and the operation) does not end the session at once: the loop retries the device's
``reconnect()`` with a backoff doubling from ``reconnect_initial_s`` to
``reconnect_max_delay_s`` for up to ``reconnect_give_up_s``, then resumes on the schedule. The
ticks in between are missing samples (counted, reported in :class:`LiveSummary` and recorded
as a gap), never filled in; the estimator keeps its state across the gap.

The loop takes its clocks and sleep as arguments, so tests drive it with a fake clock and no
real waiting. It only reads the gripper; commanding it is the user's business (a ROS driver,
``gripstate gripper move``, ...).
"""

from __future__ import annotations

import contextlib
import gc
import json
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol, TextIO

import numpy as np

from gripstate.estimators.base import Estimator
from gripstate.hand import Hand
from gripstate.hardware.recording import LiveRecorder, estimate_columns
from gripstate.hardware.robotiq import GripperConnectionError
from gripstate.hardware.taxels import TaxelConnectionError
from gripstate.provenance import versions as _versions

__all__ = [
    "GripperSource",
    "ContactSource",
    "Sink",
    "JsonLinesSink",
    "RobotiqSource",
    "NoContacts",
    "LiveConfig",
    "LiveSummary",
    "LiveModeError",
    "Gap",
    "TickStats",
    "LiveRecorder",
    "GraspSegmenter",
    "signal_requests_reset",
    "GRASP_MODES",
    "estimator_grasp_modes",
    "sample_record",
    "run_live",
    "estimate_columns",
    "ROS_FINGER_NAMES",
    "ros_joint_names",
]

#: ``provenance["generator"]`` of a recording (what ``--overwrite`` may replace).
GENERATOR = "gripstate live"

#: gripstate finger -> finger name in the ROS-Industrial robotiq URDF (robotiq-3f.md).
ROS_FINGER_NAMES = {"A": "finger_middle", "B": "finger_1", "C": "finger_2"}
#: gMOD values by name (Robotiq 3F manual, section 4.5).
GRASP_MODES = ("basic", "pinch", "wide", "scissor")
MODE_POLICIES = ("withhold", "flag", "stop")
RECONNECTABLE = (GripperConnectionError, TaxelConnectionError)


class GripperSource(Protocol):
    """Where motor positions come from.

    A source may also have ``mode: str | None`` (the grasp mode seen by the last read; None =
    unknown) and ``reconnect()`` (called after a :class:`GripperConnectionError`).
    """

    def read_positions(self) -> np.ndarray:
        """(F,) motor positions, register counts 0..255, in ``hand.finger_names`` order."""
        ...


class ContactSource(Protocol):
    """Where contact readings come from (may also have ``reconnect()``, called after a
    :class:`~gripstate.hardware.taxels.TaxelConnectionError`)."""

    def zero(self) -> None:
        """Take the current raw readings as the zero of a new grasp."""
        ...

    def read(self) -> np.ndarray:
        """(F, S) zeroed, normalised contact readings in [0, 1]."""
        ...


class Sink(Protocol):
    """Where sample records go (see the module docstring). A sink that writes the record as
    one JSON line may also have ``write_line(line)``: the loop then serialises each sample
    once (``json.dumps(record) + "\\n"``) for all such sinks and calls that instead."""

    def write(self, record: dict[str, Any]) -> None: ...

    def close(self) -> None: ...


class JsonLinesSink:
    """One JSON line per sample to a text stream, flushed per line (pipe-friendly).

    ``close()`` flushes; it closes the stream only when ``owns`` (not stdout).
    """

    def __init__(self, stream: TextIO, owns: bool = False) -> None:
        self.stream = stream
        self.owns = owns

    def write(self, record: dict[str, Any]) -> None:
        self.write_line(json.dumps(record) + "\n")

    def write_line(self, line: str) -> None:
        """One sample already serialised (``json.dumps(record) + "\\n"``): the live loop makes
        the line once for every sink that takes lines."""
        self.stream.write(line)
        self.stream.flush()

    def close(self) -> None:
        self.stream.flush()
        if self.owns:
            self.stream.close()


class RobotiqSource:
    """Motor positions (and grasp mode) of a connected
    :class:`~gripstate.hardware.robotiq.RobotiqGripper`, one status read per tick.

    The hand's finger names must be Robotiq finger names (A, B, C); the order follows the hand.
    """

    def __init__(self, gripper: Any, hand: Hand) -> None:
        unknown = [f for f in hand.finger_names if f not in ("A", "B", "C")]
        if unknown:
            raise ValueError(
                f"hand {hand.name!r}: fingers {unknown} are not Robotiq fingers A, B, C"
            )
        self.gripper = gripper
        self.names = hand.finger_names
        self.mode: str | None = None

    def read_positions(self) -> np.ndarray:
        fast = getattr(self.gripper, "positions_and_mode", None)
        if fast is not None:  # RobotiqGripper: one read, only gPO and gMOD decoded
            positions, mode = fast(self.names)
        else:  # any other gripper object with a typed status()
            status = self.gripper.status()
            positions, mode = status.positions(self.names), getattr(status, "mode", None)
        self.mode = mode.name.lower() if mode is not None else None
        return np.asarray(positions, dtype=np.float64)

    def reconnect(self) -> None:
        self.gripper.reconnect()


class NoContacts:
    """No taxel board: every reading is 0 (estimators then see a free-closing hand)."""

    def __init__(self, hand: Hand) -> None:
        self.shape = (hand.n_fingers, hand.n_sensors)

    def zero(self) -> None:
        pass

    def read(self) -> np.ndarray:
        return np.zeros(self.shape)


@dataclass
class LiveConfig:
    """Settings of a live session (saved in the recording's provenance).

    Attributes:
        rate_hz: loop rate (the taxel board and the seed paper run at 50 Hz).
        duration_s: stop after this many seconds (None = until interrupted).
        max_samples: stop after this many samples (None = no limit).
        open_margin_counts: the hand counts as fully open when every g is at most
            ``hand.motor_open + open_margin_counts``.
        segment_grasps: start a new grasp each time the hand comes back open.
        object_name: stored in the recording's ``object`` column.
        grasp_prefix: grasp ids are ``<prefix>-000``, ``<prefix>-001``, ...
        mode_policy: outside the estimator's grasp modes: ``"withhold"`` (q null, flagged),
            ``"flag"`` (q published, flagged) or ``"stop"`` (end with :class:`LiveModeError`).
        reconnect_give_up_s: how long a lost device is retried before the session ends
            (0 = end at the first I/O error).
        reconnect_initial_s, reconnect_max_delay_s: the retry backoff (doubling), seconds.
    """

    rate_hz: float = 50.0
    duration_s: float | None = None
    max_samples: int | None = None
    open_margin_counts: float = 10.0
    segment_grasps: bool = True
    object_name: str = "unknown"
    grasp_prefix: str = "live"
    mode_policy: str = "withhold"
    reconnect_give_up_s: float = 30.0
    reconnect_initial_s: float = 0.05
    reconnect_max_delay_s: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.rate_hz, int | float) and 0 < self.rate_hz <= 1000):
            raise ValueError(f"rate_hz {self.rate_hz!r}: expected a rate in (0, 1000] Hz")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ValueError(f"duration_s {self.duration_s!r}: expected a positive duration")
        if self.max_samples is not None and self.max_samples < 1:
            raise ValueError(f"max_samples {self.max_samples!r}: expected at least 1")
        if not self.open_margin_counts >= 0:
            raise ValueError("open_margin_counts: expected a non-negative number of counts")
        if not self.object_name or not self.grasp_prefix:
            raise ValueError("object_name and grasp_prefix must be non-empty")
        if self.mode_policy not in MODE_POLICIES:
            raise ValueError(f"mode_policy {self.mode_policy!r}: expected one of {MODE_POLICIES}")
        if not self.reconnect_give_up_s >= 0:
            raise ValueError("reconnect_give_up_s: expected a non-negative number of seconds")
        if not 0 < self.reconnect_initial_s <= self.reconnect_max_delay_s:
            raise ValueError(
                "expected 0 < reconnect_initial_s <= reconnect_max_delay_s, got "
                f"{self.reconnect_initial_s}, {self.reconnect_max_delay_s}"
            )


class LiveModeError(RuntimeError):
    """The gripper is in a grasp mode the estimator was not trained for (mode_policy stop)."""


class TickStats:
    """Percentiles of durations in constant memory: a log-spaced histogram, 1 us .. 100 s,
    48 bins per decade (each bin about 5 % wide; percentiles are bin centres)."""

    LO_S, DECADES, PER_DECADE = 1e-6, 8, 48

    def __init__(self) -> None:
        self.counts = np.zeros(self.DECADES * self.PER_DECADE + 2, dtype=np.int64)
        self.n = 0
        self.max_s = 0.0

    def add(self, seconds: float) -> None:
        x = math.log10(max(seconds, 1e-12) / self.LO_S) * self.PER_DECADE
        i = 0 if x < 0 else min(int(x) + 1, len(self.counts) - 1)
        self.counts[i] += 1
        self.n += 1
        self.max_s = max(self.max_s, seconds)

    def percentile(self, p: float) -> float:
        """Approximate ``p``-th percentile (0..100) in seconds; NaN when empty."""
        if self.n == 0:
            return math.nan
        i = int(np.searchsorted(np.cumsum(self.counts), math.ceil(p / 100 * self.n)))
        if i == 0:
            return self.LO_S
        return self.LO_S * 10 ** ((i - 0.5) / self.PER_DECADE)

    def summary(self) -> dict[str, float]:
        """``{"p50_ms", "p99_ms", "max_ms"}``."""
        return {
            "p50_ms": self.percentile(50) * 1e3,
            "p99_ms": self.percentile(99) * 1e3,
            "max_ms": self.max_s * 1e3,
        }


@dataclass
class Gap:
    """A device lost and found again (or given up): the ticks in between have no sample."""

    device: str  # "gripper" or "taxels"
    error: str  # the first error, naming the device and the operation
    tick: int  # the first tick without a sample
    missing: int = 0  # ticks without a sample
    duration_s: float = 0.0
    recovered: bool = False


@dataclass
class LiveSummary:
    """What a session did.

    ``overruns`` counts ticks that ended after the next tick was due; ``late`` ticks that
    started more than half a period after their schedule; ``missing`` ticks of the schedule
    without a sample (a lost device, or the loop fell more than a period behind and skipped).
    ``tick``, ``estimator`` and ``io`` time each tick's whole work, the estimator's step and
    the sources' reads.
    """

    samples: int = 0
    grasps: int = 0
    overruns: int = 0
    late: int = 0
    missing: int = 0
    skipped: int = 0
    mode_flagged: int = 0
    gaps: list[Gap] = field(default_factory=list)
    elapsed_s: float = 0.0
    interrupted: bool = False
    tick: TickStats = field(default_factory=TickStats)
    estimator: TickStats = field(default_factory=TickStats)
    io: TickStats = field(default_factory=TickStats)

    def timing(self) -> str:
        """One line: tick / estimator / I/O p50 and p99 in ms."""
        parts = []
        for name in ("tick", "estimator", "io"):
            s = getattr(self, name).summary()
            parts.append(f"{name} p50 {s['p50_ms']:.3f} / p99 {s['p99_ms']:.3f} ms")
        return ", ".join(parts)


class GraspSegmenter:
    """Says when a new grasp starts (the estimator is reset): the hand is back fully open after
    having closed and nothing touches it, or the user asked for a reset.

    Partial openings and re-closes do not start a new grasp: the estimator's state carries
    through the whole cycle.

    Args:
        open_g: the hand is fully open when every g is at most this, counts.
        contact_zero: contacts count as zero when every reading is at most this (only checked
            when :meth:`update` is given the readings).
    """

    def __init__(self, open_g: float, contact_zero: float = 0.05) -> None:
        self.open_g = open_g
        self.contact_zero = contact_zero
        self._closed = False
        self._requested: str | None = None

    def request_reset(self, source: str = "user") -> None:
        """Start a new grasp at the next sample, whatever the hand does (the user says so).

        Safe to call from a signal handler (it only sets an attribute).

        Args:
            source: who asked, recorded with the new grasp (e.g. ``"SIGUSR1"``).
        """
        self._requested = source

    @property
    def requested(self) -> str | None:
        """The source of a reset requested for the next sample (None: none pending)."""
        return self._requested

    def update(self, g: np.ndarray, c: np.ndarray | None = None) -> bool:
        """Feed one sample ``g (F,)`` (and optionally its contacts ``c (F, S)`` in [0, 1]);
        True when it starts a new grasp."""
        if self._requested is not None:
            self._requested = None
            self._closed = not bool(np.all(g <= self.open_g))
            return True
        if np.all(g <= self.open_g):
            released = c is None or bool(np.all(np.asarray(c) <= self.contact_zero))
            if self._closed and released:
                self._closed = False
                return True
        else:
            self._closed = True
        return False


@contextlib.contextmanager
def signal_requests_reset(segmenter: GraspSegmenter, name: str = "SIGUSR1") -> Iterator[bool]:
    """While inside, the signal ``name`` (default SIGUSR1) asks ``segmenter`` for a new grasp
    at the next tick (``kill -USR1 PID``); the previous handler is restored afterwards.

    POSIX only: where the platform has no such signal (Windows), or off the main thread (Python
    installs handlers only there), nothing is installed.

    Yields:
        whether the handler was installed.
    """
    import signal
    import threading

    signum = getattr(signal, name, None)
    if signum is None or threading.current_thread() is not threading.main_thread():
        yield False
        return

    def handler(_signum: int, _frame: object) -> None:
        segmenter.request_reset(name)

    previous = signal.signal(signum, handler)
    try:
        yield True
    finally:
        signal.signal(signum, previous)


def ros_joint_names(hand: Hand, prefix: str = "") -> dict[str, str]:
    """JSON ``q`` key -> ROS URDF joint name, e.g. ``"A3" -> "finger_middle_joint_3"``.

    Only the names; the angle map is :mod:`gripstate.ros.conventions` (docs/ros.md).
    ``prefix`` is the URDF's joint prefix (e.g. ``"l_"``).
    """
    unknown = [f for f in hand.finger_names if f not in ROS_FINGER_NAMES]
    if unknown:
        raise ValueError(f"hand {hand.name!r}: no ROS names for fingers {unknown}")
    return {
        f"{f.name}{j.name}": f"{prefix}{ROS_FINGER_NAMES[f.name]}_joint_{j.name}"
        for f in hand.fingers
        for j in f.joints
    }


def _num(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def estimator_grasp_modes(estimator: Estimator) -> tuple[str, ...]:
    """The grasp modes an estimator was made for (its ``grasp_modes``; default basic: the
    Franchi & Hauser model and every dataset so far are for the basic mode)."""
    modes = tuple(getattr(estimator, "grasp_modes", ("basic",)) or ("basic",))
    unknown = [m for m in modes if m not in GRASP_MODES]
    if unknown:
        raise ValueError(f"estimator {estimator.name!r}: unknown grasp modes {unknown}")
    return modes


def sample_record(
    hand: Hand,
    grasp: str,
    sample: int,
    t: float,
    g: np.ndarray,
    c: np.ndarray,
    q: np.ndarray | None,
    estimator: str,
    *,
    tick: int | None = None,
    wall_time: float | None = None,
    late: bool = False,
    mode: str | None = None,
    mode_ok: bool | None = None,
) -> dict[str, Any]:
    """The JSON object of one sample (see the module docstring); NaN -> None, ``q=None``
    (withheld) -> every joint None."""
    return {
        "grasp": grasp,
        "sample": sample,
        "tick": sample if tick is None else tick,
        "t": round(float(t), 6),
        "time": None if wall_time is None else round(float(wall_time), 6),
        "late": bool(late),
        "mode": mode,
        "mode_ok": mode_ok,
        "estimator": estimator,
        "g": {f: _num(g[i]) for i, f in enumerate(hand.finger_names)},
        "c": {
            f"{f.name}{s}": _num(c[i, k])
            for i, f in enumerate(hand.fingers)
            for k, s in enumerate(f.sensors)
        },
        "q": joint_values(hand, q),
    }


def joint_values(hand: Hand, q: np.ndarray | None) -> dict[str, float | None]:
    """``q (F, J)`` rad as the JSON lines' joint object ``{"A1": ..., ...}``; None = withheld."""
    return {
        f"{f.name}{j.name}": None if q is None else _num(q[i, k])
        for i, f in enumerate(hand.fingers)
        for k, j in enumerate(f.joints)
    }


def versions() -> dict[str, str]:
    """Versions of what a live session depends on (stored in recordings)."""
    return _versions(("gripstate", "numpy", "pandas", "pymodbus", "pyserial", "numba"))


def _device_of(error: BaseException) -> str:
    return "gripper" if isinstance(error, GripperConnectionError) else "taxels"


def run_live(
    gripper: GripperSource,
    contacts: ContactSource,
    estimator: Estimator,
    config: LiveConfig | None = None,
    sink: TextIO | None = None,
    recorder: Sink | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    on_sample: Callable[[dict[str, Any]], None] | None = None,
    sinks: Sequence[Sink] = (),
    wall_clock: Callable[[], float] = time.time,
    on_gap: Callable[[Gap], None] | None = None,
    segmenter: GraspSegmenter | None = None,
) -> LiveSummary:
    """Run the live loop until ``duration_s`` / ``max_samples`` / Ctrl-C (KeyboardInterrupt).

    Args:
        gripper, contacts: the sources (real, simulated or fakes).
        estimator: any estimator; its ``stream()`` is stepped once per sample.
        config: rate, limits, grasp segmentation, mode policy, reconnect backoff.
        sink: a text stream for JSON lines (shorthand for a :class:`JsonLinesSink`).
        recorder: one more sink (shorthand; e.g. a :class:`LiveRecorder`).
        clock, sleep: time source (s, monotonic) and sleep; inject fakes in tests.
        on_sample: called with each sample's record (e.g. a progress display).
        sinks: the sinks every record is written to (after ``sink`` and ``recorder``).
        wall_clock: Unix seconds for the records' ``time``.
        on_gap: called when a lost device is back (or given up), with the :class:`Gap`.
        segmenter: the grasp segmenter (default: fully open with ``open_margin_counts`` and
            zero contacts); keep a reference to call its ``request_reset()`` from elsewhere
            (e.g. :func:`signal_requests_reset`). A requested reset happens even with
            ``segment_grasps=False``.
    Returns:
        a :class:`LiveSummary`; Ctrl-C ends the loop cleanly with ``interrupted=True``.
    Raises:
        GripperConnectionError, TaxelConnectionError: a device stayed lost for
            ``reconnect_give_up_s``.
        LiveModeError: ``mode_policy="stop"`` and the gripper is outside the estimator's modes.
    """
    config = config or LiveConfig()
    hand = estimator.hand
    modes = estimator_grasp_modes(estimator)
    out: list[Sink] = []
    if sink is not None:
        out.append(JsonLinesSink(sink))
    if recorder is not None:
        out.append(recorder)
    out.extend(sinks)
    events = [s for s in out if hasattr(s, "event")]
    stream = estimator.stream()
    if segmenter is None:
        segmenter = GraspSegmenter(hand.motor_open + config.open_margin_counts)
    period = 1.0 / config.rate_hz
    eps = 1e-6 * period  # float slack so that 1 s at 50 Hz is 50 samples, not 51
    summary = LiveSummary()
    # what exists now (modules, the estimator, the sources) is frozen out of the garbage
    # collector for the loop, so that a full collection during it scans only what the loop
    # made instead of every object torch and the imports left behind (a multi-millisecond
    # pause at a tick otherwise); undone when the loop ends
    gc.collect()
    gc.freeze()  # before the clock starts: the first tick is on time
    start = clock()
    tick = 0  # tick k is due at start + k * period
    grasp_start = start
    grasp = ""
    sample = 0
    pending_grasp = False
    reset_by: str | None = None  # who asked for the grasp about to start (None: the hand)
    c_last: np.ndarray | None = None

    def announce(gap: Gap) -> None:
        """Pass a gap (recovered or given up) to ``on_gap`` and to the sinks taking events."""
        if on_gap is not None:
            on_gap(gap)
        for s in events:
            s.event({"gap": asdict(gap)})

    def recover(error: BaseException, lost_tick: int) -> int:
        """Reconnect the device behind ``error`` with backoff; returns the next tick."""
        gap = Gap(_device_of(error), str(error), lost_tick)
        source: Any = gripper if gap.device == "gripper" else contacts
        lost_at = clock()
        delay = config.reconnect_initial_s
        while True:
            if config.duration_s is not None and clock() - start + delay >= config.duration_s:
                break  # the session ends during the outage: the rest of it is missing
            gave_up = not hasattr(source, "reconnect") or (
                clock() - lost_at + delay > config.reconnect_give_up_s
            )
            if gave_up:
                gap.duration_s = clock() - lost_at
                summary.gaps.append(gap)
                announce(gap)
                raise error
            sleep(delay)
            try:
                source.reconnect()
                break
            except RECONNECTABLE as e:
                error = e
                delay = min(2 * delay, config.reconnect_max_delay_s)
        now = clock()
        nxt = max(lost_tick + 1, math.ceil((now - start) / period - 1e-9))
        if config.duration_s is not None:
            nxt = min(nxt, math.ceil(config.duration_s * config.rate_hz - 1e-6))
        gap.missing = max(1, nxt - lost_tick)
        nxt = lost_tick + gap.missing
        gap.duration_s = now - lost_at
        gap.recovered = config.duration_s is None or now - start < config.duration_s
        summary.missing += gap.missing
        if len(summary.gaps) < 1000:
            summary.gaps.append(gap)
        announce(gap)
        return nxt

    try:
        while True:
            due = start + tick * period
            delay = due - clock()
            if delay > 0:
                sleep(delay)
            now = clock()
            if config.duration_s is not None and now - start >= config.duration_s - eps:
                break
            if config.max_samples is not None and summary.samples >= config.max_samples:
                break
            late = now - due > 0.5 * period
            wall = wall_clock()
            try:
                g = np.asarray(gripper.read_positions(), dtype=np.float64)
                # the reset rule sees this g and the contacts of the sample before (read once a
                # tick): a new grasp only when the hand is fully open and nothing touches it
                requested = segmenter.requested  # the user's reset counts without segmenting
                started = segmenter.update(g, c_last)
                reset_by = requested or (None if started else reset_by)
                new_grasp = (started and (config.segment_grasps or requested is not None)) or (
                    pending_grasp
                )
                pending_grasp = new_grasp  # kept if the taxels fail before the sample is made
                if summary.samples == 0 or new_grasp:
                    contacts.zero()
                c = np.asarray(contacts.read(), dtype=np.float64)
                c_last = c
                pending_grasp = False
            except RECONNECTABLE as e:
                if config.reconnect_give_up_s <= 0:
                    raise
                tick = recover(e, tick)
                continue
            t_io = clock()
            if summary.samples == 0 or new_grasp:
                stream.reset()
                grasp = f"{config.grasp_prefix}-{summary.grasps:03d}"
                summary.grasps += 1
                grasp_start = now
                sample = 0
            q = np.asarray(stream.step(g, c), dtype=np.float64)  # (F, J) rad
            t_est = clock()
            mode = getattr(gripper, "mode", None)
            mode_ok = None if mode is None else mode in modes
            if mode_ok is False:
                summary.mode_flagged += 1
                if config.mode_policy == "stop":
                    raise LiveModeError(
                        f"the gripper is in {mode} mode; estimator {estimator.name!r} was made "
                        f"for {list(modes)} (its angles would be wrong): switch the mode with "
                        "`gripstate gripper activate --mode basic`, or use --mode-policy "
                        "withhold|flag"
                    )
            published = None if (mode_ok is False and config.mode_policy == "withhold") else q
            record = sample_record(
                hand,
                grasp,
                sample,
                now - grasp_start,
                g,
                c,
                published,
                estimator.name,
                tick=tick,
                wall_time=wall,
                late=late,
                mode=mode,
                mode_ok=mode_ok,
            )
            std = getattr(stream, "last_std", None)  # (F, J) rad, networks with uncertainty
            if std is not None and published is not None:
                record["q_std"] = joint_values(hand, std)
            if reset_by is not None and sample == 0:  # the user started this grasp
                record["reset"] = reset_by
                for s in events:
                    s.event({"reset": {"source": reset_by, "grasp": grasp, "tick": tick,
                                       "time": record["time"]}})  # fmt: skip
                reset_by = None
            line = None  # the sample's JSON line, made once for every sink that takes lines
            for s in out:
                write_line = getattr(s, "write_line", None)
                if write_line is None:
                    s.write(record)
                    continue
                if line is None:
                    line = json.dumps(record) + "\n"
                write_line(line)
            if on_sample is not None:
                on_sample(record)
            summary.samples += 1
            summary.late += late
            sample += 1
            end = clock()
            summary.io.add(t_io - now)
            summary.estimator.add(t_est - t_io)
            summary.tick.add(end - now)
            tick += 1
            behind = end - (start + tick * period)
            if behind >= 0:
                summary.overruns += 1
                if behind > period:  # more than a tick behind: skip ahead, do not burst
                    skip = math.floor(behind / period)
                    summary.skipped += skip
                    summary.missing += skip
                    tick += skip
    except KeyboardInterrupt:
        summary.interrupted = True
    finally:
        gc.unfreeze()
    summary.elapsed_s = clock() - start
    return summary


def live_provenance(
    estimator: Estimator, config: LiveConfig, sources: dict[str, str]
) -> dict[str, Any]:
    """Provenance stored in a recording: what ran, with which settings and versions."""
    return {
        "generator": GENERATOR,
        "started_at_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "sources": sources,
        "estimator": estimator.describe(),
        # a network's stream backend (numba or numpy: equal to float32 rounding), else None
        "stream_backend": getattr(estimator, "stream_backend", None),
        "config": asdict(config),
        "versions": versions(),
        "ground_truth": "none (q_* are NaN); the live estimate is in qhat_*",
    }
