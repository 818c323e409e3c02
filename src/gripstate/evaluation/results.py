"""The numbers of an evaluation: from predictions to the ``metrics.json`` dictionary.

Input: the evaluated grasps (a :class:`~gripstate.dataset.SequenceBatch`, N grasps) and, per
estimator, one prediction per seed ``q (S, N, T, F, J)`` rad. A single-split evaluation has
S = 1; a cross-validated one has one prediction per training seed, each grasp predicted by the
networks of the fold that held it out, plus ``folds (S, N)``, the fold of each grasp.

Every mean pools the observed errors of all seeds (equal grasps per seed, so it is the mean
over seeds of each seed's mean); intervals are BCa bootstrap intervals over clusters (objects
by default: an object's grasps are not independent), the copies of a grasp under every seed
always resampled together; differences are paired (the same clusters drawn for both sides).
``seeds`` holds the spread over seeds and ``folds`` the per-fold table.

Estimators that give a per-joint standard deviation (``predict_with_std``) also get the
coverage of their nominal intervals (Gaussian, or Student-t with the calibration's ``nu``)
and a reliability curve (:func:`uncertainty_metrics`, from
:mod:`gripstate.evaluation.calibration`), pooled over seeds, grasps and joints.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from gripstate.dataset.sequences import SequenceBatch
from gripstate.evaluation import calibration as C
from gripstate.evaluation import metrics as M

__all__ = [
    "Scored",
    "score",
    "metrics_dict",
    "uncertainty_metrics",
    "grasp_table",
    "clean",
    "PARTS",
]

PARTS = ("whole_motion", "end_state")


@dataclass
class Scored:
    """Errors of every estimator on the same grasps, seeds stacked along the grasp axis.

    Attributes:
        batch: the N evaluated grasps.
        names: estimator names, in order.
        n_seeds: S.
        errors: name -> (S * N, T, F, J) absolute errors, rad, NaN = no ground truth; row
            ``s * N + n`` is grasp n under seed s.
        ends: name -> (S * N, F, J) end-state errors, rad.
        folds: (S, N) fold of each grasp per seed, or None (a single split).
    """

    batch: SequenceBatch
    names: list[str]
    n_seeds: int
    errors: dict[str, np.ndarray]
    ends: dict[str, np.ndarray]
    folds: np.ndarray | None = None

    @property
    def objects(self) -> list[str]:
        """(S * N,) object of each stacked row."""
        return list(self.batch.objects) * self.n_seeds

    @property
    def g(self) -> np.ndarray:
        """(S * N, T, F) motor positions of each stacked row."""
        return np.concatenate([self.batch.g] * self.n_seeds, axis=0)


def score(
    predictions: Mapping[str, np.ndarray], batch: SequenceBatch, folds: np.ndarray | None = None
) -> Scored:
    """Check predictions ``name -> (S, N, T, F, J)`` (or (N, T, F, J) for S = 1) and turn
    them into errors.

    Raises:
        ValueError: a wrong shape, or NaN/inf where ground truth exists.
    """
    mask = batch.mask
    errors, ends, n_seeds = {}, {}, None
    for name, q in predictions.items():
        q = np.asarray(q, dtype=np.float64)
        if q.ndim == 4:
            q = q[None]
        if q.shape[1:] != batch.q.shape:
            raise ValueError(
                f"estimator {name!r} returned shape {q.shape[1:]}, expected {batch.q.shape} "
                "(N grasps, T samples, F fingers, J joints)"
            )
        if n_seeds is None:
            n_seeds = q.shape[0]
        elif q.shape[0] != n_seeds:
            raise ValueError(f"estimator {name!r}: {q.shape[0]} seeds, the others {n_seeds}")
        es, ee = [], []
        for s in range(q.shape[0]):
            missing = M.missing_predictions(q[s], mask)
            if missing:
                raise ValueError(
                    f"estimator {name!r} returned NaN/inf at {missing} of {int(mask.sum())} "
                    "samples that have ground truth"
                )
            e = M.abs_errors(q[s], batch.q, mask)
            es.append(e)
            ee.append(M.end_state_errors(e, mask))
        errors[name], ends[name] = np.concatenate(es), np.concatenate(ee)
    if folds is not None:
        folds = np.asarray(folds, dtype=np.int64)
        if folds.shape != (n_seeds or 1, len(batch)):
            raise ValueError(f"folds has shape {folds.shape}, expected {(n_seeds, len(batch))}")
    return Scored(batch, list(predictions), n_seeds or 1, errors, ends, folds)


def _means(errors: np.ndarray, keys: Sequence[str]) -> dict[str, float]:
    """{joint key: mean, ..., "overall": mean} of errors (..., J), rad, NaN if none."""
    flat = errors.reshape(-1, errors.shape[-1])
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(flat)
        s, n = np.where(ok, flat, 0.0).sum(0), ok.sum(0)
        out = {k: float(s[j] / n[j]) if n[j] else math.nan for j, k in enumerate(keys)}
        out["overall"] = float(s.sum() / n.sum()) if n.sum() else math.nan
    return out


def clean(obj: Any) -> Any:
    """JSON-safe copy: numpy -> Python, NaN/inf -> None."""
    from pathlib import Path

    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _grasp_means(errors: np.ndarray) -> np.ndarray:
    """(rows,) pooled mean error of each stacked row, NaN if none."""
    s, c = M.grasp_sums(errors)
    with np.errstate(invalid="ignore", divide="ignore"):
        return s.sum(1) / c.sum(1)


def _worst(sc: Scored, name: str, k: int) -> list[dict[str, Any]]:
    """The k grasps of largest whole-motion error (mean over seeds)."""
    S, N = sc.n_seeds, len(sc.batch)
    e = sc.errors[name]
    with np.errstate(invalid="ignore", divide="ignore"):
        whole = np.nanmean(_grasp_means(e).reshape(S, N), axis=0)
        end = np.nanmean(_grasp_means(sc.ends[name]).reshape(S, N), axis=0)
        fs = np.where(np.isfinite(e), e, 0).sum(axis=(1, 3)).reshape(S, N, -1).sum(0)
        fc = np.isfinite(e).sum(axis=(1, 3)).reshape(S, N, -1).sum(0)
        f_whole = fs / fc  # (N, F)
    order = np.argsort(np.where(np.isfinite(whole), -whole, np.inf), kind="stable")
    out = []
    for i in order[:k]:
        if not np.isfinite(whole[i]):
            continue
        wf = int(np.nanargmax(np.where(np.isfinite(f_whole[i]), f_whole[i], -np.inf)))
        out.append(
            {
                "grasp": sc.batch.grasps[i],
                "object": sc.batch.objects[i],
                "whole_motion": float(whole[i]),
                "end_state": float(end[i]),
                "worst_finger": sc.batch.fingers[wf],
                "worst_finger_error": float(f_whole[i, wf]),
            }
        )
    return out


def _seed_spread(sc: Scored, name: str, keys: list[str]) -> dict[str, Any]:
    S, N = sc.n_seeds, len(sc.batch)
    out: dict[str, Any] = {}
    for part, arr in (("whole_motion", sc.errors[name]), ("end_state", sc.ends[name])):
        per = [_means(arr[s * N : (s + 1) * N], keys) for s in range(S)]
        out[part] = {
            k: {
                "per_seed": [p[k] for p in per],
                "std": float(np.std([p[k] for p in per])) if S > 1 else 0.0,
                "min": float(np.min([p[k] for p in per])),
                "max": float(np.max([p[k] for p in per])),
            }
            for k in [*keys, "overall"]
        }
    return out


def _fold_table(sc: Scored, keys: list[str]) -> list[dict[str, Any]]:
    """One row per seed, fold and estimator: its grasps, objects and means."""
    if sc.folds is None:
        return []
    S, N = sc.n_seeds, len(sc.batch)
    rows = []
    for s in range(S):
        for k in sorted(set(sc.folds[s].tolist())):
            sel = np.flatnonzero(sc.folds[s] == k)
            rows_idx = s * N + sel
            for name in sc.names:
                rows.append(
                    {
                        "seed": s,
                        "fold": int(k),
                        "estimator": name,
                        "n_grasps": int(sel.size),
                        "objects": sorted({sc.batch.objects[i] for i in sel}),
                        "whole_motion": _means(sc.errors[name][rows_idx], keys),
                        "end_state": _means(sc.ends[name][rows_idx], keys),
                    }
                )
    return rows


def estimator_metrics(
    sc: Scored,
    name: str,
    kind: str,
    description: Mapping[str, Any],
    joint_keys: list[str],
    edges: np.ndarray,
    cfg: Any,
) -> dict[str, Any]:
    """Everything ``metrics.json`` holds about one estimator (see docs/evaluation.md)."""
    e, end = sc.errors[name], sc.ends[name]
    cl = sc.objects if cfg.cluster == "object" else _row_ids(sc)
    boot = (cfg.n_bootstrap, cfg.confidence, cfg.seed)
    stats = {
        "whole_motion": M.joint_summary(e, joint_keys, *boot, clusters=cl),
        "end_state": M.joint_summary(end, joint_keys, *boot, clusters=cl),
    }
    per_finger = {
        f: {
            "whole_motion": _means(e[:, :, i], joint_keys),
            "end_state": _means(end[:, i], joint_keys),
        }
        for i, f in enumerate(sc.batch.fingers)
    }
    objects = np.asarray(sc.objects)
    per_object = {}
    for obj in sorted(set(sc.batch.objects)):
        sel = objects == obj
        per_object[obj] = {
            "n_grasps": int(sel.sum()) // sc.n_seeds,
            "whole_motion": _means(e[sel], joint_keys),
            "end_state": _means(end[sel], joint_keys),
        }
    g = sc.g
    binned = M.binned_errors(g, e, edges)
    s, c = M.grasp_sums(e)
    es, ec = M.grasp_sums(end)
    return {
        "kind": kind,
        "whole_motion": {k: v["mean"] for k, v in stats["whole_motion"].items()},
        "end_state": {k: v["mean"] for k, v in stats["end_state"].items()},
        "stats": stats,
        "seeds": _seed_spread(sc, name, joint_keys),
        "per_finger": per_finger,
        "per_object": per_object,
        "by_motor_position": binned,
        "closing_trend": M.closing_trend(g, e, binned, *boot, clusters=cl),
        "joint_differences": {
            "whole_motion": M.joint_differences(e, joint_keys, *boot, clusters=cl),
            "end_state": M.joint_differences(end, joint_keys, *boot, clusters=cl),
        },
        "end_minus_whole": M.paired_bootstrap_difference(
            es.sum(1), ec.sum(1), s.sum(1), c.sum(1), *boot, clusters=cl
        ),
        "worst_grasps": _worst(sc, name, cfg.worst_k),
        "description": clean(dict(description)),
    }


def _row_ids(sc: Scored) -> list[str]:
    """Cluster = grasp: a grasp's copies under every seed stay together."""
    return list(sc.batch.grasps) * sc.n_seeds


