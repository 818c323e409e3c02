"""Bad dataset metadata, image sizes and board dictionaries: one line, exit 2 (no traceback)."""

from __future__ import annotations

import json

import pytest
from cli_testlib import one_error_line
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.dataset import write_dataset

runner = CliRunner()


@pytest.mark.parametrize(
    "change, needle",
    [(("provenance", "x"), "field 'provenance' is a str"),
     (("rates_hz", {"sensors": "fifty"}), "field 'rates_hz.sensors' is 'fifty'"),
     (("rates_hz", {"sensors": 0}), "field 'rates_hz.sensors' is 0"),
     (("rates_hz", {"sensors": 50, "ground_truth": -1}), "'rates_hz.ground_truth' is -1")],
)  # fmt: skip
def test_metadata_of_the_wrong_type_is_named(tmp_path, make_synthetic_dataset, change, needle):
    ds = make_synthetic_dataset(n_grasps=2)
    path = tmp_path / "d"
    write_dataset(ds.frame, path, ds.metadata)
    meta = json.loads((path / "metadata.json").read_text())
    meta[change[0]] = change[1]
    (path / "metadata.json").write_text(json.dumps(meta))
    one_error_line(runner.invoke(app, ["validate", str(path)]), "metadata.json", needle)


def test_an_image_size_beyond_the_offscreen_buffer_is_refused_before_rendering(tmp_path):
    args = ["render", "--objects", "mug", "--grasps-per-object", "1", "--out",
            str(tmp_path / "f.png"), "--width", "100000"]  # fmt: skip
    one_error_line(runner.invoke(app, args), "--width 100000")
    one_error_line(runner.invoke(app, [*args[:-2], "--height", "4", "--tags"]), "--height 4")
    assert not any(tmp_path.iterdir())


def test_an_unknown_charuco_dictionary_is_refused():
    pytest.importorskip("cv2")
    from gripstate.groundtruth.camera import BoardSpec, CalibrationError

    with pytest.raises(CalibrationError, match="board dictionary 'BOGUS'"):
        BoardSpec(kind="charuco", cols=5, rows=5, square_m=0.03, marker_m=0.02, dictionary="BOGUS")
    BoardSpec(kind="charuco", cols=5, rows=5, square_m=0.03, marker_m=0.02)  # the default: fine
