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


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["gripper", "status", "--gripper", "tcp://127.0.0.1:0"], "port must be 1..65535, got 0"),
        (["gripper", "status", "--gripper", "tcp://h:70000"], "port must be 1..65535"),
        (["gripper", "status", "--gripper", "tcp://h:5020/x/y"], "unexpected path '/x/y'"),
        (["gripper", "status", "--gripper", "tcp://me:pw@h:0"], "me:***@"),
        (["gripper", "status", "--gripper", "tcp://[::1"], "'tcp://[::1': Invalid IPv6 URL"),
        (["gripper", "status", "--gripper", "tcp://[zz]:502"], "'zz' does not appear"),
        (["live", "--taxels", "socket://127.0.0.1:0"], "port must be 1..65535"),
        (["live-recover", "/nonexistent/x.journal.jsonl"], "no such journal"),
    ],
)
def test_bad_addresses_and_files_are_one_line_errors(url, args, match):
    if args[0] == "live" and "--gripper" not in args:
        args = [*args, "--gripper", url]
    r = invoke(*args)
    assert r.exit_code == 2 and match in r.output, r.output
    assert "pw@" not in r.output and "Traceback" not in r.output


def test_live_mode_policy_is_checked(url):
    r = invoke("live", "--gripper", url, "--taxels", "none", "--mode-policy", "ignore")
    assert r.exit_code == 2 and "mode_policy 'ignore'" in r.output


def test_live_withholds_angles_outside_the_grasp_mode(url, tmp_path):
    assert invoke("gripper", "activate", "--gripper", url, "--mode", "pinch").exit_code == 0
    out, rec = tmp_path / "live.jsonl", tmp_path / "rec"
    r = invoke(
        "live",
        "--gripper",
        url,
        "--taxels",
        "none",
        "--duration",
        "0.2",
        "--out",
        str(out),
        "--record",
        str(rec),
    )
    assert r.exit_code == 0, r.output
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert lines and all(x["mode"] == "pinch" and x["mode_ok"] is False for x in lines)
    assert all(v is None for x in lines for v in x["q"].values())
    assert "outside the grasp modes" in r.output
    from gripstate.dataset import load_dataset

    ds = load_dataset(rec)
    assert (~ds.frame["mode_ok"]).all() and ds.frame.filter(like="qhat_").isna().all().all()
    assert ds.metadata.provenance["estimator_grasp_modes"] == ["basic"]
