"""``gripstate predict`` with a built-in estimator writes its predictions as a dataset."""

import numpy as np
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.dataset import load_dataset
from gripstate.estimators import AnalyticalEstimator


def test_predict_with_a_builtin_estimator(tmp_path, make_synthetic_dataset):
    ds = make_synthetic_dataset(n_grasps=3)
    csv = tmp_path / "data.csv"
    ds.frame.to_csv(csv, index=False)
    out = tmp_path / "pred.parquet"
    result = CliRunner().invoke(app, ["predict", "analytical:0.6", str(csv), "--out", str(out)])
    assert result.exit_code == 0, result.output
    pred = load_dataset(out)
    expected = AnalyticalEstimator(ds.hand, threshold=0.6).predict_dataset(load_dataset(csv))
    cols = ds.hand.q_columns
    np.testing.assert_allclose(pred.frame[cols].to_numpy(), expected[cols].to_numpy())
    assert pred.metadata.provenance["estimator"]["threshold"] == 0.6
    bad = CliRunner().invoke(
        app, ["predict", "openloop", str(csv), "--out", str(tmp_path / "x"), "--grasps", "test"]
    )
    assert bad.exit_code == 2 and "only a run folder" in bad.output
