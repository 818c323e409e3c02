"""Is a predicted standard deviation honest? Coverage, reliability and the scale that fixes it.

Shapes: N grasps, T samples, F fingers, J joints per finger; angles and stds in rad. Every
function takes ``q (N, T, F, J)`` truth (NaN where not observed), ``qhat`` the estimate and
``std`` its standard deviation, and pools the observed samples.

* The central interval of nominal probability p is ``qhat +- z_p * std`` with
  ``z_p = Phi^-1((1 + p) / 2)`` (1.0 for 0.6827, 1.96 for 0.95): :func:`coverage` is the share
  of observed truths inside it, pooled and per joint.
* :func:`reliability`: observed against nominal coverage at many levels (a calibrated std lies
  on the diagonal); :func:`plot_reliability` draws it.
* :func:`fit_std_scale`: the factor per joint ``(F, J)`` on ``std`` that makes the 68 % and 95 %
  intervals cover what they claim on validation grasps (least squares over both levels on a
  log grid); a network's calibration stores it.
* **Tails** (``nu``): with one scale a Gaussian interval can be right at 68 % or at 95 %, not
  both, when the errors have heavier tails than a Gaussian's. Every function here also takes
  ``nu``, the degrees of freedom of a Student-t error of the same standard deviation: the
  interval is ``qhat +- k_p * std`` with ``k_p = t_nu^-1((1 + p) / 2) * sqrt((nu - 2) / nu)``
  (``std`` stays the standard deviation; None = Gaussian, ``k_p = z_p``).
  :func:`fit_std_shape` picks ``nu`` and the scale together.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gripstate.estimators.networks.uncertainty import interval_half_width

__all__ = [
    "LEVELS",
    "z_of",
    "standardised_errors",
    "coverage",
    "coverage_table",
    "reliability",
    "fit_std_scale",
    "fit_std_shape",
    "NUS",
    "plot_reliability",
]

#: the tail shapes :func:`fit_std_shape` tries: Gaussian first (kept on a tie), then Student-t
#: degrees of freedom from light to heavy tails
NUS: tuple[float | None, ...] = (None, 30.0, 20.0, 15.0, 10.0, 8.0, 6.0, 5.0, 4.0, 3.0)

#: the nominal levels the reports use: one sigma (68.27 %) and 95 %
LEVELS = (0.6827, 0.95)


def z_of(level: float | np.ndarray, nu: float | None = None) -> np.ndarray:
    """Half-width in stds of the central interval of probability ``level``: Gaussian, or a
    Student-t with ``nu`` > 2 degrees of freedom scaled to the same standard deviation
    (:func:`gripstate.estimators.networks.uncertainty.interval_half_width`)."""
    return interval_half_width(level, nu)


def standardised_errors(q: np.ndarray, qhat: np.ndarray, std: np.ndarray) -> np.ndarray:
    """``|q - qhat| / std`` (N, T, F, J), NaN where the truth, estimate or std is missing."""
    q, qhat, std = (np.asarray(a, dtype=np.float64) for a in (q, qhat, std))
    if not (q.shape == qhat.shape == std.shape):
        raise ValueError(f"shapes differ: q {q.shape}, qhat {qhat.shape}, std {std.shape}")
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.abs(q - qhat) / std
    z[~(np.isfinite(q) & np.isfinite(qhat) & np.isfinite(std) & (std > 0))] = np.nan
    return z


def _covered(z: np.ndarray, level: float, axis=None, nu: float | None = None) -> np.ndarray:
    ok = np.isfinite(z)
    inside = (z <= z_of(level, nu)) & ok
    with np.errstate(invalid="ignore"):
        return inside.sum(axis=axis) / ok.sum(axis=axis)


def coverage(
    q: np.ndarray,
    qhat: np.ndarray,
    std: np.ndarray,
    levels: Sequence[float] = LEVELS,
    nu: float | None = None,
) -> dict[str, Any]:
    """Observed coverage of the nominal central intervals (``nu``: their tail shape).

    Returns:
        ``{"samples": n, "levels": [...], "pooled": [cov per level], "per_joint": [[F, J]
        per level]}``, coverages as fractions in [0, 1] (NaN where nothing is observed).
    """
    z = standardised_errors(q, qhat, std)
    return {
        "samples": int(np.isfinite(z).sum()),
        "levels": [float(p) for p in levels],
        "pooled": [float(_covered(z, p, nu=nu)) for p in levels],
        "per_joint": [_covered(z, p, axis=(0, 1), nu=nu).tolist() for p in levels],
    }


def coverage_table(cov: Mapping[str, Any], joint_names: Sequence[str]) -> list[dict[str, Any]]:
    """Rows ``{"joint", "cov68", "cov95"}`` (percent) from :func:`coverage` (pooled last).

    Also takes a coverage read back from JSON: a ``None`` (a joint never observed) is NaN.
    """
    per = [np.asarray(p, dtype=np.float64).reshape(-1) for p in cov["per_joint"]]
    pooled = np.asarray(cov["pooled"], dtype=np.float64)
    keys = [f"cov{round(100 * lv)}" for lv in cov["levels"]]
    rows = [
        {"joint": name, **{k: 100 * float(p[i]) for k, p in zip(keys, per, strict=True)}}
        for i, name in enumerate(joint_names)
    ]
    rows.append(
        {"joint": "pooled", **{k: 100 * float(c) for k, c in zip(keys, pooled, strict=True)}}
    )
    return rows


def reliability(
    q: np.ndarray,
    qhat: np.ndarray,
    std: np.ndarray,
    levels: np.ndarray | None = None,
    nu: float | None = None,
) -> dict[str, list[float]]:
    """Observed coverage at nominal ``levels`` (default 0.05 .. 0.95 and 0.99), pooled."""
    if levels is None:
        levels = np.r_[np.arange(0.05, 0.951, 0.05), 0.99]
    z = standardised_errors(q, qhat, std)
    zs = z[np.isfinite(z)]
    obs = [float(np.mean(zs <= z_of(p, nu))) if zs.size else float("nan") for p in levels]
    return {"nominal": [float(p) for p in levels], "observed": obs}


def fit_std_scale(
    q: np.ndarray,
    qhat: np.ndarray,
    std: np.ndarray,
    levels: Sequence[float] = LEVELS,
    per_joint: bool = True,
    min_samples: int = 50,
    nu: float | None = None,
) -> np.ndarray:
    """The factor on ``std`` whose intervals (tail shape ``nu``) cover the nominal levels best
    on these grasps.

    For each joint, the factor s minimising ``sum_p (coverage(s * std, p) - p)^2`` over a log
    grid from 1/100 to 100 (coverage is monotone in s, so the grid finds its one minimum).
    Joints with fewer than ``min_samples`` observed samples get the pooled factor.

    Returns:
        (F, J) factors (all equal with ``per_joint=False``).
    """
    z = standardised_errors(q, qhat, std)
    grid = np.geomspace(0.01, 100.0, 801)
    zp = z_of(np.asarray(levels), nu)

    def best(zs: np.ndarray) -> float:
        zs = np.sort(zs[np.isfinite(zs)])
        if zs.size == 0:
            return 1.0
        # coverage of s * std at level p = share of z <= s * z_p
        cov = np.searchsorted(zs, grid[:, None] * zp[None, :], side="right") / zs.size
        loss = ((cov - np.asarray(levels)[None, :]) ** 2).sum(axis=1)
        return float(grid[int(np.argmin(loss))])

    F, J = z.shape[2], z.shape[3]
    pooled = best(z.reshape(-1))
    out = np.full((F, J), pooled)
    if per_joint:
        for f in range(F):
            for j in range(J):
                zs = z[:, :, f, j]
                if np.isfinite(zs).sum() >= min_samples:
                    out[f, j] = best(zs)
    return out


def fit_std_shape(
    q: np.ndarray,
    qhat: np.ndarray,
    std: np.ndarray,
    levels: Sequence[float] = LEVELS,
    per_joint: bool = True,
    nus: Sequence[float | None] = NUS,
) -> tuple[float | None, np.ndarray, dict[str, float]]:
    """The tail shape and scale whose intervals cover the nominal levels best together.

    For each ``nu`` in ``nus`` (None = Gaussian), :func:`fit_std_scale` with that shape, then
    the pooled coverage loss ``sum_p (coverage_p - p)^2`` over every observed angle; the
    lowest wins (the first on a tie, so Gaussian unless a tail does strictly better).

    Returns:
        ``(nu, scale (F, J), losses)``: ``losses`` maps each shape tried (``"gaussian"`` or
        its nu) to its pooled loss.
    """
    losses: dict[str, float] = {}
    best: tuple[float, float | None, np.ndarray] | None = None
    for nu in nus:
        scale = fit_std_scale(q, qhat, std, levels, per_joint=per_joint, nu=nu)
        cov = coverage(q, qhat, std * scale, levels, nu=nu)["pooled"]
        loss = float(sum((c - p) ** 2 for c, p in zip(cov, levels, strict=True)))
        losses["gaussian" if nu is None else f"{nu:g}"] = loss
        if best is None or loss < best[0]:
            best = (loss, nu, scale)
    assert best is not None, "nus is empty"
    return best[1], best[2], losses


def plot_reliability(
    curves: Mapping[str, Mapping[str, Sequence[float | None]]],
    path: str | Path,
    title: str = "",
    dpi: int = 120,
) -> Path:
    """Reliability diagram: observed against nominal coverage, one line per ``curves`` entry
    (as :func:`reliability` returns; ``None`` values, as JSON stores NaN, are left out), the
    diagonal and the +-5 point band; PNG of ``dpi`` dots per inch, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gripstate.dataset.io import atomic_output

    fig, ax = plt.subplots(figsize=(4.6, 4.4))
    d = np.linspace(0, 1, 11)
    ax.fill_between(d, d - 0.05, d + 0.05, color="0.88", label="nominal +-5 points")
    ax.plot(d, d, color="0.4", lw=1, ls="--")
    for name, c in curves.items():
        x = np.asarray(c["nominal"], dtype=np.float64)
        y = np.asarray(c["observed"], dtype=np.float64)
        ax.plot(x, y, marker="o", ms=3, lw=1.2, label=name)
    ax.set(
        xlim=(0, 1), ylim=(0, 1), xlabel="nominal coverage", ylabel="observed coverage", title=title
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    path = Path(path)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return path
