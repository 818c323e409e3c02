"""The analytical model as a prior: an inverse-variance blend of a network and the physics.

``q = (q_net / s_net^2 + q_ana / s_ana^2) / (1 / s_net^2 + 1 / s_ana^2)`` per joint and sample,
with ``s_net`` the network's calibrated std ``(N, T, F, J)`` and ``s_ana`` one constant per
joint ``(F, J)`` (the analytical model's error spread, fitted on validation grasps); its std is
``(1 / s_net^2 + 1 / s_ana^2) ** -0.5``, which treats the two errors as independent (they are
not, so its coverage is measured, not assumed: ``benchmarks/uncertainty.py``). Where the
network is unsure (unfamiliar contacts, objects, worlds), the estimate leans on the physics.

The blend's own calibration (:class:`BlendCalibration`, optional in ``prior.json``): a
per-joint factor on that std and the tail shape of its intervals, fitted together on the
development data the network's calibration was fitted on (``benchmarks/uncertainty.py``,
:func:`gripstate.evaluation.calibration.fit_std_shape`), so ``q +- z_of(p, nu) * scale *
std`` is the blend's calibrated p interval. Without it the std is used as it is, Gaussian.

``load_estimator("pretrained:blend")`` is the shipped network blended with the analytical
model, ``s_ana`` (and the blend's calibration) from ``prior.json`` in the pretrained folder.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gripstate.dataset.sequences import SequenceBatch
from gripstate.estimators.analytical import AnalyticalEstimator
from gripstate.estimators.base import Estimator, Stream

__all__ = ["PRIOR_FILE", "blend", "BlendCalibration", "BlendEstimator", "load_blend"]

PRIOR_FILE = "prior.json"


def blend(
    q_net: np.ndarray, s_net: np.ndarray, q_ana: np.ndarray, s_ana: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse-variance blend of two estimates (any matching shapes; ``s_ana`` broadcasts).

    Returns:
        (q, std), rad, shaped like ``q_net``.
    """
    w_n, w_a = 1.0 / np.square(s_net), 1.0 / np.square(s_ana)
    return (w_n * q_net + w_a * q_ana) / (w_n + w_a), 1.0 / np.sqrt(w_n + w_a)


@dataclass(frozen=True)
class BlendCalibration:
    """The blend's std calibration: ``std = scale * blend std`` with intervals of tail shape
    ``nu`` (None: Gaussian; see :func:`gripstate.evaluation.calibration.z_of`).

    Attributes:
        scale: (F, J) positive factors.
        nu: Student-t degrees of freedom of the intervals (> 2), or None.
        info: where it was fitted (free-form, recorded).
    """

    scale: np.ndarray
    nu: float | None = None
    info: dict[str, Any] = field(default_factory=dict)


class BlendEstimator(Estimator):
    """A network with a calibrated std, blended with the analytical model per joint.

    Args:
        network: an estimator with ``predict_with_std`` and a calibration.
        analytical_std: (F, J) rad, ``s_ana``.
        threshold: the analytical model's contact threshold.
        calibration: the blend's own std calibration, or None (the std as it is, Gaussian).
    """

    def __init__(
        self,
        network: Any,
        analytical_std: np.ndarray,
        threshold: float = 0.7,
        calibration: BlendCalibration | None = None,
    ) -> None:
        self.network = network
        self.hand = network.hand
        self.analytical = AnalyticalEstimator(self.hand, threshold=threshold)
        self.s_ana = np.asarray(analytical_std, dtype=np.float64)  # (F, J) rad
        if self.s_ana.shape != (self.hand.n_fingers, self.hand.n_joints) or np.any(
            ~(self.s_ana > 0)
        ):
            raise ValueError("analytical_std: expected (F, J) positive values in rad")
        if calibration is not None:
            scale = np.asarray(calibration.scale, dtype=np.float64)
            if scale.shape != self.s_ana.shape or np.any(~(scale > 0)):
                raise ValueError("std_scale: expected (F, J) positive factors")
            if calibration.nu is not None and not calibration.nu > 2:
                raise ValueError(f"nu: expected a number above 2 or null, got {calibration.nu}")
        self.calibration = calibration
        self._scale = 1.0 if calibration is None else np.asarray(calibration.scale, np.float64)
        self.name = f"{network.name}:blend"
        self.sample_rate_hz = network.sample_rate_hz
        self.grasp_modes = network.grasp_modes

    def predict_with_std(self, batch: SequenceBatch) -> tuple[np.ndarray, np.ndarray]:
        """Blended ``q (N, T, F, J)`` and its std, rad; NaN on padding."""
        q_net, s_net = self.network.predict_with_std(batch)
        if s_net is None:
            raise ValueError(f"{self.network.name}: no std to blend with (no calibration)")
        q, s = blend(q_net, s_net, self.analytical.predict(batch), self.s_ana)
        return q, s * self._scale

    def predict_raw_std(self, batch: SequenceBatch) -> tuple[np.ndarray, np.ndarray]:
        """Blended ``q (N, T, F, J)`` and the std before the blend's own calibration, rad."""
        q_net, s_net = self.network.predict_with_std(batch)
        if s_net is None:
            raise ValueError(f"{self.network.name}: no std to blend with (no calibration)")
        return blend(q_net, s_net, self.analytical.predict(batch), self.s_ana)

    def predict(self, batch: SequenceBatch) -> np.ndarray:
        return self.predict_with_std(batch)[0]

    def stream(self) -> Stream:
        return _BlendStream(self)

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": "blend",
            "hand": self.hand.name,
            "network": self.network.describe(),
            "analytical_std_rad": self.s_ana.tolist(),
            "std_scale": None if self.calibration is None else self._scale.tolist(),
            "std_nu": None if self.calibration is None else self.calibration.nu,
        }


class _BlendStream(Stream):
    def __init__(self, est: BlendEstimator) -> None:
        self.est = est
        self.net = est.network.stream()
        self.ana = est.analytical.stream()
        self.last_std: np.ndarray | None = None

    def reset(self) -> None:
        self.net.reset()
        self.ana.reset()
        self.last_std = None

    def step(self, g: np.ndarray, c: np.ndarray) -> np.ndarray:
        q_net = self.net.step(g, c)
        q_ana = self.ana.step(g, c)
        q, std = blend(q_net, self.net.last_std, q_ana, self.est.s_ana)
        self.last_std = std * self.est._scale
        return q


def load_blend(network: Any, folder: str | Path) -> BlendEstimator:
    """The blend of ``network`` with the analytical std stored in ``folder/prior.json``, and
    the blend's calibration where the file has one (``std_scale`` (F, J) and ``nu``)."""
    path = Path(folder) / PRIOR_FILE
    if not path.is_file():
        raise ValueError(f"{path}: missing (the analytical std of the blend)")
    d = json.loads(path.read_text(encoding="utf-8"))
    try:
        cal = None
        if d.get("std_scale") is not None:
            nu = d.get("nu")
            cal = BlendCalibration(
                np.asarray(d["std_scale"], dtype=np.float64),
                None if nu is None else float(nu),
                {"fitted_on": d.get("std_fitted_on")},
            )
        return BlendEstimator(
            network,
            np.asarray(d["analytical_std_rad"], dtype=np.float64),
            float(d.get("analytical_threshold", 0.7)),
            cal,
        )
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{path}: {e}") from None
