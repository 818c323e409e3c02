"""Calibrate a trained network's standard deviation on its validation grasps.

For every std source the network has (variance head, ensemble spread, both, or a constant per
joint; :mod:`gripstate.estimators.networks.uncertainty`), the per-joint scale that makes the
68 % and 95 % intervals cover what they claim on the validation grasps is fitted
(:func:`gripstate.evaluation.calibration.fit_std_scale`); the source kept is the one with the
lowest Gaussian negative log-likelihood on those grasps after scaling (a proper score: with
equal coverage, the sharper std that still covers wins). What every source scored, before and
after scaling, is kept in the calibration's ``info``, so the choice can be checked.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gripstate.dataset.io import Dataset
from gripstate.estimators.networks.estimator import NetworkEstimator
from gripstate.estimators.networks.uncertainty import Calibration
from gripstate.evaluation.calibration import coverage, fit_std_scale, fit_std_shape

__all__ = ["calibrate", "gaussian_nll"]


def gaussian_nll(q: np.ndarray, qhat: np.ndarray, std: np.ndarray) -> float:
    """Mean Gaussian negative log-likelihood (nats per observed angle) of truth ``q``."""
    ok = np.isfinite(q) & np.isfinite(qhat) & np.isfinite(std) & (std > 0)
    if not ok.any():
        return float("nan")
    e, s = (q - qhat)[ok], std[ok]
    return float(np.mean(0.5 * np.log(2 * np.pi * s**2) + 0.5 * (e / s) ** 2))


def calibrate(
    est: NetworkEstimator,
    dataset: Dataset,
    grasps: list[str],
    source: str | None = None,
    per_joint: bool = True,
    shape: bool = False,
) -> Calibration:
    """The calibration of ``est`` fitted on ``grasps`` of ``dataset`` (its validation grasps).

    Args:
        est: the trained network.
        dataset: data with ground truth.
        grasps: the grasps to fit on (never test grasps).
        source: force one std source (default: the best by validation NLL).
        per_joint: one scale per joint (else one for all).
        shape: also fit the errors' tail shape (``Calibration.nu``) for the chosen source,
            with its scale (:func:`~gripstate.evaluation.calibration.fit_std_shape`); else
            the intervals are Gaussian.
    Raises:
        ValueError: no grasps, or no ground truth in them.
    """
    if not grasps:
        raise ValueError("calibration needs validation grasps")
    batch = dataset.batch(list(grasps))
    qhat, raws = est.predict_raw_stds(batch)
    truth = np.where(batch.mask, batch.q, np.nan)
    if not np.isfinite(truth).any():
        raise ValueError("calibration grasps have no ground truth")
    scores: dict[str, Any] = {}
    fitted: dict[str, np.ndarray] = {}
    for src, raw in raws.items():
        if source is not None and src != source:
            continue
        scale = fit_std_scale(truth, qhat, raw, per_joint=per_joint)
        std = raw * scale
        fitted[src] = scale
        scores[src] = {
            "nll": gaussian_nll(truth, qhat, std),
            "coverage_raw": None if src == "constant" else coverage(truth, qhat, raw)["pooled"],
            "coverage_scaled": coverage(truth, qhat, std)["pooled"],
        }
    if not fitted:
        raise ValueError(f"std source {source!r} is not one of {list(raws)}")
    best = min(fitted, key=lambda s: scores[s]["nll"])
    info: dict[str, Any] = {
        "fitted_on": "validation grasps",
        "grasps": len(batch),
        "levels": [0.6827, 0.95],
        "per_joint": per_joint,
        "sources": scores,
    }
    nu = None
    if shape:
        raw = raws[best]
        nu, fitted[best], losses = fit_std_shape(truth, qhat, raw, per_joint=per_joint)
        info["shape"] = {
            "chosen": "gaussian" if nu is None else nu,
            "coverage_loss": losses,  # sum over the levels of (coverage - level)^2, pooled
            "coverage_scaled": coverage(truth, qhat, raw * fitted[best], nu=nu)["pooled"],
        }
    return Calibration(best, fitted[best], info, nu)
