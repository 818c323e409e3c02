"""Usage errors (a value of the wrong type, an unknown option, a missing argument) are one
line naming the option, with exit status 2, like every other bad input; help stays a page."""

from __future__ import annotations

import pytest
from cli_testlib import one_error_line
from typer.testing import CliRunner

from gripstate.cli import app

runner = CliRunner()


@pytest.mark.parametrize(
    "args, needles",
    [(["train", "--seed", "x", "d"], ["gripstate train", "'--seed'", "integer"]),
     (["train", "--sed", "3", "d"], ["No such option: --sed", "--seed"]),
     (["train"], ["Missing argument", "dataset"]),
     (["nosuch"], ["No such command 'nosuch'"]),
     (["simulate", "--out"], ["'--out' requires an argument"])],
)  # fmt: skip
def test_a_usage_error_is_one_line_naming_the_option(args, needles):
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    lines = [x for x in result.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    for n in needles:
        assert n in lines[0], result.output


def test_help_is_still_a_page_and_succeeds():
    result = runner.invoke(app, ["train", "--help"])
    assert result.exit_code == 0
    assert "Usage:" in result.output and "--seed" in result.output
    bare = runner.invoke(app, [])  # no command: the app's help, as before
    assert "Commands" in bare.output and "train" in bare.output


@pytest.mark.parametrize(
    "args, needles",
    [(["train", "d", "--out", "r", "--split-seed", "-1"], ["'--split-seed'"]),
     (["train", "d", "--out", "r", "--seed", "-1"], ["'--seed'"]),
     (["train", "d", "--out", "r", "--test-fraction", "-0.2"], ["'--test-fraction'", "[0, 1)"]),
     (["train", "d", "--out", "r", "--test-fraction", "1"], ["'--test-fraction'"]),
     (["tune", "d", "--out", "t", "--test-fraction", "nan"], ["'--test-fraction'"]),
     (["simulate", "--out", "s", "--seed", "-1"], ["'--seed'"]),
     (["simulate", "--out", "s", "--workers", "0"], ["'--workers'"]),
     (["evaluate", "--data", "d", "--estimator", "analytical", "--out", "e", "--seeds", "0"],
      ["'--seeds'"]),
     (["twin-join", "rec", "truth", "--out", "o", "--offset", "nan"], ["'--offset'", "finite"]),
     (["live", "-t", "none", "--io-timeout", "nan"], ["'--io-timeout'"]),
     (["live", "-t", "none", "--io-timeout", "-1"], ["'--io-timeout'"]),
     (["live", "-t", "none", "--baud", "-1"], ["'--baud'"]),
     (["live", "-t", "none", "--rate", "0"], ["'--rate'"]),
     (["live", "-t", "none", "--reconnect-timeout", "nan"], ["'--reconnect-timeout'"]),
     (["live", "-t", "none", "--reconnect-max-delay", "-5"], ["'--reconnect-max-delay'"]),
     (["render", "--out", "o", "--fps", "nan"], ["'--fps'"]),
     (["render", "--out", "o", "--speed", "0"], ["'--speed'"]),
     (["import", "rec", "--out", "o", "--rate", "0"], ["'--rate'"]),
     (["import", "rec", "--out", "o", "--max-gap", "-1"], ["'--max-gap'"]),
     (["label", "rec", "--frames", "rec", "--camera", "rec", "--tags", "rec", "--out", "o",
       "--max-gap-ms", "-5"], ["'--max-gap-ms'"]),
     (["gripper", "activate", "--timeout", "nan"], ["'--timeout'"]),
     (["gripper", "move", "100", "--timeout", "-1"], ["'--timeout'"])],
)  # fmt: skip
def test_a_value_out_of_range_names_its_option_before_any_work(tmp_path, args, needles):
    args = [str(tmp_path / a) if a in ("d", "r", "t", "s", "e", "rec", "truth", "o") else a
            for a in args]  # fmt: skip
    one_error_line(runner.invoke(app, args), *needles)
    assert not any(tmp_path.iterdir())  # nothing written


def test_resume_and_overwrite_together_are_refused(tmp_path, make_synthetic_dataset):
    from gripstate.dataset import write_dataset

    ds = make_synthetic_dataset(n_grasps=2)
    data = write_dataset(ds.frame, tmp_path / "d", ds.metadata)
    for args in (["train", str(data), "--out", str(tmp_path / "r")],
                 ["simulate", "--out", str(tmp_path / "s"), "--objects", "mug"]):  # fmt: skip
        one_error_line(runner.invoke(app, [*args, "--resume", "--overwrite"]), "not both")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


def test_an_unknown_example_grasp_is_refused_with_or_without_figures(
    tmp_path, make_synthetic_dataset
):
    from gripstate.dataset import write_dataset

    ds = make_synthetic_dataset(n_grasps=2)
    data = write_dataset(ds.frame, tmp_path / "d", ds.metadata)
    base = ["evaluate", "--data", str(data), "--estimator", "analytical", "--out",
            str(tmp_path / "e"), "--example-grasp", "nosuch"]  # fmt: skip
    for extra in ([], ["--no-figures"]):
        one_error_line(runner.invoke(app, [*base, *extra]), "example_grasp 'nosuch'")
    assert not (tmp_path / "e").exists()


def test_live_checks_its_urdf_limit_policy_without_mcap():
    one_error_line(runner.invoke(app, ["live", "-t", "none", "--urdf-limits", "bogus"]),
              "--urdf-limits 'bogus'")  # fmt: skip


@pytest.mark.parametrize(
    "config, needle",
    [({"fixed_objects": "no"}, "fixed_objects: expected true or false, got 'no'"),
     ({"grasps_per_object": True}, "grasps_per_object: expected an integer, got True"),
     ({"objects": "mug"}, "objects: expected a list of object names"),
     ({"timestep_s": "0.002"}, "timestep_s: expected a number")],
)  # fmt: skip
def test_a_simulation_config_of_the_wrong_type_is_named(tmp_path, config, needle):
    import json

    path = tmp_path / "c.json"
    path.write_text(json.dumps(config))
    one_error_line(runner.invoke(app, ["simulate", "--config", str(path), "--out",
                                  str(tmp_path / "s")]), "c.json", needle)  # fmt: skip
    assert not (tmp_path / "s").exists()


def test_tune_leaves_no_folder_when_its_storage_cannot_be_opened(
    tmp_path, make_synthetic_dataset, monkeypatch
):
    from gripstate.dataset import write_dataset
    from gripstate.training import tune as tune_mod

    ds = make_synthetic_dataset(n_grasps=3)
    data = write_dataset(ds.frame, tmp_path / "d", ds.metadata)

    def unreachable(*a, **k):
        raise tune_mod.TuneError("tune: cannot open study 'gripstate' at postgresql://h/db (x)")

    monkeypatch.setattr(tune_mod, "open_study", unreachable)
    for storage in ([], ["--storage", "postgresql://h/db"]):
        out = tmp_path / "nested" / "t"
        args = ["tune", str(data), "--out", str(out), "--trials", "1", "--quiet", *storage]
        one_error_line(runner.invoke(app, args), "cannot open study")
        assert not (tmp_path / "nested").exists()  # no empty folders left behind


def test_a_library_message_over_several_lines_is_folded_into_one():
    from gripstate.scripts._common import error_line

    sqlalchemy_text = (
        "tune: cannot open study 's' at postgresql://u:pw@h:1/db ((psycopg2.OperationalError) "
        'connection to server at "h", port 1 failed: Connection refused\n\tIs the server '
        "running on that host?\n\n(Background on this error at: https://sqlalche.me/e/21/e3q8))"
    )
    line = error_line(ValueError(sqlalchemy_text))
    assert "\n" not in line and "pw" not in line and "u:***@h" in line
    assert "Background on this error" not in line and line.endswith("on that host?)")
    assert error_line(FileNotFoundError(2, "No such file or directory", "/x/.a.csv.tmp")) == (
        "/x/a.csv: No such file or directory"
    )
