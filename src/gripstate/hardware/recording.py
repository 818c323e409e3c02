"""Live recordings that survive: an append-only journal, turned into a dataset at the end.

``gripstate live --record PATH`` never holds the session in memory. :class:`RecordingJournal`
appends every sample's record (the JSON object of :func:`gripstate.hardware.live.sample_record`)
as one line to ``PATH.journal.jsonl`` beside the destination, flushed to the operating system
at once (a killed process loses nothing written) and ``fsync``-ed at least every
``sync_every_s`` (power loss loses at most that much). The first line is a header: the hand,
the rate, the object, the provenance. When the session ends, :func:`finalise_journal` converts
the journal into a gripstate dataset at ``PATH`` (written atomically) and deletes the journal.
After a SIGKILL or a power cut the journal is still there: ``gripstate live-recover JOURNAL``
(:func:`finalise_journal` again) turns it into the dataset; a last line cut in half is dropped.

Dataset columns: ``g_*``, ``c_*`` as measured, ``q_*`` NaN (no ground truth live), the estimate
in ``qhat_*`` (NaN where it was withheld, e.g. outside the estimator's grasp modes), and per
sample ``tick`` (index on the loop's schedule), ``wall_time`` (Unix s), ``late`` (started more
than half a period after its schedule), ``mode`` (gMOD, "" when unknown) and ``mode_ok``.
Missing samples (ticks without a sample: I/O lost, or the loop fell behind) are never filled
in: they are absent rows, counted in the provenance's ``recording`` block with the gaps.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from array import array
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gripstate.dataset.schema import (
    DEFAULT_UNITS,
    DatasetError,
    DatasetMetadata,
    check_header_rate,
    check_header_version,
    estimate_columns,
)
from gripstate.hand import Hand
from gripstate.provenance import json_default

__all__ = [
    "JOURNAL_FORMAT",
    "JOURNAL_SUFFIX",
    "RecordingJournal",
    "LiveRecorder",
    "FinalisedRecording",
    "journal_path",
    "estimate_columns",
    "finalise_journal",
    "records_frame",
]

JOURNAL_FORMAT = "gripstate-live-journal"
JOURNAL_VERSION = 1
JOURNAL_SUFFIX = ".journal.jsonl"
MAX_GAPS_LISTED = 200  # the provenance lists the first gaps; the counts cover all of them
EXTRA_COLUMNS = ("tick", "wall_time", "late", "mode", "mode_ok")


def journal_path(record_path: str | os.PathLike[str]) -> Path:
    """Where the journal of a recording to ``record_path`` lives: ``PATH.journal.jsonl``."""
    p = Path(record_path)
    return p.with_name(p.name + JOURNAL_SUFFIX)


def _nan(v: Any) -> float:
    return math.nan if v is None else float(v)


def _f64(a: array) -> np.ndarray:
    return np.frombuffer(a, dtype=np.float64).copy()


class _Columns:
    """Builds the table column by column from records, 8 bytes per value (an hour at 50 Hz,
    180,000 samples, is about 35 MB here, never the ~2 KB per record of parsed JSON)."""

    def __init__(self, hand: Hand) -> None:
        self.hand = hand
        self.g_keys = list(hand.finger_names)
        self.c_keys = [c.removeprefix("c_") for c in hand.c_columns]
        self.q_keys = [c.removeprefix("q_") for c in hand.q_columns]
        self.grasps: list[str] = []
        self._names: dict[str, str] = {}
        self.num = {k: array("d") for k in ("t", "wall_time")}
        self.g = [array("d") for _ in self.g_keys]
        self.c = [array("d") for _ in self.c_keys]
        self.q = [array("d") for _ in self.q_keys]
        self.tick = array("q")
        self.late = array("b")
        self.mode_ok = array("b")
        self.modes: list[str] = []

    def add(self, r: dict[str, Any]) -> None:
        grasp = str(r["grasp"])
        self.grasps.append(self._names.setdefault(grasp, grasp))
        self.num["t"].append(float(r["t"]))
        self.num["wall_time"].append(_nan(r.get("time")))
        for col, k in zip(self.g, self.g_keys, strict=True):
            col.append(_nan(r["g"][k]))
        for col, k in zip(self.c, self.c_keys, strict=True):
            col.append(_nan(r["c"][k]))
        for col, k in zip(self.q, self.q_keys, strict=True):
            col.append(_nan(r["q"][k]))
        self.tick.append(int(r.get("tick", len(self.tick))))
        self.late.append(bool(r.get("late", False)))
        self.mode_ok.append(r.get("mode_ok") is not False)
        mode = r.get("mode") or ""
        self.modes.append(self._names.setdefault(mode, mode))

    def __len__(self) -> int:
        return len(self.grasps)

    def frame(self, object_name: str) -> pd.DataFrame:
        h = self.hand
        cols: dict[str, Any] = {
            "grasp": self.grasps,
            "object": [object_name] * len(self),
            "t": _f64(self.num["t"]),
        }
        for names, arrays in ((h.g_columns, self.g), (h.c_columns, self.c)):
            cols.update({c: _f64(a) for c, a in zip(names, arrays, strict=True)})
        cols.update({c: np.full(len(self), np.nan) for c in h.q_columns})  # no ground truth
        cols.update({c: _f64(a) for c, a in zip(estimate_columns(h), self.q, strict=True)})
        cols["tick"] = np.frombuffer(self.tick, dtype=np.int64).copy()
        cols["wall_time"] = _f64(self.num["wall_time"])
        cols["late"] = np.frombuffer(self.late, dtype=np.int8).astype(bool)
        cols["mode"] = self.modes
        cols["mode_ok"] = np.frombuffer(self.mode_ok, dtype=np.int8).astype(bool)
        return pd.DataFrame(cols)


def records_frame(hand: Hand, object_name: str, records: Iterable[dict[str, Any]]) -> pd.DataFrame:
    """Sample records (JSON objects of the live loop) -> a dataset table (module docstring)."""
    cols = _Columns(hand)
    for r in records:
        cols.add(r)
    return cols.frame(object_name)


def _metadata(hand: Hand, rate_hz: float, provenance: dict[str, Any]) -> DatasetMetadata:
    units = dict(DEFAULT_UNITS)
    units["q"] = "rad; NaN: no ground truth recorded live"
    units["qhat"] = "rad, the live estimate (Franchi & Hauser convention); NaN: withheld"
    units["wall_time"] = "s since the Unix epoch (the PC's clock at the start of the tick)"
    return DatasetMetadata(
        hand=hand,
        sensor_rate_hz=rate_hz,
        ground_truth_rate_hz=None,
        units=units,
        provenance=provenance,
    )


@dataclass
class LiveRecorder:
    """In-memory recorder (a live sink): keeps every record; for tests and short sessions.

    ``gripstate live --record`` uses :class:`RecordingJournal`, which keeps nothing in memory.
    """

    hand: Hand
    object_name: str = "unknown"
    records: list[dict[str, Any]] = field(default_factory=list)

    def write(self, record: dict[str, Any]) -> None:
        self.records.append(record)

    def close(self) -> None:
        pass

    def __len__(self) -> int:
        return len(self.records)

    def frame(self) -> pd.DataFrame:
        return records_frame(self.hand, self.object_name, self.records)

    def save(
        self,
        path: str | os.PathLike[str],
        provenance: dict[str, Any],
        rate_hz: float,
        overwrite: bool = False,
    ) -> Path:
        """Write the records as a gripstate dataset (atomically)."""
        from gripstate.dataset.io import write_dataset

        meta = _metadata(self.hand, rate_hz, provenance)
        return write_dataset(self.frame(), path, meta, overwrite=overwrite)


class RecordingJournal:
    """The live sink behind ``--record``: one JSON line per sample, appended and flushed.

    Args:
        path: the dataset to make at the end (the journal is :func:`journal_path` of it).
        hand, rate_hz, object_name, provenance: written into the header line.
        overwrite: the final dataset may replace an existing one (``--overwrite``).
        sync_every_s: ``os.fsync`` at least this often (power-loss bound), seconds.
        sync_in_thread: fsync from a background thread every ``sync_every_s`` of real time
            (an fsync takes milliseconds: the live loop must not wait for it); False: fsync
            inline when ``clock`` says ``sync_every_s`` has passed (tests with a fake clock).
        clock: monotonic seconds (injected in tests).
    Raises:
        DatasetError: a journal of an unfinished recording is already there.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        hand: Hand,
        rate_hz: float,
        provenance: dict[str, Any],
        object_name: str = "unknown",
        overwrite: bool = False,
        sync_every_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        sync_in_thread: bool = True,
    ) -> None:
        if not sync_every_s > 0:
            raise ValueError(f"sync_every_s {sync_every_s}: expected a positive number")
        self.path = Path(path)
        self.journal = journal_path(self.path)
        if self.journal.exists():
            raise DatasetError(
                f"{self.journal}: the journal of an unfinished recording is in the way; turn it "
                f"into a dataset with `gripstate live-recover {self.journal}` or delete it"
            )
        self.journal.parent.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        self.sync_every_s = sync_every_s
        self.samples = 0
        header = {
            "format": JOURNAL_FORMAT,
            "format_version": JOURNAL_VERSION,
            "destination": str(self.path),
            "overwrite": bool(overwrite),
            "hand": hand.to_dict(),
            "rate_hz": float(rate_hz),
            "object": object_name,
            "provenance": provenance,
        }
        # "x": never append to (or truncate) a journal that appeared meanwhile.
        self._file = open(self.journal, "x", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self._file.write(json.dumps(header, default=json_default) + "\n")
        self._sync()
        self._stop = threading.Event()
        self._syncer: threading.Thread | None = None
        if sync_in_thread:
            self._syncer = threading.Thread(target=self._sync_loop, name="journal-fsync")
            self._syncer.daemon = True
            self._syncer.start()

    def _sync_loop(self) -> None:
        fd = self._file.fileno()
        while not self._stop.wait(self.sync_every_s):
            try:
                os.fsync(fd)  # the writes were flushed to the OS by write(); this makes them
            except OSError:  # durable. A closed fd ends the loop.
                return

    def _sync(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())
        self._last_sync = self._clock()

    def write(self, record: dict[str, Any]) -> None:
        """Append one sample record (flushed; fsynced when ``sync_every_s`` has passed)."""
        self.write_line(json.dumps(record) + "\n")

    def write_line(self, line: str) -> None:
        """:meth:`write` of a record already serialised (``json.dumps(record) + "\\n"``, one
        line): the live loop serialises each sample once for all its line sinks."""
        self._file.write(line)
        self._file.flush()
        self.samples += 1
        if self._syncer is None and self._clock() - self._last_sync >= self.sync_every_s:
            os.fsync(self._file.fileno())
            self._last_sync = self._clock()

    def event(self, info: dict[str, Any]) -> None:
        """Record a session event (e.g. a gap: a device lost and reconnected)."""
        self._file.write(json.dumps({"event": info}, default=json_default) + "\n")
        self._sync()

    def close(self) -> None:
        if self._syncer is not None:
            self._stop.set()
            self._syncer.join()
            self._syncer = None
        if not self._file.closed:
            self._sync()
            self._file.close()

    def finalise(self) -> FinalisedRecording | None:
        """Close the journal and turn it into the dataset (None when it holds no sample: the
        journal is then removed and nothing is written)."""
        self.close()
        return finalise_journal(self.journal)


@dataclass
class FinalisedRecording:
    """What :func:`finalise_journal` made."""

    path: Path
    samples: int
    missing: int
    gaps: int
    late: int
    mode_flagged: int
    dropped_partial_line: bool


def _read_journal(journal: Path) -> tuple[dict, _Columns, list[dict], bool]:
    """Parse a journal line by line into columns (never all records at once)."""
    if not journal.is_file():
        raise DatasetError(f"{journal}: no such journal")
    header: dict[str, Any] | None = None
    cols: _Columns | None = None
    events: list[dict] = []
    dropped = False
    with open(journal, "rb") as f:
        pending: bytes | None = None  # one line of look-ahead: only the last may be cut
        index = -1  # 0-based number of the pending line
        for raw in f:
            if pending is not None:
                header, cols = _parse_line(journal, index, pending, header, cols, events)
            index += 1
            pending = raw
        if pending is not None:
            complete = pending.endswith(b"\n")
            try:
                header, cols = _parse_line(journal, index, pending, header, cols, events)
            except DatasetError:
                if complete:
                    raise
                dropped = True  # cut in half by a kill or a power loss
    if header is None or cols is None:
        raise DatasetError(f"{journal}: empty journal (no header line)")
    return header, cols, events, dropped


def _parse_line(
    journal: Path,
    number: int,
    raw: bytes,
    header: dict | None,
    cols: _Columns | None,
    events: list[dict],
) -> tuple[dict | None, _Columns | None]:
    if not raw.strip():
        return header, cols
    try:
        obj = json.loads(raw)
        if not isinstance(obj, dict):
            raise ValueError
    except (ValueError, UnicodeDecodeError):
        raise DatasetError(f"{journal}, line {number + 1}: not a JSON object") from None
    if header is None:
        if obj.get("format") != JOURNAL_FORMAT:
            raise DatasetError(f"{journal}, line 1: not a {JOURNAL_FORMAT} header")
        try:
            hand = Hand.from_dict(obj["hand"], source=f"{journal}: header field 'hand'")
        except (KeyError, ValueError) as e:
            raise DatasetError(f"{journal}, line 1: bad header ({e})") from None
        check_header_version(obj, JOURNAL_VERSION, f"{journal}, line 1")
        check_header_rate(obj, "rate_hz", f"{journal}, line 1")
        return obj, _Columns(hand)
    assert cols is not None
    if "event" in obj:
        events.append(obj["event"])
        return header, cols
    try:
        cols.add(obj)
    except (KeyError, TypeError, ValueError) as e:
        raise DatasetError(
            f"{journal}, line {number + 1}: not a sample record (field {e} missing or wrong)"
        ) from None
    return header, cols


def finalise_journal(
    journal: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    overwrite: bool | None = None,
    recovered: bool = False,
) -> FinalisedRecording | None:
    """Turn a recording journal into a gripstate dataset, then delete the journal.

    Args:
        journal: the ``*.journal.jsonl`` file.
        out: the dataset to write (default: the journal's path without ``.journal.jsonl``).
        overwrite: replace an existing dataset (default: what the recording was started with).
        recovered: mark the provenance as recovered from an interrupted session.
    Returns:
        what was written, or None when the journal holds no sample (it is deleted).
    Raises:
        DatasetError: not a journal, a malformed line other than a cut last one, or ``out``
            exists without ``overwrite``.
    """
    from gripstate.dataset.io import write_dataset

    journal = Path(journal)
    header, cols, events, dropped = _read_journal(journal)
    hand = cols.hand
    # Default: beside the journal, under the name it was started with (survives a moved folder).
    dest = (
        Path(out)
        if out is not None
        else journal.with_name(
            journal.name.removesuffix(JOURNAL_SUFFIX)
            if journal.name.endswith(JOURNAL_SUFFIX) and journal.name != JOURNAL_SUFFIX
            else Path(str(header.get("destination", "recording"))).name
        )
    )
    overwrite = bool(header.get("overwrite", False)) if overwrite is None else overwrite
    if not len(cols):
        journal.unlink()
        return None
    frame = cols.frame(str(header.get("object", "unknown")))
    del cols
    ticks = frame["tick"].to_numpy()
    steps = np.diff(ticks)
    missing = int(np.sum(np.maximum(steps - 1, 0)))
    gap_at = np.flatnonzero(steps > 1)
    gaps = [
        {"after_tick": int(ticks[i]), "missing": int(steps[i] - 1)}
        for i in gap_at[:MAX_GAPS_LISTED]
    ]
    late = int(frame["late"].sum())
    flagged = int((~frame["mode_ok"]).sum())
    provenance = dict(header.get("provenance") or {})
    provenance["recording"] = {
        "samples": len(frame),
        "missing_samples": missing,
        "gaps": len(gap_at),
        "first_gaps": gaps,
        "events": events[:MAX_GAPS_LISTED],  # device gaps and user resets, in order
        "late_ticks": late,
        "mode_flagged_samples": flagged,
        "journal": journal.name,
        "recovered": bool(recovered),
        "dropped_partial_last_line": dropped,
    }
    meta = _metadata(hand, float(header["rate_hz"]), provenance)
    path = write_dataset(frame, dest, meta, overwrite=overwrite)
    journal.unlink()
    return FinalisedRecording(path, len(frame), missing, len(gap_at), late, flagged, dropped)
