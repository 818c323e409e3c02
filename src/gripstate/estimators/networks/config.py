"""The architecture of a learned estimator, as a typed config stored in every run folder.

A :class:`NetworkConfig` says how the hand's signals are laid out for the network, which
input features it reads and what it predicts:

* ``layout="finger"``: one network shared by all fingers (the paper's *equal finger*); each
  finger is its own sequence ``(T, D)`` -> ``(T, J)``.
* ``layout="hand"``: one sequence per grasp with every finger's features side by side (the
  paper's *entire hand*): ``(T, F * D)`` -> ``(T, F * J)``.
* ``layout="shared"`` (gripstate's): one network shared by all fingers like ``"finger"``, but
  each finger's sequence also carries the whole hand's features and a one-hot finger id:
  ``(T, D + F * D + F)`` -> ``(T, J)``. Every finger's data trains the same weights (three
  times the data per weight of the entire hand), and every finger still sees the others.

Features per finger (``D`` is the sum of their widths, S sensors and J joints per finger):
``g`` motor position (1), ``c`` contact readings (S), ``dg`` change of g since the previous
sample (1), ``cmax`` running maximum of each contact over the current closing motion (S; it
starts over when the finger's motor retreats ``cmax_retreat_counts`` below its highest
position, see :func:`.features.contact_max`), ``openloop`` and ``analytical`` the estimates of
those estimators (J each). ``residual`` makes the network
predict the correction to one of those estimates instead of the angles themselves.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from gripstate.config import config_from_dict

__all__ = ["NetworkConfig", "FEATURES", "BASE_FEATURES", "CELLS", "LAYOUTS", "CMAX_RETREAT_COUNTS"]

FEATURES = ("g", "c", "dg", "cmax", "openloop", "analytical")
BASE_FEATURES = ("openloop", "analytical")  # features that are another estimator's output
CELLS = ("lstm", "gru")
LAYOUTS = ("finger", "hand", "shared")

#: The default ``cmax_retreat_counts``: how far (motor register counts) a finger's motor must
#: fall below its highest position of the current closing before ``cmax`` starts over. Above
#: the largest dip of a closing motion in the simulated datasets (10 counts: the motor yields a
#: little under load), well below an opening (the hand opens over about 230 counts), so
#: ``cmax`` of a closing-only grasp is the plain running maximum, and a re-close after an
#: opening does not inherit the last grasp's contacts.
CMAX_RETREAT_COUNTS = 16.0


@dataclass(frozen=True)
class NetworkConfig:
    """Architecture of a recurrent estimator (validated on creation).

    Attributes:
        layout: ``"finger"`` (fingers pooled, one shared network), ``"hand"`` (all fingers
            in one input vector) or ``"shared"`` (pooled, with the hand as context).
        cell: ``"lstm"`` or ``"gru"``.
        hidden: units per recurrent layer.
        layers: recurrent layers.
        head: sizes of the Linear+ReLU layers between the recurrent part and the output.
        features: input features per finger, see the module docstring.
        residual: None, or a base feature (``"openloop"``/``"analytical"``) the network
            corrects: q = base + network output.
        uncertainty: also predict a log-variance per joint (trained with a Gaussian NLL).
        dropout: dropout between recurrent layers (only with ``layers > 1``).
        analytical_threshold: contact threshold of the analytical estimate feature.
        ensemble: independently initialised copies of the network, averaged.
        cmax_retreat_counts: the motor retreat (counts) that starts ``cmax`` over; None: never
            (the running maximum since the grasp began, as before this field existed: a run
            folder written then loads with None, so it keeps the feature it was trained on).
    """

    layout: str = "hand"
    cell: str = "lstm"
    hidden: int = 37
    layers: int = 1
    head: tuple[int, ...] = (184,)
    features: tuple[str, ...] = ("g", "c")
    residual: str | None = None
    uncertainty: bool = False
    dropout: float = 0.0
    analytical_threshold: float = 0.7
    ensemble: int = 1
    cmax_retreat_counts: float | None = CMAX_RETREAT_COUNTS

    def __post_init__(self) -> None:
        object.__setattr__(self, "head", tuple(int(h) for h in self.head))
        object.__setattr__(self, "features", tuple(str(f) for f in self.features))
        if self.layout not in LAYOUTS:
            raise ValueError(f"network.layout: expected one of {LAYOUTS}, got {self.layout!r}")
        if self.cell not in CELLS:
            raise ValueError(f"network.cell: expected one of {CELLS}, got {self.cell!r}")
        if not (isinstance(self.hidden, int) and self.hidden >= 1):
            raise ValueError(f"network.hidden: expected a positive integer, got {self.hidden!r}")
        if not (isinstance(self.layers, int) and self.layers >= 1):
            raise ValueError(f"network.layers: expected a positive integer, got {self.layers!r}")
        if any(h < 1 for h in self.head):
            raise ValueError(f"network.head: layer sizes must be positive, got {self.head}")
        if not self.features:
            raise ValueError("network.features: expected at least one feature")
        bad = [f for f in self.features if f not in FEATURES]
        if bad or len(set(self.features)) != len(self.features):
            raise ValueError(
                f"network.features: expected distinct names from {FEATURES}, got "
                f"{list(self.features)}"
            )
        if self.residual is not None and self.residual not in BASE_FEATURES:
            raise ValueError(
                f"network.residual: expected None or one of {BASE_FEATURES}, got {self.residual!r}"
            )
        if not (isinstance(self.ensemble, int) and self.ensemble >= 1):
            raise ValueError(f"network.ensemble: expected an integer >= 1, got {self.ensemble!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"network.dropout: expected a value in [0, 1), got {self.dropout}")
        r = self.cmax_retreat_counts
        if r is not None and not (isinstance(r, int | float) and r > 0 and r == r):
            raise ValueError(
                f"network.cmax_retreat_counts: expected None or a positive number, got {r!r}"
            )
        if not 0.0 <= self.analytical_threshold <= 1.0:
            raise ValueError(
                "network.analytical_threshold: expected a value in [0, 1], got "
                f"{self.analytical_threshold}"
            )

    @property
    def base_estimates(self) -> tuple[str, ...]:
        """The other estimators whose output this network needs (features or residual)."""
        need = [f for f in self.features if f in BASE_FEATURES]
        if self.residual is not None and self.residual not in need:
            need.append(self.residual)
        return tuple(need)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["head"] = list(self.head)
        d["features"] = list(self.features)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "network config") -> NetworkConfig:
        """Parse :meth:`to_dict` output; unknown or ill-typed fields name ``source``. A config
        without ``cmax_retreat_counts`` (written before it existed) gets None: its feature."""
        if isinstance(d, dict) and "cmax_retreat_counts" not in d:
            d = {**d, "cmax_retreat_counts": None}
        return config_from_dict(cls, d, source)

    @property
    def cmax_retreat(self) -> float:
        """``cmax_retreat_counts`` as a number (infinity for None: never starts over)."""
        r = self.cmax_retreat_counts
        return float("inf") if r is None else float(r)
