"""The ground-truth commands write only into their own outputs (fresh-user audit).

``render --tags --overwrite`` replaces only a finished rig folder; ``tags render`` (PNGs)
refuses tag images already there without ``--overwrite``; ``label --report`` writes only into
a new, empty or (with ``--overwrite``) earlier report folder, checked before labelling.
"""

from __future__ import annotations

import json

import pytest
from cli_testlib import one_error_line
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.groundtruth.qa import check_report_folder

runner = CliRunner()


def test_render_tags_overwrite_keeps_a_folder_it_did_not_write(tmp_path):
    folder = tmp_path / "rig"
    (folder / "truth").mkdir(parents=True)
    (folder / "truth" / "mug-1.csv").write_text("precious\n")
    args = ["render", "--objects", "mug", "--grasps-per-object", "1", "--out", str(folder),
            "--tags", "--max-frames", "2"]  # fmt: skip
    one_error_line(runner.invoke(app, args), "not empty", "--overwrite")
    one_error_line(runner.invoke(app, [*args, "--overwrite"]), "not a finished")
    assert (folder / "truth" / "mug-1.csv").read_text() == "precious\n"
    assert sorted(p.name for p in folder.rglob("*")) == ["mug-1.csv", "truth"]


def test_tags_render_pngs_refuses_images_already_there(tmp_path):
    pytest.importorskip("PIL")
    out = tmp_path / "pngs"
    assert runner.invoke(app, ["tags", "render", "--out", str(out)]).exit_code == 0
    names = sorted(p.name for p in out.iterdir())
    mine = out / names[0]
    mine.write_bytes(b"my photo")
    one_error_line(runner.invoke(app, ["tags", "render", "--out", str(out)]), "--overwrite")
    assert mine.read_bytes() == b"my photo"
    # --overwrite replaces the images tags render wrote, never a file of the user's
    result = runner.invoke(app, ["tags", "render", "--out", str(out), "--overwrite"])
    one_error_line(result, "not a tag image gripstate wrote")
    assert mine.read_bytes() == b"my photo"
    mine.unlink()
    result = runner.invoke(app, ["tags", "render", "--out", str(out), "--overwrite"])
    assert result.exit_code == 0, result.output
    assert mine.read_bytes().startswith(b"\x89PNG") and sorted(p.name for p in out.iterdir()) == (
        names
    )


def test_label_report_folder_rules(tmp_path):
    check_report_folder(tmp_path / "new")
    (tmp_path / "empty").mkdir()
    check_report_folder(tmp_path / "empty")
    users = tmp_path / "users"
    users.mkdir()
    (users / "summary.json").write_text('{"mine": 1}')
    with pytest.raises(ValueError, match="not a label QA report"):
        check_report_folder(users, overwrite=True)
    earlier = tmp_path / "earlier"
    earlier.mkdir()
    (earlier / "summary.json").write_text(json.dumps({"per_grasp": {}}))
    (earlier / "coverage.png").write_bytes(b"")
    with pytest.raises(ValueError, match="pass --overwrite"):
        check_report_folder(earlier)
    check_report_folder(earlier, overwrite=True)
    (earlier / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="notes.txt"):
        check_report_folder(earlier, overwrite=True)


def test_label_checks_the_report_folder_before_labelling(tmp_path):
    users = tmp_path / "users"
    users.mkdir()
    (users / "summary.json").write_text('{"mine": 1}')
    nothing = tmp_path / "nothing"  # never read: the report folder is refused first
    labelled = str(tmp_path / "labelled")
    args = ["label", str(nothing), "--frames", str(nothing), "--camera", str(nothing),
            "--tags", str(nothing), "--out", labelled, "--report", str(users)]  # fmt: skip
    one_error_line(runner.invoke(app, args), "--report", "not a label QA report")
    assert (users / "summary.json").read_text() == '{"mine": 1}'
    assert not (tmp_path / "labelled").exists()
