"""Secrets in URLs never reach a message: the redact helper, tune's storage errors, the CLI."""

import json

import pytest
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.redact import redact


@pytest.mark.parametrize(
    "text, kept",
    [
        ("postgresql://me:hunter2@db.lab:5432/studies", "postgresql://me:***@db.lab:5432/studies"),
        ("cannot open postgresql+psycopg2://me:hunter2@h/db (refused)", "me:***@h/db (refused)"),
        ("socket://h:1?password=hunter2&x=1", "socket://h:1?password=***&x=1"),
        ("host=h user=me password=hunter2 dbname=x", "password=*** dbname=x"),
        ("tcp://192.168.1.11:502", "tcp://192.168.1.11:502"),  # nothing secret: unchanged
        ("rtu:///admin:hunter2@/dev/ttyUSB0", "rtu:///admin:***@/dev/ttyUSB0"),
        ("postgresql://h/db?sslpassword=hunter2&x=1", "?sslpassword=***&x=1"),
        ("host=h sslpassword = hunter2", "sslpassword = ***"),
    ],
)
def test_redact_hides_passwords_and_keeps_the_rest(text, kept):
    out = redact(text)
    assert "hunter2" not in out and kept in out


def test_tune_storage_error_is_one_line_without_the_password(tmp_path, make_synthetic_dataset):
    csv = tmp_path / "d.csv"
    make_synthetic_dataset(n_grasps=4).frame.to_csv(csv, index=False)
    url = "mysql://me:hunter2@127.0.0.1:1/db"  # no MySQL driver installed: fails at once
    result = CliRunner().invoke(
        app, ["tune", str(csv), "--out", str(tmp_path / "t"), "--storage", url, "--quiet"]
    )
    assert result.exit_code == 2, result.output
    assert "hunter2" not in result.output and "Traceback" not in result.output
    assert "me:***@127.0.0.1" in result.output


def test_tune_by_object_keeps_the_test_objects_out(tmp_path, make_synthetic_dataset):
    ds = make_synthetic_dataset(n_grasps=6, seed=2)
    csv = tmp_path / "d.csv"
    ds.frame.to_csv(csv, index=False)
    out = tmp_path / "t"
    args = ["tune", str(csv), "--out", str(out), "--trials", "1", "--epochs", "2",
            "--hidden", "4,4", "--layers", "1,1", "--seed", "0", "--quiet",
            "--test-fraction", "0.34"]  # fmt: skip
    result = CliRunner().invoke(app, [*args, "--by-object"])
    assert result.exit_code == 0, result.output
    trained = json.loads((out / "best.json").read_text())["train_grasps"]
    objects = ds.grasp_objects()
    held_out = {objects[g] for g in ds.grasp_ids if g not in trained}
    assert held_out and not held_out & {objects[g] for g in trained}  # whole objects held out


def test_a_serial_gripper_address_hides_its_password():
    result = CliRunner().invoke(
        app, ["gripper", "status", "--gripper", "rtu://admin:hunter2@/dev/nonexistent-tty"]
    )
    assert result.exit_code == 2, result.output
    assert "hunter2" not in result.output and "Traceback" not in result.output


def test_gripper_url_errors_hide_the_password():
    result = CliRunner().invoke(app, ["gripper", "status", "--gripper", "ftp://me:hunter2@h:1"])
    assert result.exit_code == 2, result.output
    assert "hunter2" not in result.output and "me:***@h:1" in result.output
