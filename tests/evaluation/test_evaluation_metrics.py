"""Metrics on hand-made arrays with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from gripstate.evaluation import metrics as M

KEYS = ["joint_1", "joint_2", "joint_3"]


def test_abs_errors_nan_where_no_truth_and_mask_respected():
    truth = np.array([0.0, 1.0, np.nan, 2.0]).reshape(1, 4, 1, 1)
    pred = np.array([0.5, 0.0, 3.0, 2.5]).reshape(1, 4, 1, 1)
    e = M.abs_errors(pred, truth)
    np.testing.assert_allclose(e.ravel(), [0.5, 1.0, np.nan, 0.5])
    mask = np.array([True, False, True, True]).reshape(1, 4, 1, 1)
    e = M.abs_errors(pred, truth, mask)
    np.testing.assert_allclose(e.ravel(), [0.5, np.nan, np.nan, 0.5])
    with pytest.raises(ValueError, match="shape"):
        M.abs_errors(pred[:, :3], truth)


def test_missing_predictions_counts_nan_where_truth_exists():
    truth = np.zeros((1, 3, 1, 1))
    pred = np.array([0.0, np.nan, np.inf]).reshape(1, 3, 1, 1)
    assert M.missing_predictions(pred, np.isfinite(truth)) == 2


def test_end_state_index_is_last_observed_sample_per_finger():
    # 2 grasps, 6 samples, 3 fingers, 2 joints
    mask = np.zeros((2, 6, 3, 2), dtype=bool)
    mask[0, :4, 0] = True  # finger 0: observed 0..3, occluded after
    mask[0, [0, 1, 5], 1, 0] = True  # finger 1: a gap, last observed sample 5 (joint 0 only)
    # finger 2 of grasp 0: never observed
    mask[1, :2, :] = True  # grasp 1 has 2 samples (rest is padding)
    idx = M.end_state_index(mask)
    np.testing.assert_array_equal(idx, [[3, 5, -1], [1, 1, 1]])


def test_end_state_errors_pick_last_observed_value_and_ignore_padding():
    T = 5
    err = np.full((1, T, 2, 2), np.nan)
    err[0, :3, 0, :] = [[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]]  # finger 0: last observed t=2
    err[0, :, 1, 0] = [1.0, 2.0, 3.0, 4.0, np.nan]  # finger 1: last observed t=3, joint 0 only
    end = M.end_state_errors(err)
    np.testing.assert_allclose(end[0, 0], [0.5, 0.6])
    np.testing.assert_allclose(end[0, 1], [4.0, np.nan])


def test_end_state_errors_nan_for_finger_without_truth():
    err = np.full((1, 3, 2, 1), np.nan)
    err[0, 1, 0, 0] = 0.7
    end = M.end_state_errors(err)
    assert end[0, 0, 0] == pytest.approx(0.7)
    assert np.isnan(end[0, 1, 0])


def test_joint_summary_known_means_pooled_overall_and_degrees():
    rng = np.random.default_rng(0)
    N, T, F = 4, 10, 3
    err = np.broadcast_to(np.array([0.1, 0.2, 0.3]), (N, T, F, 3)).copy()
    err[0, 5:, :, 2] = np.nan  # fewer joint-3 errors: overall must weigh by count
    err[1, :, 1, :] = np.nan
    err += 0.0 * rng.random(err.shape)
    s = M.joint_summary(err, KEYS, n_resamples=200, seed=1)
    for key, v in zip(KEYS, [0.1, 0.2, 0.3], strict=True):
        assert s[key]["mean"] == pytest.approx(v)
        assert s[key]["median"] == pytest.approx(v)
        assert s[key]["deg"]["mean"] == pytest.approx(np.degrees(v))
    fin = err[np.isfinite(err)]
    assert s["overall"]["mean"] == pytest.approx(fin.mean())
    assert s["overall"]["mean"] < 0.2  # joint 3 (largest) has fewer samples
    assert s["overall"]["n"] == fin.size
    assert s["joint_1"]["n_grasps"] == N


def test_bootstrap_ci_contains_mean_and_is_deterministic():
    rng = np.random.default_rng(3)
    err = rng.gamma(2.0, 0.05, size=(12, 30, 3, 3))
    err[rng.random(err.shape) < 0.1] = np.nan
    sums, counts = M.grasp_sums(err)
    mean = sums.sum(0) / counts.sum(0)
    lo, hi = M.bootstrap_mean_ci(sums, counts, n_resamples=500, seed=7)
    assert np.all(lo <= mean) and np.all(mean <= hi)
    assert np.all(hi - lo > 0)
    lo2, hi2 = M.bootstrap_mean_ci(sums, counts, n_resamples=500, seed=7)
    np.testing.assert_array_equal(lo, lo2)
    np.testing.assert_array_equal(hi, hi2)
    lo3, _ = M.bootstrap_mean_ci(sums, counts, n_resamples=500, seed=8)
    assert not np.array_equal(lo, lo3)
    lo99, hi99 = M.bootstrap_mean_ci(sums, counts, n_resamples=500, confidence=0.99, seed=7)
    assert np.all(lo99 <= lo) and np.all(hi99 >= hi)


def test_bootstrap_resamples_whole_grasps():
    # every grasp has the same mean: any resample of whole grasps has that mean exactly,
    # although single samples vary a lot inside each grasp
    err = np.tile(np.array([0.0, 1.0])[None, :, None, None], (5, 3, 1, 1))  # (5, 6, 1, 1)
    sums, counts = M.grasp_sums(err)
    lo, hi = M.bootstrap_mean_ci(sums, counts, n_resamples=300, seed=0)
    assert lo[0] == pytest.approx(0.5) and hi[0] == pytest.approx(0.5)


def test_paired_difference_of_constant_offset_is_exact():
    rng = np.random.default_rng(0)
    base = rng.random((8, 20, 3, 3))
    sa, ca = M.grasp_sums(base + 0.1)
    sb, cb = M.grasp_sums(base)
    d = M.paired_bootstrap_difference(sa.sum(1), ca.sum(1), sb.sum(1), cb.sum(1), 300, 0.95, 0)
    assert d["difference"] == pytest.approx(0.1)
    assert d["ci"][0] == pytest.approx(0.1) and d["ci"][1] == pytest.approx(0.1)
    assert d["mean_a"] - d["mean_b"] == pytest.approx(0.1)


def test_paired_ratio_of_a_constant_factor_is_exact_and_a_noisy_one_is_bracketed():
    rng = np.random.default_rng(1)
    base = rng.random((10, 20, 3, 3))
    sa, ca = M.grasp_sums(base * 1.3)
    sb, cb = M.grasp_sums(base)
    r = M.paired_bootstrap_ratio(sa.sum(1), ca.sum(1), sb.sum(1), cb.sum(1), 300, 0.95, 0)
    assert r["ratio"] == pytest.approx(1.3)
    assert r["ci"][0] == pytest.approx(1.3) and r["ci"][1] == pytest.approx(1.3)
    noisy = base * rng.uniform(1.0, 1.6, (10, 1, 1, 1))  # a factor that varies by grasp
    sa, ca = M.grasp_sums(noisy)
    r = M.paired_bootstrap_ratio(sa.sum(1), ca.sum(1), sb.sum(1), cb.sum(1), 300, 0.95, 0)
    assert r["ci"][0] < r["ratio"] < r["ci"][1]
    assert 1.0 < r["ci"][0] and r["ci"][1] < 1.6
    with pytest.raises(ValueError, match="equal shape"):
        M.paired_bootstrap_ratio(sa.sum(1), ca.sum(1), sb.sum(1)[:5], cb.sum(1)[:5])


def test_binned_errors_and_closing_trend():
    g = np.tile(np.linspace(6, 240, 50)[None, :, None], (2, 1, 3))  # (N, T, F)
    err = np.repeat((g / 1000.0)[..., None], 3, axis=3)  # error grows with g
    edges = np.linspace(6, 240, 11)
    b = M.binned_errors(g, err, edges)
    means = np.asarray(b["mean"])
    assert means.shape == (10, 3)
    assert np.all(np.diff(means[:, 0]) > 0)
    assert sum(np.asarray(b["n"])[:, 0]) == g.size
    tr = M.closing_trend(g, err, b)
    assert tr["closed_mean"] > tr["open_mean"]
    assert tr["spearman_rho"] == pytest.approx(1.0)
    flat = M.closing_trend(
        g, np.full_like(err, 0.2), M.binned_errors(g, np.full_like(err, 0.2), edges)
    )
    assert flat["closed_mean"] == pytest.approx(flat["open_mean"])
