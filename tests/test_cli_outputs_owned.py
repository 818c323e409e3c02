"""Outputs that another command or the user wrote are never replaced, and a failed or stopped
command leaves nothing half-written (found by a fresh-user audit of the ground-truth, import,
twin and MCAP commands)."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest
from cli_testlib import one_error_line
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.dataset import DatasetError, write_dataset

runner = CliRunner()


def test_tags_render_replaces_only_its_own_sheet_and_images(tmp_path):
    sheet = tmp_path / "sheet.pdf"
    assert runner.invoke(app, ["tags", "render", "--out", str(sheet)]).exit_code == 0
    assert runner.invoke(app, ["tags", "render", "--out", str(sheet), "--overwrite"]).exit_code == 0
    mine = tmp_path / "notes.pdf"
    mine.write_text("my own notes")
    one_error_line(runner.invoke(app, ["tags", "render", "--out", str(mine), "--overwrite"]),
              "not a tag sheet gripstate wrote")  # fmt: skip
    assert mine.read_text() == "my own notes"
    pngs = tmp_path / "pngs"
    assert runner.invoke(app, ["tags", "render", "--out", str(pngs), "--dpi", "100"]).exit_code == 0
    args = ["tags", "render", "--out", str(pngs), "--dpi", "100", "--overwrite"]
    assert runner.invoke(app, args).exit_code == 0  # its own images: replaced
    first = sorted(pngs.iterdir())[0]
    first.write_bytes(b"a photo of mine")
    one_error_line(runner.invoke(app, args), first.name, "not a tag image gripstate wrote")
    assert first.read_bytes() == b"a photo of mine"


def test_tags_init_does_not_reset_a_calibrated_layout(tmp_path):
    path = tmp_path / "tags.json"
    assert runner.invoke(app, ["tags", "init", "--out", str(path)]).exit_code == 0
    assert runner.invoke(app, ["tags", "init", "--out", str(path), "--overwrite"]).exit_code == 0
    d = json.loads(path.read_text())
    d["calibration"] = {"source": "known pose"}
    d["tags"][1]["offset_deg"] = 19.96
    path.write_text(json.dumps(d))
    one_error_line(runner.invoke(app, ["tags", "init", "--out", str(path), "--overwrite"]),
              "a calibrated tag layout")  # fmt: skip
    assert json.loads(path.read_text())["tags"][1]["offset_deg"] == 19.96


def test_calibrate_replaces_only_a_calibration_it_made(tmp_path):
    from gripstate.groundtruth.camera import (
        CALIBRATE_TOOL,
        CalibrationError,
        Camera,
        load_camera,
        save_camera,
    )

    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    sim = Camera(K, np.zeros(5), (640, 480), name="tagcam1", provenance={"source": "simulator"})
    path = save_camera(sim, tmp_path / "tagcam1.json")
    ours = Camera(K, np.zeros(5), (640, 480), name="cam", provenance={"tool": CALIBRATE_TOOL})
    with pytest.raises(CalibrationError, match="made by 'simulator', not by this command"):
        save_camera(ours, path, overwrite=True, replaces_tool=CALIBRATE_TOOL)
    assert load_camera(path).name == "tagcam1"
    save_camera(ours, tmp_path / "c.json")
    save_camera(ours, tmp_path / "c.json", overwrite=True, replaces_tool=CALIBRATE_TOOL)


def test_a_csv_and_a_parquet_of_one_name_cannot_share_a_sidecar(tmp_path, make_synthetic_dataset):
    ds = make_synthetic_dataset(n_grasps=1)
    write_dataset(ds.frame, tmp_path / "x.csv", ds.metadata)
    before = (tmp_path / "x.meta.json").read_text()
    for overwrite in (False, True):
        with pytest.raises(DatasetError, match="x.csv is beside it"):
            write_dataset(ds.frame, tmp_path / "x.parquet", ds.metadata, overwrite=overwrite)
    assert (tmp_path / "x.meta.json").read_text() == before
    (tmp_path / "x.csv").unlink()  # only the sidecar left: it is named
    with pytest.raises(DatasetError, match=r"x\.meta\.json: already exists"):
        write_dataset(ds.frame, tmp_path / "x.parquet", ds.metadata)


def test_an_mcap_part_file_is_never_overwritten_and_an_aborted_one_is_removed(tmp_path):
    pytest.importorskip("mcap")
    from gripstate.hand import ROBOTIQ_3F
    from gripstate.ros.mcap_out import McapSink

    out = tmp_path / "k.mcap"
    part = tmp_path / "k.mcap.part"
    part.write_text("notes")  # a user's file, or a killed session's partial file
    with pytest.raises(ValueError, match=r"k\.mcap\.part: already exists"):
        McapSink(out, ROBOTIQ_3F)
    assert part.read_text() == "notes"
    part.unlink()
    sink = McapSink(out, ROBOTIQ_3F)
    sink.write_sample(1, np.zeros((3, 3)), np.zeros((3, 3)))
    sink.abort()  # predict stopped: neither the target nor its .part remains
    assert not out.exists() and not part.exists()


def test_a_binary_file_where_json_is_expected_is_named(tmp_path):
    blob = tmp_path / "s.bag"
    blob.write_bytes(b"#ROSBAG V2.0\n\x00\xb3\xff" * 20)
    for args in (
        ["twin-dataset", str(blob), "--out", str(tmp_path / "x")],
        ["tags", "render", "--tags", str(blob), "--out", str(tmp_path / "y.pdf")],
    ):
        one_error_line(runner.invoke(app, args), "s.bag: not a text file")  # fmt: skip


def test_an_output_under_a_regular_file_names_that_file(tmp_path):
    f = tmp_path / "foo.txt"
    f.write_text("x")
    one_error_line(runner.invoke(app, ["tags", "render", "--out", str(f / "x")]),
              "foo.txt: is a file, where the output")  # fmt: skip
    assert f.read_text() == "x"


def test_known_pose_angles_are_finite_within_the_limits_and_given_once():
    from gripstate.hand import ROBOTIQ_3F
    from gripstate.scripts.groundtruth import _parse_pose

    q = _parse_pose(["3,0,-3", "A:4,0,-4"], ROBOTIQ_3F)
    assert q[0].tolist() == [4, 0, -4] and q[1].tolist() == [3, 0, -3]
    for specs, match in ((["nan,0,0"], "finite"), (["1000,0,0"], "beyond its limits"),
                         (["A:3,0,-3", "A:4,0,-4"], "given twice")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            _parse_pose(specs, ROBOTIQ_3F)


def test_a_physics_twin_that_cannot_start_leaves_no_truth_file(tmp_path):
    from gripstate.hardware.physics_twin import PhysicsTwinServer
    from gripstate.sim.twin import TwinConfig

    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    truth = tmp_path / "truth.jsonl"
    try:
        server = PhysicsTwinServer(
            TwinConfig(object_name="soda_can"), port=busy.getsockname()[1], truth_path=truth
        )
        with pytest.raises(Exception):  # noqa: B017, PT011 - the port is taken
            server.start()
    finally:
        busy.close()
    assert not truth.exists()  # so the next start is not refused


def test_a_physics_twin_that_cannot_start_keeps_the_truth_it_was_to_overwrite(tmp_path):
    from gripstate.hardware.physics_twin import PhysicsTwinServer
    from gripstate.sim.twin import TRUTH_FORMAT, TwinConfig

    truth = tmp_path / "truth.jsonl"
    earlier = json.dumps({"format": TRUTH_FORMAT, "format_version": 1}) + "\n" + "{}\n" * 5
    truth.write_text(earlier)
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        server = PhysicsTwinServer(
            TwinConfig(object_name="soda_can"), port=busy.getsockname()[1], truth_path=truth,
            overwrite=True,
        )  # fmt: skip
        with pytest.raises(Exception):  # noqa: B017, PT011 - the port is taken
            server.start()
    finally:
        busy.close()
    assert truth.read_text() == earlier and sorted(p.name for p in tmp_path.iterdir()) == [
        "truth.jsonl"
    ]


def test_a_truth_file_with_a_line_that_is_not_an_object_is_named(tmp_path):
    from gripstate.hand import ROBOTIQ_3F
    from gripstate.sim.twin import TRUTH_FORMAT, read_truth

    path = tmp_path / "truth.jsonl"
    header = {"format": TRUTH_FORMAT, "format_version": 1, "hand": ROBOTIQ_3F.name}
    path.write_text(json.dumps(header) + "\nnull\n")
    with pytest.raises(DatasetError, match="line 2: not a JSON object"):
        read_truth(path, ROBOTIQ_3F)


def test_live_refuses_a_leftover_mcap_part_before_it_opens_anything(tmp_path):
    part = tmp_path / "x.mcap.part"
    part.write_text("a killed session's file")
    args = ["live", "--gripper", "tcp://127.0.0.1:1", "--taxels", "none", "--mcap",
            str(tmp_path / "x.mcap"), "--record", str(tmp_path / "rec"), "--out",
            str(tmp_path / "o.jsonl")]  # fmt: skip
    one_error_line(runner.invoke(app, args), "x.mcap.part: already exists")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mcap.part"]  # no journal, no --out


def test_a_camera_file_whose_provenance_is_text_is_not_replaced_by_calibrate(tmp_path):
    from gripstate.groundtruth.camera import (
        CALIBRATE_TOOL,
        CalibrationError,
        Camera,
        save_camera,
    )

    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    cam = Camera(K, np.zeros(5), (640, 480), name="c", provenance={"tool": CALIBRATE_TOOL})
    path = save_camera(cam, tmp_path / "c.json")
    d = json.loads(path.read_text())
    d["provenance"] = "measured by hand"
    path.write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match="made by 'unknown'"):
        save_camera(cam, path, overwrite=True, replaces_tool=CALIBRATE_TOOL)
