"""Alignment of a slower measurement (camera frames) onto the sensor rows of a dataset.

Used by both producers of ground truth: the simulator's camera model and the AprilTag labeller.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["align_to_rows"]


def align_to_rows(
    t_frames: np.ndarray, q_frames: np.ndarray, t_rows: np.ndarray, max_gap_s: float
) -> np.ndarray:
    """Interpolate per-frame values onto row times, never across long gaps, never extrapolating.

    For a row at time t, with frames i and i + 1 the neighbours ``t_i <= t < t_{i+1}``:

    * ``t == t_i``: the frame's value ``q_i``;
    * else, if ``t_{i+1} - t_i <= max_gap_s`` and both values are finite: the linear
      interpolation ``q_i + (t - t_i) / (t_{i+1} - t_i) * (q_{i+1} - q_i)``;
    * otherwise NaN (a gap, an unseen value, or a row before the first or after the last frame).

    So a row never takes a value from a frame more than ``max_gap_s`` in its future (or past).
    Each column is treated on its own.

    Args:
        t_frames: (M,) frame times, seconds, strictly increasing.
        q_frames: (M, K) values at the frames (NaN = unseen).
        t_rows: (N,) row times, seconds, any order.
        max_gap_s: longest interval between two frames that is interpolated, seconds.
    Returns:
        (N, K) values at the rows.
    """
    t_frames = np.asarray(t_frames, np.float64)
    q_frames = np.asarray(q_frames, np.float64)
    t_rows = np.asarray(t_rows, np.float64)
    if q_frames.ndim != 2 or t_frames.shape != (q_frames.shape[0],):
        raise ValueError(
            f"align_to_rows: expected t_frames (M,) and q_frames (M, K), got {t_frames.shape} "
            f"and {q_frames.shape}"
        )
    if not (max_gap_s >= 0 and math.isfinite(max_gap_s)):
        raise ValueError(f"align_to_rows: max_gap_s must be finite and >= 0, got {max_gap_s}")
    if np.any(np.diff(t_frames) <= 0):
        raise ValueError("align_to_rows: t_frames must be strictly increasing")
    M, K = q_frames.shape
    out = np.full((t_rows.shape[0], K), np.nan)
    if M == 0:
        return out
    i = np.searchsorted(t_frames, t_rows, side="right") - 1  # t_i <= t < t_{i+1}
    inside = i >= 0
    exact = inside & (t_frames[np.clip(i, 0, M - 1)] == t_rows)
    out[exact] = q_frames[i[exact]]
    j = i + 1
    between = inside & ~exact & (j < M)
    ib, jb = i[between], j[between]
    dt = t_frames[jb] - t_frames[ib]
    ok = dt <= max_gap_s
    rows = np.flatnonzero(between)[ok]
    ib, jb, dt = ib[ok], jb[ok], dt[ok]
    w = ((t_rows[rows] - t_frames[ib]) / dt)[:, None]
    out[rows] = (1 - w) * q_frames[ib] + w * q_frames[jb]  # NaN stays NaN
    return out
