"""Error metrics as plain array functions: absolute errors, end states, summaries, bootstrap.

Shapes: N grasps, T time steps (padded), F fingers, J joints per finger. Angles in radians.

* ``abs_errors(pred, truth) -> (N, T, F, J)``: ``|pred - truth|``, NaN where there is no ground
  truth (missing, occluded or padding), so every reduction below is a NaN-aware mean.
* ``end_state_index(mask) -> (N, F)``: the last sample of each finger with ground truth (the
  paper's "end state" of a grasp, per finger, since a finger's sequence stops where its tags
  become occluded); ``-1`` where a finger has none.
* ``grasp_sums(errors) -> (sums, counts)``: per grasp and joint, the sum and the number of
  observed errors. Every mean in gripstate's evaluation is ``sums.sum() / counts.sum()`` (all
  observed samples pooled, as the paper's Table II).
* ``bootstrap_mean_ci`` / ``paired_bootstrap_difference``: BCa intervals from
  :func:`scipy.stats.bootstrap` that resample whole clusters (objects, since an object's grasps
  are not independent; or grasps) of those per-grasp sums, paired for differences.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "abs_errors",
    "missing_predictions",
    "end_state_index",
    "end_state_errors",
    "grasp_sums",
    "cluster_sums",
    "bootstrap_mean_ci",
    "paired_bootstrap_difference",
    "paired_bootstrap_ratio",
    "describe_values",
    "joint_summary",
    "binned_errors",
    "closing_trend",
    "joint_differences",
]


def abs_errors(pred: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Absolute joint errors.

    Args:
        pred: (N, T, F, J) predicted angles, rad.
        truth: (N, T, F, J) ground truth, rad, NaN where not observed.
        mask: optional (N, T, F, J) bool, True where an error should count (e.g.
            ``SequenceBatch.mask``, which also excludes padding).
    Returns:
        (N, T, F, J) ``|pred - truth|`` in rad; NaN where truth is NaN or ``mask`` is False.
        A NaN prediction where truth exists stays NaN (see :func:`missing_predictions`).
    """
    pred = np.asarray(pred, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    if pred.shape != truth.shape:
        raise ValueError(f"pred has shape {pred.shape}, truth {truth.shape}; expected equal")
    err = np.abs(pred - truth)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != truth.shape:
            raise ValueError(f"mask has shape {mask.shape}, expected {truth.shape}")
        err = np.where(mask, err, np.nan)
    return err


def missing_predictions(pred: np.ndarray, mask: np.ndarray) -> int:
    """Number of entries where ground truth exists (``mask``) but ``pred`` is not finite."""
    return int(np.count_nonzero(mask & ~np.isfinite(pred)))


def end_state_index(mask: np.ndarray) -> np.ndarray:
    """Index of the last sample with ground truth, per grasp and finger.

    Args:
        mask: (N, T, F, J) bool, True where ground truth exists. A sample counts for a finger
            when any of its joints is observed.
    Returns:
        (N, F) int64 time index, ``-1`` where the finger has no ground truth at all.
    """
    mask = np.asarray(mask, dtype=bool)
    seen = mask.any(axis=3)  # (N, T, F)
    T = seen.shape[1]
    # last True along T: position of the first True in the reversed array
    last = T - 1 - np.argmax(seen[:, ::-1, :], axis=1)  # (N, F)
    return np.where(seen.any(axis=1), last, -1).astype(np.int64)


def end_state_errors(errors: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Errors at each finger's end state.

    Args:
        errors: (N, T, F, J) from :func:`abs_errors` (NaN = not observed).
        mask: (N, T, F, J) bool; default ``isfinite(errors)``.
    Returns:
        (N, F, J) rad; NaN where the finger has no ground truth (or a joint is not observed at
        the finger's last observed sample).
    """
    if mask is None:
        mask = np.isfinite(errors)
    idx = end_state_index(mask)  # (N, F)
    N, _, F, J = errors.shape
    picked = errors[np.arange(N)[:, None], np.maximum(idx, 0), np.arange(F)[None, :]]  # (N,F,J)
    return np.where((idx >= 0)[:, :, None], picked, np.nan)


def grasp_sums(errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-grasp sums and counts of the observed errors, per joint.

    Args:
        errors: (N, ..., J) NaN where not observed (e.g. (N, T, F, J) or end states (N, F, J)).
    Returns:
        ``sums (N, J)`` in rad and ``counts (N, J)``.
    """
    e = np.asarray(errors, dtype=np.float64)
    e = e.reshape(e.shape[0], -1, e.shape[-1])
    ok = np.isfinite(e)
    return np.where(ok, e, 0.0).sum(axis=1), ok.sum(axis=1).astype(np.float64)


def cluster_sums(
    sums: np.ndarray, counts: np.ndarray, clusters: Sequence[Any] | None
) -> tuple[np.ndarray, np.ndarray]:
    """Per-grasp sums/counts ``(N, ...)`` added up per cluster -> ``(C, ...)``.

    ``clusters`` (N,) labels each grasp with its cluster (its object: an object's grasps are
    not independent); None makes every grasp its own cluster. Clusters come out sorted.
    """
    sums, counts = np.asarray(sums, np.float64), np.asarray(counts, np.float64)
    if clusters is None:
        return sums, counts
    labels = np.asarray([str(c) for c in clusters])
    if labels.shape[0] != sums.shape[0]:
        raise ValueError(f"{labels.shape[0]} cluster labels for {sums.shape[0]} grasps")
    keys, inv = np.unique(labels, return_inverse=True)
    cs = np.zeros((len(keys), *sums.shape[1:]))
    cc = np.zeros((len(keys), *counts.shape[1:]))
    np.add.at(cs, inv, sums)
    np.add.at(cc, inv, counts)
    return cs, cc


def _ratio(s: np.ndarray, n: np.ndarray, axis: int = -1) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sum(s, axis=axis) / np.sum(n, axis=axis)


def _ratio_difference(
    sa: np.ndarray, na: np.ndarray, sb: np.ndarray, nb: np.ndarray, axis: int = -1
) -> np.ndarray:
    return _ratio(sa, na, axis) - _ratio(sb, nb, axis)


def _bca(data: tuple[np.ndarray, ...], statistic, n_resamples: int, confidence: float, seed: int):
    """scipy.stats.bootstrap, BCa, clusters paired across the arrays; (lo, hi).

    NaN where there are fewer than 2 clusters or BCa is undefined for a non-constant
    statistic; where leaving out any one cluster does not change the statistic (every cluster
    alike), the interval is that value (e.g. a constant offset between two estimators). A NaN
    interval makes a finding inconclusive, never holds.
    """
    import warnings

    from scipy.stats import bootstrap

    full = np.asarray(statistic(*data, axis=0), dtype=np.float64)
    shape = full.shape
    nan = np.full(shape, np.nan)
    C = data[0].shape[0]
    if C < 2:
        return nan, nan.copy()
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore")  # degenerate resamples -> NaN, handled below
        res = bootstrap(
            data,
            statistic,
            paired=True,
            vectorized=True,
            axis=0,
            method="BCa",
            n_resamples=n_resamples,
            confidence_level=confidence,
            random_state=np.random.default_rng(seed),
        )
        keep = ~np.eye(C, dtype=bool)
        loo = np.stack([statistic(*(d[keep[i]] for d in data), axis=0) for i in range(C)])
    lo = np.asarray(res.confidence_interval.low, dtype=np.float64).reshape(shape)
    hi = np.asarray(res.confidence_interval.high, dtype=np.float64).reshape(shape)
    flat = np.isfinite(full) & (np.nanmax(np.abs(loo - full), axis=0) <= 1e-12 * (1 + abs(full)))
    lo, hi = np.where(flat, full, lo), np.where(flat, full, hi)
    return lo, hi


def bootstrap_mean_ci(
    sums: np.ndarray,
    counts: np.ndarray,
    n_resamples: int = 1000,
    confidence: float = 0.95,
    seed: int = 0,
    clusters: Sequence[Any] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """BCa bootstrap interval of the pooled mean ``sums.sum(0) / counts.sum(0)``.

    Whole clusters (objects; or grasps when ``clusters`` is None) are resampled with
    replacement by :func:`scipy.stats.bootstrap` (``method="BCa"``), so correlated samples
    within a grasp or an object never split. Same ``seed`` -> same interval.

    Args:
        sums, counts: (N, ...) per-grasp sums and counts (see :func:`grasp_sums`).
        clusters: (N,) cluster of each grasp (e.g. its object), or None.
    Returns:
        ``(lo, hi)`` each of shape ``sums.shape[1:]``, rad; NaN where undefined.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    sums, counts = np.asarray(sums, np.float64), np.asarray(counts, np.float64)
    if sums.shape != counts.shape:
        raise ValueError(f"sums {sums.shape} and counts {counts.shape} differ in shape")
    cs, cc = cluster_sums(sums, counts, clusters)
    if cs.shape[0] < 2:
        nan = np.full(sums.shape[1:], np.nan)
        return nan, nan.copy()
    return _bca((cs, cc), _ratio, n_resamples, confidence, seed)


def _paired(
    arrays: tuple[Any, Any, Any, Any],
    statistic: Any,
    n_resamples: int,
    confidence: float,
    seed: int,
    clusters: Sequence[Any] | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pooled means of A and B and a paired BCa interval of ``statistic`` over clusters,
    from ``(sums_a, counts_a, sums_b, counts_b)`` of equal shape."""
    sa, ca, sb, cb = (np.asarray(x, np.float64) for x in arrays)
    if not sa.shape == ca.shape == sb.shape == cb.shape:
        raise ValueError("paired bootstrap needs sums and counts of equal shape for A and B")
    csa, cca = cluster_sums(sa, ca, clusters)
    csb, ccb = cluster_sums(sb, cb, clusters)
    lo, hi = _bca((csa, cca, csb, ccb), statistic, n_resamples, confidence, seed)
    return _ratio(sa, ca, 0), _ratio(sb, cb, 0), lo, hi


def paired_bootstrap_difference(
    sums_a: np.ndarray,
    counts_a: np.ndarray,
    sums_b: np.ndarray,
    counts_b: np.ndarray,
    n_resamples: int = 1000,
    confidence: float = 0.95,
    seed: int = 0,
    clusters: Sequence[Any] | None = None,
) -> dict[str, Any]:
    """Mean of A minus mean of B, with a paired BCa bootstrap interval over clusters.

    Args:
        sums_a, counts_a, sums_b, counts_b: (N,) or (N, K) per-grasp sums/counts of two
            estimators (or two parts, or two joints) on the same N grasps.
        clusters: (N,) cluster of each grasp (its object), or None (every grasp its own).
    Returns:
        ``{"difference": a - b, "ci": [lo, hi], "mean_a": a, "mean_b": b}`` (floats or lists;
        the interval NaN where undefined).
    """
    a, b, lo, hi = _paired(
        (sums_a, counts_a, sums_b, counts_b),
        _ratio_difference,
        n_resamples,
        confidence,
        seed,
        clusters,
    )
    return {
        "mean_a": _py(a),
        "mean_b": _py(b),
        "difference": _py(a - b),
        "ci": [_py(lo), _py(hi)],
    }


def _ratio_ratio(
    sa: np.ndarray, na: np.ndarray, sb: np.ndarray, nb: np.ndarray, axis: int = -1
) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return _ratio(sa, na, axis) / _ratio(sb, nb, axis)


def paired_bootstrap_ratio(
    sums_a: np.ndarray,
    counts_a: np.ndarray,
    sums_b: np.ndarray,
    counts_b: np.ndarray,
    n_resamples: int = 1000,
    confidence: float = 0.95,
    seed: int = 0,
    clusters: Sequence[Any] | None = None,
) -> dict[str, Any]:
    """Mean of A over mean of B, with a paired BCa bootstrap interval over clusters (e.g. one
    estimator's error in one phase over its error on the same grasps of another dataset).

    Args and clusters as :func:`paired_bootstrap_difference`.
    Returns:
        ``{"ratio": a / b, "ci": [lo, hi], "mean_a": a, "mean_b": b}``.
    """
    a, b, lo, hi = _paired(
        (sums_a, counts_a, sums_b, counts_b),
        _ratio_ratio,
        n_resamples,
        confidence,
        seed,
        clusters,
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        r = a / b
    return {"mean_a": _py(a), "mean_b": _py(b), "ratio": _py(r), "ci": [_py(lo), _py(hi)]}


def _py(x: Any) -> Any:
    """numpy scalar/array -> float / nested list (NaN kept as float nan)."""
    arr = np.asarray(x, dtype=np.float64)
    return float(arr) if arr.ndim == 0 else arr.tolist()


def describe_values(values: np.ndarray) -> dict[str, float | int]:
    """Mean, median, quartiles, std, max and count of the finite entries of ``values`` (rad)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        nan = float("nan")
        return {"mean": nan, "median": nan, "q25": nan, "q75": nan, "std": nan, "max": nan, "n": 0}
    q25, med, q75 = np.quantile(v, [0.25, 0.5, 0.75])
    return {
        "mean": float(v.mean()),
        "median": float(med),
        "q25": float(q25),
        "q75": float(q75),
        "std": float(v.std()),
        "max": float(v.max()),
        "n": int(v.size),
    }


def _with_degrees(stats: dict[str, Any]) -> dict[str, Any]:
    keys = ("mean", "median", "q25", "q75", "std", "max")
    deg = {k: float(np.degrees(stats[k])) for k in keys}
    if "ci" in stats:
        deg["ci"] = [float(np.degrees(x)) for x in stats["ci"]]
    return {**stats, "deg": deg}


def joint_summary(
    errors: np.ndarray,
    joint_keys: Sequence[str],
    n_resamples: int = 1000,
    confidence: float = 0.95,
    seed: int = 0,
    clusters: Sequence[Any] | None = None,
) -> dict[str, dict[str, Any]]:
    """Statistics per joint and overall (all joints pooled), with cluster-bootstrap CIs.

    Args:
        errors: (N, ..., J) rad, NaN = not observed (whole motion (N, T, F, J) or end states
            (N, F, J)); axis 0 must be grasps.
        joint_keys: J names for the output keys (e.g. ``["joint_1", "joint_2", "joint_3"]``).
        clusters: (N,) cluster of each grasp for the bootstrap (its object), or None.
    Returns:
        ``{key: stats, ..., "overall": stats}``; stats hold ``mean median q25 q75 std max`` in
        rad, ``n`` (errors), ``n_grasps`` (grasps with any error), ``ci`` ([lo, hi] of the
        mean) and the same in degrees under ``deg``.
    """
    J = errors.shape[-1]
    if len(joint_keys) != J:
        raise ValueError(f"{len(joint_keys)} joint keys for {J} joints")
    sums, counts = grasp_sums(errors)  # (N, J)
    both_s = np.concatenate([sums, sums.sum(1, keepdims=True)], axis=1)  # (N, J+1)
    both_c = np.concatenate([counts, counts.sum(1, keepdims=True)], axis=1)
    lo, hi = bootstrap_mean_ci(both_s, both_c, n_resamples, confidence, seed, clusters)
    flat = errors.reshape(-1, J)
    out: dict[str, dict[str, Any]] = {}
    for k, key in enumerate([*joint_keys, "overall"]):
        values = flat[:, k] if k < J else flat
        stats: dict[str, Any] = describe_values(values)
        stats["n_grasps"] = int(np.count_nonzero(both_c[:, k] > 0))
        stats["ci"] = [float(lo[k]), float(hi[k])]
        out[key] = _with_degrees(stats)
    return out


def binned_errors(
    x: np.ndarray, errors: np.ndarray, edges: np.ndarray
) -> dict[str, list[float] | list[list[float]]]:
    """Error statistics per bin of a per-sample quantity (e.g. motor position g).

    Args:
        x: (N, T, F) the quantity per sample and finger (motor counts).
        errors: (N, T, F, J) rad, NaN = not observed.
        edges: (B+1,) increasing bin edges; values outside go to the first/last bin.
    Returns:
        ``centres (B,)``, and per bin and joint ``n``, ``mean``, ``median``, ``q25``, ``q75``
        as nested lists (B, J) (NaN for empty bins), plus ``overall_mean (B,)``.
    """
    edges = np.asarray(edges, dtype=np.float64)
    B, J = edges.size - 1, errors.shape[-1]
    xs = np.broadcast_to(np.asarray(x, np.float64)[..., None], errors.shape).reshape(-1, J)
    es = errors.reshape(-1, J)
    which = np.clip(np.searchsorted(edges, xs, side="right") - 1, 0, B - 1)
    res = {k: np.full((B, J), np.nan) for k in ("mean", "median", "q25", "q75")}
    n = np.zeros((B, J), dtype=np.int64)
    overall = np.full(B, np.nan)
    for b in range(B):
        tot_s, tot_n = 0.0, 0
        for j in range(J):
            v = es[(which[:, j] == b) & np.isfinite(es[:, j]), j]
            n[b, j] = v.size
            if v.size:
                res["mean"][b, j] = v.mean()
                res["q25"][b, j], res["median"][b, j], res["q75"][b, j] = np.quantile(
                    v, [0.25, 0.5, 0.75]
                )
                tot_s, tot_n = tot_s + v.sum(), tot_n + v.size
        if tot_n:
            overall[b] = tot_s / tot_n
    return {
        "edges": edges.tolist(),
        "centres": (0.5 * (edges[1:] + edges[:-1])).tolist(),
        "n": n.tolist(),
        **{k: v.tolist() for k, v in res.items()},
        "overall_mean": overall.tolist(),
    }


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman rank correlation (ties get average ranks), NaN when undefined."""
    import warnings

    from scipy.stats import spearmanr

    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(spearmanr(x, y).statistic)


def closing_trend(
    x: np.ndarray,
    errors: np.ndarray,
    binned: dict[str, Any],
    n_resamples: int = 1000,
    confidence: float = 0.95,
    seed: int = 0,
    clusters: Sequence[Any] | None = None,
) -> dict[str, Any]:
    """Does the error grow as the hand closes? Compare the most open and most closed thirds.

    The observed samples are ranked by ``x`` (motor position) and split into thirds of equal
    size; the mean error of the most closed third is compared with the most open third, with a
    paired BCa interval of ``closed - open`` over clusters (objects) or grasps.
    ``spearman_rho`` is the rank correlation of the bin centres with the binned overall mean
    (from :func:`binned_errors`), over non-empty bins.

    Args:
        x: (N, T, F) motor position per sample.
        errors: (N, T, F, J) rad, NaN = not observed.
        binned: output of :func:`binned_errors` on the same data.
        clusters: (N,) cluster of each grasp for the interval, or None.
    Returns:
        ``open_mean``, ``closed_mean`` (rad), ``open_g_max`` and ``closed_g_min`` (counts;
        the thirds' boundaries), ``ratio`` (closed / open), ``spearman_rho`` and
        ``difference`` ``{"difference", "ci"}`` (closed minus open, rad).
    """
    N = errors.shape[0]
    xs = np.broadcast_to(np.asarray(x, np.float64)[..., None], errors.shape).reshape(-1)
    es = errors.reshape(-1)
    gi = np.broadcast_to(np.arange(N).reshape(N, *([1] * (errors.ndim - 1))), errors.shape)
    gi = gi.reshape(-1)
    ok = np.isfinite(es) & np.isfinite(xs)
    xs, es, gi = xs[ok], es[ok], gi[ok]
    nan = float("nan")
    if xs.size < 3:
        return {
            "open_mean": nan,
            "closed_mean": nan,
            "open_g_max": nan,
            "closed_g_min": nan,
            "ratio": nan,
            "spearman_rho": nan,
            "n": int(xs.size),
            "difference": {"difference": nan, "ci": [nan, nan]},
        }
    order = np.argsort(xs, kind="stable")
    third = xs.size // 3
    open_idx, closed_idx = order[:third], order[-third:]
    open_mean, closed_mean = float(es[open_idx].mean()), float(es[closed_idx].mean())
    rho = _spearman(np.asarray(binned["centres"]), np.asarray(binned["overall_mean"]))

    def per_grasp(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (
            np.bincount(gi[idx], weights=es[idx], minlength=N),
            np.bincount(gi[idx], minlength=N).astype(np.float64),
        )

    (sc, cc), (so, co) = per_grasp(closed_idx), per_grasp(open_idx)
    d = paired_bootstrap_difference(sc, cc, so, co, n_resamples, confidence, seed, clusters)
    return {
        "open_mean": open_mean,
        "closed_mean": closed_mean,
        "open_g_max": float(xs[open_idx].max()),
        "closed_g_min": float(xs[closed_idx].min()),
        "ratio": closed_mean / open_mean if open_mean > 0 else nan,
        "spearman_rho": rho,
        "n": int(xs.size),
        "difference": {"difference": d["difference"], "ci": d["ci"]},
    }


def joint_differences(
    errors: np.ndarray,
    joint_keys: Sequence[str],
    n_resamples: int = 1000,
    confidence: float = 0.95,
    seed: int = 0,
    clusters: Sequence[Any] | None = None,
) -> dict[str, dict[str, Any]]:
    """Mean error of each joint minus each later joint, paired BCa intervals over clusters.

    Args:
        errors: (N, ..., J) rad, NaN = not observed.
    Returns:
        ``{"joint_1-joint_2": {"difference", "ci"}, ...}`` for every pair i < k, rad.
    """
    sums, counts = grasp_sums(errors)
    out: dict[str, dict[str, Any]] = {}
    J = sums.shape[1]
    for i in range(J):
        for k in range(i + 1, J):
            d = paired_bootstrap_difference(
                sums[:, i],
                counts[:, i],
                sums[:, k],
                counts[:, k],
                n_resamples,
                confidence,
                seed,
                clusters,
            )
            out[f"{joint_keys[i]}-{joint_keys[k]}"] = {"difference": d["difference"], "ci": d["ci"]}
    return out
