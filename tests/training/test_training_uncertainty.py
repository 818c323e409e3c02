"""Per-joint std of the networks: sources, calibration in the run folder, fine-tuning, the
shipped pretrained network, and the CLI (qstd_* columns, train --init)."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.estimators import load_estimator
from gripstate.estimators.networks import NetworkConfig, RunError, load_run
from gripstate.estimators.networks.uncertainty import CALIBRATION_FILE, Calibration
from gripstate.estimators.pretrained import PRETRAINED_DIR, load_pretrained
from gripstate.training import train
from gripstate.training.config import PRESETS, RunConfig, TrainConfig

runner = CliRunner()

TINY = NetworkConfig(
    layout="shared",
    hidden=8,
    head=(8,),
    features=("g", "c", "analytical"),
    residual="analytical",
    uncertainty=True,
    ensemble=2,
)


def _cfg(net=TINY, epochs=3, **kw) -> RunConfig:
    tr = dict(epochs=epochs, lr=3e-3, batch_size=4, val_fraction=0.34, eval_every=1, threads=1)
    tr.update(kw)
    return RunConfig(name="tiny", network=net, train=TrainConfig(**tr))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, make_synthetic_dataset):
    ds = make_synthetic_dataset(n_grasps=6, seed=1)
    return ds, train(ds, _cfg(), tmp_path_factory.mktemp("run") / "r", progress=False)


def test_training_calibrates_the_std_on_validation_grasps(tiny_run):
    ds, run = tiny_run
    cal = json.loads((run / CALIBRATION_FILE).read_text())
    split = json.loads((run / "split.json").read_text())
    assert cal["grasps"] == len(split["validation"]) > 0
    assert set(cal["sources"]) == {"head", "spread", "total", "constant"}
    assert cal["source"] == min(cal["sources"], key=lambda s: cal["sources"][s]["nll"])
    est = load_run(run, ds.hand)
    assert est.calibration is not None and est.calibration.scale.shape == (3, 3)
    batch = ds.batch()
    q, raws = est.predict_raw_stds(batch)
    q2, std = est.predict_with_std(batch)
    np.testing.assert_allclose(q, q2)
    np.testing.assert_allclose(std, raws[cal["source"]] * np.asarray(cal["scale"]))
    assert np.isnan(std[~batch.valid]).all() and (std[batch.valid] > 0).all()


def test_a_fitted_tail_shape_is_saved_loaded_and_used_by_the_evaluation(tiny_run, tmp_path):
    from gripstate.evaluation.calibration import coverage
    from gripstate.evaluation.pipeline import std_info
    from gripstate.evaluation.results import uncertainty_metrics
    from gripstate.training.calibrate import calibrate

    ds, run = tiny_run
    est = load_run(run, ds.hand)
    cal = calibrate(est, ds, ds.grasp_ids, shape=True)
    assert cal.nu is None or cal.nu > 2
    assert set(cal.info["shape"]["coverage_loss"]) >= {"gaussian", "4", "10"}
    # the file keeps nu; a file without it (every run before the field) reads as Gaussian
    t = Calibration("head", np.ones((3, 3)), {"fitted_on": "x"}, nu=5.0)
    back = Calibration.from_dict(json.loads(json.dumps(t.to_dict())))
    assert back.nu == 5.0 and "nu" not in back.info
    assert Calibration.from_dict({"source": "head", "scale": np.ones((3, 3)).tolist()}).nu is None
    with pytest.raises(ValueError, match="calibration.nu"):
        Calibration("head", np.ones((3, 3)), nu=1.5)
    # the evaluation's coverage uses the calibration's tail shape
    est.calibration = Calibration(est.calibration.source, est.calibration.scale, nu=4.0)
    batch = ds.batch()
    q, std = est.predict_with_std(batch)
    info = std_info(est)
    assert info["std_nu"] == 4.0
    got = uncertainty_metrics(batch, {"n": q}, {"n": std}, {"n": info})["estimators"]["n"]
    truth = np.where(batch.mask, batch.q, np.nan)
    assert got["coverage"]["pooled"] == coverage(truth, q, std, nu=4.0)["pooled"]
    assert got["coverage"]["pooled"] != coverage(truth, q, std)["pooled"]


def test_stream_last_std_matches_predict_with_std(tiny_run):
    ds, run = tiny_run
    est = load_run(run, ds.hand)
    batch = ds.batch(ds.grasp_ids[:1])
    q, std = est.predict_with_std(batch)
    s = est.stream()
    for t in range(int(batch.lengths[0])):
        qt = s.step(batch.g[0, t], batch.c[0, t])
        np.testing.assert_allclose(qt, q[0, t], atol=1e-5)
        np.testing.assert_allclose(s.last_std, std[0, t], rtol=1e-4, atol=1e-7)
    s.reset()
    assert s.last_std is None


def test_a_network_without_head_or_ensemble_gets_a_constant_calibrated_std(
    tmp_path, make_synthetic_dataset
):
    ds = make_synthetic_dataset(n_grasps=6, seed=2)
    net = NetworkConfig(layout="finger", hidden=8, head=(), features=("g", "c"))
    run = train(ds, _cfg(net, epochs=2), tmp_path / "r", progress=False)
    est = load_run(run, ds.hand)
    assert est.std_sources == ("constant",) and est.calibration.source == "constant"
    _, std = est.predict_with_std(ds.batch())
    v = ds.batch().valid
    np.testing.assert_allclose(std[v], np.broadcast_to(est.calibration.scale, std[v].shape))
    (run / CALIBRATION_FILE).unlink()
    assert load_run(run, ds.hand).predict_with_std(ds.batch())[1] is None


def test_a_calibration_the_network_cannot_give_is_refused(tmp_path, make_synthetic_dataset):
    ds = make_synthetic_dataset(n_grasps=6, seed=2)
    net = NetworkConfig(layout="finger", hidden=8, head=(), features=("g", "c"))
    run = train(ds, _cfg(net, epochs=1), tmp_path / "r", progress=False)
    (run / CALIBRATION_FILE).write_text(
        json.dumps(Calibration("head", np.ones((3, 3))).to_dict())
    )
    with pytest.raises(RunError, match="calibration.json: std source 'head'"):
        load_run(run)
    (run / CALIBRATION_FILE).write_text('{"source": "head"}')
    with pytest.raises(RunError, match="calibration.json: expected an object"):
        load_run(run)


def test_fine_tuning_starts_from_the_initial_weights_and_keeps_its_normalisation(
    tiny_run, tmp_path, make_synthetic_dataset
):
    from gripstate.training.train import prepare

    ds0, run0 = tiny_run
    init = load_run(run0, ds0.hand)
    new = make_synthetic_dataset(n_grasps=4, seed=7)
    cfg = _cfg(val_fraction=0.0)
    est, *_ = prepare(new, cfg, new.grasp_ids, __import__("torch").device("cpu"), init=init)
    np.testing.assert_allclose(est.predict(new.batch()), init.predict(new.batch()), atol=1e-6)
    assert est.norm is init.norm and est.model is not init.model
    run = train(new, cfg.replace(epochs=2), tmp_path / "ft", progress=False, init=init)
    ft = load_run(run, new.hand)
    np.testing.assert_allclose(ft.norm.x_mean, init.norm.x_mean)
    assert ft.calibration is not None  # no validation grasps: the initial calibration stays
    np.testing.assert_allclose(ft.calibration.scale, init.calibration.scale)
    assert not np.allclose(ft.predict(new.batch()), init.predict(new.batch()), equal_nan=True)
    # with std_inflation the kept calibration is widened by the factor, and says so
    wide = train(new, _cfg(epochs=1, val_fraction=0.0, std_inflation=1.5), tmp_path / "w",
                 progress=False, init=init)  # fmt: skip
    wt = load_run(wide, new.hand)
    np.testing.assert_allclose(wt.calibration.scale, 1.5 * init.calibration.scale)
    assert wt.calibration.info["fine_tuned"] == {"std_inflation": 1.5}
    assert wt.calibration.source == init.calibration.source
    # fine-tuning that fine-tuned network again widens the calibrated scale, not 1.5 times it
    again = train(new, _cfg(epochs=1, val_fraction=0.0, std_inflation=2.0), tmp_path / "w2",
                  progress=False, init=wt)  # fmt: skip
    np.testing.assert_allclose(load_run(again, new.hand).calibration.scale,
                               2.0 * init.calibration.scale)  # fmt: skip
    with pytest.raises(ValueError, match="std_inflation"):
        TrainConfig(std_inflation=0.0)
    cfg_other = _cfg(net=NetworkConfig(layout="finger", hidden=8, head=()))
    with pytest.raises(ValueError, match="fine-tuning keeps the initial network"):
        train(new, cfg_other, tmp_path / "bad", progress=False, init=init)


def test_presets_for_pretraining_and_fine_tuning_exist_and_agree():
    assert PRESETS["pretrained"].network.residual == "analytical"
    assert PRESETS["pretrained-plain"].network.residual is None
    # the finetune preset's network is the shipped one's (pretrained-plain, the rule's choice)
    assert PRESETS["finetune"].network == PRESETS["pretrained-plain"].network
    assert PRESETS["finetune"].train.val_fraction == 0.0


def test_the_shipped_network_is_the_one_the_residual_rule_chose():
    # benchmarks/compare_residual.py decides, on development data, between the residual
    # network and the plain one; the shipped network (and the finetune preset) follow it
    if not (PRETRAINED_DIR / "config.json").is_file():
        pytest.skip("no pretrained network shipped in this checkout")
    root = Path(__file__).resolve().parents[2] / "benchmarks" / "results"
    choice = json.loads((root / "residual_choice.json").read_text())["choice"]
    cfg = json.loads((PRETRAINED_DIR / "config.json").read_text())
    want = None if choice == "plain" else "analytical"
    assert cfg["network"]["residual"] == want
    assert PRESETS["finetune"].network.to_dict() == cfg["network"]


def test_the_shipped_files_name_no_path_of_the_machine_that_built_them():
    # the run folder records its data as given (absolute paths of the build machine); the
    # package names the corpus's parts and the development folders by name instead
    # (benchmarks/pretrain.py and calibrate_pretrained.py write them so)
    if not (PRETRAINED_DIR / "config.json").is_file():
        pytest.skip("no pretrained network shipped in this checkout")

    def strings(o):
        if isinstance(o, dict):
            for v in o.values():
                yield from strings(v)
        elif isinstance(o, list):
            for v in o:
                yield from strings(v)
        elif isinstance(o, str):
            yield o

    for path in sorted(PRETRAINED_DIR.glob("*.json")):
        for text in strings(json.loads(path.read_text())):
            absolute = [t for t in text.replace("+", " ").split() if t.startswith(("/", "~"))]
            assert not absolute, f"{path.name}: {text!r} names {absolute}"
    corpus = json.loads((PRETRAINED_DIR / "corpus.json").read_text())
    cfg = json.loads((PRETRAINED_DIR / "config.json").read_text())
    names = [p["path"] for p in corpus["corpus"]["parts"]]
    assert cfg["training"]["dataset"]["source"] == "+".join(names)
    assert cfg["training"]["dataset"]["fingerprint"] == corpus["corpus"]["fingerprint"]


def test_pretrained_resolves_by_name_or_says_what_is_missing(tmp_path, make_synthetic_dataset):
    with pytest.raises(ValueError, match="no pretrained network in"):
        load_pretrained(run_dir=tmp_path)
    if not (PRETRAINED_DIR / "config.json").is_file():
        pytest.skip("no pretrained network shipped in this checkout")
    est = load_estimator("pretrained")
    assert est.name == "pretrained" and est.calibration is not None
    assert est.info["corpus"]["grasps"] >= 500
    ds = make_synthetic_dataset(n_grasps=2, seed=3)
    q, std = est.predict_with_std(ds.batch())
    v = ds.batch().valid
    assert np.isfinite(q[v]).all() and (std[v] > 0).all()
    size = sum(p.stat().st_size for p in PRETRAINED_DIR.iterdir())
    assert size < 3_000_000


def test_the_shipped_std_is_the_calibration_the_docs_report():
    # benchmarks/calibrate_pretrained.py refits the shipped std on the development worlds;
    # benchmarks/pretrain.py --ship would silently put the corpus fit back: the docs' numbers
    # (uncertainty.json, calibrate_pretrained.json) are of the calibration shipped
    if not (PRETRAINED_DIR / "config.json").is_file():
        pytest.skip("no pretrained network shipped in this checkout")
    root = Path(__file__).resolve().parents[2] / "benchmarks" / "results"
    shipped = json.loads((PRETRAINED_DIR / "calibration.json").read_text())
    refit = json.loads((root / "calibrate_pretrained.json").read_text())
    reported = json.loads((root / "uncertainty.json").read_text())["calibration"]
    assert shipped["fitted_on"].startswith("development worlds")
    assert shipped["source"] == refit["source"] == reported["source"]
    assert np.allclose(shipped["scale"], refit["scale"])
    assert np.allclose(shipped["scale"], reported["scale"])


def test_cli_predict_writes_qstd_and_train_init_fine_tunes(tiny_run, tmp_path):
    ds, run = tiny_run
    csv = tmp_path / "d.csv"
    ds.frame.to_csv(csv, index=False)
    out = tmp_path / "pred.csv"
    r = runner.invoke(app, ["predict", str(run), str(csv), "--out", str(out)])
    assert r.exit_code == 0, r.output
    frame = pd.read_csv(out)
    std_cols = [c for c in frame if c.startswith("qstd_")]
    assert len(std_cols) == 9 and (frame[std_cols].to_numpy() > 0).all()
    ft = tmp_path / "ft"
    r = runner.invoke(
        app,
        ["train", str(csv), "--init", str(run), "--out", str(ft), "--epochs", "1", "--quiet",
         "--test-fraction", "0"],
    )
    assert r.exit_code == 0, r.output
    cfg = json.loads((ft / "config.json").read_text())
    assert cfg["network"] == TINY.to_dict()
    assert cfg["training"]["init"]["run"] == str(run)
    assert cfg["training"]["config"]["train"]["lr"] == PRESETS["finetune"].train.lr
    # --model gives the schedule only: the run keeps the initial network's name, not the preset's
    named = runner.invoke(
        app,
        ["train", str(csv), "--init", str(run), "--out", str(tmp_path / "ft2"), "--epochs", "1",
         "--quiet", "--test-fraction", "0", "--model", "equal-finger"],
    )  # fmt: skip
    assert named.exit_code == 0, named.output
    cfg2 = json.loads((tmp_path / "ft2" / "config.json").read_text())
    assert cfg2["network"] == TINY.to_dict() and cfg2["name"] != "equal-finger"
    assert cfg2["name"].endswith("-finetuned") and "note: --init" in named.output
    bad = runner.invoke(app, ["train", str(csv), "--init", "analytical", "--out", str(ft / "x")])
    assert bad.exit_code == 2 and "expected 'pretrained' or a run folder" in bad.output
