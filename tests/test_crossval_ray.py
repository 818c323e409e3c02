"""Cross-validation on Ray: one Ray task per network, the local executor's results and run
folders; Ray missing is one line with exit 2; a cluster address's password is never shown."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gripstate.crossval import CrossValConfig, cross_validate
from gripstate.estimators import load_estimator
from gripstate.evaluation import EvaluationConfig
from gripstate.training import preset

SRC = str(Path(__file__).resolve().parents[1] / "src")
SECRET_ADDRESS = "ray://alice:hunter2@127.0.0.1:1"


def _tiny():
    return preset("entire-hand", epochs=2, val_fraction=0.0, eval_every=2, checkpoint_every=2)


def _run(ds, out: Path, cv: CrossValConfig) -> dict:
    return cross_validate(
        ds, {"analytical": load_estimator("analytical", ds.hand)}, {"eh": _tiny()}, out, cv,
        EvaluationConfig(n_bootstrap=20, figures=False), progress=False, log=None,
    )  # fmt: skip


def test_ray_executor_gives_the_local_executor_s_results_and_run_folders(
    make_synthetic_dataset, tmp_path
):
    ray = pytest.importorskip("ray")
    ds = make_synthetic_dataset(n_grasps=6, seed=7)
    local = _run(ds, tmp_path / "local", CrossValConfig(folds=3, threads=1))
    assert not ray.is_initialized()
    # a local Ray started (and shut down) by cross_validate: 2 workers x 1 thread = 2 CPUs
    remote = _run(
        ds, tmp_path / "ray", CrossValConfig(folds=3, threads=1, workers=2, executor="ray")
    )
    assert not ray.is_initialized()
    assert remote["protocol"]["executor"] == "ray" and local["protocol"]["executor"] == "local"
    key = lambda r: (r["estimator"], r["seed"], r["fold"])  # noqa: E731
    rows_l, rows_r = sorted(local["folds"], key=key), sorted(remote["folds"], key=key)
    assert [key(r) for r in rows_l] == [key(r) for r in rows_r] and len(rows_l) == 6
    for a, b in zip(rows_l, rows_r, strict=True):
        assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)  # exactly
    for name in ("eh", "analytical"):
        for part in ("whole_motion", "end_state"):
            assert remote["estimators"][name][part] == pytest.approx(
                local["estimators"][name][part], rel=1e-12, abs=1e-12
            )
    # the run folders are where the local executor writes them, with the same weights
    batch = ds.batch(ds.grasp_ids)
    for k in range(3):
        runs = [tmp_path / w / "runs" / "s0" / f"f{k}" / "eh" for w in ("local", "ray")]
        files = [sorted(p.name for p in r.iterdir()) for r in runs]
        assert files[0] == files[1]
        q = [load_estimator(r, ds.hand).predict(batch) for r in runs]
        np.testing.assert_array_equal(q[0], q[1])
    folds = [json.loads((tmp_path / w / "folds.json").read_text()) for w in ("local", "ray")]
    assert folds[0]["folds"] == folds[1]["folds"]
    assert folds[1]["config"]["executor"] == "ray"


def test_a_cluster_address_s_password_is_masked_everywhere(
    make_synthetic_dataset, tmp_path, monkeypatch
):
    ray = pytest.importorskip("ray")
    from typer.testing import CliRunner

    from gripstate.cli import app
    from gripstate.dataset import write_dataset

    def refuse(address=None, **_kwargs):
        raise ConnectionError(f"could not reach {address}")

    monkeypatch.setattr(ray, "init", refuse)
    ds = make_synthetic_dataset(n_grasps=4, seed=5)
    data = tmp_path / "data"
    write_dataset(ds.frame, data, ds.metadata)
    out = tmp_path / "cv"
    base = ["evaluate", "--data", str(data), "--out", str(out), "--folds", "2", "--model",
            "entire-hand", "--epochs", "1", "--bootstrap", "10", "--no-figures"]  # fmt: skip
    r = CliRunner().invoke(app, [*base, "--executor", "ray", "--address", SECRET_ADDRESS])
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output
    assert "hunter2" not in r.output and "ray://alice:***@127.0.0.1:1" in r.output
    assert "cannot connect to the Ray cluster" in r.output
    stored = (out / "folds.json").read_text()
    assert "hunter2" not in stored and json.loads(stored)["config"]["address"].count("***") == 1
    # an address without Ray, and Ray options without --folds, are refused before any work
    r = CliRunner().invoke(app, [*base, "--address", SECRET_ADDRESS, "--out", str(tmp_path / "a")])
    assert r.exit_code == 2 and "--address: only with --executor ray" in r.output
    assert not (tmp_path / "a").exists()
    r = CliRunner().invoke(app, ["evaluate", "--data", str(data), "--out", str(tmp_path / "b"),
                                 "--executor", "ray"])  # fmt: skip
    assert r.exit_code == 2 and "need --folds" in r.output
    # reproduce hands both to the sweep, and stores the address masked
    import gripstate.crossval as crossval
    from gripstate.reproduce import ReproduceConfig, reproduce

    seen = {}

    def stop(dataset, fixed, trainable, out_dir, cv, *args, **kwargs):
        seen["cv"] = cv
        raise ValueError("stopped before training")

    monkeypatch.setattr(crossval, "cross_validate", stop)
    cfg = ReproduceConfig(
        data=str(data), folds=2, epochs=1, models=("entire-hand",), executor="ray",
        address=SECRET_ADDRESS,
    )  # fmt: skip
    with pytest.raises(ValueError, match="stopped before training"):
        reproduce(cfg, tmp_path / "job", progress=False, log=None)
    assert (seen["cv"].executor, seen["cv"].address) == ("ray", SECRET_ADDRESS)
    assert "hunter2" not in (tmp_path / "job" / "reproduce.json").read_text()
    with pytest.raises(ValueError, match="need folds"):
        ReproduceConfig(executor="ray")
    with pytest.raises(ValueError, match="--executor: expected one of"):
        CrossValConfig(executor="dask")


def test_without_ray_the_sweep_is_one_line_and_exit_2(tmp_path):
    script = (
        "import sys; sys.modules['ray'] = None\n"
        "from typer.testing import CliRunner\n"
        "from gripstate.cli import app\n"
        "for args in (['evaluate', '--data', sys.argv[1], '--out', sys.argv[2], '--folds', '2',\n"
        "              '--executor', 'ray', '--address', sys.argv[3]],\n"
        "             ['reproduce', '--out', sys.argv[2], '--folds', '2', '--executor', 'ray']):\n"
        "    r = CliRunner().invoke(app, args)\n"
        "    print(r.exit_code, repr(r.output))\n"
    )
    env = {**os.environ, "PYTHONPATH": SRC}
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "nodata"), str(out), SECRET_ADDRESS],
        env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 2
    for line in lines:
        code, text = line.split(" ", 1)
        text = ast.literal_eval(text)  # the repr printed above
        assert code == "2" and text.count("\n") == 1 and "hunter2" not in text
        assert "Ray is not installed here (pip install 'gripstate[ray]')" in text
    assert not out.exists()
