"""The live reset rule over whole grasp cycles: no reset on partial openings or while touching."""

from __future__ import annotations

import os
import signal
import threading

import numpy as np
import pytest
from hardware_testlib import FakeClock

from gripstate.estimators import AnalyticalEstimator
from gripstate.hand import ROBOTIQ_3F
from gripstate.hardware.live import GraspSegmenter, LiveConfig, run_live, signal_requests_reset

HAND = ROBOTIQ_3F
F, S = HAND.n_fingers, HAND.n_sensors


def test_partial_opening_and_reclose_keep_the_grasp():
    seg = GraspSegmenter(16)
    c0 = np.zeros((F, S))
    c1 = np.full((F, S), 0.8)
    seq = [([6] * 3, c0), ([120] * 3, c1), ([60] * 3, c1), ([150] * 3, c1), ([40] * 3, c0)]
    assert [seg.update(np.array(g, float), c) for g, c in seq] == [False] * 5


def test_fully_open_but_touching_waits_for_zero_contacts():
    seg = GraspSegmenter(16, contact_zero=0.05)
    touching = np.zeros((F, S))
    touching[1, 2] = 0.3  # an object still leans on finger B's distal
    steps = [
        (np.full(F, 150.0), touching),
        (np.full(F, 6.0), touching),  # open, but not released: keep the state
        (np.full(F, 6.0), touching),
        (np.full(F, 6.0), np.zeros((F, S))),  # released: new grasp
        (np.full(F, 6.0), np.zeros((F, S))),
    ]
    assert [seg.update(g, c) for g, c in steps] == [False, False, False, True, False]


def test_user_requested_reset():
    seg = GraspSegmenter(16)
    assert not seg.update(np.full(F, 100.0))
    seg.request_reset()
    assert seg.update(np.full(F, 100.0))  # whatever the hand does
    assert not seg.update(np.full(F, 100.0))
    assert seg.update(np.full(F, 6.0))  # it was closed at the reset: open again ends the grasp


class _Gripper:
    def __init__(self, g: np.ndarray) -> None:
        self.g, self.i = g, 0

    def read_positions(self) -> np.ndarray:
        out = self.g[min(self.i, len(self.g) - 1)]
        self.i += 1
        return out


class _Contacts:
    def __init__(self, c: np.ndarray, gripper: _Gripper) -> None:
        self.c, self.gripper, self.zeroed = c, gripper, 0

    def zero(self) -> None:
        self.zeroed += 1

    def read(self) -> np.ndarray:
        return self.c[self.gripper.i - 1]


def test_live_stream_runs_through_an_opening():
    """Close onto an object, open partly, re-close: one grasp, and the estimate equals the
    stream stepped over the whole cycle without a reset."""
    close = np.linspace(6, 150, 30)
    g1 = np.concatenate([close, np.linspace(150, 70, 10), np.linspace(70, 160, 20)])
    g = np.repeat(g1[:, None], F, axis=1)
    c = np.zeros((len(g1), F, S))
    c[15:30, :, 0] = 0.9  # proximal contact while closing ...
    c[45:, :, 0] = 0.9  # ... and again on the re-close
    gripper = _Gripper(g)
    contacts = _Contacts(c, gripper)
    est = AnalyticalEstimator(HAND)
    out: list[dict] = []
    clock = FakeClock(0.0)
    summary = run_live(
        gripper,
        contacts,
        est,
        LiveConfig(max_samples=len(g1)),
        clock=clock,
        sleep=clock.sleep,
        on_sample=out.append,
    )
    assert summary.grasps == 1 and contacts.zeroed == 1
    stream = est.stream()
    for t in range(len(g1)):
        q = stream.step(g[t], c[t])
    last = out[-1]["q"]
    assert np.allclose([last[f"{f}{j}"] for f in "ABC" for j in "123"], q.ravel())
    # proximal blocked on the re-close: joint 1 well below its free-closing 70 deg
    assert last["A1"] < np.radians(60)


