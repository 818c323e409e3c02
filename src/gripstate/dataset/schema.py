"""The dataset contract: column names, metadata, format version.

A dataset is a table with one row per sample (wide format):

=========  ========  =================================================================
column     type      meaning
=========  ========  =================================================================
grasp      string    grasp id; one grasp = one closing motion of the whole hand
object     string    name of the grasped object
t          float     seconds since the grasp started, strictly increasing per grasp
g_F        number    motor position of finger F, register counts in [0, 255]
c_Fs       number    contact sensor s of finger F (1 proximal, 2 medial, 3 distal), [0, 1]
q_Fj       float     ground-truth joint angle j of finger F, radians; NaN = not observed
phase      string    optional: ``closing``, ``holding``, ``opening`` or ``reclosing`` (whole
                     grasp cycles, :data:`PHASES`); absent = closing only (the paper's data)
=========  ========  =================================================================

Estimates never go into ``q_*``: an estimator's output is ``qhat_Fj`` (radians, what
``gripstate predict`` and ``gripstate live --record`` write) beside the truth, and the column
name ``qstd_Fj`` is reserved for its standard deviation (radians, per-joint uncertainty). A
table without ground truth keeps ``q_*`` all NaN. Ground truth must lie within the hand's joint
limits widened by :data:`JOINT_LIMIT_MARGIN_RAD` (0.2 rad, about 11 degrees: room for camera
noise, calibration offsets and the simulator's soft limits, which overshoot by at most 0.04 rad
in the default data; a value in degrees lands far outside).

Other columns are kept and ignored. The finger, sensor and joint names come from the
:class:`~gripstate.hand.Hand` in the metadata. Metadata (JSON) carries the format version, the
hand, sample rates, units and provenance. Units come from a fixed vocabulary
(:data:`UNIT_VOCABULARY`): each column family's unit text starts with one of its units, e.g.
``"rad (Franchi & Hauser convention, positive = closing)"``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

from gripstate.hand import ROBOTIQ_3F, Hand, HandError

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "GRASP",
    "OBJECT",
    "TIME",
    "PHASE",
    "PHASES",
    "DatasetError",
    "DatasetMetadata",
    "DEFAULT_UNITS",
    "UNIT_VOCABULARY",
    "JOINT_LIMIT_MARGIN_RAD",
    "ESTIMATE_PREFIX",
    "STD_PREFIX",
    "estimate_columns",
    "std_columns",
    "check_units",
    "check_header_version",
    "check_header_rate",
]

FORMAT_NAME = "gripstate-dataset"
FORMAT_VERSION = 1

GRASP = "grasp"
OBJECT = "object"
TIME = "t"
#: Optional column: what the hand is doing on each row (a grasp cycle's phase). The motor is
#: closing from open (``closing``), keeping its command while the object is held (``holding``),
#: running back toward a more open position (``opening``) or closing again after an opening in the
#: same grasp (``reclosing``). Data without the column is closing only.
PHASE = "phase"
PHASES: tuple[str, ...] = ("closing", "holding", "opening", "reclosing")

DEFAULT_UNITS: dict[str, str] = {
    "t": "s",
    "g": "motor register counts (0 open .. 255 closed)",
    "c": "normalised sensor reading [0, 1], zeroed at grasp start",
    "q": "rad (Franchi & Hauser convention, positive = closing)",
}


#: Ground truth may lie this far outside the hand's joint limits (rad) before it is an error.
JOINT_LIMIT_MARGIN_RAD = 0.2

#: Column prefix of an estimate (``qhat_A1``) and of its standard deviation (``qstd_A1``).
ESTIMATE_PREFIX = "qhat_"
STD_PREFIX = "qstd_"

#: Column family -> the units its unit text may start with (then a space, ``;``, ``(`` or end).
UNIT_VOCABULARY: dict[str, tuple[str, ...]] = {
    "t": ("s", "seconds"),
    "g": ("motor register counts", "register counts", "counts"),
    "c": ("normalised", "normalized"),
    "q": ("rad", "radians"),
    "qhat": ("rad", "radians"),
    "qstd": ("rad", "radians"),
    "wall_time": ("s", "seconds"),  # live recordings: Unix time of each tick
    "g_S": ("motor register counts", "register counts", "counts"),  # scissor (imported bags)
}


def estimate_columns(hand: Hand) -> list[str]:
    """Columns of an estimate, ``qhat_A1``, ... in ``hand.q_columns`` order."""
    return [ESTIMATE_PREFIX + c.removeprefix("q_") for c in hand.q_columns]


def std_columns(hand: Hand) -> list[str]:
    """Columns reserved for an estimate's standard deviation, ``qstd_A1``, ... (rad)."""
    return [STD_PREFIX + c.removeprefix("q_") for c in hand.q_columns]


