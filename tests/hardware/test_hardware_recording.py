"""Live recordings that survive (journal, finalise, recover, fsync cadence, memory), lost
devices (reconnect, gaps as missing samples), late ticks and grasp modes; fake clock."""

from __future__ import annotations

import io
import json
import os
import tracemalloc

import numpy as np
import pytest
from hardware_testlib import FakeClock

from gripstate.dataset import load_dataset
from gripstate.dataset.schema import DatasetError
from gripstate.estimators import AnalyticalEstimator, OpenLoopEstimator
from gripstate.hand import ROBOTIQ_3F
from gripstate.hardware.live import (
    JsonLinesSink,
    LiveConfig,
    LiveModeError,
    LiveRecorder,
    NoContacts,
    TickStats,
    estimate_columns,
    run_live,
)
from gripstate.hardware.recording import RecordingJournal, finalise_journal, journal_path
from gripstate.hardware.robotiq import GripperConnectionError
from gripstate.hardware.taxels import TaxelConnectionError

HAND = ROBOTIQ_3F
F, S, J = HAND.n_fingers, HAND.n_sensors, HAND.n_joints
PERIOD = 1 / 50


class Gripper:
    """Closes from 6 to 200 and back, forever; optional failures and a grasp mode."""

    def __init__(self, clock: FakeClock, mode: str | None = "basic") -> None:
        self.clock, self.i, self.mode = clock, 0, mode
        self.fail_reads: set[int] = set()  # read numbers that raise
        self.fail_reconnects = 0  # reconnect attempts that raise before one succeeds
        self.reconnects = 0
        self.work_s: dict[int, float] = {}  # read number -> extra time it takes

    def read_positions(self) -> np.ndarray:
        i = self.i
        self.i += 1
        self.clock.t += self.work_s.get(i, 0.0)
        if i in self.fail_reads:
            raise GripperConnectionError(
                "gripper tcp://127.0.0.1:5020: reading input registers at 0x0000: "
                "connection reset by peer"
            )
        phase = i % 80
        g = 6 + 194 * (phase if phase < 40 else 80 - phase) / 40
        return np.array([g, 0.9 * g, 0.8 * g])

    def reconnect(self) -> None:
        self.reconnects += 1
        if self.reconnects <= self.fail_reconnects:
            raise GripperConnectionError("gripper tcp://127.0.0.1:5020: connecting: refused")


def journal_run(tmp_path, n: int, clock=None, gripper=None, sync_in_thread=True, **cfg):
    clock = clock or FakeClock(1000.0)
    gripper = gripper or Gripper(clock)
    journal = RecordingJournal(
        tmp_path / "rec",
        HAND,
        50.0,
        {"generator": "test"},
        "mug",
        clock=clock,
        sync_in_thread=sync_in_thread,
    )
    memory = LiveRecorder(HAND, "mug")
    summary = run_live(
        gripper,
        NoContacts(HAND),
        AnalyticalEstimator(HAND),
        LiveConfig(max_samples=n, **cfg),
        sinks=[journal, memory],
        clock=clock,
        sleep=clock.sleep,
        wall_clock=lambda: clock.t,
    )
    return journal, memory, summary


def test_journal_becomes_the_same_dataset_as_the_records(tmp_path):
    journal, memory, summary = journal_run(tmp_path, 200)
    assert journal.journal.exists() and not (tmp_path / "rec").exists()
    done = journal.finalise()
    assert not journal.journal.exists()  # turned into the dataset, then removed
    assert done.samples == summary.samples == 200 and done.missing == 0
    ds = load_dataset(done.path)
    cols = [*HAND.g_columns, *HAND.c_columns, *estimate_columns(HAND), "t", "tick"]
    np.testing.assert_array_equal(ds.frame[cols].to_numpy(), memory.frame()[cols].to_numpy())
    assert ds.frame["grasp"].nunique() == 3  # 200 ticks of an 80-tick close/open cycle
    rec = ds.metadata.provenance["recording"]
    assert rec["samples"] == 200 and rec["missing_samples"] == 0 and not rec["recovered"]
    assert ds.metadata.provenance["generator"] == "test" and ds.metadata.sensor_rate_hz == 50


def test_journal_is_fsynced_at_least_every_second(tmp_path, monkeypatch):
    clock = FakeClock(1000.0)
    synced: list[float] = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(clock.t), real_fsync(fd)))
    journal, _, _ = journal_run(tmp_path, 500, clock=clock, sync_in_thread=False)  # 10 s
    gaps = np.diff(synced)
    assert len(synced) >= 10 and gaps.max() <= 1.0 + PERIOD
    journal.finalise()