def test_live_reset_on_request_from_the_caller():
    g = np.repeat(np.linspace(6, 150, 20)[:, None], F, axis=1)
    gripper = _Gripper(g)
    contacts = _Contacts(np.zeros((20, F, S)), gripper)
    seg = GraspSegmenter(16)
    out: list[dict] = []

    def on_sample(record: dict) -> None:
        out.append(record)
        if record["sample"] == 9 and record["grasp"] == "live-000":
            seg.request_reset()  # e.g. the user pressed a key

    clock = FakeClock(0.0)
    summary = run_live(
        gripper,
        contacts,
        AnalyticalEstimator(HAND),
        LiveConfig(max_samples=20),
        clock=clock,
        sleep=clock.sleep,
        on_sample=on_sample,
        segmenter=seg,
    )
    assert summary.grasps == 2 and contacts.zeroed == 2
    assert [r["grasp"] for r in out].count("live-001") == 10


class _EventSink:
    def __init__(self) -> None:
        self.records: list[dict] = []
        self.events: list[dict] = []

    def write(self, record: dict) -> None:
        self.records.append(record)

    def event(self, info: dict) -> None:
        self.events.append(info)

    def close(self) -> None:
        pass


@pytest.mark.skipif(not hasattr(signal, "SIGUSR1"), reason="POSIX only (no SIGUSR1)")
@pytest.mark.parametrize("segment", [True, False])
def test_sigusr1_starts_a_new_grasp_at_the_next_tick(segment):
    """SIGUSR1 to the live process, mid-closing (no release the rule would see): the next
    sample starts a new grasp (stream reset, taxels zeroed), marked and sent as an event."""
    g = np.repeat(np.linspace(6, 150, 20)[:, None], F, axis=1)
    gripper = _Gripper(g)
    contacts = _Contacts(np.zeros((20, F, S)), gripper)
    seg = GraspSegmenter(16)
    sink = _EventSink()

    def on_sample(record: dict) -> None:
        if record["tick"] == 9:
            os.kill(os.getpid(), signal.SIGUSR1)

    before = signal.getsignal(signal.SIGUSR1)
    clock = FakeClock(0.0)
    with signal_requests_reset(seg) as installed:
        assert installed
        summary = run_live(
            gripper,
            contacts,
            AnalyticalEstimator(HAND),
            LiveConfig(max_samples=20, segment_grasps=segment),
            clock=clock,
            sleep=clock.sleep,
            on_sample=on_sample,
            sinks=[sink],
            segmenter=seg,
        )
    assert signal.getsignal(signal.SIGUSR1) is before  # restored
    out = sink.records
    assert summary.grasps == 2 and contacts.zeroed == 2
    assert [(r["grasp"], r["sample"]) for r in out[9:11]] == [("live-000", 9), ("live-001", 0)]
    assert out[10]["reset"] == "SIGUSR1" and out[10]["t"] == 0.0
    assert all("reset" not in r for i, r in enumerate(out) if i != 10)
    assert sink.events == [
        {"reset": {"source": "SIGUSR1", "grasp": "live-001", "tick": 10, "time": out[10]["time"]}}
    ]
    # the stream restarted: the new grasp's estimate is a fresh stream's on its samples
    stream = AnalyticalEstimator(HAND).stream()
    for t in range(10, 20):
        q = stream.step(g[t], np.zeros((F, S)))
    last = out[-1]["q"]
    assert np.allclose([last[f"{f}{j}"] for f in "ABC" for j in "123"], q.ravel())


def test_signal_requests_reset_off_the_main_thread_installs_nothing():
    seg = GraspSegmenter(16)
    result: list[bool] = []

    def run() -> None:
        with signal_requests_reset(seg) as installed:
            result.append(installed)

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    assert result == [False]
    with signal_requests_reset(seg, name="SIGNOTONTHISPLATFORM") as installed:
        assert installed is False  # e.g. SIGUSR1 on Windows
