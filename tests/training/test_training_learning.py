"""Learning behaviour on tiny data: overfitting, masks, the exact bucketed full-batch gradient."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from gripstate.estimators.networks import NetworkConfig, NetworkEstimator
from gripstate.estimators.networks.estimator import input_names, network_arrays
from gripstate.estimators.networks.model import Normalisation, RecurrentNet
from gripstate.training import preset, train
from gripstate.training.loop import SplitTensors, choose_buckets, masked_loss
from gripstate.training.train import prepare


@pytest.mark.parametrize(
    "model, layout",
    [("entire-hand", "hand"), ("equal-finger", "finger"), ("gripstate", "shared"),
     ("gripstate", "hand")],
)  # fmt: skip
def test_training_network_overfits_a_few_sequences(make_synthetic_dataset, model, layout):
    ds = make_synthetic_dataset(n_grasps=3, seed=1)
    cfg = preset(model, epochs=250, lr=0.01, val_fraction=0.0, eval_every=50)
    net = dataclasses.replace(cfg.network, layout=layout)
    if model == "equal-finger":  # keep the test fast: the paper's 148 units are not needed
        net = dataclasses.replace(net, hidden=48)
    cfg = dataclasses.replace(cfg, network=net)
    est, fit_t, _, _ = prepare(ds, cfg, ds.grasp_ids, torch.device("cpu"))
    # Error of the untrained network and of the best constant (the target mean), in rad.
    batch = ds.batch()
    q0 = est.predict(batch)
    mask = batch.mask
    before = np.abs(q0 - batch.q)[mask].mean()
    constant = np.abs(batch.q - np.nanmean(batch.q, axis=(0, 1)))[mask].mean()

    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        from gripstate.estimators.networks import load_run

        run = train(ds, cfg, f"{tmp}/run", progress=False)
        after = np.abs(load_run(run).predict(batch) - batch.q)[mask].mean()
    assert after < 0.2 * before
    assert after < 0.25 * constant
    assert after < 0.03  # rad, on the sequences it was trained on


def _tiny_net(layout: str = "hand") -> RecurrentNet:
    torch.manual_seed(0)
    cfg = NetworkConfig(layout=layout, hidden=8, head=(8,))
    return RecurrentNet(cfg, n_in=5, n_out=3)


def test_training_masked_loss_gives_no_gradient_where_ground_truth_is_missing():
    torch.manual_seed(0)
    pred = torch.randn(2, 7, 3, requires_grad=True)
    y = torch.randn(2, 7, 3)
    m = (torch.rand(2, 7, 3) > 0.4).float()
    y_bad = torch.where(m > 0, y, torch.full_like(y, float("nan")))  # NaN where missing
    for kind in ("mse", "l1", "huber"):
        pred.grad = None
        masked_loss(pred, None, y_bad, m, kind).backward()
        g = pred.grad
        assert torch.isfinite(g).all()
        assert (g[m == 0] == 0).all()
        assert (g[m > 0] != 0).any()
    # Gaussian NLL path (uncertainty) too.
    logvar = torch.zeros(2, 7, 3, requires_grad=True)
    pred.grad = None
    masked_loss(pred, logvar, y_bad, m, "mse").backward()
    assert (pred.grad[m == 0] == 0).all() and (logvar.grad[m == 0] == 0).all()


def test_training_missing_targets_do_not_change_the_parameter_gradient():
    net = _tiny_net()
    x = torch.randn(3, 12, 5)
    y = torch.randn(3, 12, 3)
    m = torch.ones(3, 12, 3)
    m[1, 6:] = 0  # ground truth of sequence 1 ends at sample 6 (occlusion)
    m[2, 2:4, 1] = 0  # one joint of sequence 2 missing for two samples

    def grads(targets: torch.Tensor) -> list[torch.Tensor]:
        net.zero_grad()
        mean, logvar, _ = net(x)
        masked_loss(mean, logvar, targets, m, "mse").backward()
        return [p.grad.clone() for p in net.parameters()]

    g1 = grads(y)
    y2 = y.clone()
    y2[m == 0] = 1e6  # anything where there is no ground truth
    g2 = grads(y2)
    for a, b in zip(g1, g2, strict=True):
        assert torch.equal(a, b)
    # ... while a change where ground truth exists does change it.
    y3 = y.clone()
    y3[0, 0, 0] += 1.0
    g3 = grads(y3)
    assert any(not torch.equal(a, b) for a, b in zip(g1, g3, strict=True))


def test_training_bucketed_gradient_equals_padded_full_batch_gradient():
    rng = np.random.default_rng(0)
    B, T, D, n_out = 7, 30, 5, 3
    x = rng.normal(size=(B, T, D))
    y = rng.normal(size=(B, T, n_out))
    lengths = rng.integers(5, T + 1, size=B)
    y[np.arange(T)[None, :] >= lengths[:, None]] = np.nan  # no ground truth after the end
    net = _tiny_net()

    def loss_grad(data: SplitTensors) -> list[torch.Tensor]:
        net.zero_grad()
        for idx, Tb in data.buckets:
            mean, logvar, _ = net(data.x[idx, :Tb])
            loss = masked_loss(mean, logvar, data.y[idx, :Tb], data.m[idx, :Tb], "mse")
            (loss / data.n_targets).backward()
        return [p.grad.clone() for p in net.parameters()]

    full = SplitTensors.build(x, y, np.ones(n_out), torch.device("cpu"), n_buckets=1)
    assert full.x.shape[1] == lengths.max()  # cut at the longest effective length
    bucketed = SplitTensors.build(x, y, np.ones(n_out), torch.device("cpu"), n_buckets=3)
    assert len(bucketed.buckets) == 3
    assert [Tb for _, Tb in bucketed.buckets] == sorted(Tb for _, Tb in bucketed.buckets)
    # The reference: plain padded full batch over all T samples, loss masked.
    ref = SplitTensors.build(x, y, np.ones(n_out), torch.device("cpu"), n_buckets=1)
    ref.x = torch.as_tensor(x, dtype=torch.float32)
    ref.y = torch.as_tensor(np.nan_to_num(y), dtype=torch.float32)
    ref.m = torch.as_tensor(np.isfinite(y), dtype=torch.float32)
    ref.buckets = [(torch.arange(B), T)]
    for a, b, c in zip(loss_grad(ref), loss_grad(full), loss_grad(bucketed), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
        torch.testing.assert_close(a, c, rtol=1e-4, atol=1e-6)


def test_training_automatic_buckets_follow_the_length_spread():
    same = np.full(40, 100)
    assert len(choose_buckets(same, 0)) == 1
    spread = np.sort(np.r_[np.full(20, 20), np.full(20, 400)])
    assert len(choose_buckets(spread, 0)) >= 2


def test_training_finger_without_ground_truth_still_feeds_the_entire_hand(
    make_synthetic_dataset,
):
    ds = make_synthetic_dataset(n_grasps=6, seed=0)  # last grasp: finger C occluded half-way
    hand = ds.hand
    last = ds.grasp_ids[-1]
    batch = ds.batch([last])
    cfg = NetworkConfig(layout="hand", hidden=8, head=(8,))
    x, y, valid, _ = network_arrays(batch, cfg, hand)
    n_out = y.shape[-1]
    J = hand.n_joints
    c_cols = slice(n_out - J, n_out)  # finger C's outputs
    has_c = np.isfinite(y[0, :, c_cols]).any(axis=1)
    has_a = np.isfinite(y[0, :, :J]).any(axis=1)
    t_end_c = int(np.flatnonzero(has_c)[-1]) + 1
    assert t_end_c < batch.lengths[0] and has_a[t_end_c:].all()
    # Training keeps the samples after C's end (A and B still have targets there) ...
    data = SplitTensors.build(x, y, np.ones(n_out), torch.device("cpu"))
    assert data.x.shape[1] == batch.lengths[0]
    assert data.m[0, t_end_c:, :J].all() and not data.m[0, t_end_c:, c_cols].any()
    # ... and finger A's estimate there still depends on finger C's inputs.
    names = input_names(cfg, hand)
    c_input = names.index(f"{hand.finger_names[-1]}:c1")
    norm = Normalisation.fit(x, valid, y, names)
    est = NetworkEstimator.build(cfg, hand, norm, seed=0)
    xt = torch.tensor(norm.x(x), dtype=torch.float32, requires_grad=True)
    mean, _, _ = est.model(xt)
    mean[0, batch.lengths[0] - 1, 0].backward()
    assert xt.grad[0, t_end_c:, c_input].abs().sum() > 0


def test_training_uncertainty_head_predicts_a_positive_std_in_batch_and_live(
    make_synthetic_dataset, tmp_path
):
    from gripstate.estimators.networks import load_run

    ds = make_synthetic_dataset(n_grasps=4, seed=3)
    cfg = preset("gripstate", epochs=60, val_fraction=0.0, eval_every=20)
    cfg = dataclasses.replace(cfg, network=dataclasses.replace(cfg.network, uncertainty=True))
    est = load_run(train(ds, cfg, tmp_path / "run", progress=False))
    batch = ds.batch()
    q, std = est.predict_with_std(batch)
    assert std is not None and std.shape == q.shape
    assert np.isnan(std[~batch.valid]).all() and (std[batch.valid] > 0).all()
    np.testing.assert_array_equal(q, est.predict(batch))
    stream = est.stream()
    stream.step(batch.g[0, 0], batch.c[0, 0])
    np.testing.assert_allclose(stream.last_std, std[0, 0], rtol=1e-4)


def test_bfloat16_on_a_cpu_without_it_is_one_clear_error(make_synthetic_dataset, monkeypatch):
    from gripstate.training import loop
    from gripstate.training.loop import FitState, fit

    monkeypatch.setattr(loop, "bfloat16_supported", lambda device: False)
    ds = make_synthetic_dataset(n_grasps=2, seed=1)
    cfg = preset("entire-hand", epochs=2, val_fraction=0.0, precision="bfloat16")
    est, fit_t, _, _ = prepare(ds, cfg, ds.grasp_ids, torch.device("cpu"))
    opt = torch.optim.Adam(est.model.parameters())
    with pytest.raises(ValueError, match="train.precision: bfloat16 needs"):
        fit(est.model, opt, fit_t, None, cfg.train, FitState(), None, torch.Generator())


def test_training_bfloat16_autocast_trains_and_keeps_float32_weights(make_synthetic_dataset):
    from gripstate.training.loop import bfloat16_supported

    if not bfloat16_supported(torch.device("cpu")):
        pytest.skip("this CPU has no bfloat16 LSTM in oneDNN (AVX-512 BF16 / AMX)")
    ds = make_synthetic_dataset(n_grasps=3, seed=1)
    cfg = preset("entire-hand", epochs=40, lr=0.01, val_fraction=0.0, precision="bfloat16")
    est, fit_t, _, _ = prepare(ds, cfg, ds.grasp_ids, torch.device("cpu"))
    from gripstate.training.loop import FitState, evaluate, fit

    opt = torch.optim.Adam(est.model.parameters(), lr=cfg.train.lr)
    before = evaluate(est.model, fit_t, "mse")[1]
    fit(est.model, opt, fit_t, None, cfg.train, FitState(), None, torch.Generator())
    after = evaluate(est.model, fit_t, "mse")[1]
    assert after < 0.5 * before
    assert all(p.dtype == torch.float32 for p in est.model.parameters())
    with pytest.raises(ValueError, match="train.precision"):
        preset("entire-hand", precision="float16")


def _old_minibatches(eff: np.ndarray, batch_size: int, gen: torch.Generator) -> list:
    # the loop's minibatches before length_batches existed, kept here as the reference
    perm = torch.randperm(len(eff), generator=gen, device="cpu").numpy()
    return [np.sort(perm[s : s + batch_size]) for s in range(0, len(eff), batch_size)]


def test_minibatches_plain_are_the_old_random_batches_and_length_batches_pad_less():
    from gripstate.training.config import TrainConfig
    from gripstate.training.loop import minibatches

    # 200 closing-like sequences (~200 samples) mixed with 40 cycle-like ones (~1,100)
    rng = np.random.default_rng(0)
    eff = np.sort(np.r_[rng.integers(150, 250, 200), rng.integers(1000, 1200, 40)])
    plain = TrainConfig(batch_size=16)
    sorted_ = TrainConfig(batch_size=16, length_batches=True)
    for cfg in (plain, sorted_):  # every sequence in exactly one batch, none larger than 16
        got = minibatches(eff, cfg, torch.Generator().manual_seed(3))
        assert sorted(np.concatenate(got).tolist()) == list(range(len(eff)))
        assert max(len(b) for b in got) <= 16
    old = _old_minibatches(eff, 16, torch.Generator().manual_seed(3))
    new = minibatches(eff, plain, torch.Generator().manual_seed(3))
    assert all(np.array_equal(a, b) for a, b in zip(old, new, strict=True))

    def padded(batches):  # the samples the recurrent pass runs: each batch to its longest
        return sum(len(b) * int(eff[b].max()) for b in batches)

    lb = minibatches(eff, sorted_, torch.Generator().manual_seed(3))
    assert padded(lb) < 0.5 * padded(new)
    # the batches come in a seeded random order, not shortest first
    assert [int(eff[b].max()) for b in lb] != sorted(int(eff[b].max()) for b in lb)
    again = minibatches(eff, sorted_, torch.Generator().manual_seed(3))
    assert all(np.array_equal(a, b) for a, b in zip(lb, again, strict=True))


def test_length_batches_must_be_a_bool():
    from gripstate.training.config import TrainConfig

    with pytest.raises(ValueError, match="train.length_batches: expected true or false"):
        TrainConfig(length_batches="yes")
