"""Input features of the learned estimators, in a batch form and a live (one sample) form.

Both forms compute the same numbers (tested): :func:`batch_features` for whole padded
sequences, :class:`FeatureStream` for one sample at a time. Every feature is causal (it depends
on the past and the present only), so a network's output at sample t never depends on later
samples, which is what lets training cut each sequence after its last ground truth.

Per finger, in this order (S sensors, J joints per finger):

======================  =====  ===============================================================
feature                 width  meaning
======================  =====  ===============================================================
``g``                   1      motor position, counts
``c``                   S      contact readings in [0, 1]
``dg``                  1      g[t] - g[t-1], counts (0 at the first sample)
``cmax``                S      running maximum of each contact reading over the current closing
                               motion: since the grasp began, or since the finger's motor last
                               retreated (see :func:`contact_max`)
``openloop``            J      the open-loop estimate (free closing of g), rad
``analytical``          J      Franchi & Hauser's hybrid-model estimate, rad
======================  =====  ===============================================================
"""

from __future__ import annotations

import numpy as np

from gripstate.dataset.sequences import SequenceBatch
from gripstate.estimators.base import Estimator, Stream
from gripstate.estimators.networks.config import CMAX_RETREAT_COUNTS, NetworkConfig
from gripstate.hand import Hand

__all__ = [
    "CMAX_RETREAT_COUNTS",
    "contact_max",
    "feature_width",
    "feature_names",
    "base_estimator",
    "batch_features",
    "FeatureStream",
]


