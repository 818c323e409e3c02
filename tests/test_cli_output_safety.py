"""Outputs a command did not write are never replaced, and OS errors are one line.

``live --out`` (JSON lines), ``--mcap`` / ``predict --out FILE.mcap`` and ``tune --out``
replace only what the same kind of command wrote; an unwritable or impossible output path,
or a folder where a file goes, ends in one line naming the path and exit status 2.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from cli_testlib import one_error_line
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.scripts._common import os_error_line
from gripstate.training.tune import check_tune_folder

runner = CliRunner()


@pytest.fixture()
def csv(tmp_path, make_synthetic_dataset) -> Path:
    path = tmp_path / "d.csv"
    make_synthetic_dataset(n_grasps=3, seed=1).frame.to_csv(path, index=False)
    return path


def _live(out: Path, *extra: str) -> list[str]:
    # nothing listens on port 1: the output is checked before the gripper is reached
    return ["live", "--gripper", "tcp://127.0.0.1:1", "--taxels", "none", "--duration", "0.1",
            "--reconnect-timeout", "0", "--out", str(out), *extra]  # fmt: skip


@pytest.mark.parametrize("overwrite", [False, True])
def test_live_out_never_replaces_a_users_file(tmp_path, overwrite):
    mine = tmp_path / "notes.txt"
    mine.write_text("precious\n")
    result = runner.invoke(app, _live(mine, *(["--overwrite"] if overwrite else [])))
    one_error_line(result, str(mine))
    assert mine.read_text() == "precious\n"


def test_live_out_may_replace_an_earlier_live_output_only_with_overwrite(tmp_path):
    earlier = tmp_path / "lines.jsonl"
    sample = {"grasp": "live-000", "sample": 0, "tick": 0, "estimator": "analytical", "q": {}}
    earlier.write_text(json.dumps(sample) + "\n")
    one_error_line(runner.invoke(app, _live(earlier)), "already exists", "--overwrite")
    # with --overwrite the file is accepted: the run goes on to the gripper, which is absent
    line = one_error_line(runner.invoke(app, _live(earlier, "--overwrite")))
    assert "lines.jsonl" not in line
    folder = tmp_path / "a-folder"
    folder.mkdir()
    one_error_line(runner.invoke(app, _live(folder)), "is a folder")


def test_mcap_overwrite_replaces_only_gripstates_mcap_files(tmp_path, csv):
    pytest.importorskip("mcap")
    from gripstate.ros.mcap_out import check_mcap_replaceable

    out = tmp_path / "js.mcap"
    args = ["predict", "analytical", str(csv), "--out", str(out)]
    assert runner.invoke(app, args).exit_code == 0
    check_mcap_replaceable(out)  # its own: accepted
    result = runner.invoke(app, [*args, "--overwrite"])
    assert result.exit_code == 0, result.output  # predict replaces its own earlier joint states
    mine = tmp_path / "mine.mcap"
    mine.write_bytes(b"not an mcap file")
    with pytest.raises(ValueError, match="not an MCAP file written by gripstate"):
        check_mcap_replaceable(mine)
    result = runner.invoke(app, ["predict", "analytical", str(csv), "--out", str(mine),
                                 "--overwrite"])  # fmt: skip
    one_error_line(result, str(mine), "not an MCAP file written by gripstate")
    assert mine.read_bytes() == b"not an mcap file"


def test_tune_writes_only_into_a_new_empty_or_tune_folder(tmp_path, csv):
    check_tune_folder(tmp_path / "new")  # free
    (tmp_path / "empty").mkdir()
    check_tune_folder(tmp_path / "empty")
    users = tmp_path / "users"
    users.mkdir()
    (users / "trials.csv").write_text("precious\n")
    (users / "notes.txt").write_text("mine\n")
    with pytest.raises(ValueError, match="not a tune folder"):
        check_tune_folder(users)
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "best.json").write_text('{"mine": 1}')
    with pytest.raises(ValueError, match="not a tune result"):
        check_tune_folder(fake)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="not a folder"):
        check_tune_folder(tmp_path / "file")
    args = ["tune", str(csv), "--trials", "1", "--epochs", "1", "--hidden", "4,4", "--layers",
            "1,1", "--seed", "0", "--quiet", "--test-fraction", "0.34"]  # fmt: skip
    one_error_line(runner.invoke(app, [*args, "--out", str(users)]), "not a tune folder")
    assert (users / "trials.csv").read_text() == "precious\n"
    out = tmp_path / "t"
    assert runner.invoke(app, [*args, "--out", str(out)]).exit_code == 0
    again = runner.invoke(app, [*args, "--out", str(out)])  # a second worker's turn
    assert again.exit_code == 0, again.output
    assert json.loads((out / "best.json").read_text())["trials"] == 2


def test_os_errors_are_one_line_naming_the_path(tmp_path, csv):
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    result = runner.invoke(
        app, ["predict", "analytical", str(csv), "--out", str(a_file / "p.parquet")]
    )
    one_error_line(result, "a-file")
    result = runner.invoke(
        app, ["simulate", "--objects", "mug", "--grasps-per-object", "1", "--out",
              str(tmp_path / "s"), "--config", str(tmp_path)],
    )  # fmt: skip
    one_error_line(result, str(tmp_path), "Is a directory")


def test_os_error_lines_name_the_output_not_its_temporary_file():
    e = PermissionError(13, "Permission denied", "/data/out/.x.parquet.k2j_8a9z.tmp")
    assert os_error_line(e) == "/data/out/x.parquet: Permission denied"
    e = PermissionError(13, "Permission denied", "/data/out/.x.parquet.tmp")
    assert os_error_line(e) == "/data/out/x.parquet: Permission denied"
    e = OSError("[Errno 13] Failed to open local file '/d/.x.parquet.tmp'. Detail: denied")
    assert "/d/x.parquet'" in os_error_line(e) and ".tmp" not in os_error_line(e)
