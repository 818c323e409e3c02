"""``reproduce --resume`` refuses a changed data option, split or set of training grasps."""

import json

import pytest
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.reproduce import ReproduceConfig, _check_resume


@pytest.mark.parametrize(
    "change, option",
    [
        ({"split_by_object": True}, "--split-by-object"),
        ({"fixed_objects": True}, "--fixed-objects"),
        ({"grasps_per_object": 5}, "--grasps-per-object"),
        ({"seed": 1}, "--seed"),
        ({"data": "other.csv"}, "--data"),
        ({"epochs": 7}, "--epochs"),
        ({"test_fraction": 0.3}, "--test-fraction"),
        ({"objects": ("mug",)}, "--objects"),
    ],
)
def test_check_resume_names_the_changed_option(tmp_path, change, option):
    stored = json.loads(json.dumps(ReproduceConfig().to_dict()))  # as read from reproduce.json
    new = ReproduceConfig(**change).to_dict()
    with pytest.raises(ValueError, match=f"cannot resume, {option} is"):
        _check_resume(stored, new, tmp_path)


def test_check_resume_lets_harmless_options_change(tmp_path):
    stored = json.loads(json.dumps(ReproduceConfig().to_dict()))
    _check_resume(stored, ReproduceConfig(workers=1, n_bootstrap=10).to_dict(), tmp_path)
    _check_resume(None, ReproduceConfig().to_dict(), tmp_path)  # nothing stored yet


def test_resume_with_another_split_is_refused_on_the_command_line(tmp_path, make_synthetic_dataset):
    csv = tmp_path / "mine.csv"
    make_synthetic_dataset(n_grasps=10, seed=3).frame.to_csv(csv, index=False)
    out = tmp_path / "job"
    args = ["reproduce", "--out", str(out), "--data", str(csv), "--epochs", "2",
            "--models", "entire-hand", "--no-progress"]  # fmt: skip
    assert CliRunner().invoke(app, args).exit_code == 0
    before = (out / "reproduce.json").read_text()
    runs_before = (out / "runs" / "entire-hand" / "split.json").read_text()
    result = CliRunner().invoke(app, [*args, "--resume", "--split-by-object"])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert "--split-by-object" in result.output and "cannot resume" in result.output
    assert json.loads((out / "reproduce.json").read_text()) == json.loads(before)
    assert (out / "runs" / "entire-hand" / "split.json").read_text() == runs_before
    same = CliRunner().invoke(app, [*args, "--resume"])
    assert same.exit_code == 0, same.output
    # the resumed call reused the finished run; the first call's timings are kept beside its own
    first, resumed = json.loads(before), json.loads((out / "reproduce.json").read_text())
    assert resumed["earlier_calls"] == [{"stages": first["stages"], "seconds": first["seconds"]}]
    assert set(resumed["stages"]) == set(first["stages"])
