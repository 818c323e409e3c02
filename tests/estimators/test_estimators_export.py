"""``gripstate export``: the ONNX step graph runs in ONNX Runtime without torch and agrees with
``gripstate predict`` over whole test grasps; it carries its metadata; bad requests are one
clear line."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from network_runs import TINY_RUNS
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.dataset import load_dataset
from gripstate.hand import Hand

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

# Runs the exported graph over whole grasps with torch made unimportable: what a consumer
# without torch (a ROS 2 node) does. Reads inputs.npz (g (N, T, F), c (N, T, F, S), lengths).
NO_TORCH_RUNNER = textwrap.dedent(
    """
    import json, sys
    sys.modules["torch"] = None  # any import of torch now raises ImportError
    import numpy as np
    import onnxruntime as ort

    model, inputs, out = sys.argv[1:4]
    sess = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
    meta = sess.get_modelmeta().custom_metadata_map
    state = json.loads(meta["state"])
    data = np.load(inputs)
    g, c, lengths = data["g"], data["c"], data["lengths"]
    q = np.full(g.shape + (len(json.loads(meta["joints"])) // g.shape[2],), np.nan)
    names = ["q"] + [s["output"] for s in state]
    for n in range(len(g)):
        feed = {s["input"]: np.zeros(s["shape"], np.float32) for s in state}
        for t in range(lengths[n]):
            feed["g"], feed["c"] = g[n, t].astype(np.float32), c[n, t].astype(np.float32)
            res = sess.run(names, feed)
            q[n, t] = res[0]
            for s, v in zip(state, res[1:]):
                feed[s["input"]] = v
    assert "torch" not in {m.split(".")[0] for m, v in sys.modules.items() if v is not None}
    np.save(out, q)
    """
)


def _cli(*args: str):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.mark.parametrize("name", TINY_RUNS)
def test_export_agrees_with_predict_over_whole_test_grasps_without_torch(
    tiny_data, tiny_runs, tmp_path, name
):
    _, data_path = tiny_data
    run = tiny_runs[name]
    model = tmp_path / "model.onnx"
    r = _cli("export", run, "--out", model)
    assert r.exit_code == 0, r.output
    pred = tmp_path / "pred"
    r = _cli("predict", run, data_path, "--grasps", "test", "--out", pred)
    assert r.exit_code == 0, r.output

    ds = load_dataset(pred)
    batch = ds.batch()  # the test grasps
    assert len(batch) == 2
    # gripstate predict's estimates, (N, T, F, J) rad, from its qhat_* columns
    qhat = _estimates(ds, batch)
    np.savez(tmp_path / "inputs.npz", g=batch.g, c=batch.c, lengths=batch.lengths)
    script = tmp_path / "runner.py"
    script.write_text(NO_TORCH_RUNNER)
    out = tmp_path / "q.npy"
    done = subprocess.run(
        [sys.executable, str(script), str(model), str(tmp_path / "inputs.npz"), str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    q = np.load(out)
    v = batch.valid
    assert np.isfinite(q[v]).all()
    np.testing.assert_allclose(q[v], qhat[v], atol=1e-5, rtol=0)


def _estimates(ds, batch) -> np.ndarray:  # noqa: ANN001 - dataset, batch
    """The ``qhat_*`` columns of a predictions dataset laid out like ``batch.q``."""
    from gripstate.dataset.schema import estimate_columns

    F, J = ds.hand.n_fingers, ds.hand.n_joints
    out = np.full(batch.q.shape, np.nan)
    for i, gid in enumerate(batch.grasps):
        rows = ds.frame[ds.frame["grasp"] == gid].sort_values("t")
        out[i, : len(rows)] = rows[estimate_columns(ds.hand)].to_numpy().reshape(-1, F, J)
    return out


def test_export_metadata_names_hand_channels_rate_version_opset_and_config(tiny_runs, tmp_path):
    run = tiny_runs["gripstate"]
    path = tmp_path / "m.onnx"
    assert _cli("export", run, "--out", path).exit_code == 0
    m = onnx.load(str(path))
    meta = {p.key: p.value for p in m.metadata_props}
    hand = Hand.from_dict(json.loads(meta["hand"]))
    assert json.loads(meta["joints"]) == hand.q_columns
    assert json.loads(meta["g_channels"]) == hand.g_columns
    assert json.loads(meta["c_channels"]) == hand.c_columns
    assert float(meta["sample_rate_hz"]) == 50.0
    assert meta["opset"] == "17" and m.opset_import[0].version == 17
    assert meta["gripstate_version"]
    cfg = json.loads((run / "config.json").read_text())
    assert json.loads(meta["config"])["network"] == cfg["network"]
    assert json.loads(meta["config"])["training"] == cfg["training"]["config"]
    inputs = [i.name for i in m.graph.input]
    outputs = [o.name for o in m.graph.output]
    # every layer's state, of every member (K = 4) of the ensemble, is explicit
    assert inputs == [
        "g",
        "c",
        "started_in",
        "g_prev_in",
        "cmax_in",
        "peak_in",
        "h_in_0",
        "c_in_0",
    ]
    assert outputs == [
        "q",
        "clamped",
        "started_out",
        "g_prev_out",
        "cmax_out",
        "peak_out",
        "h_out_0",
        "c_out_0",
    ]
    dims = [d.dim_value for d in m.graph.input[6].type.tensor_type.shape.dim]
    assert dims == [4, 3, cfg["network"]["hidden"]]
    two = tmp_path / "gru.onnx"
    assert _cli("export", tiny_runs["gru2-uncertainty"], "--out", two).exit_code == 0
    names = [o.name for o in onnx.load(str(two)).graph.output]
    assert names == [
        "q",
        "clamped",
        "q_std",
        "started_out",
        "g_prev_out",
        "cmax_out",
        "peak_out",
        "h_out_0",
        "h_out_1",
    ]


def test_export_refuses_what_it_cannot_write_with_one_line(tiny_data, tiny_runs, tmp_path):
    from gripstate.estimators.networks import load_run
    from gripstate.estimators.networks.export import ExportError, onnx_model

    est = load_run(tiny_runs["entire-hand"])
    est.config = dataclasses.replace(est.config, residual="analytical")
    with pytest.raises(ExportError, match="analytical"):
        onnx_model(est)

    out = tmp_path / "m.onnx"
    out.write_text("not a model, somebody's notes")
    r = _cli("export", tiny_runs["entire-hand"], "--out", out)
    assert r.exit_code == 2 and "--overwrite" in r.output
    r = _cli("export", tiny_runs["entire-hand"], "--out", out, "--overwrite")
    assert r.exit_code == 2 and "not an ONNX file written by gripstate export" in r.output
    assert out.read_text() == "not a model, somebody's notes"
    out.unlink()
    assert _cli("export", tiny_runs["entire-hand"], "--out", out).exit_code == 0
    assert _cli("export", tiny_runs["equal-finger"], "--out", out, "--overwrite").exit_code == 0
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert meta["name"] == "equal-finger"
    r = _cli("export", tmp_path / "nowhere", "--out", tmp_path / "x.onnx")
    assert r.exit_code == 2 and "nowhere" in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1


def test_core_imports_and_streams_without_onnx_and_numba(tiny_runs):
    code = textwrap.dedent(
        f"""
        import sys
        sys.modules["onnx"] = None
        sys.modules["onnxruntime"] = None
        sys.modules["numba"] = None  # the fast extra too: the stream falls back to NumPy
        import numpy as np
        from gripstate.estimators import load_estimator
        import gripstate.cli  # every command module imports
        est = load_estimator({str(tiny_runs["gripstate"])!r})
        s = est.stream()
        assert s.backend == "numpy"
        q = s.step(np.array([10.0, 20.0, 30.0]), np.zeros((3, 3)))
        assert q.shape == (3, 3) and np.isfinite(q).all()
        try:
            est.stream("onnxruntime")
        except ValueError as e:
            assert "onnxruntime" in str(e)
        else:
            raise AssertionError("no error without onnxruntime")
        try:
            est.stream("numba")
        except ValueError as e:
            assert "gripstate[fast]" in str(e)
        else:
            raise AssertionError("no error without numba")
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


@pytest.mark.parametrize("opset", [18, 21])
def test_export_later_opsets_give_the_same_step(tiny_runs, opset):
    from gripstate.estimators.networks import load_run
    from gripstate.estimators.networks.export import onnx_model
    from gripstate.estimators.networks.streams import OnnxStream

    est = load_run(tiny_runs["gru2-uncertainty"])  # every op kind, ReduceMean included
    m = onnx_model(est, 50.0, opset)
    assert m.opset_import[0].version == opset
    a, b = OnnxStream(est), OnnxStream(est, m.SerializeToString())
    rng = np.random.default_rng(0)
    for _ in range(20):
        g, c = rng.uniform(0, 255, 3), rng.uniform(0, 1, (3, 3))
        np.testing.assert_array_equal(a.step(g, c), b.step(g, c))


def test_export_of_a_run_without_a_recorded_rate_asks_for_it(tiny_runs, tmp_path):
    import shutil

    run = tmp_path / "old-run"
    shutil.copytree(tiny_runs["entire-hand"], run)
    cfg = json.loads((run / "config.json").read_text())
    del cfg["training"]["sensor_rate_hz"]  # as written by gripstate before the export
    (run / "config.json").write_text(json.dumps(cfg))
    r = _cli("export", run, "--out", tmp_path / "m.onnx")
    assert r.exit_code == 2 and "--sample-rate" in r.output
    assert not (tmp_path / "m.onnx").exists()
    r = _cli("export", run, "--out", tmp_path / "m.onnx", "--sample-rate", "100")
    assert r.exit_code == 0, r.output
    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "m.onnx")).metadata_props}
    assert meta["sample_rate_hz"] == "100.0"


