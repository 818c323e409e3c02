"""``reproduce`` and ``evaluate --folds`` write only into their own output folders.

``--overwrite`` replaces only what the same command wrote (known by its metadata); any other
existing folder or file -- a user's, another command's, a job folder with a user's file in it
-- is refused in one line with exit status 2 and nothing is deleted. Without ``--overwrite``
(or ``--resume``) an existing output is refused too.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from cli_testlib import one_error_line
from typer.testing import CliRunner

from gripstate.cli import app

runner = CliRunner()


def _reproduce(out: Path, csv: Path, *extra: str) -> list[str]:
    """A cheap job: nothing to train (open loop and analytical only), two folds."""
    return ["reproduce", "--out", str(out), "--data", str(csv), "--models", "", "--no-progress",
            *extra]  # fmt: skip


def _evaluate(out: Path, csv: Path, *extra: str) -> list[str]:
    return ["evaluate", "--data", str(csv), "--folds", "2", "--out", str(out), "--no-figures",
            "--bootstrap", "20", *extra]  # fmt: skip


def _tree(path: Path) -> dict[str, bytes]:
    return {p.relative_to(path).as_posix(): p.read_bytes() for p in path.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def earlier(tmp_path_factory, make_synthetic_dataset) -> Iterator[dict[str, Path]]:
    """A dataset and the outputs of earlier runs: reproduce (one split and folds) and
    evaluate --folds. Figures are not drawn (they cost seconds and are not the point)."""
    root = tmp_path_factory.mktemp("earlier")
    csv = root / "mine.csv"
    make_synthetic_dataset(n_grasps=6, seed=3).frame.to_csv(csv, index=False)
    runs = {
        "single": _reproduce(root / "single", csv),
        "folds": _reproduce(root / "folds", csv, "--folds", "2"),
        "evaluate": _evaluate(root / "evaluate", csv),
    }
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("gripstate.evaluation.figure_set.draw_figures", lambda *a, **k: {})
        for args in runs.values():
            result = runner.invoke(app, args)
            assert result.exit_code == 0, result.output
    yield {"csv": csv, **{name: root / name for name in runs}}


@pytest.fixture()
def no_figures(monkeypatch) -> None:
    monkeypatch.setattr("gripstate.evaluation.figure_set.draw_figures", lambda *a, **k: {})


def _copy(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    return dst


def _users_folder(tmp_path: Path) -> Path:
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("my notes\n")
    return precious


@pytest.mark.parametrize("flags", [[], ["--overwrite"], ["--resume"]])
@pytest.mark.parametrize("folds", [[], ["--folds", "2"]])
def test_reproduce_refuses_a_users_folder(earlier, tmp_path, flags, folds):
    precious = _users_folder(tmp_path)
    result = runner.invoke(app, _reproduce(precious, earlier["csv"], *folds, *flags))
    one_error_line(result, str(precious), "not an output folder of gripstate reproduce")
    assert _tree(precious) == {"notes.txt": b"my notes\n"}


@pytest.mark.parametrize("flags", [[], ["--overwrite"], ["--resume"]])
def test_evaluate_folds_refuses_a_users_folder(earlier, tmp_path, flags):
    precious = _users_folder(tmp_path)
    result = runner.invoke(app, _evaluate(precious, earlier["csv"], *flags))
    one_error_line(result, str(precious), "not an output folder of gripstate evaluate")
    assert _tree(precious) == {"notes.txt": b"my notes\n"}


@pytest.mark.parametrize("job", ["single", "folds"])
def test_reproduce_without_overwrite_refuses_its_own_earlier_job(earlier, tmp_path, job):
    out = _copy(earlier[job], tmp_path)
    before = _tree(out)
    result = runner.invoke(app, _reproduce(out, earlier["csv"], "--folds", "2"))
    one_error_line(result, "already holds the output of gripstate reproduce", "--overwrite")
    assert _tree(out) == before


@pytest.mark.parametrize("job", ["single", "folds"])
def test_reproduce_folds_overwrite_replaces_its_own_earlier_job(earlier, tmp_path, job, no_figures):
    out = _copy(earlier[job], tmp_path)
    (out / "report" / "stale.json").write_text("{}")  # a file the report stage may write
    result = runner.invoke(app, _reproduce(out, earlier["csv"], "--folds", "2", "--overwrite"))
    assert result.exit_code == 0, result.output
    assert not (out / "report" / "stale.json").exists()
    assert not (out / "split.json").exists()  # the single split's leftovers are gone
    assert json.loads((out / "reproduce.json").read_text())["config"]["folds"] == 2
    assert (out / "folds.json").is_file() and (out / "report" / "metrics.json").is_file()


@pytest.mark.parametrize("flags", [["--overwrite"], ["--resume"]])
@pytest.mark.parametrize("job", ["single", "folds"])
def test_reproduce_refuses_its_job_holding_a_users_file(earlier, tmp_path, job, flags):
    out = _copy(earlier[job], tmp_path)
    (out / "runs").mkdir(exist_ok=True)
    (out / "runs" / "notes.txt").write_text("mine")
    before = _tree(out)
    result = runner.invoke(app, _reproduce(out, earlier["csv"], "--folds", "2", *flags))
    one_error_line(result, "'runs/notes.txt'", "gripstate reproduce did not write")
    assert _tree(out) == before


def test_reproduce_refuses_another_commands_output(earlier, tmp_path):
    out = _copy(earlier["evaluate"], tmp_path)
    before = _tree(out)
    result = runner.invoke(app, _reproduce(out, earlier["csv"], "--folds", "2", "--overwrite"))
    one_error_line(result, "holds the output of gripstate evaluate --folds")
    assert _tree(out) == before


@pytest.mark.parametrize("job", ["single", "folds"])
def test_evaluate_folds_refuses_a_reproduce_job(earlier, tmp_path, job):
    out = _copy(earlier[job], tmp_path)
    before = _tree(out)
    result = runner.invoke(app, _evaluate(out, earlier["csv"], "--overwrite"))
    one_error_line(result, "holds the output of gripstate reproduce, not of gripstate evaluate")
    assert _tree(out) == before


def test_evaluate_folds_overwrite_replaces_its_own_and_refuses_without(earlier, tmp_path):
    out = _copy(earlier["evaluate"], tmp_path)
    before = _tree(out)
    one_error_line(runner.invoke(app, _evaluate(out, earlier["csv"])), "--overwrite")
    assert _tree(out) == before
    (out / "report" / "old.md").write_text("an older report")
    result = runner.invoke(app, _evaluate(out, earlier["csv"], "--overwrite"))
    assert result.exit_code == 0, result.output
    assert not (out / "report" / "old.md").exists()
    assert (out / "folds.json").is_file() and (out / "report" / "metrics.json").is_file()
    (out / "notes.txt").write_text("mine")  # now it holds a user's file: refused, kept
    before = _tree(out)
    result = runner.invoke(app, _evaluate(out, earlier["csv"], "--overwrite"))
    one_error_line(result, "'notes.txt'", "gripstate evaluate did not write")
    assert _tree(out) == before


def test_evaluate_folds_resume_refuses_a_single_split_evaluation(earlier, tmp_path, no_figures):
    """--resume continues an interrupted cross-validation; a single-split report in --out is
    not one, and a cross-validation must not be written beside it."""
    out = tmp_path / "single-eval"
    one = ["evaluate", "--data", str(earlier["csv"]), "-e", "analytical", "--out", str(out),
           "--no-figures", "--bootstrap", "20"]  # fmt: skip
    assert runner.invoke(app, one).exit_code == 0
    before = _tree(out)
    result = runner.invoke(app, _evaluate(out, earlier["csv"], "--resume"))
    one_error_line(result, "--resume", "nothing to resume", "--overwrite")
    assert _tree(out) == before


def test_overwrite_refuses_to_delete_its_own_input(earlier, tmp_path):
    out = _copy(earlier["evaluate"], tmp_path)
    data = out / "mine.csv"
    shutil.copy(earlier["csv"], data)
    shutil.move(data, out / "report" / "mine.csv")  # a file the layout allows (*.csv)
    data = out / "report" / "mine.csv"
    before = _tree(out)
    result = runner.invoke(app, _evaluate(out, data, "--overwrite"))
    one_error_line(result, "the input lies inside --out")
    assert _tree(out) == before


@pytest.mark.parametrize("command", ["reproduce", "evaluate"])
def test_a_file_as_out_is_refused(earlier, tmp_path, command):
    target = tmp_path / "report.txt"
    target.write_text("mine")
    build = _reproduce if command == "reproduce" else _evaluate
    extra = ["--folds", "2"] if command == "reproduce" else []
    result = runner.invoke(app, build(target, earlier["csv"], *extra, "--overwrite"))
    one_error_line(result, "exists and is not a folder")
    assert target.read_text() == "mine"


def test_resume_and_overwrite_together_are_refused(earlier, tmp_path):
    out = _copy(earlier["folds"], tmp_path)
    before = _tree(out)
    args = _reproduce(out, earlier["csv"], "--folds", "2", "--overwrite", "--resume")
    one_error_line(runner.invoke(app, args), "not both")
    assert _tree(out) == before