def test_journal_fsyncs_from_a_thread_in_real_time(tmp_path, monkeypatch):
    import time

    synced: list[float] = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(time.monotonic()), real_fsync(fd)))
    journal = RecordingJournal(tmp_path / "rec", HAND, 50.0, {}, sync_every_s=0.1)
    t0 = time.monotonic()
    journal.write({"tick": 0})
    time.sleep(0.35)
    journal.close()
    in_thread = [t for t in synced if t0 < t < t0 + 0.34]
    assert 2 <= len(in_thread) <= 4  # about every 0.1 s while the loop did nothing


def test_every_written_sample_is_on_disk_before_the_next_tick(tmp_path):
    """What a SIGKILL leaves: every line written so far is in the file (flushed per line)."""
    clock = FakeClock(1000.0)
    journal = RecordingJournal(tmp_path / "rec", HAND, 50.0, {}, clock=clock)
    seen = []

    def on_sample(record):
        with open(journal.journal, encoding="utf-8") as f:  # another reader, as after a kill
            seen.append(sum(1 for _ in f) - 1)

    run_live(
        Gripper(clock),
        NoContacts(HAND),
        OpenLoopEstimator(HAND),
        LiveConfig(max_samples=30),
        sinks=[journal],
        clock=clock,
        sleep=clock.sleep,
        on_sample=on_sample,
    )
    assert seen == list(range(1, 31))
    journal.close()


def test_recovery_drops_a_cut_last_line_and_marks_the_dataset(tmp_path):
    journal, memory, _ = journal_run(tmp_path, 120)
    journal.close()
    with open(journal.journal, "ab") as f:
        f.write(b'{"grasp": "live-001", "sample": 4')  # the kill came mid-line
    done = finalise_journal(journal.journal, recovered=True)
    assert done.samples == 120 and done.dropped_partial_line
    meta = load_dataset(tmp_path / "rec").metadata.provenance["recording"]
    assert meta["recovered"] and meta["dropped_partial_last_line"]


def test_a_corrupt_line_inside_the_journal_is_named(tmp_path):
    journal, _, _ = journal_run(tmp_path, 10)
    journal.close()
    lines = journal.journal.read_bytes().split(b"\n")
    lines[4] = b"{not json"
    journal.journal.write_bytes(b"\n".join(lines))
    with pytest.raises(DatasetError, match=r"rec\.journal\.jsonl, line 5: not a JSON object"):
        finalise_journal(journal.journal)
    assert journal.journal.exists()  # nothing lost


def test_a_leftover_journal_blocks_a_new_recording(tmp_path):
    journal_run(tmp_path, 5)
    with pytest.raises(DatasetError, match="live-recover"):
        RecordingJournal(tmp_path / "rec", HAND, 50.0, {})


class ZeroEstimator(OpenLoopEstimator):
    """A free step, so that the test measures the loop and its sinks, quickly."""

    name = "zero"

    def stream(self):
        class Zero:
            def reset(self):
                pass

            def step(self, g, c):
                return np.zeros((F, J))

        return Zero()


def test_memory_stays_flat_over_a_long_session(tmp_path):
    """3,000 samples (60 s at 50 Hz) on a fake clock: nothing accumulates per sample. The
    hour-long (180,000-sample) measurement is benchmarks/bench_live_recording.py."""
    clock = FakeClock(1000.0)
    journal = RecordingJournal(tmp_path / "rec", HAND, 50.0, {}, clock=clock)
    sinks = [JsonLinesSink(open(os.devnull, "w"), owns=True), journal]  # noqa: SIM115
    grip = Gripper(clock)

    def run(n):
        return run_live(
            grip,
            NoContacts(HAND),
            ZeroEstimator(HAND),
            LiveConfig(max_samples=n),
            sinks=sinks,
            clock=clock,
            sleep=clock.sleep,
        )

    run(500)  # warm-up
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    summary = run(3_000)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    growth = sum(s.size_diff for s in after.compare_to(before, "filename"))
    assert summary.samples == 3_000
    # a one-off ~90 KB of numpy caches shows up whatever n is; the records would be ~6 MB
    assert growth < 500_000
    for s in sinks:
        s.close()
    assert journal.samples == 3_500