def check_units(units: Any, source: str = "metadata") -> None:
    """Raise :class:`DatasetError` unless every unit is from :data:`UNIT_VOCABULARY`."""
    if not isinstance(units, dict):
        raise DatasetError(f"{source}: field 'units' must be an object")
    for key, text in units.items():
        allowed = UNIT_VOCABULARY.get(key)
        if allowed is None:
            raise DatasetError(
                f"{source}: field 'units.{key}': unknown column family; expected one of "
                f"{sorted(UNIT_VOCABULARY)}"
            )
        ok = isinstance(text, str) and any(
            re.match(rf"{re.escape(u)}(?:$|[\s;(,])", text.strip()) for u in allowed
        )
        if not ok:
            raise DatasetError(
                f"{source}: field 'units.{key}' is {text!r}; expected a unit from {list(allowed)} "
                "(optionally followed by a description)"
            )


class DatasetError(ValueError):
    """A dataset violates the contract. ``issues`` lists every violation found."""

    def __init__(self, message: str, issues: list[Any] | None = None) -> None:
        super().__init__(message)
        self.issues = list(issues or [])


@dataclass
class DatasetMetadata:
    """Metadata stored beside (and inside) every dataset.

    Attributes:
        hand: the hand the columns refer to.
        sensor_rate_hz: rate of the input rows (contacts, motor), Hz; None if unknown.
        ground_truth_rate_hz: rate of the ground-truth source before alignment, Hz.
        units: unit of each column family.
        provenance: who made it and how (generator, seed, resolved config, versions ...).
        format_version: version of this contract the data was written with.
    """

    hand: Hand = ROBOTIQ_3F
    sensor_rate_hz: float | None = 50.0
    ground_truth_rate_hz: float | None = None
    units: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_UNITS))
    provenance: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION

    def __post_init__(self) -> None:
        for name in ("sensor_rate_hz", "ground_truth_rate_hz"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, int | float) and v > 0):
                raise DatasetError(
                    f"metadata field {name!r}: expected a positive number, got {v!r}"
                )
        check_units(self.units)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT_NAME,
            "format_version": self.format_version,
            "hand": self.hand.to_dict(),
            "rates_hz": {"sensors": self.sensor_rate_hz, "ground_truth": self.ground_truth_rate_hz},
            "units": dict(self.units),
            "provenance": self.provenance,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "metadata") -> DatasetMetadata:
        """Parse metadata JSON; every error names ``source`` and the offending field."""
        if not isinstance(d, dict):
            raise DatasetError(f"{source}: expected a JSON object at the top level")
        if d.get("format") != FORMAT_NAME:
            raise DatasetError(
                f"{source}: field 'format' is {d.get('format')!r}, expected {FORMAT_NAME!r}"
            )
        version = d.get("format_version")
        if not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
            raise DatasetError(
                f"{source}: field 'format_version' is {version!r}; this gripstate reads versions "
                f"1..{FORMAT_VERSION}"
            )
        if "hand" not in d:
            raise DatasetError(f"{source}: missing field 'hand'")
        try:
            hand = Hand.from_dict(d["hand"], source=f"{source}: field 'hand'")
        except HandError as e:
            raise DatasetError(str(e)) from None
        rates = d.get("rates_hz", {}) or {}
        if not isinstance(rates, dict):
            raise DatasetError(f"{source}: field 'rates_hz' must be an object")
        for key in ("sensors", "ground_truth"):
            r = rates.get(key)
            ok = r is None or (
                isinstance(r, (int, float)) and not isinstance(r, bool) and 0 < r < float("inf")
            )
            if not ok:
                raise DatasetError(
                    f"{source}: field 'rates_hz.{key}' is {r!r}, expected a positive number of Hz "
                    "or null"
                )
        units = d.get("units") or {}
        check_units(units, source)
        prov = d.get("provenance") or {}
        if not isinstance(prov, dict):
            raise DatasetError(
                f"{source}: field 'provenance' is a {type(prov).__name__}, expected an object"
            )
        return cls(
            hand=hand,
            sensor_rate_hz=rates.get("sensors"),
            ground_truth_rate_hz=rates.get("ground_truth"),
            units={**DEFAULT_UNITS, **units},
            provenance=prov,
            format_version=version,
        )


def check_header_version(header: dict, newest: int, where: str) -> None:
    """Refuse a line file's header (a live journal, a twin's truth) whose
    ``format_version`` is not an integer this gripstate reads (1 to ``newest``): a newer
    writer's file may mean other things by the same fields."""
    v = header.get("format_version", 1)
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= newest:
        raise DatasetError(
            f"{where}: header field 'format_version' is {v!r}; this gripstate reads 1 to "
            f"{newest} (a newer gripstate wrote it?)"
        )


def check_header_rate(header: dict, key: str, where: str) -> None:
    """Refuse a header whose rate (Hz) or period (s) ``key`` is not a positive number."""
    v = header.get(key)
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
    if not ok:
        raise DatasetError(f"{where}: header field {key!r} is {v!r}; expected a positive number")