def comparisons(sc: Scored, cfg: Any) -> dict[str, list[dict[str, Any]]]:
    """Paired differences of overall error, every ordered pair of estimators, both parts."""
    cl = sc.objects if cfg.cluster == "object" else _row_ids(sc)
    out: dict[str, list[dict[str, Any]]] = {}
    for part in PARTS:
        src = sc.errors if part == "whole_motion" else sc.ends
        sums = {n: M.grasp_sums(src[n]) for n in sc.names}
        rows = []
        for a in sc.names:
            for b in sc.names:
                if a == b:
                    continue
                (sa, ca), (sb, cb) = sums[a], sums[b]
                d = M.paired_bootstrap_difference(
                    sa.sum(1), ca.sum(1), sb.sum(1), cb.sum(1),
                    cfg.n_bootstrap, cfg.confidence, cfg.seed, clusters=cl,
                )  # fmt: skip
                rows.append({"a": a, "b": b, **d})
        out[part] = rows
    return out


def metrics_dict(
    sc: Scored,
    kinds: Mapping[str, str],
    descriptions: Mapping[str, Mapping[str, Any]],
    joint_keys: list[str],
    edges: np.ndarray,
    cfg: Any,
    dataset_info: Mapping[str, Any],
    protocol: Mapping[str, Any],
) -> dict[str, Any]:
    """The ``metrics.json`` dictionary (before the findings and the figures are added)."""
    from gripstate.evaluation.paper import PAPER_TABLE_II
    from gripstate.provenance import versions

    est = {
        n: estimator_metrics(sc, n, kinds[n], descriptions[n], joint_keys, edges, cfg)
        for n in sc.names
    }
    return {
        "units": "rad",
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "joints": joint_keys,
        "protocol": dict(protocol),
        "estimators": est,
        "comparisons": comparisons(sc, cfg),
        "folds": _fold_table(sc, joint_keys),
        "paper_table_ii": PAPER_TABLE_II,
        "config": cfg.to_dict(),
        "versions": versions(),
        "dataset": dict(dataset_info),
    }