def test_lost_gripper_is_reconnected_and_the_gap_is_missing_samples(tmp_path):
    clock = FakeClock(1000.0)
    gripper = Gripper(clock)
    gripper.fail_reads = {30}
    gripper.fail_reconnects = 3  # back at the 4th attempt: 0.05 + 0.1 + 0.2 + 0.4 s later
    gaps = []
    journal = RecordingJournal(tmp_path / "rec", HAND, 50.0, {}, clock=clock)
    out = io.StringIO()
    summary = run_live(
        gripper,
        NoContacts(HAND),
        AnalyticalEstimator(HAND),
        LiveConfig(duration_s=3.0),
        sink=out,
        sinks=[journal],
        clock=clock,
        sleep=clock.sleep,
        on_gap=gaps.append,
    )
    lines = [json.loads(x) for x in out.getvalue().splitlines()]
    ticks = [x["tick"] for x in lines]
    missing = 38  # the failed tick 30 and everything due during the 0.75 s outage
    assert len(gaps) == 1 and gaps[0].recovered and gaps[0].missing == missing
    assert "reading input registers at 0x0000: connection reset by peer" in gaps[0].error
    assert summary.missing == missing and summary.samples == 150 - missing
    assert ticks[:30] == list(range(30)) and ticks[30] == 30 + missing  # never filled in
    assert ticks[30:] == list(range(30 + missing, 150))
    assert not lines[30]["late"]  # the loop resumed on its schedule
    done = journal.finalise()
    assert done.missing == missing and done.gaps == 1
    prov = load_dataset(done.path).metadata.provenance["recording"]
    assert prov["first_gaps"] == [{"after_tick": 29, "missing": missing}]
    assert prov["events"][0]["gap"]["device"] == "gripper"


def test_a_device_that_stays_lost_ends_the_session_after_the_give_up_time():
    clock = FakeClock(1000.0)
    gripper = Gripper(clock)
    gripper.fail_reads = {10}
    gripper.fail_reconnects = 10**6
    gaps = []
    with pytest.raises(GripperConnectionError, match="connecting: refused"):
        run_live(
            gripper,
            NoContacts(HAND),
            OpenLoopEstimator(HAND),
            LiveConfig(reconnect_give_up_s=2.0, reconnect_max_delay_s=0.5),
            clock=clock,
            sleep=clock.sleep,
            on_gap=gaps.append,
        )
    assert len(gaps) == 1 and not gaps[0].recovered and gaps[0].duration_s <= 2.0
    assert 6 <= gripper.reconnects <= 8  # 0.05, 0.1, 0.2, 0.4, 0.5, 0.5 ... within 2 s


def test_without_reconnect_the_first_io_error_ends_the_session():
    clock = FakeClock(1000.0)
    gripper = Gripper(clock)
    gripper.fail_reads = {3}
    with pytest.raises(GripperConnectionError):
        run_live(
            gripper,
            NoContacts(HAND),
            OpenLoopEstimator(HAND),
            LiveConfig(reconnect_give_up_s=0),
            clock=clock,
            sleep=clock.sleep,
        )
    assert gripper.reconnects == 0


def test_lost_taxel_board_is_reconnected_and_keeps_its_zero():
    clock = FakeClock(1000.0)

    class Board:
        def __init__(self):
            self.reads, self.zeros, self.reconnects = 0, 0, 0

        def zero(self):
            self.zeros += 1

        def read(self):
            self.reads += 1
            if self.reads == 5:
                raise TaxelConnectionError("taxels socket://h:7: reading: connection closed")
            return np.zeros((F, S))

        def reconnect(self):
            self.reconnects += 1

    board = Board()
    summary = run_live(
        Gripper(clock),
        board,
        OpenLoopEstimator(HAND),
        LiveConfig(max_samples=20),
        clock=clock,
        sleep=clock.sleep,
    )
    assert board.reconnects == 1 and summary.samples == 20 and summary.missing == 3
    assert summary.gaps[0].device == "taxels" and board.zeros == 1


def test_late_flag_marks_ticks_that_start_half_a_period_behind():
    clock = FakeClock(1000.0)
    gripper = Gripper(clock)
    gripper.work_s = {5: 0.034, 12: 0.008}  # read 5 ends 14 ms after tick 6 was due
    out = io.StringIO()
    summary = run_live(
        gripper,
        NoContacts(HAND),
        OpenLoopEstimator(HAND),
        LiveConfig(max_samples=20),
        sink=out,
        clock=clock,
        sleep=clock.sleep,
        wall_clock=lambda: 1.7e9 + clock.t,
    )
    lines = [json.loads(x) for x in out.getvalue().splitlines()]
    assert [x["tick"] for x in lines if x["late"]] == [6]  # 8 ms behind is not late
    assert summary.late == 1 and summary.missing == 0
    np.testing.assert_allclose(np.diff([x["time"] for x in lines[7:]]), PERIOD, atol=1e-6)


