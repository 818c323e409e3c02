"""The main job on a user's own CSV dataset without metadata (no simulator involved)."""

import json

from typer.testing import CliRunner

from gripstate.cli import app


def test_reproduce_runs_on_a_csv_without_metadata(tmp_path, make_synthetic_dataset):
    csv = tmp_path / "mine.csv"
    make_synthetic_dataset(n_grasps=10, seed=3).frame.to_csv(csv, index=False)
    out = tmp_path / "job"
    args = ["reproduce", "--out", str(out), "--data", str(csv), "--epochs", "3",
            "--models", "equal-finger,entire-hand", "--no-progress"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    record = json.loads((out / "reproduce.json").read_text())
    assert record["stages"]["data"]["grasps"] == 10
    split = json.loads((out / "split.json").read_text())
    assert len(split["test"]) == 2 and not set(split["test"]) & set(split["train"])
    metrics = json.loads((out / "report" / "metrics.json").read_text())
    names = set(metrics["estimators"])
    assert {"openloop", "analytical", "equal-finger", "entire-hand"} <= names
    md = (out / "report" / "report.md").read_text()
    assert "Table II" in md and "entire-hand" in md
    assert not (out / "data").exists()  # the user's data is read, not copied or simulated
    # the folder is not silently reused
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 2 and "--resume" in again.output
