"""The steppable grasp (sim/twin.py): the offline simulator step for step, the motor law, the
taxel counts, and the truth file with its datasets."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from gripstate.dataset import Dataset, DatasetMetadata
from gripstate.dataset.schema import DatasetError
from gripstate.hand import ROBOTIQ_3F
from gripstate.sensing import condition_grasp
from gripstate.sim.experiment import ExperimentConfig, place_object, plan_grasps
from gripstate.sim.grasp import run_grasp
from gripstate.sim.twin import (
    GraspTwin,
    TruthWriter,
    TwinConfig,
    join_truth,
    read_truth,
    truth_dataset,
)

HAND = ROBOTIQ_3F


def test_the_twin_driven_at_the_simulators_speed_is_the_offline_grasp():
    exp = ExperimentConfig(objects=("soda_can",), grasps_per_object=1, seed=0)
    plan = plan_grasps(exp, HAND)[0]
    obj, model, _ = place_object(exp, HAND, plan)
    pp = replace(plan.world.physics, max_extra_s=0.0, truth_tail_s=0.0)
    pp = replace(pp, closing_speed_counts_per_s=120.0)  # a short grasp: ramp 2 s
    rec = run_grasp(HAND, plan.world.mp, pp, obj, model=model)
    n_settle = int(round(pp.settle_s / pp.control_period_s))
    offline = rec.truth_q[n_settle:]  # (K, F, J) after each tick of the grasp

    twin = GraspTwin(TwinConfig(min_rate_counts_per_s=120.0, max_rate_counts_per_s=120.0))
    twin.command([HAND.motor_closed] * 3, [0] * 3, [255] * 3)
    q, g = [], []
    for _ in range(len(offline)):
        twin.step()
        q.append(twin.true_q())
        if twin.step_index % twin.ticks_per_sample == 0:
            g.append(twin.reported_g())
    assert np.array_equal(np.asarray(q), offline)  # bit for bit: same scene, same motor law
    assert np.array_equal(np.asarray(g), rec.g[1 : len(g) + 1])
    assert twin.fingers()[0].status == "contact_closing"  # the can stops finger A


def test_motor_follows_position_speed_and_force_requests():
    cfg = TwinConfig(object_name="none")
    twin = GraspTwin(cfg)
    g0 = float(HAND.motor_open)
    assert np.all(twin.g_cmd == g0)
    twin.command([100, 50, 0], [255, 0, 0], [255, 255, 255])
    for _ in range(50):  # 0.2 s
        twin.step()
    fast, slow = cfg.rate(255) * 0.2, cfg.rate(0) * 0.2
    assert twin.g_cmd[0] == pytest.approx(g0 + fast)
    assert twin.g_cmd[1] == pytest.approx(g0 + slow)  # speed 0 is the slowest rate
    assert twin.g_cmd[2] == g0  # a request below the open position: fully open
    for _ in range(500):
        twin.step()
    states = twin.fingers()
    assert [s.status for s in states] == ["at_request"] * 3
    assert abs(states[0].position - 100) <= 3 and abs(states[1].position - 50) <= 3
    twin.command([0, 0, 0], [255] * 3, [255] * 3)  # opening follows the request down
    for _ in range(300):
        twin.step()
    assert twin.g_cmd[0] == g0 and twin.reported_g()[0] <= g0 + 2


def test_a_lower_force_request_squeezes_less():
    def squeeze(force: int) -> tuple[float, str]:
        twin = GraspTwin(TwinConfig(object_name="wooden_block", fixed_object=True))
        twin.command([255] * 3, [255] * 3, [force] * 3)
        for _ in range(int(3.0 / twin.dt_s)):
            twin.step()
        touch = twin.data.sensordata[twin.h.touch_adr].sum()
        return float(touch), twin.fingers()[0].status

    strong, status = squeeze(255)
    weak, _ = squeeze(0)
    assert status == "contact_closing"
    assert weak < 0.8 * strong


def test_taxel_counts_rise_in_contact_and_are_raw():
    twin = GraspTwin(TwinConfig(object_name="soda_can"))
    rest = twin.last_adc.copy()
    assert rest.dtype.kind == "i" and rest.max() < 120  # unloaded film: low counts
    twin.command([255] * 3, [255] * 3, [255] * 3)
    samples = [a for _ in range(int(3.0 / twin.dt_s)) if (a := twin.step()) is not None]
    assert len(samples) == int(3.0 * 50)  # one sample per 20 ms
    assert np.max(samples[-1]) > 700 and np.all(np.asarray(samples) <= 1023)


def test_config_refuses_what_the_twin_cannot_do():
    with pytest.raises(ValueError, match="hysteresis"):
        TwinConfig(experiment=ExperimentConfig(taxel=replace(ExperimentConfig().taxel,
                                                              hysteresis_n=1.0)))
    with pytest.raises(ValueError, match="no_such"):
        TwinConfig(object_name="no_such")
    with pytest.raises(ValueError, match="rate"):
        TwinConfig(min_rate_counts_per_s=10, max_rate_counts_per_s=5)


def _truth_file(tmp_path, ticks: int = 200):
    twin = GraspTwin(TwinConfig(object_name="soda_can"))
    path = tmp_path / "truth.jsonl"
    w = TruthWriter(path, twin)
    twin.command([255] * 3, [255] * 3, [255] * 3)
    w.command(twin, 1000.0)
    for _ in range(ticks):
        adc = twin.step()
        w.tick(twin, 1000.0 + twin.time_s, adc)
    w.close()
    return path, twin


def test_truth_file_round_trip_and_a_cut_last_line(tmp_path):
    path, twin = _truth_file(tmp_path)
    truth = read_truth(path)
    assert truth.q.shape == (200, 3, 3) and truth.adc.shape == (40, 3, 3)
    assert np.allclose(truth.q[-1], twin.true_q(), atol=1e-6)
    assert np.array_equal(truth.adc[-1], twin.last_adc)
    assert np.allclose(np.diff(truth.time), twin.dt_s)
    text = path.read_text()
    path.write_text(text[: len(text) - 25])  # killed while writing the last line
    assert read_truth(path).q.shape == (199, 3, 3)
    lines = text.splitlines()
    lines[5] = "{not json"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match="line 6"):
        read_truth(path)
    with pytest.raises(FileExistsError):
        TruthWriter(path, twin)
    other = tmp_path / "notes.txt"
    other.write_text("mine\n")
    with pytest.raises(ValueError, match="not a twin truth file"):
        TruthWriter(other, twin, overwrite=True)
    assert other.read_text() == "mine\n"


def test_truth_dataset_conditions_contacts_like_the_simulator(tmp_path):
    path, _ = _truth_file(tmp_path)
    truth = read_truth(path)
    t0 = truth.time[truth.sample_rows[10]]
    ds = truth_dataset(truth, start_time=t0)
    assert len(ds.frame) == 30 and ds.frame["t"].iloc[0] == 0.0
    c = condition_grasp(truth.adc[6:], 4)  # the 4 samples before the first row complete the zero
    assert np.allclose(ds.frame[HAND.c_columns].to_numpy(), c.reshape(30, -1))
    assert np.allclose(ds.frame[HAND.q_columns].to_numpy(),
                       truth.q[truth.sample_rows[10:]].reshape(30, -1))


def test_join_puts_the_truth_at_each_rows_wall_time(tmp_path):
    path, _ = _truth_file(tmp_path)
    truth = read_truth(path)
    wall = np.array([truth.time[0] - 1.0, truth.time[50], 0.5 * (truth.time[80] + truth.time[81])])
    frame = pd.DataFrame({"grasp": ["live-000"] * 3, "object": ["x"] * 3, "t": [0.0, 0.02, 0.04],
                          "wall_time": wall})
    for col in HAND.g_columns + HAND.c_columns + HAND.q_columns:
        frame[col] = 0.0
    joined = join_truth(Dataset(frame, DatasetMetadata(provenance={"generator": "test"})), truth)
    q = joined.frame[HAND.q_columns].to_numpy()
    assert np.all(np.isnan(q[0]))  # before the twin started: no truth, never extrapolated
    assert np.allclose(q[1], truth.q[50].ravel())
    assert np.allclose(q[2], 0.5 * (truth.q[80] + truth.q[81]).ravel())
    assert joined.metadata.provenance["join"]["rows_with_truth"] == 2
    with pytest.raises(DatasetError, match="wall_time"):
        join_truth(Dataset(frame.drop(columns="wall_time"), DatasetMetadata()), truth)
    header = json.loads(path.read_text().splitlines()[0])
    assert header["provenance"]["config"]["object_name"] == "soda_can"


def test_a_tick_that_leaves_the_joint_limits_is_flagged_and_gets_no_truth(tmp_path):
    twin = GraspTwin(TwinConfig(object_name="soda_can"))
    path = tmp_path / "truth.jsonl"
    w = TruthWriter(path, twin)
    twin.command([255] * 3, [255] * 3, [255] * 3)
    adr = twin.h.qpos_adr[1, 0]  # finger B, joint 1 (qpos_adr is (F, J))
    for _ in range(100):
        adc = twin.step()
        saved = twin.data.qpos[adr]
        if twin.step_index == 50:  # a sample tick: a blow-up of one frame, as seen offline
            twin.data.qpos[adr] = -0.5
            assert twin.physics_failure() == "B1 = -0.500 rad"
        w.tick(twin, 1000.0 + twin.time_s, adc)
        twin.data.qpos[adr] = saved
    w.close()
    assert w.physics_failures == 1 and twin.physics_failure() is None
    from gripstate.scripts.hardware import physics_failure_warning

    said = physics_failure_warning(w, path)
    assert said is not None and "1 control tick(s)" in said and str(path) in said
    assert physics_failure_warning(None, path) is None
    truth = read_truth(path)
    assert np.flatnonzero(~truth.valid).tolist() == [49]  # line of step 50
    assert truth.q[49, 1, 0] == -0.5 and np.all(np.isnan(truth.q_valid[49]))
    ds = truth_dataset(truth)
    q = ds.frame[HAND.q_columns].to_numpy()
    row = int(np.flatnonzero(truth.sample_rows == 49)[0])
    assert np.all(np.isnan(q[row])) and np.isfinite(q[np.arange(len(q)) != row]).all()
    assert ds.metadata.provenance["physics_failure_ticks"] == 1
    wall = np.array([truth.time[49], 0.5 * (truth.time[48] + truth.time[49]), truth.time[60]])
    frame = pd.DataFrame({"grasp": ["live-000"] * 3, "object": ["x"] * 3, "t": [0.0, 0.02, 0.04],
                          "wall_time": wall})  # fmt: skip
    for col in HAND.g_columns + HAND.c_columns + HAND.q_columns:
        frame[col] = 0.0
    joined = join_truth(Dataset(frame, DatasetMetadata(provenance={"generator": "test"})), truth)
    jq = joined.frame[HAND.q_columns].to_numpy()
    assert np.all(np.isnan(jq[:2])) and np.allclose(jq[2], truth.q[60].ravel())


@pytest.mark.parametrize(
    "field, value, needle",
    [("format_version", 9, "'format_version' is 9"),
     ("rate_hz", "fifty", "'rate_hz' is 'fifty'"),
     ("control_period_s", 0, "'control_period_s' is 0")],
)  # fmt: skip
def test_a_truth_header_of_a_newer_format_or_a_bad_rate_is_named(tmp_path, field, value, needle):
    path, _ = _truth_file(tmp_path)
    lines = path.read_text().splitlines()
    header = json.loads(lines[0])
    header[field] = value
    path.write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    with pytest.raises(DatasetError, match=needle):
        read_truth(path)
