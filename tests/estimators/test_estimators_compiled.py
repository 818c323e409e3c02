"""The compiled live step (estimators/networks/compiled.py) is the NumPy stream in one call: its
tanh is within float32 rounding of NumPy's, its feature table builds FastInput's input for
every layout, and the Numba stream agrees with the NumPy stream (itself tested against torch in
test_estimators_streams.py) over whole grasps for every LSTM shape the presets use and more
(layers, head layers, a variance head, every std source, a calibration), clips and counts the
same values, and takes any input the NumPy stream takes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from network_runs import cycle_path

from gripstate.dataset.sequences import SequenceBatch
from gripstate.estimators.networks import NetworkConfig, NetworkEstimator
from gripstate.estimators.networks.compiled import input_index, numba_available, tanh_rational
from gripstate.estimators.networks.fast import FastInput
from gripstate.estimators.networks.features import contact_max
from gripstate.estimators.networks.uncertainty import Calibration
from gripstate.hand import ROBOTIQ_3F

needs_numba = pytest.mark.skipif(not numba_available(), reason="numba (the fast extra)")


def test_rational_tanh_is_tanh_to_float32_rounding():
    x = np.linspace(-30.0, 30.0, 600_001, dtype=np.float32)
    err = np.abs(tanh_rational(x).astype(np.float64) - np.tanh(x.astype(np.float64)))
    assert err.max() < 4e-7
    assert tanh_rational(np.float32(0.0)) == 0.0
    assert np.all(np.abs(tanh_rational(x)) <= 1.0)


def _pool(g, c, g_prev, cmax):
    """The kernel's pool of one sample (see the module docstring of compiled.py)."""
    return np.concatenate([g, c.ravel(), g - g_prev, cmax.ravel(), [0.0, 1.0]])


@pytest.mark.parametrize("layout", ["finger", "hand", "shared"])
@pytest.mark.parametrize("features", [("g", "c"), ("g", "c", "dg", "cmax"), ("cmax", "dg", "g")])
def test_feature_table_builds_the_fast_input(layout, features):
    cfg = NetworkConfig(layout=layout, features=features)
    index = input_index(cfg, ROBOTIQ_3F)
    ref = FastInput(cfg, ROBOTIQ_3F)
    assert index.shape == ref.step(np.zeros(3), np.zeros((3, 3))).shape
    gs, cs = cycle_path(np.random.default_rng(5), n=1)  # a close, an opening, a re-close
    cmax = contact_max(gs, cs)[0]
    ref.reset()
    for t in range(gs.shape[1]):
        x = ref.step(gs[0, t], cs[0, t])
        g_prev = gs[0, t - 1] if t else gs[0, t]
        np.testing.assert_array_equal(_pool(gs[0, t], cs[0, t], g_prev, cmax[t])[index], x)


def test_feature_table_places_the_base_estimates_after_the_contacts():
    cfg = NetworkConfig(layout="finger", features=("g", "analytical", "c"), residual="openloop")
    index = input_index(cfg, ROBOTIQ_3F)  # base estimates: analytical, then openloop
    F, S, J = 3, 3, 3
    analytical = 2 * F + 2 * F * S  # after g, c, dg, cmax
    assert index[1].tolist() == [1, *(analytical + F * J * 0 + 1 * J + j for j in range(J)),
                                 *(F + 1 * S + s for s in range(S))]  # fmt: skip


def _estimator(
    cfg: NetworkConfig, seed: int = 0
) -> tuple[NetworkEstimator, np.ndarray, np.ndarray]:
    """An untrained network with a normalisation fitted to random closing grasps, and them."""
    rng = np.random.default_rng(seed)
    N, T = 3, 60
    g = np.clip(6 + np.arange(T)[None, :, None] * rng.uniform(0.8, 2.5, (N, 1, 3)), 0, 255)
    c = np.clip(rng.uniform(-0.8, 1.0, (N, T, 3, 3)).cumsum(1) / 8, 0, 1)
    q = rng.normal(0.3, 0.3, (N, T, 3, 3))
    batch = SequenceBatch.from_arrays(g, c, ROBOTIQ_3F.finger_names, q=q)
    return NetworkEstimator.fitted_to(cfg, ROBOTIQ_3F, batch, seed=seed), g, c


