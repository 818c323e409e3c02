"""The live loop with the shipped pretrained network: q and its calibrated q_std per line."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from gripstate.dataset import load_dataset
from gripstate.estimators import load_estimator
from gripstate.estimators.pretrained import PRETRAINED_DIR
from gripstate.hand import ROBOTIQ_3F
from gripstate.hardware.live import LiveConfig, LiveRecorder, run_live

pytestmark = pytest.mark.skipif(
    not (PRETRAINED_DIR / "config.json").is_file(), reason="no pretrained network shipped"
)
F, S, J = ROBOTIQ_3F.n_fingers, ROBOTIQ_3F.n_sensors, ROBOTIQ_3F.n_joints


class _Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


class _Gripper:
    def __init__(self, g):
        self.g, self.i = g, 0

    def read_positions(self):
        out = self.g[min(self.i, len(self.g) - 1)]
        self.i += 1
        return out


class _Contacts:
    def __init__(self, c, gripper):
        self.c, self.gripper = c, gripper

    def zero(self) -> None:
        pass

    def read(self):
        return self.c[self.gripper.i - 1]


def test_live_pretrained_puts_the_calibrated_std_in_every_line(tmp_path):
    est = load_estimator("pretrained")
    T = 30
    g = np.round(np.linspace(6, 180, T)[:, None] * np.array([[1.0, 0.9, 0.8]]))
    c = np.clip((g[:, :, None] - np.array([[60.0, 90, 120]] * F)[None]) / 30.0, 0, 1)
    clock = _Clock()
    gripper = _Gripper(g)
    out = io.StringIO()
    rec = LiveRecorder(ROBOTIQ_3F, object_name="mug")
    run_live(
        gripper,
        _Contacts(c, gripper),
        est,
        LiveConfig(max_samples=T, object_name="mug"),
        sink=out,
        recorder=rec,
        clock=clock,
        sleep=clock.sleep,
    )
    lines = [json.loads(x) for x in out.getvalue().splitlines()]
    assert len(lines) == T and all(x["estimator"] == "pretrained" for x in lines)
    ds = load_dataset(rec.save(tmp_path / "rec", {"generator": "test"}, 50.0))
    q, std = est.predict_with_std(ds.batch())
    for x in lines:
        live_std = np.array(list(x["q_std"].values())).reshape(F, J)
        assert (live_std > 0).all()
        np.testing.assert_allclose(live_std, std[0, x["sample"]], rtol=1e-4)
        np.testing.assert_allclose(
            np.array(list(x["q"].values())).reshape(F, J), q[0, x["sample"]], atol=1e-5
        )


def test_the_blend_leans_on_the_surer_estimate_and_its_two_forms_agree():
    from gripstate.dataset import Dataset, DatasetMetadata
    from gripstate.estimators.prior import blend

    q, s = blend(np.array([0.0, 0.0]), np.array([0.1, 1.0]), np.array([1.0, 1.0]), 1.0)
    np.testing.assert_allclose(q, [1 / 101, 0.5])
    np.testing.assert_allclose(s, [1 / np.sqrt(101), 1 / np.sqrt(2)])
    est = load_estimator("pretrained:blend")
    assert est.name == "pretrained:blend"
    T = 25
    g = np.round(np.linspace(6, 170, T)[:, None] * np.array([[1.0, 0.85, 0.7]]))
    c = np.clip((g[:, :, None] - np.array([[50.0, 80, 110]] * F)[None]) / 25.0, 0, 1)
    import pandas as pd

    frame = pd.DataFrame({"grasp": "g0", "object": "mug", "t": np.arange(T) * 0.02})
    for f, fn in enumerate(ROBOTIQ_3F.finger_names):
        frame[ROBOTIQ_3F.g_column(fn)] = g[:, f]
        for k, sn in enumerate(ROBOTIQ_3F.fingers[f].sensors):
            frame[ROBOTIQ_3F.c_column(fn, sn)] = c[:, f, k]
    ds = Dataset(frame, DatasetMetadata(hand=ROBOTIQ_3F, provenance={}), "<test>")
    qb, sb = est.predict_with_std(ds.batch())
    stream = est.stream()
    for t in range(T):
        np.testing.assert_allclose(stream.step(g[t], c[t]), qb[0, t], atol=1e-5)
        np.testing.assert_allclose(stream.last_std, sb[0, t], rtol=1e-4)
    qn, sn = est.network.predict_with_std(ds.batch())
    q_raw, s_raw = est.predict_raw_std(ds.batch())
    np.testing.assert_allclose(q_raw, qb)
    assert (s_raw[0] <= sn[0] + 1e-12).all()  # two sources: never less sure than the network
    scale = 1.0 if est.calibration is None else np.asarray(est.calibration.scale)
    np.testing.assert_allclose(sb, s_raw * scale)  # the blend's own calibration on top


def test_the_blend_reads_its_calibration_from_prior_json_or_says_what_is_wrong(tmp_path):
    from gripstate.estimators.prior import PRIOR_FILE, load_blend
    from gripstate.evaluation.pipeline import std_info

    net = load_estimator("pretrained")
    prior = json.loads((PRETRAINED_DIR / PRIOR_FILE).read_text())
    plain = {k: prior[k] for k in ("analytical_std_rad", "analytical_threshold")}
    (tmp_path / PRIOR_FILE).write_text(json.dumps(plain))
    old = load_blend(net, tmp_path)  # a prior.json from before the blend had a calibration
    assert old.calibration is None and std_info(old)["calibrated"] is False
    scale = np.full((F, J), 1.5)
    (tmp_path / PRIOR_FILE).write_text(json.dumps({**plain, "std_scale": scale.tolist(), "nu": 6}))
    new = load_blend(net, tmp_path)
    assert std_info(new)["calibrated"] is True and std_info(new)["std_nu"] == 6
    g = np.round(np.linspace(6, 150, 10)[:, None] * np.ones((1, F)))
    c = np.zeros((10, F, S))
    a, b = old.stream(), new.stream()
    for t in range(10):
        np.testing.assert_allclose(a.step(g[t], c[t]), b.step(g[t], c[t]))
        np.testing.assert_allclose(b.last_std, 1.5 * a.last_std)
    for bad, field in (({"std_scale": [[1.0, 2.0]]}, "std_scale"), ({"nu": 1.0}, "nu")):
        (tmp_path / PRIOR_FILE).write_text(
            json.dumps({**plain, "std_scale": scale.tolist(), "nu": None, **bad})
        )
        with pytest.raises(ValueError, match=f"prior.json: {field}"):
            load_blend(net, tmp_path)
