"""Live network streams: the NumPy, Numba, ONNX Runtime and torch eager backends are one
estimator (they agree over whole grasps), the NumPy and Numba steps never call torch, and every
output is inside the hand's joint limits, with what was clipped counted."""

from __future__ import annotations

import json
import shutil
import sys

import numpy as np
import pytest
from network_runs import TINY_RUNS
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.dataset import load_dataset
from gripstate.estimators.networks import NetworkEstimator, NumpyStream, load_run


def _run_stream(stream, batch, n: int) -> np.ndarray:
    stream.reset()
    return np.stack([stream.step(batch.g[n, t], batch.c[n, t]) for t in range(batch.lengths[n])])


def _backends(est=None) -> list[str]:
    """The backends other than torch that this machine has (for ``est``, those that apply)."""
    from gripstate.estimators.networks.compiled import numba_available

    out = ["numpy"]
    if numba_available() and (est is None or est.config.cell == "lstm"):
        out.append("numba")
    try:
        import onnxruntime  # noqa: F401

        out.append("onnxruntime")
    except ImportError:
        pass
    return out


@pytest.mark.parametrize("name", TINY_RUNS)
def test_stream_backends_agree_with_the_eager_torch_step_over_whole_grasps(
    tiny_data, tiny_runs, name
):
    ds, _ = tiny_data
    est = load_run(tiny_runs[name])
    batch = ds.batch()
    eager = est.stream("torch")
    ref = [_run_stream(eager, batch, n) for n in range(len(batch))]
    ref_std = eager.last_std
    for backend in _backends(est):
        s = est.stream(backend)
        assert s.backend == backend
        for n in range(len(batch)):
            np.testing.assert_allclose(_run_stream(s, batch, n), ref[n], atol=1e-6, rtol=0)
        if est.config.uncertainty:
            assert ref_std is not None and s.last_std is not None
            np.testing.assert_allclose(s.last_std, ref_std, atol=1e-6, rtol=0)
        assert s.samples == int(batch.lengths.sum())


def test_stream_default_backend_is_numba_else_numpy(tiny_runs):
    from gripstate.estimators.networks import NumbaStream
    from gripstate.estimators.networks.compiled import numba_available

    est = load_run(tiny_runs["entire-hand"])
    assert isinstance(est.stream(), NumbaStream if numba_available() else NumpyStream)
    with pytest.raises(ValueError, match="stream backend"):
        est.stream("cuda")


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("name", ["entire-hand", "gripstate"])
def test_stream_numpy_and_numba_steps_never_call_torch(tiny_data, tiny_runs, name, backend):
    import torch

    from gripstate.estimators.networks.compiled import numba_available

    if backend == "numba" and not numba_available():
        pytest.skip("numba (the fast extra)")
    ds, _ = tiny_data
    batch = ds.batch()
    est = load_run(tiny_runs[name])
    stream = est.stream(backend)
    eager = est.stream("torch")
    torch_calls: list[str] = []

    def where(frame, event, arg) -> str | None:
        if event == "call":
            mod = frame.f_globals.get("__name__", "")
        elif event == "c_call":
            owner = type(getattr(arg, "__self__", None)).__module__
            mod = getattr(arg, "__module__", None) or owner
        else:
            return None
        return mod if mod and mod.split(".")[0] == "torch" else None

    def tracer(frame, event, arg):
        mod = where(frame, event, arg)
        if mod:
            torch_calls.append(f"{mod}:{getattr(arg, '__name__', frame.f_code.co_name)}")

    torch.set_num_threads(2)  # a training job's setting must not matter to the live loop
    try:
        sys.setprofile(tracer)
        try:
            q = _run_stream(stream, batch, 0)
        finally:
            sys.setprofile(None)
        assert torch_calls == []
        # the tracer does see torch: the eager backend is caught
        sys.setprofile(tracer)
        try:
            eager.step(batch.g[0, 0], batch.c[0, 0])
        finally:
            sys.setprofile(None)
        assert torch_calls
    finally:
        torch.set_num_threads(1)
    assert np.isfinite(q).all()


def _shift_outputs(run, dest):
    """A copy of ``run`` whose output normalisation pushes the estimates past the limits."""
    shutil.copytree(run, dest)
    path = dest / "normalisation.json"
    norm = json.loads(path.read_text())
    shift = {0: 0.9, 1: 0.0, 2: -0.5}  # rad, joint 1 up, joint 3 down
    norm["y_mean"] = [m + shift[i % 3] for i, m in enumerate(norm["y_mean"])]
    path.write_text(json.dumps(norm))
    return dest


@pytest.mark.parametrize("name", ["entire-hand", "gripstate"])
def test_outputs_are_clipped_to_the_joint_limits_and_counted(tiny_data, tiny_runs, tmp_path, name):
    ds, data_path = tiny_data
    run = _shift_outputs(tiny_runs[name], tmp_path / "run")
    est = load_run(run)
    batch = ds.batch()
    lo, hi = est.lower_rad, est.upper_rad

    free = NetworkEstimator(est.config, est.hand, est.model, est.norm)
    free.lower_rad, free.upper_rad = np.full_like(lo, -np.inf), np.full_like(hi, np.inf)
    raw = free.predict(batch)  # the same network, unclipped
    outside = ((raw < lo) | (raw > hi))[batch.valid]  # (n valid, F, J)
    assert outside.any() and not outside.all()  # the test case clips some, not all

    q = est.predict(batch)
    v = batch.valid
    assert (q[v] >= lo).all() and (q[v] <= hi).all()
    np.testing.assert_allclose(q[v], np.clip(raw[v], lo, hi))
    assert est.last_clamped["values"] == int(outside.sum())
    assert est.last_clamped["samples"] == int(outside.any(-1).sum())
    assert est.last_clamped["of_samples"] == int(v.sum()) * est.hand.n_fingers

    for backend in ["torch", *_backends(est)]:
        s = est.stream(backend)
        for n in range(len(batch)):
            live = _run_stream(s, batch, n)
            assert (live >= lo).all() and (live <= hi).all()
            np.testing.assert_allclose(live, q[n, : batch.lengths[n]], atol=1e-5, rtol=0)
        assert s.clamped_samples == est.last_clamped["samples"], backend
        assert s.clamped_values == est.last_clamped["values"], backend

    # gripstate predict records the count beside its predictions
    out = tmp_path / "pred"
    r = CliRunner().invoke(app, ["predict", str(run), str(data_path), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "clipped to the joint limits" in r.output
    prov = load_dataset(out).metadata.provenance
    assert prov["clamped_to_joint_limits"] == est.last_clamped


@pytest.mark.parametrize("retreat", [16.0, None])
def test_every_backend_agrees_with_the_batch_prediction_through_an_opening(tiny_runs, retreat):
    """Over a close, an opening and a re-close (``cmax`` starts over when the motor retreats,
    or with ``cmax_retreat_counts=None``, as runs made before it, never) every live backend
    gives what the whole-sequence prediction gives."""
    import dataclasses

    from network_runs import cycle_path

    from gripstate.dataset.sequences import SequenceBatch

    est = load_run(tiny_runs["gripstate"])
    est.config = dataclasses.replace(est.config, cmax_retreat_counts=retreat)
    g, c = cycle_path(np.random.default_rng(7))
    batch = SequenceBatch.from_arrays(g, c, est.hand.finger_names)
    whole = np.asarray(est.predict(batch))  # (N, T, F, J)
    for backend in ["torch", *_backends(est)]:
        s = est.stream(backend)
        for n in range(len(batch)):
            np.testing.assert_allclose(_run_stream(s, batch, n), whole[n], atol=2e-5, rtol=0)
