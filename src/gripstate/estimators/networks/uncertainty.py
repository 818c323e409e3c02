"""Per-joint standard deviations of a network's estimate, and their calibration.

A network can say how unsure it is in up to three ways (``SOURCES``):

* ``"head"``: the variance head (``NetworkConfig.uncertainty``), trained with a Gaussian
  negative log-likelihood; with an ensemble, the mean of the members' variances.
* ``"spread"``: the variance of the ensemble members' means (``ensemble > 1``): how much
  independently initialised networks disagree.
* ``"total"``: head + spread (the variance of the members' mixture).
* ``"constant"``: no input-dependent source at all (one network, no head): one standard
  deviation per joint, the scale alone (the validation error's spread).

A :class:`Calibration` (``calibration.json`` in a run folder) names the source and a scale per
joint ``(F, J)``, fitted on validation grasps so that the nominal intervals cover what they
claim (:func:`gripstate.evaluation.calibration.fit_std_scale`). Calibrated std =
scale * raw std (for ``"constant"``: scale, rad). It may also name the errors' tail shape,
``nu``: the degrees of freedom of a Student-t of that std (None: Gaussian), which sets how
wide the 68 % and 95 % intervals are in stds (:func:`interval_half_width`).

Shapes: B network rows, T samples, O outputs; K ensemble members.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = [
    "SOURCES",
    "interval_half_width",
    "CALIBRATION_FILE",
    "Calibration",
    "available_sources",
    "member_moments",
    "raw_variance",
]

SOURCES = ("head", "spread", "total", "constant")
CALIBRATION_FILE = "calibration.json"


def interval_half_width(level: float | np.ndarray, nu: float | None = None) -> np.ndarray:
    """Half-width in stds of the central interval of probability ``level``: the Gaussian's
    ``Phi^-1((1 + p) / 2)``, or with ``nu`` > 2 a Student-t's of the same standard deviation,
    ``t_nu^-1((1 + p) / 2) * sqrt((nu - 2) / nu)`` (:attr:`Calibration.nu`)."""
    from scipy.stats import norm
    from scipy.stats import t as student_t

    p = 0.5 + 0.5 * np.asarray(level, dtype=np.float64)
    if nu is None:
        return norm.ppf(p)
    if not nu > 2:
        raise ValueError(f"nu {nu}: expected more than 2 degrees of freedom (a finite std)")
    return student_t.ppf(p, nu) * np.sqrt((nu - 2.0) / nu)


def available_sources(uncertainty: bool, ensemble: int) -> tuple[str, ...]:
    """Which std sources a network with a variance head (or not) and ``ensemble`` members has."""
    out = []
    if uncertainty:
        out.append("head")
    if ensemble > 1:
        out.append("spread")
    if uncertainty and ensemble > 1:
        out.append("total")
    out.append("constant")
    return tuple(out)


def member_moments(
    model: torch.nn.Module, xn: torch.Tensor, state: Any = None
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None, Any]:
    """Mean (B, T, O), head variance (B, T, O) or None, spread variance (B, T, O) or None, all
    in normalised units, and the new recurrent state, from normalised inputs ``xn``."""
    mean, logvar, state = model.forward_members(xn, state)  # (K, B, T, O)
    head = None if logvar is None else torch.exp(logvar).mean(0)
    spread = mean.var(0, unbiased=False) if mean.shape[0] > 1 else None
    return mean.mean(0), head, spread, state


def raw_variance(
    source: str, head: np.ndarray | None, spread: np.ndarray | None, shape: tuple[int, ...]
) -> np.ndarray:
    """The uncalibrated variance of ``source`` (normalised units), ``shape``; 1 for constant."""
    if source == "head" and head is not None:
        return head
    if source == "spread" and spread is not None:
        return spread
    if source == "total" and head is not None and spread is not None:
        return head + spread
    if source == "constant":
        return np.ones(shape)
    raise ValueError(f"std source {source!r} is not available for this network")


@dataclass
class Calibration:
    """A std source and its scale per joint, fitted on validation grasps.

    Attributes:
        source: one of :data:`SOURCES`.
        scale: (F, J) factor on the raw std (rad for ``"constant"``).
        info: how it was fitted (grasps, coverage before and after); JSON-able.
        nu: the errors' tail shape, Student-t degrees of freedom (> 2); None: Gaussian. The
            std is the standard deviation either way; ``nu`` sets the intervals' width in stds.
    """

    source: str
    scale: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)
    nu: float | None = None

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"calibration.source: expected one of {SOURCES}, got {self.source!r}")
        self.scale = np.asarray(self.scale, dtype=np.float64)
        if self.scale.ndim != 2 or not np.all(np.isfinite(self.scale)) or np.any(self.scale <= 0):
            raise ValueError("calibration.scale: expected an (F, J) array of positive numbers")
        if self.nu is not None and not (isinstance(self.nu, int | float) and self.nu > 2):
            raise ValueError(f"calibration.nu: expected a number above 2 or null, got {self.nu!r}")

    def to_dict(self) -> dict[str, Any]:
        tail = {} if self.nu is None else {"nu": float(self.nu)}
        return {"source": self.source, "scale": self.scale.tolist(), **tail, **self.info}

    @classmethod
    def from_dict(cls, d: Any, source: str = CALIBRATION_FILE) -> Calibration:
        if not isinstance(d, dict) or "source" not in d or "scale" not in d:
            raise ValueError(f"{source}: expected an object with fields 'source' and 'scale'")
        info = {k: v for k, v in d.items() if k not in ("source", "scale", "nu")}
        try:
            return cls(
                str(d["source"]), np.asarray(d["scale"], dtype=np.float64), info, d.get("nu")
            )
        except (TypeError, ValueError) as e:
            raise ValueError(f"{source}: {e}") from None

    @classmethod
    def read(cls, path: str | Path) -> Calibration | None:
        """The calibration file, None when there is none."""
        path = Path(path)
        if not path.is_file():
            return None
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise ValueError(f"{path}: not valid JSON") from None
        return cls.from_dict(d, str(path))