def contact_max(
    g: np.ndarray, c: np.ndarray, retreat_counts: float | None = CMAX_RETREAT_COUNTS
) -> np.ndarray:
    """The ``cmax`` feature of whole sequences: the running maximum of each contact reading over
    the current closing motion of its finger.

    Per finger, with ``peak`` the highest motor position since the last start::

        start at t = 0 or when g[t] < peak[t-1] - retreat_counts:
            peak[t] = g[t];                 cmax[t] = c[t]
        else:
            peak[t] = max(peak[t-1], g[t]); cmax[t] = max(cmax[t-1], c[t])

    (strictly below: a motor exactly ``retreat_counts`` below its peak does not start over).
    While the hand opens, ``cmax`` therefore starts over every ``retreat_counts`` counts and ends
    near the open hand's readings; closing again, it rises only with the new contacts. g is
    register counts (integers), so float32 (the ONNX graph) and float64 decide alike.

    Args:
        g: ``(N, T, F)`` motor positions, counts.
        c: ``(N, T, F, S)`` contact readings.
        retreat_counts: the retreat that starts a new closing motion, counts; None: never
            (the running maximum since the grasp began).
    Returns:
        ``(N, T, F, S)``, NaN where ``np.maximum`` gives NaN: a NaN reading stays until the
        next start; a NaN motor position makes the peak NaN, and nothing starts over for the
        rest of the grasp.
    """
    retreat = float("inf") if retreat_counts is None else float(retreat_counts)
    g = np.asarray(g, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    out = np.empty(np.broadcast_shapes(c.shape), dtype=np.float64)
    if c.shape[1] == 0:
        return out
    peak = g[:, 0].copy()  # (N, F)
    m = c[:, 0].copy()  # (N, F, S)
    out[:, 0] = m
    for t in range(1, c.shape[1]):
        start = g[:, t] < peak - retreat  # (N, F)
        peak = np.where(start, g[:, t], np.maximum(peak, g[:, t]))
        m = np.where(start[..., None], c[:, t], np.maximum(m, c[:, t]))
        out[:, t] = m
    return out


def feature_width(name: str, hand: Hand) -> int:
    """Width of one feature per finger."""
    return {
        "g": 1,
        "c": hand.n_sensors,
        "dg": 1,
        "cmax": hand.n_sensors,
        "openloop": hand.n_joints,
        "analytical": hand.n_joints,
    }[name]


def feature_names(config: NetworkConfig, hand: Hand) -> list[str]:
    """Names of the D per-finger channels, e.g. ``["g", "c1", "c2", "c3"]``."""
    out: list[str] = []
    sensors = [s for s in hand.fingers[0].sensors]
    joints = [j.name for j in hand.fingers[0].joints]
    for f in config.features:
        if f in ("g", "dg"):
            out.append(f)
        elif f in ("c", "cmax"):
            out += [f"{f}{s}" for s in sensors]
        else:
            out += [f"{f}{j}" for j in joints]
    return out


def base_estimator(name: str, config: NetworkConfig, hand: Hand) -> Estimator:
    """The estimator behind a base feature (``openloop`` or ``analytical``)."""
    if name == "openloop":
        from gripstate.estimators.openloop import OpenLoopEstimator

        return OpenLoopEstimator(hand)
    if name == "analytical":
        from gripstate.estimators.analytical import AnalyticalEstimator

        return AnalyticalEstimator(hand, threshold=config.analytical_threshold)
    raise ValueError(f"unknown base estimate {name!r}")


def base_predictions(
    batch: SequenceBatch, config: NetworkConfig, hand: Hand
) -> dict[str, np.ndarray]:
    """Each base estimate the config needs, ``(N, T, F, J)`` rad, NaN on padding."""
    return {n: base_estimator(n, config, hand).predict(batch) for n in config.base_estimates}


def _fill_padding(a: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Repeat the last valid sample over the padding of ``a (N, T, ...)`` (no NaN left)."""
    T = a.shape[1]
    idx = np.minimum(np.arange(T)[None, :], np.maximum(lengths[:, None] - 1, 0))
    out = np.take_along_axis(a, idx.reshape(idx.shape + (1,) * (a.ndim - 2)), axis=1)
    return np.nan_to_num(out, nan=0.0)


def batch_features(
    batch: SequenceBatch,
    config: NetworkConfig,
    hand: Hand,
    base: dict[str, np.ndarray] | None = None,
) -> np.ndarray:
    """Per-finger features of whole sequences.

    Args:
        batch: ``g (N, T, F)``, ``c (N, T, F, S)``, ``lengths (N,)``.
        config: which features.
        hand: sizes.
        base: precomputed base estimates (``name -> (N, T, F, J)``), else computed here.
    Returns:
        ``(N, T, F, D)`` float64, finite everywhere (padding repeats the last sample).
    """
    if base is None:
        base = base_predictions(batch, config, hand)
    g = batch.g.astype(np.float64)  # (N, T, F)
    c = batch.c.astype(np.float64)  # (N, T, F, S)
    parts = []
    for f in config.features:
        if f == "g":
            parts.append(g[..., None])
        elif f == "c":
            parts.append(c)
        elif f == "dg":
            dg = np.zeros_like(g)
            dg[:, 1:] = g[:, 1:] - g[:, :-1]
            parts.append(dg[..., None])
        elif f == "cmax":
            parts.append(contact_max(g, c, config.cmax_retreat_counts))
        else:
            parts.append(_fill_padding(base[f], batch.lengths))
    return np.concatenate(parts, axis=-1)


class FeatureStream:
    """The live form of :func:`batch_features`.

    ``step(g (F,), c (F, S))`` returns the features ``(F, D)`` and the base estimates
    (``name -> (F, J)`` rad) of this sample.
    """

    def __init__(self, config: NetworkConfig, hand: Hand) -> None:
        self.config = config
        self.hand = hand
        self._base: dict[str, Stream] = {
            n: base_estimator(n, config, hand).stream() for n in config.base_estimates
        }
        self.reset()

    def reset(self) -> None:
        self._g_prev: np.ndarray | None = None
        self._cmax: np.ndarray | None = None
        self._peak: np.ndarray | None = None  # (F,) the motor's highest position this closing
        for s in self._base.values():
            s.reset()

    def step(self, g: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        g = np.asarray(g, dtype=np.float64).reshape(self.hand.n_fingers)
        c = np.asarray(c, dtype=np.float64).reshape(self.hand.n_fingers, self.hand.n_sensors)
        base = {n: s.step(g, c) for n, s in self._base.items()}
        dg = np.zeros_like(g) if self._g_prev is None else g - self._g_prev
        self._g_prev = g.copy()
        if self._cmax is None or self._peak is None:
            self._peak, self._cmax = g.copy(), c.copy()
        else:  # contact_max, one sample
            start = g < self._peak - self.config.cmax_retreat
            self._peak = np.where(start, g, np.maximum(self._peak, g))
            self._cmax = np.where(start[:, None], c, np.maximum(self._cmax, c))
        parts = []
        for f in self.config.features:
            if f == "g":
                parts.append(g[:, None])
            elif f == "c":
                parts.append(c)
            elif f == "dg":
                parts.append(dg[:, None])
            elif f == "cmax":
                parts.append(self._cmax)  # concatenate copies
            else:
                parts.append(np.nan_to_num(base[f], nan=0.0))
        return np.concatenate(parts, axis=-1), base