def _per_seed(a: np.ndarray) -> np.ndarray:
    """(S, N, T, F, J) float64 from (S, N, T, F, J) or (N, T, F, J)."""
    a = np.asarray(a, dtype=np.float64)
    return a[None] if a.ndim == 4 else a


def uncertainty_metrics(
    batch: SequenceBatch,
    predictions: Mapping[str, np.ndarray],
    stds: Mapping[str, np.ndarray | None],
    info: Mapping[str, Mapping[str, Any]] | None = None,
    levels: Sequence[float] = C.LEVELS,
) -> dict[str, Any]:
    """Coverage of the nominal intervals (Gaussian unless ``std_nu``) and the reliability curve
    of every estimator that gives a standard deviation (``metrics["uncertainty"]``, see
    docs/evaluation.md).

    Args:
        batch: the N evaluated grasps (truth ``q``, NaN or outside ``valid`` = not observed).
        predictions: name -> (S, N, T, F, J) or (N, T, F, J) estimates, rad (as :func:`score`).
        stds: name -> the std of that estimate, the prediction's shape or (N, T, F, J) for
            every seed, rad; None (or a name left out) = no std, and the estimator is absent
            from the result.
        info: name -> facts stored beside its coverage (e.g. ``std_source``, ``calibrated``;
            ``std_nu``, the tail shape of its intervals, see :func:`calibration.z_of`).
        levels: nominal probabilities of the central intervals ``qhat +- z_p * std``.
    Returns:
        ``{"levels": [...], "estimators": {name: {"std_source", "calibrated", "n_observed",
        "n_samples", "mean_std", "coverage": calibration.coverage(...), "reliability":
        calibration.reliability(...)}}}``; every seed's copy of a grasp is pooled (so a
        cross-validation pools its folds' test grasps); coverages are fractions in [0, 1].
    Raises:
        ValueError: a std for an unknown estimator, or of the wrong shape.
    """
    unknown = sorted(set(stds) - set(predictions))
    if unknown:
        raise ValueError(f"std given for unknown estimators {unknown}")
    truth = np.where(batch.mask, batch.q, np.nan)  # (N, T, F, J)
    out: dict[str, Any] = {}
    for name, std in stds.items():
        if std is None:
            continue
        q = _per_seed(predictions[name])
        s = _per_seed(std)
        if s.shape[1:] != q.shape[1:] or s.shape[0] not in (1, q.shape[0]):
            raise ValueError(
                f"estimator {name!r}: std has shape {np.shape(std)}, its prediction "
                f"{np.shape(predictions[name])}"
            )
        s = np.broadcast_to(s, q.shape)
        flat = (-1, *q.shape[2:])  # seeds stacked along the grasp axis
        t = np.broadcast_to(truth, q.shape).reshape(flat)
        qh, sh = q.reshape(flat), s.reshape(flat)
        nu = dict((info or {}).get(name, {})).get("std_nu")  # the intervals' tail shape
        cov = C.coverage(t, qh, sh, levels, nu=nu)
        counted = np.isfinite(C.standardised_errors(t, qh, sh))
        out[name] = {
            **dict((info or {}).get(name, {})),
            "n_observed": int(np.isfinite(t).sum()),
            "n_samples": cov["samples"],
            "mean_std": float(sh[counted].mean()) if counted.any() else math.nan,
            "coverage": cov,
            "reliability": C.reliability(t, qh, sh, nu=nu),
        }
    return {"levels": [float(p) for p in levels], "estimators": out}


