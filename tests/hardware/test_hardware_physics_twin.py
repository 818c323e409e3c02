"""The physics twin on the wire: register behaviour with physics fingers (fake clock), taxel
lines over TCP and a pty, `serve-sim --physics`, and live -> record -> twin-join -> evaluate
end to end on loopback."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hardware_testlib import FakeClock, write
from typer.testing import CliRunner

import gripstate
from gripstate.cli import app
from gripstate.dataset import load_dataset
from gripstate.estimators import load_estimator
from gripstate.hand import ROBOTIQ_3F
from gripstate.hardware.physics_twin import (
    PhysicsTwinGripper,
    PhysicsTwinServer,
    TaxelLineServer,
    TaxelPtyWriter,
)
from gripstate.hardware.robotiq import RobotiqGripper
from gripstate.hardware.robotiq_registers import (
    FingerCommand,
    MotionStatus,
    ObjectStatus,
)
from gripstate.hardware.simulated import SimulatedGripperConfig
from gripstate.hardware.taxels import TaxelBoard, format_line
from gripstate.sim.twin import GraspTwin, TruthWriter, TwinConfig, read_truth

SRC = str(Path(gripstate.__file__).resolve().parents[1])
HAND = ROBOTIQ_3F


def close_all(position: int = 255, speed: int = 255, force: int = 255) -> dict:
    return {"A": FingerCommand(position, speed, force)}


def test_registers_follow_the_manual_and_the_fingers_the_physics(tmp_path):
    clock = FakeClock(100.0)
    twin = GraspTwin(TwinConfig(object_name="soda_can"))
    truth = TruthWriter(tmp_path / "truth.jsonl", twin)
    sim = PhysicsTwinGripper(
        twin, SimulatedGripperConfig(activation_time_s=0.05), clock=clock, truth=truth
    )
    write(sim, activate=True)
    assert sim.status_registers()[0] >> 8 == 0x11  # activating
    clock.sleep(0.1)
    assert sim.status_registers()[0] == 0x3100  # the manual's 0x31 / 0x00
    write(sim, activate=True, go=True, fingers=close_all())  # rICF = 0: B and C follow rPRA
    positions = []
    for _ in range(30):  # 3 s of physics in 0.1 s steps
        clock.sleep(0.1)
        positions.append(sim.status().positions(["A", "B", "C"]))
    status = sim.status()
    positions = np.asarray(positions)
    assert np.all(np.diff(positions, axis=0) >= -1)  # closing, never opening
    assert np.all(positions[-1] > 120) and np.all(positions[-1] < 240)  # stopped by the can
    assert np.array_equal(positions[-1], twin.reported_g())  # gPO is the physics'
    assert status.fingers["A"].object == ObjectStatus.CONTACT_CLOSING
    assert status.motion in (MotionStatus.ALL_STOPPED, MotionStatus.SOME_STOPPED)
    assert status.fingers["B"].requested == 0  # the echo repeats rPRB as written
    assert status.fingers["A"].current > 50  # squeezing
    assert twin.step_index == round(3.1 / twin.dt_s)  # the physics kept the clock's pace
    held = twin.reported_g().copy()
    write(sim, activate=False)  # reset: the motors hold where they are
    clock.sleep(0.5)
    sim.status()
    assert np.all(np.abs(twin.reported_g() - held) <= 1)
    write(sim, activate=True)
    write(sim, activate=True, auto_release=True)  # automatic release opens, then 0x0F
    clock.sleep(4.0)
    status = sim.status()
    assert status.fault == 0x0F and max(status.positions(["A", "B", "C"])) <= 10
    truth.close()
    lines = [json.loads(x) for x in (tmp_path / "truth.jsonl").read_text().splitlines()]
    commands = [x["command"] for x in lines if "command" in x]
    assert any(c["position"] == [255.0] * 3 for c in commands)  # rPRA for every finger
    assert read_truth(tmp_path / "truth.jsonl").q.shape[0] == twin.step_index


def test_a_read_never_waits_for_a_physics_step_of_the_pacing_thread():
    """With a pacing thread (read_steps=False, as serve-sim --physics runs it), the register
    lock is not held during the physics step: a status read while a (here, slowed) step runs
    answers at once, with the last finished tick; the pacing thread alone steps the twin."""
    import threading

    clock = FakeClock(100.0)
    twin = GraspTwin(TwinConfig(object_name="soda_can"))
    sim = PhysicsTwinGripper(twin, clock=clock, read_steps=False)
    stepping, release = threading.Event(), threading.Event()
    real_step = twin.step

    def slow_step():
        stepping.set()
        release.wait(5.0)  # the physics "takes" until the test lets it go
        return real_step()

    twin.step = slow_step
    clock.sleep(0.01)  # two control ticks are due
    pacer = threading.Thread(target=sim.pace)
    pacer.start()
    try:
        assert stepping.wait(5.0)
        t0 = time.perf_counter()
        status = sim.status()  # the old form waited here for the lock held by the step
        waited = time.perf_counter() - t0
        assert waited < 0.5, waited
        assert twin.step_index == 0  # the read saw the state before the running step
        assert status.positions(["A", "B", "C"]) == list(twin.reported_g().astype(int))
    finally:
        release.set()
        pacer.join(5.0)
    assert not pacer.is_alive() and twin.step_index == 2  # the pacer caught up with the clock
    clock.sleep(0.004)
    sim.status()
    assert twin.step_index == 2  # a read does not step the physics


def test_taxel_lines_over_tcp_carry_the_twins_raw_counts():
    clock = FakeClock(100.0)
    twin = GraspTwin(TwinConfig(object_name="soda_can"))
    out = TaxelLineServer(port=0)
    sent: list[np.ndarray] = []

    def on_sample(adc, wall):
        sent.append(adc.copy())
        out.send(format_line(adc))

    sim = PhysicsTwinGripper(twin, clock=clock, on_sample=on_sample)
    try:
        board = TaxelBoard.open(out.where, HAND)
        write(sim, activate=True)
        clock.sleep(0.3)
        write(sim, activate=True, go=True, fingers=close_all())
        for _ in range(20):
            clock.sleep(0.1)
            sim.status()
            board.poll(block=False)
        time.sleep(0.05)
        board.poll(block=True)
        assert len(sent) == round(2.3 / 0.02)
        assert np.array_equal(board.latest_raw().ravel(), sent[-1].ravel())
        assert board.lines_read >= 50 and board.bad_lines == 0
        assert sent[-1].max() > 500  # in contact: the film's counts rose
        board.close()
    finally:
        out.close()


def test_taxel_lines_over_a_pty():
    out = TaxelPtyWriter()
    try:
        board = TaxelBoard.open(out.where, HAND)
        lines = [np.arange(9) * k for k in range(1, 8)]
        for v in lines:
            out.send(format_line(v))
        time.sleep(0.1)
        board.poll(block=True)
        assert np.array_equal(board.latest_raw().ravel(), lines[-1])
        board.close()
    finally:
        out.close()


def test_serve_sim_physics_options_are_checked(tmp_path):
    runner = CliRunner()
    mine = tmp_path / "truth.jsonl"
    mine.write_text("not a truth file\n")
    r = runner.invoke(app, ["gripper", "serve-sim", "--physics", "--truth", str(mine)])
    assert r.exit_code == 2 and "already exists" in r.output
    r = runner.invoke(app, ["gripper", "serve-sim", "--physics", "--truth", str(mine),
                            "--overwrite"])
    assert r.exit_code == 2 and "not a twin truth file" in r.output
    assert mine.read_text() == "not a truth file\n"
    r = runner.invoke(app, ["gripper", "serve-sim", "--object", "mug"])
    assert r.exit_code == 2 and "--object need --physics" in r.output
    r = runner.invoke(app, ["gripper", "serve-sim", "--physics", "--taxels", "tcp://x:0"])
    assert r.exit_code == 2 and "port must be 1..65535" in r.output
    r = runner.invoke(app, ["gripper", "serve-sim", "--physics", "--object", "no_such"])
    assert r.exit_code == 2 and "no_such" in r.output


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))


def test_serve_sim_physics_process_serves_taxels_and_truth_and_stops_on_sigterm(tmp_path):
    truth = tmp_path / "truth.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from gripstate.cli import main; main()", "gripper", "serve-sim",
         "--physics", "--port", "0", "--taxels", "pty", "--truth", str(truth),
         "--activation-time", "0.05"],
        env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        line = proc.stdout.readline()
        m = re.search(r"on (tcp://\S+); taxels on (\S+);", line)
        assert m, line
        with RobotiqGripper.from_url(m[1]) as g, TaxelBoard.open(m[2], HAND) as board:
            g.activate(timeout_s=20)
            assert board.latest_raw().shape == (3, 3)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 0
    finally:
        proc.kill()
        proc.wait()
    assert read_truth(truth).q.shape[0] > 10


@pytest.fixture(scope="module")
def tiny_network(make_synthetic_dataset, tmp_path_factory):
    """A tiny entire-hand run folder (2 epochs on synthetic grasps): a second estimator kind."""
    import dataclasses

    import torch

    from gripstate.training import preset, train

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cfg = preset("entire-hand", epochs=2, eval_every=1, checkpoint_every=2)
        cfg = dataclasses.replace(cfg, network=dataclasses.replace(cfg.network, hidden=8))
        root = tmp_path_factory.mktemp("tiny")
        return str(train(make_synthetic_dataset(n_grasps=6, seed=3), cfg, root / "run",
                         progress=False))
    finally:
        torch.set_num_threads(n)


@pytest.mark.parametrize("kind", ["analytical", "network"])
def test_live_against_the_twin_end_to_end(tmp_path, kind, request):
    """live --record against the twin, twin-join, evaluate: samples, replay, error."""
    spec = "analytical" if kind == "analytical" else request.getfixturevalue("tiny_network")
    truth_path = tmp_path / "truth.jsonl"
    rec, lines = tmp_path / "rec", tmp_path / "live.jsonl"
    env = dict(_env(), OMP_NUM_THREADS="1")  # a network's torch: one thread on a busy machine
    with PhysicsTwinServer(
        TwinConfig(object_name="soda_can"), port=0, truth_path=truth_path,
        activation_time_s=0.05,
    ) as server, RobotiqGripper.from_url(server.where) as g:
        g.activate(timeout_s=20)
        live = subprocess.Popen(
            [sys.executable, "-c", "from gripstate.cli import main; main()", "live",
             "--gripper", server.where, "--taxels", server.taxels_where, "--estimator",
             spec, "--duration", "3", "--record", str(rec), "--out", str(lines)],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )
        try:
            deadline = time.monotonic() + 60
            while not (lines.exists() and lines.stat().st_size) and time.monotonic() < deadline:
                time.sleep(0.05)
            g.move(255, speed=100, force=255, wait=False)  # close while live runs
            out, _ = live.communicate(timeout=90)
        finally:
            live.kill()
            live.wait()
        assert live.returncode == 0, out
    assert server.error is None
    runner = CliRunner()
    joined, offline = tmp_path / "joined", tmp_path / "offline"
    r = runner.invoke(app, ["twin-join", str(rec), str(truth_path), "--out", str(joined)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["twin-dataset", str(truth_path), "--like", str(rec), "--out",
                            str(offline)])
    assert r.exit_code == 0, r.output

    ds = load_dataset(joined)
    info = ds.metadata.provenance["recording"]["recording"]
    present = info["samples"] / (info["samples"] + info["missing_samples"])
    assert info["samples"] >= 0.99 * 3 * 50 - 1 and present >= 0.99, info
    q = ds.frame[HAND.q_columns].to_numpy()
    assert np.isfinite(q).all()  # every recorded sample has the twin's truth

    est = load_estimator(spec, HAND)
    batch = ds.batch()
    L = int(batch.lengths[0])
    replay = est.predict(batch)[0, :L].reshape(L, -1)
    live_q = ds.frame[["qhat_" + c[2:] for c in HAND.q_columns]].to_numpy()
    assert np.nanmax(np.abs(replay - live_q)) <= 1e-5

    # evaluate scores the joined recording against the twin's truth, and the twin's own view
    # of the same grasp; how close the two errors are depends on where the live ticks fell in
    # real time, so that comparison (goal: within 0.005 rad) is measured, side by side, by
    # benchmarks/twin_live_vs_offline.py, not asserted here
    errs = {}
    grasps = tmp_path / "grasps.txt"  # not a network's own test split: this grasp
    grasps.write_text(ds.grasp_ids[0] + "\n")
    for name, data, scored in (("live", joined, str(joined)), ("offline", offline, spec)):
        ev = tmp_path / f"ev-{name}"
        r = runner.invoke(app, ["evaluate", "--data", str(data), "-e", scored, "--out", str(ev),
                                "--test-split", str(grasps), "--no-figures", "--bootstrap",
                                "50"])
        assert r.exit_code == 0, r.output
        metrics = json.loads((ev / "metrics.json").read_text())
        (entry,) = metrics["estimators"].values()
        errs[name] = entry["whole_motion"]["overall"]
    closed = ds.frame[HAND.g_columns].to_numpy().max()
    assert closed > 100  # the grasp happened while live ran
    assert all(np.isfinite(v) and 0 < v < 1.0 for v in errs.values()), errs
