"""``gripstate validate`` / ``info`` on a small CSV written by hand; one test per bad input."""

import json

import pytest
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.dataset import DatasetError, DatasetMetadata, load_dataset, write_dataset
from gripstate.dataset.io import iter_issues

HEADER = (
    "grasp,object,t,g_A,c_A1,c_A2,c_A3,q_A1,q_A2,q_A3,g_B,c_B1,c_B2,c_B3,q_B1,q_B2,q_B3,"
    "g_C,c_C1,c_C2,c_C3,q_C1,q_C2,q_C3"
)
ROWS = [
    "g1,mug,0.00,6,0,0,0,0.05,0,-0.05,6,0,0,0,0.05,0,-0.05,6,0,0,0,0.05,0,-0.05",
    "g1,mug,0.02,20,0.1,0,0,0.17,0,-0.17,20,0,0,0,0.17,0,-0.17,20,0,0,0,0.17,0,-0.17",
    "g1,mug,0.04,40,0.8,0,0,0.35,0,-0.35,40,0,0,0,0.35,0,-0.35,40,0,0,0,,,",
    "g2,book,0.00,6,0,0,0,0.05,0,-0.05,6,0,0,0,0.05,0,-0.05,6,0,0,0,0.05,0,-0.05",
    "g2,book,0.02,30,0,0.5,0,0.26,0,-0.26,30,0,0,0,0.26,0,-0.26,30,0,0,0,0.26,0,-0.26",
]


def write_csv(path, rows=ROWS, header=HEADER):
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def edit(row: int, column: str, value: str) -> list[str]:
    cols = HEADER.split(",")
    rows = [r.split(",") for r in ROWS]
    rows[row][cols.index(column)] = value
    return [",".join(r) for r in rows]


runner = CliRunner()


def test_valid_csv_passes_and_info_summarises(tmp_path):
    path = write_csv(tmp_path / "ok.csv")
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["info", str(path), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert (summary["grasps"], summary["objects"], summary["rows"]) == (2, 2, 5)
    assert summary["columns"]["g_A"] == {"min": 6.0, "max": 40.0, "missing_fraction": 0.0}
    assert summary["missing_ground_truth_fraction"] == pytest.approx(3 / 45)
    assert summary["rates_hz"]["measured"] == pytest.approx(50.0)
    human = runner.invoke(app, ["info", str(path)])
    assert human.exit_code == 0 and "2 grasps" in human.output
    assert "2 grasps" in human.stdout and "2 grasps" not in human.stderr  # the output, not a log


@pytest.mark.parametrize(
    "rows, header, expected",
    [
        (ROWS, HEADER.replace(",c_B2", ",c_XX"), "column 'c_B2': missing column"),
        (
            edit(1, "g_A", "300"),
            HEADER,
            "grasp 'g1', row 1, column 'g_A': motor position outside 0..255",
        ),
        (
            edit(4, "c_C3", "1.5"),
            HEADER,
            "grasp 'g2', row 4, column 'c_C3': contact value outside [0, 1]",
        ),
        (edit(2, "c_A2", "-0.1"), HEADER, "row 2, column 'c_A2': contact value outside [0, 1]"),
        (edit(2, "t", "0.01"), HEADER, "grasp 'g1', row 2, column 't': t is not increasing"),
        (edit(1, "g_B", ""), HEADER, "grasp 'g1', row 1, column 'g_B': NaN or infinite input"),
        (edit(3, "c_A1", "high"), HEADER, "column 'c_A1': wrong type"),
        (edit(0, "q_A1", "inf"), HEADER, "row 0, column 'q_A1': infinite joint angle"),
    ],
)
def test_each_bad_input_gets_its_own_message(tmp_path, rows, header, expected):
    path = write_csv(tmp_path / "bad.csv", rows, header)
    messages = [str(i) for i in iter_issues(path)]
    assert any(expected in m and "bad.csv" in m for m in messages), messages
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert expected in result.output
    with pytest.raises(DatasetError, match="bad.csv"):
        load_dataset(path)


def test_empty_file(tmp_path):
    for text in ("", HEADER + "\n"):
        path = tmp_path / "empty.csv"
        path.write_text(text)
        result = runner.invoke(app, ["validate", str(path)])
        assert result.exit_code == 2
        assert "empty.csv: the file holds no data rows" in result.output


def test_unknown_finger_names_in_metadata(tmp_path):
    ds = load_dataset(write_csv(tmp_path / "ok.csv"))
    write_dataset(ds.frame, tmp_path / "ds", DatasetMetadata())
    meta_path = tmp_path / "ds" / "metadata.json"
    meta = json.loads(meta_path.read_text())
    meta["hand"]["fingers"][2]["name"] = "D"
    meta_path.write_text(json.dumps(meta))
    result = runner.invoke(app, ["validate", str(tmp_path / "ds")])
    assert result.exit_code == 2
    # the metadata's finger D has no columns in the file, and D is unknown to the Robotiq hand
    assert "column 'g_D': missing column" in result.output
    from gripstate.hand import ROBOTIQ_3F

    with pytest.raises(DatasetError, match=r"unknown fingers \['D'\]"):
        load_dataset(tmp_path / "ds", hand=ROBOTIQ_3F, validate=False)


def test_missing_path_is_a_clean_error(tmp_path):
    result = runner.invoke(app, ["info", str(tmp_path / "nowhere")])
    assert result.exit_code == 2
    assert "no such file or folder" in result.output
