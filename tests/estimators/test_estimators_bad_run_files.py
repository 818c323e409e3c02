"""A run folder whose config.json or split.json has the wrong types is one error line."""

from __future__ import annotations

import json
import shutil

import pytest
from cli_testlib import one_error_line
from typer.testing import CliRunner

from gripstate.cli import app

runner = CliRunner()


@pytest.mark.parametrize("field", ["inputs", "training", "outputs"])
def test_a_config_field_of_the_wrong_type_is_named(tiny_runs, tiny_data, tmp_path, field):
    _, data = tiny_data
    run = tmp_path / "run"
    shutil.copytree(next(iter(tiny_runs.values())), run)
    cfg = json.loads((run / "config.json").read_text())
    cfg[field] = "garbage"
    (run / "config.json").write_text(json.dumps(cfg))
    result = runner.invoke(app, ["predict", str(run), str(data), "--out", str(tmp_path / "p")])
    one_error_line(result, "config.json", f"field {field!r}", "expected an object")


@pytest.mark.parametrize(
    "split, needle",
    [({"test": 5}, "must be a list of grasp ids"), ({"test": ["nosuch-1"]}, "none of its 1"),
     ({"train": []}, "must be a list")],
)  # fmt: skip
def test_predict_grasps_test_checks_the_split_file(tiny_runs, tiny_data, tmp_path, split, needle):
    _, data = tiny_data
    run = tmp_path / "run"
    shutil.copytree(next(iter(tiny_runs.values())), run)
    (run / "split.json").write_text(json.dumps(split))
    result = runner.invoke(
        app, ["predict", str(run), str(data), "--out", str(tmp_path / "p"), "--grasps", "test"]
    )
    one_error_line(result, "split.json", needle)
    (run / "split.json").unlink()
    result = runner.invoke(
        app, ["predict", str(run), str(data), "--out", str(tmp_path / "q"), "--grasps", "test"]
    )
    one_error_line(result, "split.json: missing")
