"""The gripper and live commands against the simulated gripper on a free loopback port."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.hardware.simulated import (
    SimulatedGripper,
    SimulatedGripperConfig,
    SimulatedGripperServer,
)


@pytest.fixture
def url():
    # Real clock here (the CLI sleeps for real): short activation and fast fingers keep it quick.
    config = SimulatedGripperConfig(
        activation_time_s=0.02,
        min_rate_counts_per_s=2000,
        max_rate_counts_per_s=5000,
        obstacles={"C": 90.0},
    )
    with SimulatedGripperServer(SimulatedGripper(config), port=0) as server:
        yield f"tcp://127.0.0.1:{server.port}"


def invoke(*args):
    return CliRunner().invoke(app, list(args))


def test_gripper_commands(url):
    r = invoke("gripper", "status", "--gripper", url, "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["activated"] is False

    r = invoke("gripper", "move", "100", "--gripper", url)
    assert r.exit_code == 2 and "not activated" in r.output

    r = invoke("gripper", "activate", "--gripper", url)
    assert r.exit_code == 0, r.output
    r = invoke("gripper", "move", "150", "--gripper", url, "--speed", "200")
    assert r.exit_code == 0, r.output
    r = invoke("gripper", "move", "60", "--gripper", url, "--finger", "A")
    assert r.exit_code == 0, r.output

    status = json.loads(invoke("gripper", "status", "--gripper", url, "--json").stdout)
    assert status["activated"] and status["activation"] == "done"
    fingers = status["fingers"]
    assert fingers["A"]["position"] == 60 and fingers["B"]["position"] == 150
    assert fingers["C"]["position"] == 90 and fingers["C"]["object"] == "contact_closing"


def test_gripper_errors_are_clean(url):
    r = invoke("gripper", "status", "--gripper", "ftp://nowhere")
    assert r.exit_code == 2 and "expected tcp://HOST" in r.output
    r = invoke("gripper", "serve-sim", "--obstacle", "Z=3")
    assert r.exit_code == 2 and "FINGER=POSITION" in r.output


def test_live_command_records_a_valid_dataset(url, tmp_path):
    assert invoke("gripper", "activate", "--gripper", url).exit_code == 0
    assert invoke("gripper", "move", "200", "--gripper", url, "--no-wait").exit_code == 0
    out, rec = tmp_path / "live.jsonl", tmp_path / "rec"
    r = invoke(
        "live",
        "--gripper",
        url,
        "--taxels",
        "none",
        "--estimator",
        "openloop",
        "--duration",
        "0.2",
        "--out",
        str(out),
        "--record",
        str(rec),
        "--object",
        "sim",
    )
    assert r.exit_code == 0, r.output
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert lines and all(x["estimator"] == "openloop" for x in lines)
    assert all(set(x["q"]) == {f"{f}{j}" for f in "ABC" for j in "123"} for x in lines)
    r = invoke("validate", str(rec))
    assert r.exit_code == 0, r.output

    r = invoke("live", "--gripper", url, "--taxels", "none", "--record", str(rec))
    assert r.exit_code == 2 and "already exists" in r.output
    r = invoke("live", "--gripper", url, "--taxels", "none", "--estimator", "nope")
    assert r.exit_code == 2 and "nope" in r.output


def test_live_stops_cleanly_when_the_taxel_board_is_silent(url, tmp_path):
    rec = tmp_path / "rec"
    r = invoke("live", "--gripper", url, "--taxels", "loop://", "--record", str(rec))
    assert r.exit_code == 2 and "no sample from the taxel board" in r.output
    assert not rec.exists()  # nothing recorded, nothing half-written