SHAPES = {
    "entire-hand": NetworkConfig(layout="hand", hidden=37, head=(184,)),
    "equal-finger": NetworkConfig(layout="finger", hidden=148, head=()),
    "gripstate": NetworkConfig(
        layout="shared", hidden=48, head=(64,), features=("g", "c", "dg", "cmax"), ensemble=4
    ),
    "pretrained": NetworkConfig(  # the shipped network's shape: the analytical model inside
        layout="shared",
        hidden=48,
        head=(64,),
        features=("g", "c", "dg", "cmax", "analytical"),
        residual="analytical",
        uncertainty=True,
        ensemble=2,
    ),  # fmt: skip
    "two-layers-variance-head": NetworkConfig(
        layout="shared",
        hidden=16,
        layers=2,
        head=(8, 8),
        features=("g", "c", "dg", "cmax"),
        ensemble=3,
        uncertainty=True,
    ),  # fmt: skip
}


def _run(stream, g, c):
    out, std = [], []
    for n in range(g.shape[0]):
        stream.reset()
        for t in range(g.shape[1]):
            out.append(stream.step(g[n, t], c[n, t]))
            std.append(None if stream.last_std is None else stream.last_std)
    return np.array(out), std


@needs_numba
@pytest.mark.parametrize("shape", list(SHAPES))
def test_numba_stream_agrees_with_the_numpy_stream_over_whole_grasps(shape):
    est, g, c = _estimator(SHAPES[shape])
    sources = [None, *est.std_sources, "constant"]
    for source in sources:
        if source is not None:  # a calibrated source, with a per-joint scale
            scale = np.random.default_rng(1).uniform(0.5, 2.0, (3, 3))
            est.calibration = Calibration(source, scale)
        fast, ref = est.stream("numba"), est.stream("numpy")
        assert fast.backend == "numba"
        q_fast, std_fast = _run(fast, g, c)
        q_ref, std_ref = _run(ref, g, c)
        np.testing.assert_allclose(q_fast, q_ref, atol=2e-6, rtol=0)
        assert (std_fast[0] is None) == (std_ref[0] is None)
        if std_ref[0] is not None:
            np.testing.assert_allclose(np.array(std_fast), np.array(std_ref), rtol=2e-5, atol=1e-6)
        assert fast.samples == ref.samples == g.shape[0] * g.shape[1]
        assert (fast.clamped_values, fast.clamped_samples) == (
            ref.clamped_values,
            ref.clamped_samples,
        )


@needs_numba
def test_numba_stream_clips_to_the_limits_and_counts_like_numpy():
    est, g, c = _estimator(SHAPES["entire-hand"], seed=2)
    est.norm = dataclasses.replace(est.norm, y_mean=est.norm.y_mean + np.tile([0.9, 0, -0.5], 3))
    fast, ref = est.stream("numba"), est.stream("numpy")
    q_fast, _ = _run(fast, g, c)
    q_ref, _ = _run(ref, g, c)
    assert ref.clamped_values > 0 and ref.clamped_samples < ref.samples * 3  # some, not all
    assert (q_fast >= est.lower_rad).all() and (q_fast <= est.upper_rad).all()
    np.testing.assert_allclose(q_fast, q_ref, atol=2e-6, rtol=0)
    assert (fast.clamped_values, fast.clamped_samples) == (ref.clamped_values, ref.clamped_samples)


@needs_numba
def test_numba_stream_takes_any_input_the_numpy_stream_takes():
    est, g, c = _estimator(SHAPES["gripstate"])
    fast, ref = est.stream("numba"), est.stream("numpy")
    inputs = [  # lists, float32, a read-only array, a transposed (non-contiguous) view
        (g[0, 0].tolist(), c[0, 0].tolist()),
        (g[0, 1].astype(np.float32), c[0, 1].astype(np.float32)),
        (np.frombuffer(g[0, 2].tobytes()), c[0, 2]),
        (g[0, 3], np.ascontiguousarray(c[0, 3].T).T),
    ]
    for gi, ci in inputs:
        np.testing.assert_allclose(fast.step(gi, ci), ref.step(gi, ci), atol=2e-6, rtol=0)
    with pytest.raises(ValueError, match=r"expected g \(3,\) and c \(3, 3\)"):
        fast.step(np.zeros(4), c[0, 0])
    with pytest.raises(ValueError, match=r"expected g \(3,\) and c \(3, 3\)"):
        fast.step(np.zeros(3), np.zeros((3, 4)))