@pytest.mark.parametrize(("policy", "q_published"), [("withhold", False), ("flag", True)])
def test_samples_outside_the_estimators_grasp_modes_are_flagged(policy, q_published):
    clock = FakeClock(1000.0)
    gripper = Gripper(clock, mode="pinch")
    out = io.StringIO()
    summary = run_live(
        gripper,
        NoContacts(HAND),
        AnalyticalEstimator(HAND),
        LiveConfig(max_samples=10, mode_policy=policy),
        sink=out,
        clock=clock,
        sleep=clock.sleep,
    )
    lines = [json.loads(x) for x in out.getvalue().splitlines()]
    assert all(x["mode"] == "pinch" and x["mode_ok"] is False for x in lines)
    assert summary.mode_flagged == 10
    published = [v is not None for x in lines for v in x["q"].values()]
    assert all(published) if q_published else not any(published)


def test_grasp_mode_policy_stop_and_basic_mode_passes():
    clock = FakeClock(1000.0)
    with pytest.raises(LiveModeError, match="wide mode.*made for \\['basic'\\]"):
        run_live(
            Gripper(clock, mode="wide"),
            NoContacts(HAND),
            AnalyticalEstimator(HAND),
            LiveConfig(max_samples=10, mode_policy="stop"),
            clock=clock,
            sleep=clock.sleep,
        )
    out = io.StringIO()
    run_live(
        Gripper(clock),
        NoContacts(HAND),
        AnalyticalEstimator(HAND),
        LiveConfig(max_samples=3, mode_policy="stop"),
        sink=out,
        clock=clock,
        sleep=clock.sleep,
    )
    assert all(json.loads(x)["mode_ok"] is True for x in out.getvalue().splitlines())


def test_run_folders_record_their_grasp_modes(tmp_path):
    from gripstate.estimators.networks import NetworkConfig, NetworkEstimator, load_run, save_run
    from gripstate.estimators.networks.estimator import input_names
    from gripstate.estimators.networks.model import Normalisation
    from gripstate.estimators.networks.run import RunError

    cfg = NetworkConfig(layout="hand", hidden=4, head=(4,))
    names = input_names(cfg, HAND)
    norm = Normalisation(
        np.zeros(len(names)), np.ones(len(names)), np.zeros(F * J), np.ones(F * J), names
    )
    run = save_run(tmp_path / "run", NetworkEstimator.build(cfg, HAND, norm))
    assert json.loads((run / "config.json").read_text())["grasp_modes"] == ["basic"]
    config = json.loads((run / "config.json").read_text())
    del config["grasp_modes"]  # a run folder written before the field existed
    (run / "config.json").write_text(json.dumps(config))
    assert load_run(run).grasp_modes == ("basic",)
    config["grasp_modes"] = ["basic", "pinch"]
    (run / "config.json").write_text(json.dumps(config))
    assert load_run(run).grasp_modes == ("basic", "pinch")
    config["grasp_modes"] = ["fist"]
    (run / "config.json").write_text(json.dumps(config))
    with pytest.raises(RunError, match="grasp_modes"):
        load_run(run)


def test_tick_stats_percentiles_agree_with_numpy():
    rng = np.random.default_rng(0)
    x = rng.lognormal(np.log(1e-3), 0.8, 20_000)
    stats = TickStats()
    for v in x:
        stats.add(float(v))
    for p in (50, 99):
        assert stats.percentile(p) == pytest.approx(np.percentile(x, p), rel=0.05)
    assert stats.max_s == x.max() and stats.n == len(x)


def test_journal_path_sits_beside_the_destination(tmp_path):
    assert journal_path(tmp_path / "rec") == tmp_path / "rec.journal.jsonl"
    assert journal_path(tmp_path / "s.parquet") == tmp_path / "s.parquet.journal.jsonl"


def test_recovery_writes_beside_a_moved_journal(tmp_path):
    journal, _, _ = journal_run(tmp_path / "a", 20)
    journal.close()
    moved = tmp_path / "b" / "session.journal.jsonl"
    moved.parent.mkdir()
    journal.journal.rename(moved)
    done = finalise_journal(moved, recovered=True)
    assert done.path == tmp_path / "b" / "session" and done.samples == 20
    assert not moved.exists() and not (tmp_path / "a" / "rec").exists()


@pytest.mark.parametrize(
    "field, value, needle",
    [("rate_hz", "50", "header field 'rate_hz' is '50'"),
     ("rate_hz", -1, "header field 'rate_hz' is -1"),
     ("format_version", 2, "header field 'format_version' is 2")],
)  # fmt: skip
def test_a_journal_header_with_a_bad_rate_or_version_is_named(tmp_path, field, value, needle):
    journal, _, _ = journal_run(tmp_path, 10)
    journal.close()
    lines = journal.journal.read_bytes().split(b"\n")
    header = json.loads(lines[0])
    header[field] = value
    lines[0] = json.dumps(header).encode()
    journal.journal.write_bytes(b"\n".join(lines))
    with pytest.raises(DatasetError, match=needle):
        finalise_journal(journal.journal)
    assert journal.journal.exists()  # nothing lost
