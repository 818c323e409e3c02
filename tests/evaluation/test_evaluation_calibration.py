"""Coverage, reliability and the fitted std scale on data whose true spread is known."""

import numpy as np
import pytest

from gripstate.evaluation.calibration import (
    coverage,
    coverage_table,
    fit_std_scale,
    fit_std_shape,
    plot_reliability,
    reliability,
    z_of,
)


def _gaussian(n=400, T=50, F=3, J=3, seed=0, true_std=0.05):
    rng = np.random.default_rng(seed)
    qhat = rng.uniform(0, 1, (n, T, F, J))
    q = qhat + rng.normal(0, true_std, qhat.shape)
    q[:, -5:] = np.nan  # padding / missing truth
    return q, qhat, np.full(qhat.shape, true_std)


def test_z_of_matches_the_normal_quantiles():
    assert z_of(0.6827) == pytest.approx(1.0, abs=1e-3)
    assert z_of(0.95) == pytest.approx(1.96, abs=1e-3)


def test_a_true_std_covers_its_nominal_levels_pooled_and_per_joint():
    q, qhat, std = _gaussian()
    cov = coverage(q, qhat, std)
    assert cov["samples"] == 400 * 45 * 9
    assert cov["pooled"][0] == pytest.approx(0.6827, abs=0.01)
    assert cov["pooled"][1] == pytest.approx(0.95, abs=0.01)
    per = np.asarray(cov["per_joint"])
    assert per.shape == (2, 3, 3)
    assert np.all(np.abs(per[0] - 0.6827) < 0.02)
    rows = coverage_table(cov, [f"j{i}" for i in range(9)])
    assert rows[-1]["joint"] == "pooled" and rows[-1]["cov95"] == pytest.approx(95, abs=1)


def test_an_overconfident_std_undercovers_and_the_fitted_scale_repairs_it():
    q, qhat, std = _gaussian()
    std = std / 2.0
    std[:, :, 1, 2] *= 4.0  # one joint underconfident instead (2x too wide)
    assert coverage(q, qhat, std)["pooled"][0] < 0.5
    scale = fit_std_scale(q, qhat, std)
    assert scale.shape == (3, 3)
    assert scale[0, 0] == pytest.approx(2.0, rel=0.05)
    assert scale[1, 2] == pytest.approx(0.5, rel=0.05)
    fixed = coverage(q, qhat, std * scale)
    assert fixed["pooled"][0] == pytest.approx(0.6827, abs=0.01)
    pooled = fit_std_scale(q, qhat, std, per_joint=False)
    assert np.all(pooled == pooled[0, 0])


def test_reliability_lies_on_the_diagonal_for_a_true_std_and_plots(tmp_path):
    q, qhat, std = _gaussian(n=100)
    rel = reliability(q, qhat, std)
    assert np.allclose(rel["observed"], rel["nominal"], atol=0.02)
    wide = reliability(q, qhat, 3 * std)
    assert all(o > n for o, n in zip(wide["observed"][:-1], wide["nominal"][:-1], strict=True))
    out = plot_reliability({"true": rel, "too wide": wide}, tmp_path / "rel.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_missing_std_or_truth_is_not_counted():
    q, qhat, std = _gaussian(n=10)
    std[0] = np.nan
    std[1] = 0.0
    assert coverage(q, qhat, std)["samples"] == 8 * 45 * 9
    with pytest.raises(ValueError, match="shapes differ"):
        coverage(q, qhat, std[:, :10])


def _student(nu=4.0, n=300, T=50, seed=1, true_std=0.05):
    """Errors from a Student-t with ``nu`` degrees of freedom and standard deviation
    ``true_std``: heavier tails than a Gaussian of the same std."""
    rng = np.random.default_rng(seed)
    qhat = rng.uniform(0, 1, (n, T, 3, 3))
    e = rng.standard_t(nu, qhat.shape) * true_std * np.sqrt((nu - 2) / nu)
    return qhat + e, qhat, np.full(qhat.shape, true_std)


def test_student_t_half_widths_keep_the_std_and_widen_the_tails():
    # a unit-std t: narrower than the Gaussian near the middle, relatively wider in the tails
    assert z_of(0.95, 1e6) == pytest.approx(z_of(0.95), rel=1e-4)
    k68, k95 = z_of(0.6827, 4.0), z_of(0.95, 4.0)
    assert k68 < 1.0 and k95 / k68 > 1.96
    with pytest.raises(ValueError, match="more than 2 degrees"):
        z_of(0.95, 2.0)


def test_heavy_tails_need_the_shape_and_fit_std_shape_finds_it():
    q, qhat, std = _student(nu=4.0)
    gauss = coverage(q, qhat, std)["pooled"]  # the true std, Gaussian intervals: wrong shape
    assert gauss[0] > 0.70 and gauss[1] < 0.95
    exact = coverage(q, qhat, std, nu=4.0)["pooled"]
    assert exact == pytest.approx([0.6827, 0.95], abs=0.01)
    nu, scale, losses = fit_std_shape(q, qhat, std / 2)  # an overconfident std to repair
    assert nu is not None and 3.0 <= nu <= 6.0
    assert np.allclose(scale, 2.0, rtol=0.1)
    fixed = coverage(q, qhat, std / 2 * scale, nu=nu)["pooled"]
    assert fixed == pytest.approx([0.6827, 0.95], abs=0.01)
    assert losses[f"{nu:g}"] < losses["gaussian"] / 5
    rel = reliability(q, qhat, std, nu=4.0)
    assert np.allclose(rel["observed"], rel["nominal"], atol=0.02)


def test_gaussian_errors_keep_a_gaussian_or_nearly_gaussian_shape():
    q, qhat, std = _gaussian()
    nu, scale, _ = fit_std_shape(q, qhat, std)
    assert nu is None or nu >= 15
    assert np.allclose(scale, 1.0, rtol=0.05)