def test_default_backend_is_numba_where_it_applies_else_numpy(monkeypatch):
    import gripstate.estimators.networks.streams as streams

    lstm, _, _ = _estimator(SHAPES["entire-hand"])
    gru, _, _ = _estimator(dataclasses.replace(SHAPES["entire-hand"], cell="gru"))
    if numba_available():
        assert lstm.stream().backend == "numba"
    assert gru.stream().backend == "numpy"  # the GRU is not compiled
    with pytest.raises(ValueError, match="only an LSTM"):
        gru.stream("numba")
    monkeypatch.setattr(streams, "numba_available", lambda: False)
    assert lstm.stream().backend == "numpy"  # without numba, NumPy
    with pytest.raises(ValueError, match=r"gripstate\[fast\]"):
        lstm.stream("numba")


def test_a_recording_names_the_stream_backend_that_made_its_estimates():
    from gripstate.estimators import load_estimator
    from gripstate.hardware.live import LiveConfig, live_provenance

    est, _, _ = _estimator(SHAPES["gripstate"])
    prov = live_provenance(est, LiveConfig(), {"gripper": "fake"})
    assert prov["stream_backend"] == est.stream_backend == est.stream().backend
    assert prov["versions"]["numba"] != "" and "numba" in prov["versions"]
    analytical = load_estimator("analytical", ROBOTIQ_3F)
    assert live_provenance(analytical, LiveConfig(), {})["stream_backend"] is None


@needs_numba
def test_the_kernel_compiles_without_a_writable_cache_folder(monkeypatch):
    """A read-only install: Numba finds nowhere to cache and the kernel compiles uncached."""
    import gripstate.estimators.networks.compiled as compiled

    calls = []
    real = compiled._build_kernel

    def no_cache_folder(cache):
        calls.append(cache)
        if cache:
            raise RuntimeError("cannot cache function 'step': no locator available")
        return real(cache)

    monkeypatch.setattr(compiled, "_KERNEL", None)
    monkeypatch.setattr(compiled, "_build_kernel", no_cache_folder)
    est, g, c = _estimator(SHAPES["entire-hand"])
    q = est.stream("numba").step(g[0, 0], c[0, 0])
    assert calls == [True, False] and np.isfinite(q).all()


@needs_numba
def test_nan_inputs_give_what_the_numpy_stream_gives():
    """A NaN contact reading propagates (NaN angles, counted as clipped, in both streams); a
    NaN base estimate is 0 as an input (FeatureStream's nan_to_num) and NaN in the residual."""
    est, g, c = _estimator(SHAPES["pretrained"])
    fast, ref = est.stream("numba"), est.stream("numpy")
    c_nan = c[0].copy()
    c_nan[40:45, 1, 2] = np.nan  # a taxel of finger B reads NaN for five samples
    base_real = [s.step for s in fast._base] + [s.step for s in ref.features._base.values()]

    def with_nan(step):
        def nan_now(g_, c_):
            q = np.array(step(g_, c_), dtype=float)
            if 20 <= nan_now.t < 25:
                q[0, 1] = np.nan  # the analytical model has no estimate for A2 here
            nan_now.t += 1
            return q

        nan_now.t = 0
        return nan_now

    for s, step in zip([*fast._base, *ref.features._base.values()], base_real, strict=True):
        s.step = with_nan(step)
    fast.reset()
    ref.reset()
    out = []
    for t in range(g.shape[1]):
        a, b = fast.step(g[0, t], c_nan[t]), ref.step(g[0, t], c_nan[t])
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        np.testing.assert_allclose(a[~np.isnan(a)], b[~np.isnan(b)], atol=2e-6, rtol=0)
        out.append(a)
    out = np.array(out)  # (T, F, J)
    assert np.isfinite(out[:20]).all() and np.isfinite(out[25:40]).all()
    assert np.isnan(out[20:25, 0, 1]).all()  # the residual adds the NaN base estimate ...
    assert np.isfinite(np.delete(out[20:25].reshape(5, -1), 1, axis=1)).all()  # ... input 0
    # the NaN reading reaches every finger (the hand context) and stays in cmax, the running
    # maximum, for the rest of the grasp (in both streams: see the closing note)
    assert np.isnan(out[40:]).all()
    assert (fast.clamped_values, fast.clamped_samples) == (ref.clamped_values, ref.clamped_samples)


@needs_numba
def test_numba_stream_agrees_with_the_numpy_stream_through_an_opening_and_reclose():
    est, _, _ = _estimator(SHAPES["gripstate"], seed=4)
    g, c = cycle_path(np.random.default_rng(4))  # cmax starts over after the motor retreats
    q_fast, _ = _run(est.stream("numba"), g, c)
    q_ref, _ = _run(est.stream("numpy"), g, c)
    np.testing.assert_allclose(q_fast, q_ref, atol=2e-6, rtol=0)
