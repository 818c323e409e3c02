"""ROS 1 and ROS 2 bags -> a gripstate dataset (``gripstate import BAG --out DATASET``).

Read with ``rosbags`` (``AnyReader``: ROS 1 ``.bag`` files, ROS 2 bag folders, or a single
``.db3`` / ``.mcap`` storage file), without a ROS install:

* the gripper status (``Robotiq3FGripperRobotInput``, no header: the bag's receive time is its
  time): ``gPOA``/``gPOB``/``gPOC`` give ``g_A``/``g_B``/``g_C``; ``gPOS`` is kept as the extra
  column ``g_S`` (the scissor position, for the URDF's scissor joints);
* the taxels, one message per sample, the hand's sensors in ``Hand.c_columns`` order:
  ``std_msgs/msg/UInt16MultiArray`` of raw ADC counts, zeroed at each grasp start and
  normalised exactly as the live reader does (:func:`condition_taxels`), or
  ``std_msgs/msg/Float32MultiArray`` already in [0, 1] (taken as it is);
* optionally the ground truth: ``sensor_msgs/msg/JointState`` in the URDF's names and
  conventions (:mod:`gripstate.ros.conventions`), stamped by its header (the receive time when
  the stamp is zero), converted back to Franchi & Hauser angles.

Rows: ``rate_hz`` (50) from the first status message to the last; every series is put onto them
by :func:`gripstate.dataset.align.align_to_rows` (linear between neighbouring messages, never
across a gap longer than its ``max_gap_s``, never extrapolated). Rows without a motor position
or a contact reading are dropped (counted in the provenance). Grasps are split as ``gripstate
live`` splits them (:class:`gripstate.hardware.live.GraspSegmenter`): the first row starts grasp
0, a new grasp starts when the hand is back fully open after having closed.

Every problem with the bag (no such topic, another type, a corrupt or empty file, an empty
topic) raises :class:`BagError`, one line naming the bag and the topic.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gripstate.dataset.align import align_to_rows
from gripstate.dataset.schema import DEFAULT_UNITS, DatasetMetadata
from gripstate.hand import ROBOTIQ_3F, Hand
from gripstate.ros import conventions
from gripstate.ros.messages import (
    FLOAT32_ARRAY,
    JOINT_STATE,
    ROBOTIQ_INPUT,
    UINT16_ARRAY,
    require_rosbags,
    typestore,
)

__all__ = ["BagError", "BagImportConfig", "import_bag", "condition_taxels", "SCISSOR_COLUMN"]

#: extra dataset column holding the scissor position gPOS (counts), when the bag has it.
SCISSOR_COLUMN = "g_S"


class BagError(ValueError):
    """A bag cannot be imported: one line naming the bag, the topic and what was expected."""


@dataclass
class BagImportConfig:
    """What to read from a bag and how to turn it into rows (saved in the provenance).

    Attributes:
        status_topic: the Robotiq status topic.
        taxel_topic: the taxel topic; None = no taxels (every contact reads 0, like
            ``gripstate live --taxels none``).
        joint_state_topic: ground-truth joint states in URDF conventions; None = no truth.
        joint_prefix: the URDF joint prefix of those joint states (``"l_"``).
        rate_hz: row rate.
        max_gap_s: longest interval between two status (or taxel) messages interpolated.
        truth_max_gap_s: the same for the joint states.
        open_margin_counts: the hand is fully open when every g <= motor_open + this.
        segment_grasps: split grasps at each reopening (else one grasp).
        adc_max, zero_samples: taxel conditioning, as in
            :class:`~gripstate.hardware.taxels.TaxelConfig`.
        object_name, grasp_prefix: the ``object`` column and the grasp ids (``bag-000``, ...).
    """

    status_topic: str = "/Robotiq3FGripperRobotInput"
    taxel_topic: str | None = "/taxels"
    joint_state_topic: str | None = None
    joint_prefix: str = ""
    rate_hz: float = 50.0
    max_gap_s: float = 0.1
    truth_max_gap_s: float = 0.1
    open_margin_counts: float = 10.0
    segment_grasps: bool = True
    adc_max: int = 1023
    zero_samples: int = 5
    object_name: str = "unknown"
    grasp_prefix: str = "bag"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 0 < self.rate_hz <= 1000):
            raise ValueError(f"rate_hz {self.rate_hz!r}: expected a rate in (0, 1000] Hz")
        for name in ("max_gap_s", "truth_max_gap_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} {v!r}: expected a positive number of seconds")
        if not self.open_margin_counts >= 0:
            raise ValueError("open_margin_counts: expected a non-negative number of counts")
        if not 1 <= self.adc_max <= 65535 or self.zero_samples < 1:
            raise ValueError("adc_max must be 1..65535 and zero_samples at least 1")
        if not self.status_topic or not self.object_name or not self.grasp_prefix:
            raise ValueError("status_topic, object_name and grasp_prefix must be non-empty")


def condition_taxels(raw: np.ndarray, zero: np.ndarray, adc_max: int) -> np.ndarray:
    """Raw ADC counts -> zeroed, normalised readings: the live reader's conditioning.

    The one place the import calls the taxel code (today :func:`gripstate.hardware.taxels.
    normalise`, what ``TaxelBoard.read`` uses).

    Args:
        raw: (N, K) counts; zero: (K,) counts at the grasp start.
    Returns:
        (N, K) in [0, 1].
    """
    from gripstate.hardware.taxels import normalise

    return normalise(raw, zero, adc_max)


def _topic(name: str) -> str:
    return name if name.startswith("/") else "/" + name


@dataclass
class _Series:
    t_ns: np.ndarray  # (M,) int64, strictly increasing
    values: np.ndarray  # (M, K)


def _series(t_ns: list[int], values: list[np.ndarray]) -> _Series:
    t = np.asarray(t_ns, dtype=np.int64)
    v = np.asarray(values, dtype=np.float64).reshape(len(t), -1)
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    keep = np.ones(len(t), bool)
    keep[:-1] = t[1:] != t[:-1]  # one message per time: the last one received
    return _Series(t[keep], v[keep])


class _Bag:
    """An open ``AnyReader`` with the checks every topic needs."""

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader

        self.path = path
        if not path.exists():
            raise BagError(f"{path}: no such bag")
        try:
            self.reader = AnyReader([path], default_typestore=typestore())
            self.reader.open()
        except Exception as e:  # rosbags raises several types for unreadable files
            raise BagError(f"{path}: not a readable ROS bag ({_short(e)})") from None

    def close(self) -> None:
        self.reader.close()

    def connections(self, topic: str, types: tuple[str, ...], role: str) -> list[Any]:
        conns = [c for c in self.reader.connections if c.topic == topic]
        if not conns:
            have = sorted({c.topic for c in self.reader.connections})
            raise BagError(
                f"{self.path}: no topic {topic} ({role}); the bag has {have or 'no topics'}"
            )
        wrong = sorted({c.msgtype for c in conns if c.msgtype not in types})
        if wrong:
            raise BagError(
                f"{self.path}: topic {topic} has type {', '.join(wrong)}, expected "
                f"{' or '.join(types)} ({role})"
            )
        return conns

    def messages(self, topic: str, types: tuple[str, ...], role: str) -> list[tuple[int, Any]]:
        conns = self.connections(topic, types, role)
        out = []
        try:
            for conn, t_ns, raw in self.reader.messages(connections=conns):
                out.append((int(t_ns), self.reader.deserialize(raw, conn.msgtype)))
        except BagError:
            raise
        except Exception as e:
            msg = f"{self.path}: topic {topic}: unreadable message ({_short(e)})"
            raise BagError(msg) from None
        if not out:
            raise BagError(f"{self.path}: topic {topic} holds no messages ({role})")
        return out


def _short(e: Exception) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text[:160]


def _status(bag: _Bag, topic: str, hand: Hand) -> tuple[_Series, _Series]:
    fields = [f"gPO{f}" for f in hand.finger_names]
    t, g, s = [], [], []
    for t_ns, msg in bag.messages(topic, (ROBOTIQ_INPUT,), "gripper status"):
        t.append(t_ns)
        g.append([getattr(msg, f) for f in fields])
        s.append([msg.gPOS])
    return _series(t, g), _series(t, s)


def _taxels(bag: _Bag, topic: str, n: int) -> tuple[_Series, str]:
    t, v, kinds = [], [], set()
    for t_ns, msg in bag.messages(topic, (UINT16_ARRAY, FLOAT32_ARRAY), "taxels"):
        data = np.asarray(msg.data, dtype=np.float64)
        if data.size != n:
            raise BagError(
                f"{bag.path}: topic {topic}: a message holds {data.size} values at "
                f"t={t_ns} ns, expected {n} (one per sensor, in c_* column order)"
            )
        kinds.add(msg.__msgtype__)
        t.append(t_ns)
        v.append(data)
    if len(kinds) > 1:
        raise BagError(f"{bag.path}: topic {topic} mixes {sorted(kinds)}; expected one type")
    kind = kinds.pop()
    series = _series(t, v)
    if kind == FLOAT32_ARRAY:
        bad = ~((series.values >= -1e-6) & (series.values <= 1 + 1e-6))
        if bad.any():
            k = int(np.argwhere(bad)[0][0])
            raise BagError(
                f"{bag.path}: topic {topic}: Float32MultiArray readings must lie in [0, 1], "
                f"got {series.values[bad][0]:g} at t={series.t_ns[k]} ns"
            )
        series.values = np.clip(series.values, 0.0, 1.0)
    return series, kind


def _joint_states(bag: _Bag, topic: str, m: conventions.RosJointMap) -> _Series:
    t, q = [], []
    for t_ns, msg in bag.messages(topic, (JOINT_STATE,), "ground-truth joint states"):
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        t.append(stamp if stamp > 0 else t_ns)
        q.append(conventions.from_joint_state(list(msg.name), list(msg.position), m).ravel())
    series = _series(t, q)
    if np.isnan(series.values).all():
        raise BagError(
            f"{bag.path}: topic {topic}: no joint named {m.names[0]}, ... (expected URDF names "
            f"{list(m.names[:3])}...; set the joint prefix?)"
        )
    return series


def row_indices(t_ns: np.ndarray, period_ns: float, max_gap_ns: float) -> np.ndarray:
    """The rows ``k`` (row time ``t_ns[0] + round(k * period_ns)``) that can have data: those
    inside a run of messages ``t_ns`` (sorted, ns) at most ``max_gap_ns`` apart, and one more
    on each side of a run (a row's time is rounded to the ns, so a message exactly on it may
    lie just outside the exact grid's span). Rows in longer gaps have no value and are never
    built, so a clock that jumps (years) does not make a grid of billions of rows.

    Returns:
        (R,) sorted unique row indices into the full grid ``0 .. n_grid - 1``.
    """
    t0 = int(t_ns[0])
    n_grid = int(math.floor((t_ns[-1] - t0) / period_ns + 1e-9)) + 1
    cut = np.flatnonzero(np.diff(t_ns) > max_gap_ns)
    pieces = []
    for a, b in zip(np.r_[t_ns[0], t_ns[cut + 1]], np.r_[t_ns[cut], t_ns[-1]], strict=True):
        k0 = max(0, math.ceil((a - t0) / period_ns) - 1)
        k1 = min(n_grid - 1, math.floor((b - t0) / period_ns) + 1)
        if k1 >= k0:
            pieces.append(np.arange(k0, k1 + 1))
    return np.unique(np.concatenate(pieces)) if pieces else np.zeros(0, dtype=np.int64)


def import_bag(
    path: str | Path, config: BagImportConfig | None = None, hand: Hand = ROBOTIQ_3F
) -> tuple[pd.DataFrame, DatasetMetadata]:
    """Read a bag into a dataset table and its metadata (not written; see ``write_dataset``).

    Returns:
        the table (``grasp, object, t, g_*, c_*, q_*``, plus ``g_S``) and the metadata, whose
        provenance holds the bag, the config, message counts, rows dropped and each grasp's
        start time in the bag (``grasp_start_ns``).
    Raises:
        BagError: see the module docstring.
    """
    require_rosbags()
    config = config or BagImportConfig()
    path = Path(path)
    unknown = [f for f in hand.finger_names if f not in ("A", "B", "C")]
    if unknown:
        raise ValueError(f"hand {hand.name!r}: fingers {unknown} are not Robotiq fingers A, B, C")
    m = conventions.joint_map(hand, config.joint_prefix)
    n_c = len(hand.c_columns)
    bag = _Bag(path)
    try:
        status_topic = _topic(config.status_topic)
        g_series, s_series = _status(bag, status_topic, hand)
        taxel_kind = None
        if config.taxel_topic is not None:
            c_series, taxel_kind = _taxels(bag, _topic(config.taxel_topic), n_c)
        truth = None
        if config.joint_state_topic is not None:
            truth = _joint_states(bag, _topic(config.joint_state_topic), m)
    finally:
        bag.close()

    # ---- rows at rate_hz over the status messages -----------------------------------------
    t0 = int(g_series.t_ns[0])
    period_ns = 1e9 / config.rate_hz
    n_grid = int(math.floor((g_series.t_ns[-1] - t0) / period_ns + 1e-9)) + 1
    # rows only where the status messages are (row_indices); rows_dropped counts the grid
    k_rows = row_indices(g_series.t_ns, period_ns, config.max_gap_s * 1e9)
    n_rows = len(k_rows)
    row_ns = t0 + np.round(k_rows * period_ns).astype(np.int64)

    def onto_rows(series: _Series, max_gap_s: float) -> np.ndarray:
        # relative seconds keep float64 exact to well below a microsecond
        return align_to_rows(
            (series.t_ns - t0) / 1e9, series.values, (row_ns - t0) / 1e9, max_gap_s
        )

    g = onto_rows(g_series, config.max_gap_s)  # (N, F) counts
    scissor = onto_rows(s_series, config.max_gap_s)[:, 0]  # (N,)
    if config.taxel_topic is None:
        c_rows = np.zeros((n_rows, n_c))
    else:
        c_rows = onto_rows(c_series, config.max_gap_s)  # raw counts or [0, 1]
    q = (
        onto_rows(truth, config.truth_max_gap_s)
        if truth is not None
        else np.full((n_rows, len(hand.q_columns)), np.nan)
    )
    keep = np.isfinite(g).all(axis=1) & np.isfinite(c_rows).all(axis=1)
    dropped = int(n_grid - keep.sum())  # the grid's rows without data, gaps included
    row_ns, g, scissor, c_rows, q = row_ns[keep], g[keep], scissor[keep], c_rows[keep], q[keep]
    if len(row_ns) == 0:
        raise BagError(
            f"{path}: topics {status_topic} and {config.taxel_topic} do not overlap in time "
            f"(no row has both a motor position and a contact reading)"
        )

    # ---- grasps, as live splits them; taxels zeroed at each grasp start --------------------
    from gripstate.hardware.live import GraspSegmenter

    segmenter = GraspSegmenter(hand.motor_open + config.open_margin_counts)
    starts = [0]
    for i in range(len(row_ns)):
        if segmenter.update(g[i]) and config.segment_grasps and i > 0:
            starts.append(i)
    bounds = [*starts, len(row_ns)]
    c = np.empty_like(c_rows)
    grasp = np.empty(len(row_ns), dtype=object)
    t = np.empty(len(row_ns))
    grasp_start_ns = {}
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        gid = f"{config.grasp_prefix}-{k:03d}"
        grasp[a:b] = gid
        t[a:b] = (row_ns[a:b] - row_ns[a]) / 1e9
        grasp_start_ns[gid] = int(row_ns[a])
        if taxel_kind == UINT16_ARRAY:
            # zero: mean of the last zero_samples messages received up to the grasp start
            # (TaxelBoard.zero), or the first ones when the grasp starts before any.
            j = int(np.searchsorted(c_series.t_ns, row_ns[a], side="right"))
            n0 = config.zero_samples
            window = c_series.values[max(0, j - n0) : j] if j > 0 else c_series.values[:n0]
            c[a:b] = condition_taxels(c_rows[a:b], window.mean(axis=0), config.adc_max)
        else:
            c[a:b] = c_rows[a:b]

    frame = pd.DataFrame({"grasp": grasp, "object": config.object_name, "t": t})
    for i, col in enumerate(hand.g_columns):
        frame[col] = g[:, i]
    for i, col in enumerate(hand.c_columns):
        frame[col] = c[:, i]
    for i, col in enumerate(hand.q_columns):
        frame[col] = q[:, i]
    frame[SCISSOR_COLUMN] = scissor

    from gripstate.provenance import versions

    units = dict(DEFAULT_UNITS)
    if truth is None:
        units["q"] = "rad; NaN: the bag held no ground-truth joint states"
    units[SCISSOR_COLUMN] = "register counts; the scissor position gPOS (extra column)"
    meta = DatasetMetadata(
        hand=hand,
        sensor_rate_hz=config.rate_hz,
        ground_truth_rate_hz=_rate(truth.t_ns) if truth is not None else None,
        units=units,
        provenance={
            "generator": "gripstate import",
            "bag": str(path),
            "config": asdict(config),
            "messages": {
                status_topic: int(len(g_series.t_ns)),
                **({_topic(config.taxel_topic): int(len(c_series.t_ns))} if taxel_kind else {}),
                **(
                    {_topic(config.joint_state_topic): int(len(truth.t_ns))}
                    if truth is not None
                    else {}
                ),
            },
            "taxel_type": taxel_kind,
            "rows_dropped": dropped,
            "grasp_start_ns": grasp_start_ns,
            "versions": versions(("gripstate", "numpy", "pandas", "pyarrow", "rosbags")),
        },
    )
    return frame, meta


def _rate(t_ns: np.ndarray) -> float | None:
    if len(t_ns) < 2:
        return None
    return float(round(1e9 / np.median(np.diff(t_ns)), 3))
