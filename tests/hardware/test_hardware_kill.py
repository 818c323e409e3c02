"""Kill tests: a real `gripstate live --record` subprocess against the simulated gripper, ended by
SIGTERM / SIGHUP / SIGINT (finalised like Ctrl-C) or SIGKILL (the journal survives; recovered)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import gripstate
from gripstate.cli import app
from gripstate.dataset import load_dataset
from gripstate.hardware.recording import journal_path
from gripstate.hardware.simulated import (
    SimulatedGripper,
    SimulatedGripperConfig,
    SimulatedGripperServer,
)

SRC = str(Path(gripstate.__file__).resolve().parents[1])


@pytest.fixture
def url():
    config = SimulatedGripperConfig(
        activation_time_s=0.02, min_rate_counts_per_s=20, max_rate_counts_per_s=40
    )
    with SimulatedGripperServer(SimulatedGripper(config), port=0) as server:
        yield f"tcp://127.0.0.1:{server.port}"


def start_live(
    url: str, tmp_path: Path, sigint_ignored: bool = False
) -> tuple[subprocess.Popen, Path, Path]:
    runner = CliRunner()
    assert runner.invoke(app, ["gripper", "activate", "--gripper", url]).exit_code == 0
    r = runner.invoke(app, ["gripper", "move", "250", "--gripper", url, "--no-wait"])
    assert r.exit_code == 0
    rec, out = tmp_path / "rec", tmp_path / "lines.jsonl"
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [
        sys.executable,
        "-c",
        "from gripstate.cli import main; main()",
        "live",
        "--gripper",
        url,
        "--taxels",
        "none",
        "--estimator",
        "analytical",
        "--record",
        str(rec),
        "--out",
        str(out),
    ]
    # SIGINT's disposition as a background job (`cmd &`) has it (ignored), or the default
    ignore = signal.SIG_IGN if sigint_ignored else signal.SIG_DFL
    proc = subprocess.Popen(
        cmd,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=lambda: signal.signal(signal.SIGINT, ignore),
    )
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:  # wait for about half a second of samples
        if journal_path(rec).exists() and len(journal_path(rec).read_bytes().splitlines()) > 25:
            return proc, rec, out
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"live did not start recording: {proc.stderr.read().decode()[-2000:]}")


def published(out: Path) -> list[dict]:
    return [json.loads(x) for x in out.read_text().splitlines() if x.strip()]


@pytest.mark.parametrize(
    "sig, sigint_ignored",
    [
        (signal.SIGTERM, False),
        (signal.SIGHUP, False),
        (signal.SIGINT, False),
        (signal.SIGINT, True),
    ],
)
def test_terminating_signals_finalise_the_recording(url, tmp_path, sig, sigint_ignored):
    """Also SIGINT to a session started as a background job, which inherits SIGINT ignored."""
    proc, rec, out = start_live(url, tmp_path, sigint_ignored)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err.decode()[-2000:]
    assert not journal_path(rec).exists()
    ds = load_dataset(rec)  # validated on load
    lines = published(out)
    assert len(ds.frame) == len(lines) >= 25
    g = np.array([list(x["g"].values()) for x in lines])
    np.testing.assert_array_equal(ds.frame[ds.hand.g_columns].to_numpy(), g)
    assert "recorded" in err.decode()


def test_sigkill_leaves_a_journal_that_live_recover_turns_into_the_dataset(url, tmp_path):
    proc, rec, out = start_live(url, tmp_path)
    time.sleep(0.3)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert journal_path(rec).exists() and not rec.exists()
    lines = published(out)
    r = CliRunner().invoke(app, ["live-recover", str(journal_path(rec))])
    assert r.exit_code == 0, r.output
    ds = load_dataset(rec)
    # Every sample published before the kill is in the dataset but (at most) the very last.
    assert len(lines) - 1 <= len(ds.frame) <= len(lines)
    g = np.array([list(x["g"].values()) for x in lines[: len(ds.frame)]])
    np.testing.assert_array_equal(ds.frame[ds.hand.g_columns].to_numpy(), g)
    assert ds.metadata.provenance["recording"]["recovered"] is True
    assert not journal_path(rec).exists()
    r = CliRunner().invoke(app, ["validate", str(rec)])
    assert r.exit_code == 0, r.output


@pytest.mark.skipif(not hasattr(signal, "SIGUSR1"), reason="POSIX only (no SIGUSR1)")
def test_sigusr1_starts_a_new_grasp_in_a_running_live_session(url, tmp_path):
    """The hand keeps closing (nothing the reset rule would take for a release); SIGUSR1 to
    the live process starts a new grasp at the next tick, marked in the JSON lines and listed
    among the recording's events; the session goes on until SIGTERM."""
    proc, rec, out = start_live(url, tmp_path)
    proc.send_signal(signal.SIGUSR1)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not any(x["grasp"] != "live-000" for x in published(out)):
        time.sleep(0.05)
    time.sleep(0.2)  # a few samples of the new grasp
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err.decode()[-2000:]
    assert "kill -USR1" in err.decode()  # the start line says how
    lines = published(out)
    first = next(i for i, x in enumerate(lines) if x["grasp"] == "live-001")
    assert lines[first]["sample"] == 0 and lines[first]["reset"] == "SIGUSR1"
    assert lines[first]["tick"] == lines[first - 1]["tick"] + 1  # the next tick
    g = np.array([list(x["g"].values()) for x in lines])
    assert np.all(np.diff(g, axis=0) >= 0)  # only closing: no release for the rule to see
    assert {x["grasp"] for x in lines} == {"live-000", "live-001"}
    assert sum("reset" in x for x in lines) == 1
    ds = load_dataset(rec)
    assert sorted(ds.grasp_ids) == ["live-000", "live-001"]
    events = ds.metadata.provenance["recording"]["events"]
    assert [e["reset"]["source"] for e in events if "reset" in e] == ["SIGUSR1"]
    assert events[0]["reset"]["grasp"] == "live-001"