def test_exported_q_std_is_the_calibrated_std_of_the_stream(tiny_data, tiny_runs, tmp_path):
    # the graph's q_std must be what predict_with_std / stream().last_std give: the calibrated
    # source times its per-joint scale, not the raw total variance; with a tail shape the
    # metadata says how wide the intervals are
    import onnxruntime as ort

    from gripstate.estimators.networks import load_run
    from gripstate.estimators.networks.export import export_onnx
    from gripstate.estimators.networks.uncertainty import Calibration

    ds, _ = tiny_data
    est = load_run(tiny_runs["gru2-uncertainty"])
    for source in ("head", "spread", "total"):
        scale = np.linspace(0.5, 2.0, 9).reshape(3, 3)
        est.calibration = Calibration(source, scale, nu=5.0)
        path = export_onnx(est, tmp_path / f"{source}.onnx", sample_rate_hz=50.0)
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        meta = sess.get_modelmeta().custom_metadata_map
        info = json.loads(meta["q_std"])
        assert info["source"] == source and info["calibrated"] and info["nu"] == 5.0
        k = info["interval_half_width_in_std"]
        assert k["0.6827"] < 1.0 and k["0.95"] / k["0.6827"] > 1.96  # heavier tails
        state = json.loads(meta["state"])
        feed = {s["input"]: np.zeros(s["shape"], np.float32) for s in state}
        names = ["q_std"] + [s["output"] for s in state]
        b = ds.batch(ds.grasp_ids[:1])
        stream = est.stream()
        for t in range(0, int(b.lengths[0]), 7):
            feed["g"], feed["c"] = b.g[0, t].astype(np.float32), b.c[0, t].astype(np.float32)
            res = sess.run(names, feed)
            for s, v in zip(state, res[1:], strict=True):
                feed[s["input"]] = v
            stream.step(b.g[0, t], b.c[0, t])
            np.testing.assert_allclose(res[0], stream.last_std, rtol=1e-4, atol=1e-6)


def test_export_refuses_a_rate_other_than_the_one_the_run_was_trained_at(tiny_runs, tmp_path):
    run = tiny_runs["entire-hand"]
    r = _cli("export", run, "--out", tmp_path / "m.onnx", "--sample-rate", "20")
    assert r.exit_code == 2 and "--sample-rate 20" in r.output and "50 Hz" in r.output
    assert not (tmp_path / "m.onnx").exists()
    r = _cli("export", run, "--out", tmp_path / "m.onnx", "--sample-rate", "50")  # its own: fine
    assert r.exit_code == 0, r.output