def grasp_table(sc: Scored, joint_names: list[str]) -> pd.DataFrame:
    """One row per estimator, seed, grasp, finger and joint: whole-motion and end-state error
    (``per_grasp.csv``)."""
    S, N = sc.n_seeds, len(sc.batch)
    frames = []
    F, J = len(sc.batch.fingers), len(joint_names)
    for name in sc.names:
        e, end = sc.errors[name], sc.ends[name]
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(e)
            whole = np.where(ok, e, 0).sum(1) / ok.sum(1)  # (S*N, F, J)
            n = ok.sum(1)
        rows = S * N * F * J
        seed = np.repeat(np.arange(S), N * F * J)
        grasp_i = np.tile(np.repeat(np.arange(N), F * J), S)
        fold = (
            sc.folds[seed, grasp_i] if sc.folds is not None else np.full(rows, -1, dtype=np.int64)
        )
        frames.append(
            pd.DataFrame(
                {
                    "estimator": name,
                    "seed": seed,
                    "fold": fold,
                    "grasp": np.asarray(sc.batch.grasps, dtype=object)[grasp_i],
                    "object": np.asarray(sc.batch.objects, dtype=object)[grasp_i],
                    "finger": np.tile(np.repeat(np.asarray(sc.batch.fingers), J), S * N),
                    "joint": np.tile(np.asarray(joint_names), S * N * F),
                    "whole_motion_rad": whole.reshape(-1),
                    "end_state_rad": end.reshape(-1),
                    "n_samples": n.reshape(-1).astype(np.int64),
                }
            )
        )
    return pd.concat(frames, ignore_index=True)
