"""The laid-out live step of estimators/networks/fast.py is the reference step of step.py in
fewer NumPy calls: the two forms agree step by step, for every LSTM shape the presets use and
more (layers, members, a variance head), and the fast input equals FeatureStream +
hand_input for every layout. The NumPy stream that uses them is tested against torch's own step
in test_estimators_streams.py, and with base-estimate features (the general path) here."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from network_runs import cycle_path

from gripstate.estimators.networks import NetworkConfig
from gripstate.estimators.networks.fast import FastInput, FastStep
from gripstate.estimators.networks.features import FeatureStream
from gripstate.estimators.networks.step import (
    StepWeights,
    hand_input,
    initial_state,
    network_step,
)
from gripstate.hand import ROBOTIQ_3F


def _weights(rng, K: int, D: int, H: int, layers: int, head: tuple, n_out: int, var: bool):
    def r(*shape):  # torch's initial scale, 1 / sqrt(fan in)
        return rng.normal(0.0, 1.0 / np.sqrt(max(shape[-2], 4)), shape)

    w_ih = tuple(r(K, D if i == 0 else H, 4 * H) for i in range(layers))
    w_hh = tuple(r(K, H, 4 * H) for _ in range(layers))
    b_ih = tuple(r(K, 1, 4 * H) for _ in range(layers))
    b_hh = tuple(np.zeros((K, 1, 4 * H)) for _ in range(layers))
    sizes = (H, *head)
    heads = tuple((r(K, a, b), r(K, 1, b)) for a, b in zip(sizes[:-1], sizes[1:], strict=True))
    o = n_out * (2 if var else 1)
    return StepWeights(
        cell="lstm",
        w_ih=w_ih,
        w_hh=w_hh,
        b_ih=b_ih,
        b_hh=b_hh,
        head=heads,
        out_w=r(K, sizes[-1], o),
        out_b=r(K, 1, o),
        n_out=n_out,
        uncertainty=var,
    ).astype(np.float32)


@pytest.mark.parametrize(
    "K,B,D,H,layers,head,var",
    [
        (1, 1, 12, 37, 1, (184,), False),  # entire hand
        (1, 3, 4, 148, 1, (), False),  # equal finger
        (4, 3, 35, 48, 1, (64,), False),  # gripstate
        (3, 3, 9, 16, 2, (8, 8), True),  # two layers, two head layers, variance head
    ],
)
def test_fast_step_agrees_with_the_reference_step(K, B, D, H, layers, head, var):
    rng = np.random.default_rng(K * 100 + H)
    w = _weights(rng, K, D, H, layers, head, n_out=3, var=var)
    x_mean, x_std = rng.normal(0, 5, D), rng.uniform(0.5, 20, D)
    y_mean, y_std = rng.normal(0, 1, 3), rng.uniform(0.05, 0.5, 3)  # rad
    fast = FastStep(w, B, x_mean, x_std, y_mean, y_std)
    for _ in range(2):  # two grasps, reset in between
        fast.reset()
        state = initial_state(w, B)
        for _ in range(40):
            x = x_mean + x_std * rng.normal(0, 1.5, (B, D))
            mean, logvar, state = network_step(w, ((x - x_mean) / x_std).astype(np.float32), state)
            fast.x_in[0] = x  # raw features into member 0's slot
            y = fast.step()  # (K, B, O) rad, or (K, B, 2 O) with the log-variance
            np.testing.assert_allclose(y[..., :3], mean * y_std + y_mean, atol=2e-6, rtol=0)
            if var:  # the raw log-variance (the stream clips it like the reference)
                np.testing.assert_allclose(
                    np.clip(y[..., 3:], -12.0, 8.0), logvar, atol=1e-5, rtol=0
                )


def test_fast_step_reset_forgets_the_grasp():
    rng = np.random.default_rng(1)
    w = _weights(rng, 2, 5, 8, 1, (), n_out=3, var=False)
    fast = FastStep(w, 3, np.zeros(5), np.ones(5))
    fast.x_in[0] = rng.normal(0, 1, (3, 5))
    first = fast.step().copy()
    second = fast.step().copy()
    assert not np.allclose(first, second)  # the state carries over within a grasp
    fast.reset()
    np.testing.assert_array_equal(fast.step(), first)


def test_fast_step_refuses_a_gru():
    rng = np.random.default_rng(2)
    w = dataclasses.replace(_weights(rng, 1, 4, 4, 1, (), 3, False), cell="gru")
    with pytest.raises(ValueError, match="LSTM"):
        FastStep(w, 1, np.zeros(4), np.ones(4))


@pytest.mark.parametrize("layout", ["finger", "hand", "shared"])
@pytest.mark.parametrize("features", [("g", "c"), ("g", "c", "dg", "cmax"), ("cmax", "dg", "g")])
def test_fast_input_equals_feature_stream_and_hand_input(layout, features):
    cfg = NetworkConfig(layout=layout, features=features)
    ref, fast = FeatureStream(cfg, ROBOTIQ_3F), FastInput(cfg, ROBOTIQ_3F)
    width = hand_input(np.zeros((3, fast._D)), layout).shape
    slot = np.zeros((2, *width), np.float32)[0]  # like FastStep.x_in[0]
    into = FastInput(cfg, ROBOTIQ_3F, out=slot)
    gs, cs = cycle_path(np.random.default_rng(3))  # a close, an opening, a re-close
    for n in range(2):  # two grasps: reset restarts dg and cmax
        ref.reset()
        fast.reset()
        into.reset()
        for g, c in zip(gs[n], cs[n], strict=True):
            feats, _ = ref.step(g, c)
            np.testing.assert_array_equal(fast.step(g, c), hand_input(feats, layout))
            np.testing.assert_allclose(  # written straight into a float32 slot
                into.step(g, c), hand_input(feats, layout), rtol=1e-7, atol=0
            )


def test_fast_input_refuses_base_estimate_features():
    cfg = NetworkConfig(layout="shared", features=("g", "c", "analytical"))
    with pytest.raises(ValueError, match="FeatureStream"):
        FastInput(cfg, ROBOTIQ_3F)


def test_numpy_stream_with_base_estimate_features_agrees_with_torch(tiny_data, tiny_runs):
    """The general input path (the analytical estimate as a feature, as the shipped pretrained
    network) and the fast LSTM together, against torch's eager step."""
    from gripstate.estimators.networks import NetworkEstimator, load_run

    ds, _ = tiny_data
    g = load_run(tiny_runs["gripstate"])
    cfg = dataclasses.replace(
        g.config, features=("g", "c", "analytical"), residual="analytical", layers=2
    )
    from gripstate.estimators.networks.estimator import input_names, network_arrays
    from gripstate.estimators.networks.model import Normalisation

    batch = ds.batch()
    x, y, valid, _ = network_arrays(batch, cfg, ROBOTIQ_3F)
    norm = Normalisation.fit(x, valid, y, input_names(cfg, ROBOTIQ_3F))
    est = NetworkEstimator.build(cfg, ROBOTIQ_3F, norm, seed=0)
    fast, eager = est.stream("numpy"), est.stream("torch")
    assert fast._fast is not None and fast._fast_in is None  # the paths under test
    for n in range(2):
        fast.reset()
        eager.reset()
        for t in range(int(batch.lengths[n])):
            a = fast.step(batch.g[n, t], batch.c[n, t])
            b = eager.step(batch.g[n, t], batch.c[n, t])
            np.testing.assert_allclose(a, b, atol=1e-6, rtol=0)
