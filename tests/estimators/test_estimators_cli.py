"""``gripstate predict`` / ``evaluate`` on files: predictions in ``qhat_*``, truth in ``q_*``,
nothing replaced that the command did not write, every bad input one line and exit 2."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.dataset import load_dataset
from gripstate.dataset.schema import estimate_columns
from gripstate.estimators import AnalyticalEstimator

runner = CliRunner()


def assert_user_error(result, *needles: str) -> None:
    """Exit 2, the message says what is wrong, and no traceback."""
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert isinstance(result.exception, SystemExit)
    for n in needles:
        assert n in result.output, result.output


def test_predict_writes_qhat_and_keeps_the_truth(tmp_path, make_synthetic_dataset):
    ds = make_synthetic_dataset(n_grasps=3)
    csv = tmp_path / "data.csv"
    ds.frame.to_csv(csv, index=False)
    out = tmp_path / "pred.parquet"
    result = runner.invoke(app, ["predict", "analytical:0.6", str(csv), "--out", str(out)])
    assert result.exit_code == 0, result.output
    pred = load_dataset(out)
    expected = AnalyticalEstimator(ds.hand, threshold=0.6).predict(load_dataset(csv).batch())
    hat = estimate_columns(ds.hand)
    got = pred.frame[hat].to_numpy()
    assert np.isfinite(got).all()
    exp_rows = AnalyticalEstimator(ds.hand, threshold=0.6).predict_dataset(load_dataset(csv))
    np.testing.assert_allclose(got, exp_rows[hat].to_numpy())
    assert expected.shape[-1] == 3
    truth = ds.hand.q_columns
    np.testing.assert_array_equal(pred.frame[truth].to_numpy(), ds.frame[truth].to_numpy())
    assert pred.metadata.provenance["estimator"]["threshold"] == 0.6
    bad = runner.invoke(
        app, ["predict", "openloop", str(csv), "--out", str(tmp_path / "x"), "--grasps", "test"]
    )
    assert_user_error(bad, "only a run folder")


def test_predict_accepts_data_without_ground_truth(tmp_path, make_synthetic_dataset):
    ds = make_synthetic_dataset(n_grasps=2)
    csv = tmp_path / "recording.csv"
    ds.frame.drop(columns=ds.hand.q_columns).to_csv(csv, index=False)
    out = tmp_path / "pred"
    result = runner.invoke(app, ["predict", "analytical", str(csv), "--out", str(out)])
    assert result.exit_code == 0, result.output
    pred = load_dataset(out)
    assert np.isnan(pred.frame[ds.hand.q_columns].to_numpy()).all()
    assert np.isfinite(pred.frame[estimate_columns(ds.hand)].to_numpy()).all()


def test_predict_overwrite_never_deletes_an_unrelated_folder(tmp_path, make_synthetic_dataset):
    csv = tmp_path / "x.csv"
    make_synthetic_dataset(n_grasps=2).frame.to_csv(csv, index=False)
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("my notes")
    result = runner.invoke(
        app, ["predict", "analytical", str(csv), "--out", str(precious), "--overwrite"]
    )
    assert_user_error(result, "precious", "refusing to replace it")
    assert (precious / "notes.txt").read_text() == "my notes"
    assert [p.name for p in precious.iterdir()] == ["notes.txt"]
    # its own output it does replace
    out = tmp_path / "pred"
    for _ in range(2):
        again = runner.invoke(
            app, ["predict", "openloop", str(csv), "--out", str(out), "--overwrite"]
        )
        assert again.exit_code == 0, again.output
    # and a simulator's dataset it does not
    sim = tmp_path / "sim"
    sim.mkdir()
    (sim / "metadata.json").write_text(
        (out / "metadata.json").read_text().replace('"gripstate predict"', '"gripstate.sim"')
    )
    result = runner.invoke(app, ["predict", "openloop", str(csv), "--out", str(sim), "--overwrite"])
    assert_user_error(result, "gripstate.sim")
    assert (sim / "metadata.json").is_file()


def test_evaluate_scores_a_predictions_file_from_its_qhat_columns(tmp_path, make_synthetic_dataset):
    ds = make_synthetic_dataset(n_grasps=4)
    csv = tmp_path / "data.csv"
    ds.frame.to_csv(csv, index=False)
    pred = tmp_path / "pred.parquet"
    assert (
        runner.invoke(app, ["predict", "analytical", str(csv), "--out", str(pred)]).exit_code == 0
    )
    out = tmp_path / "report"
    common = ["evaluate", "--data", str(csv), "--no-figures", "--bootstrap", "20"]
    result = runner.invoke(app, [*common, "-e", str(pred), "-e", "analytical", "--out", str(out)])
    assert result.exit_code == 0, result.output
    metrics = json.loads((out / "metrics.json").read_text())
    names = list(metrics["estimators"])
    assert len(names) == 2  # the recorded file and the live analytical estimator
    a, b = (metrics["estimators"][n]["whole_motion"]["overall"] for n in names)
    assert a == pytest.approx(b, abs=1e-12)  # the same predictions, read back from qhat_*
    # a predictions file given as --data: its q_* is the truth, and the user is told so
    out2 = tmp_path / "report2"
    result = runner.invoke(
        app,
        [
            "evaluate",
            "--data",
            str(pred),
            "--no-figures",
            "--bootstrap",
            "20",
            "-e",
            "openloop",
            "--out",
            str(out2),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "holds predictions (qhat_*)" in result.output.replace("\n", " ")
    # predictions made on other rows are an error, not a score
    other = tmp_path / "other.csv"
    make_synthetic_dataset(n_grasps=4, seed=5).frame.to_csv(other, index=False)
    result = runner.invoke(
        app,
        [
            "evaluate",
            "--data",
            str(other),
            "--no-figures",
            "-e",
            str(pred),
            "--out",
            str(tmp_path / "r3"),
        ],
    )
    assert_user_error(result, "made on other rows")


def test_evaluate_with_a_joint_never_observed_is_one_line(tmp_path, make_synthetic_dataset):
    frame = make_synthetic_dataset(n_grasps=3).frame.copy()
    frame[["q_A3", "q_B3", "q_C3"]] = np.nan
    csv = tmp_path / "nojoint3.csv"
    frame.to_csv(csv, index=False)
    out = tmp_path / "r"
    result = runner.invoke(app, ["evaluate", "--data", str(csv), "--no-figures", "--out", str(out)])
    assert_user_error(result, "joint 3 has no ground truth", "q_A3")
    assert not out.exists()


def test_evaluate_refuses_to_write_into_an_unrelated_folder(tmp_path, make_synthetic_dataset):
    csv = tmp_path / "d.csv"
    make_synthetic_dataset(n_grasps=3).frame.to_csv(csv, index=False)
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "report.md").write_text("my report")
    for extra in ([], ["--overwrite"]):
        result = runner.invoke(
            app, ["evaluate", "--data", str(csv), "--no-figures", "--out", str(precious), *extra]
        )
        assert_user_error(result, "not an evaluation folder")
    assert (precious / "report.md").read_text() == "my report"
    assert [p.name for p in precious.iterdir()] == ["report.md"]


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda f: f.__setitem__("q_A2", f["q_A2"] * 57.29577951308232), "degrees?"),
        (lambda f: f.__setitem__("c_B1", f["c_B1"] + 2.0), "contact value outside"),
    ],
)
def test_bad_input_to_predict_is_one_line(tmp_path, make_synthetic_dataset, edit, needle):
    frame = make_synthetic_dataset(n_grasps=2).frame.copy()
    edit(frame)
    csv = tmp_path / "bad.csv"
    frame.to_csv(csv, index=False)
    result = runner.invoke(app, ["predict", "openloop", str(csv), "--out", str(tmp_path / "p")])
    assert_user_error(result, needle, "bad.csv")


def test_a_grasp_in_two_files_and_bad_units_are_one_line(tmp_path, make_synthetic_dataset):
    from gripstate.dataset import DatasetMetadata, write_dataset

    ds = make_synthetic_dataset(n_grasps=2)
    write_dataset(ds.frame, tmp_path / "ds", DatasetMetadata())
    one = ds.frame[ds.frame["grasp"] == ds.grasp_ids[0]]
    data = tmp_path / "ds" / "data"
    (data / "part-00000.parquet").unlink()
    one.iloc[:10].to_parquet(data / "a.parquet")
    one.iloc[10:].to_parquet(data / "b.parquet")
    result = runner.invoke(app, ["predict", "openloop", str(tmp_path / "ds"), "--out",
                                 str(tmp_path / "p")])  # fmt: skip
    assert_user_error(result, "grasp also appears in")
    assert len(result.output.strip().splitlines()) <= 3  # one message (the console may wrap)
    meta = tmp_path / "ds" / "metadata.json"
    meta.write_text(meta.read_text().replace('"rad (Franchi', '"deg (Franchi'))
    result = runner.invoke(app, ["info", str(tmp_path / "ds")])
    assert_user_error(result, "units.q", "deg")


def test_validate_says_a_predictions_file_holds_predictions(tmp_path, make_synthetic_dataset):
    csv = tmp_path / "d.csv"
    make_synthetic_dataset(n_grasps=2).frame.to_csv(csv, index=False)
    pred = tmp_path / "pred"
    assert runner.invoke(app, ["predict", "openloop", str(csv), "--out", str(pred)]).exit_code == 0
    result = runner.invoke(app, ["validate", str(pred)])
    assert result.exit_code == 0, result.output
    assert "holds predictions of openloop in qhat_*" in result.output.replace("\n", " ")


def test_evaluate_reports_the_coverage_of_a_predictions_files_qstd(
    tmp_path, make_synthetic_dataset
):
    """A predictions file with qstd_* (as predict writes for a network with a std) is scored
    for coverage like the network itself; without qstd_* it has no uncertainty entry."""
    from gripstate.dataset.schema import std_columns

    ds = make_synthetic_dataset(n_grasps=4)
    csv = tmp_path / "data.csv"
    ds.frame.to_csv(csv, index=False)
    pred = tmp_path / "pred.csv"
    assert (
        runner.invoke(app, ["predict", "analytical", str(csv), "--out", str(pred)]).exit_code == 0
    )
    frame = load_dataset(pred).frame
    hat, truth = estimate_columns(ds.hand), ds.hand.q_columns
    err = np.abs(frame[hat].to_numpy() - frame[truth].to_numpy())
    frame[std_columns(ds.hand)] = np.where(np.isfinite(err), 1e6, np.nan)  # covers everything
    with_std = tmp_path / "with_std.csv"
    frame.to_csv(with_std, index=False)
    out = tmp_path / "report"
    result = runner.invoke(
        app,
        ["evaluate", "--data", str(csv), "--no-figures", "--bootstrap", "20", "-e",
         str(with_std), "-e", str(pred), "--out", str(out)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    unc = json.loads((out / "metrics.json").read_text())["uncertainty"]["estimators"]
    assert len(unc) == 1  # only the file with qstd_*
    (entry,) = unc.values()
    assert entry["n_samples"] > 0
    assert entry["coverage"]["pooled"] == pytest.approx([1.0] * len(entry["coverage"]["levels"]))
