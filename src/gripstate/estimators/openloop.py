"""Open-loop motor mapping: joint angles as a fixed function of the motor position g alone.

This is what ROS users get today from the existing joint-state publishers (no contact
information), and the floor every other estimator is compared with. It is the quasistatic
free-closing form of Franchi & Hauser's model (robotiq-3f.md, "Free closing"):

    g <= 110:        th1 = m1 g,   th2 = 0,               th3 = -m1 g
    110 < g <= 140:  th1 = m1 g,   th2 = 0,               th3 = th3_min (-55 deg)
    140 < g <= 240:  th1 = 70 deg, th2 = m2 (g - 140),    th3 = -55 deg
    g > 240:         th1 = 70 deg, th2 = 90 deg,          th3 = -55 deg

with m1 = th1_range / 140 (0.5 deg per count) and m2 = th2_range / 100 (0.9 deg per count).
Written in terms of the joint limits of the hand so that another three-phalanx finger with other
limits gets its own curve.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from gripstate.dataset.sequences import SequenceBatch
from gripstate.estimators.base import Estimator, Stream, mask_padding
from gripstate.hand import Finger, Hand, HandError

__all__ = ["FHConstants", "free_closing", "OpenLoopEstimator"]


@dataclass(frozen=True)
class FHConstants:
    """Constants of the Franchi & Hauser model for one finger (angles in rad, g in counts).

    Attributes:
        th_min, th_max: joint limits (3,) of the finger, rad.
        g_proximal_counts: g at which joint 1 reaches its limit in free closing (140).
        medial_span_counts: counts over which joint 2 sweeps its range once joint 1 stops (100).
        g_distal_pole_counts: the pole of the distal law th3(g) (255, the end of the register).
        g_saturation_counts: g beyond which the finger does not move (240, "fully closed").
    """

    th_min: tuple[float, float, float]
    th_max: tuple[float, float, float]
    g_proximal_counts: float = 140.0
    medial_span_counts: float = 100.0
    g_distal_pole_counts: float = 255.0
    g_saturation_counts: float = 240.0

    @property
    def m1_rad_per_count(self) -> float:
        return (self.th_max[0] - self.th_min[0]) / self.g_proximal_counts

    @property
    def m2_rad_per_count(self) -> float:
        return (self.th_max[1] - self.th_min[1]) / self.medial_span_counts

    @classmethod
    def for_finger(cls, finger: Finger, g_saturation_counts: float = 240.0) -> FHConstants:
        if finger.n_joints != 3 or finger.n_sensors != 3:
            raise HandError(
                f"finger {finger.name}: the Franchi & Hauser model needs 3 joints and 3 sensors, "
                f"got {finger.n_joints} joints and {finger.n_sensors} sensors"
            )
        lo = tuple(j.lower_rad for j in finger.joints)
        hi = tuple(j.upper_rad for j in finger.joints)
        return cls(th_min=lo, th_max=hi, g_saturation_counts=float(g_saturation_counts))  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def free_closing(g: np.ndarray, k: FHConstants) -> np.ndarray:
    """Quasistatic free-closing pose of one finger.

    Args:
        g: (...,) motor positions, counts.
        k: the finger's constants.
    Returns:
        (..., 3) joint angles, rad.
    """
    g = np.minimum(np.maximum(np.asarray(g, dtype=np.float64), 0.0), k.g_saturation_counts)
    m1, m2 = k.m1_rad_per_count, k.m2_rad_per_count
    q = np.empty(g.shape + (3,))  # written per joint (np.stack and np.clip cost more live)
    np.minimum(k.th_min[0] + m1 * g, k.th_max[0], out=q[..., 0])
    th2 = np.maximum(k.th_min[1] + m2 * (g - k.g_proximal_counts), k.th_min[1])
    np.minimum(th2, k.th_max[1], out=q[..., 1])
    # Joint 3 counter-rotates with joint 1 (distal orientation kept) until its opening limit.
    np.maximum(-m1 * g, k.th_min[2], out=q[..., 2])
    return q


class _OpenLoopStream(Stream):
    def __init__(self, constants: list[FHConstants]) -> None:
        # free_closing is elementwise, so one FHConstants whose fields are per-finger arrays
        # ((F,) scalars; (3, F) limits, so that th_min[j] is joint j of every finger) gives the
        # whole hand in one call instead of one call per finger
        fields = {
            name: np.array([getattr(k, name) for k in constants], dtype=np.float64).T
            for name in FHConstants.__dataclass_fields__
        }
        self._all = FHConstants(**fields)

    def reset(self) -> None:
        pass

    def step(self, g: np.ndarray, c: np.ndarray) -> np.ndarray:
        return free_closing(g, self._all)  # (F,) counts -> (F, 3) rad


class OpenLoopEstimator(Estimator):
    """Joint angles from g alone (the ROS joint-state publisher's view)."""

    name = "openloop"
    kind = "openloop"

    def __init__(self, hand: Hand) -> None:
        self.hand = hand
        self.constants = [
            FHConstants.for_finger(f, g_saturation_counts=hand.motor_closed) for f in hand.fingers
        ]

    def predict(self, batch: SequenceBatch) -> np.ndarray:
        # g (N, T, F) -> q (N, T, F, 3)
        q = np.stack(
            [free_closing(batch.g[:, :, f], k) for f, k in enumerate(self.constants)], axis=2
        )
        return mask_padding(q, batch.lengths)

    def stream(self) -> Stream:
        return _OpenLoopStream(self.constants)

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "hand": self.hand.name,
            "constants": [k.to_dict() for k in self.constants],
        }
