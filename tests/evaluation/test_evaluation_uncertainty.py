"""The evaluation's uncertainty report: coverage of the nominal intervals and the reliability
figure, for estimators that give a std, on fakes whose coverage is known exactly."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gripstate.dataset import SequenceBatch
from gripstate.estimators.base import Estimator, Stream
from gripstate.evaluation import EvaluationConfig, evaluate, evaluate_predictions
from gripstate.evaluation.calibration import z_of
from gripstate.hand import Hand

FAST = dict(n_bootstrap=50, dpi=40)
OFFSET = 0.1  # rad, every joint of every sample
# std per finger and joint (rad): A1 covers both levels, A2 only 95 % (0.1 / 0.07 = 1.43 sd),
# A3 neither (2.5 sd); fingers B and C cover both (0.1 sd)
STD = np.array([[0.2, 0.07, 0.04], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
COVERED = {  # 1 where every sample of the joint lies inside the interval, per level
    0.6827: np.array([[1, 0, 0], [1, 1, 1], [1, 1, 1]]),
    0.95: np.array([[1, 1, 0], [1, 1, 1], [1, 1, 1]]),
}


class NoStd(Estimator):
    """Truth + ``OFFSET`` wherever truth exists, junk on padding; no ``predict_with_std``.
    Counts its calls, so a test can see that it is asked once."""

    def __init__(self, hand: Hand, name: str) -> None:
        self.hand, self.name, self.kind = hand, name, "learned"
        self.calls = {"predict": 0, "predict_with_std": 0}

    def _q(self, batch: SequenceBatch) -> np.ndarray:
        q = np.where(np.isfinite(batch.q), batch.q, 0.0) + OFFSET
        q[~batch.valid] = 1e3
        return q

    def predict(self, batch: SequenceBatch) -> np.ndarray:
        self.calls["predict"] += 1
        return self._q(batch)

    def stream(self) -> Stream:  # not used by evaluation
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "hand": self.hand.name}


class FixedStd(NoStd):
    """:class:`NoStd` with a fixed std per finger and joint (``(F, J)`` rad; None: the method
    exists but returns no std, as a network without head, ensemble or calibration)."""

    def __init__(self, hand: Hand, name: str, std: np.ndarray | None = STD) -> None:
        super().__init__(hand, name)
        self.std = None if std is None else np.asarray(std, dtype=np.float64)
        self.std_source, self.calibration = "head", None

    def predict_with_std(self, batch: SequenceBatch) -> tuple[np.ndarray, np.ndarray | None]:
        self.calls["predict_with_std"] += 1
        if self.std is None:
            return self._q(batch), None
        std = np.broadcast_to(self.std, batch.q.shape).copy()
        std[~batch.valid] = np.nan
        return self._q(batch), std


def _expected(mask: np.ndarray, level: float) -> float:
    """Pooled coverage by hand: the share of observed samples whose joint is covered."""
    w = mask.sum(axis=(0, 1))  # (F, J) observed samples per joint
    return float((w * COVERED[level]).sum() / w.sum())


def _ests(hand: Hand) -> dict[str, Estimator]:
    return {
        "with-std": FixedStd(hand, "with-std"),
        "std-none": FixedStd(hand, "std-none", std=None),  # has the method, returns None
        "no-method": NoStd(hand, "no-method"),
    }


def test_coverage_of_a_known_std_pooled_and_per_joint(make_synthetic_dataset):
    ds = make_synthetic_dataset(n_grasps=5, seed=1)
    ests = _ests(ds.hand)
    m = evaluate(ests, ds, config=EvaluationConfig(**FAST, figures=False))
    unc = m["uncertainty"]
    assert unc["levels"] == [0.6827, 0.95]
    assert list(unc["estimators"]) == ["with-std"]  # the others are simply absent
    u = unc["estimators"]["with-std"]
    mask = ds.batch().mask
    assert u["n_observed"] == u["n_samples"] == int(mask.sum())
    assert (u["std_source"], u["calibrated"]) == ("head", False)
    for i, level in enumerate(unc["levels"]):
        assert u["coverage"]["per_joint"][i] == COVERED[level].tolist()
        assert u["coverage"]["pooled"][i] == pytest.approx(_expected(mask, level))
    w = mask.sum(axis=(0, 1))
    assert u["mean_std"] == pytest.approx(float((w * STD).sum() / w.sum()))
    rel = u["reliability"]
    assert rel["nominal"][0] == pytest.approx(0.05) and rel["nominal"][-1] == pytest.approx(0.99)
    for p, obs in zip(rel["nominal"], rel["observed"], strict=True):
        inside = (OFFSET / STD) <= z_of(p)  # (F, J): every sample of a joint alike
        assert obs == pytest.approx(float((w * inside).sum() / w.sum()))
    # one call per estimator: the std comes with the prediction, never a second predict
    assert ests["with-std"].calls == {"predict": 0, "predict_with_std": 1}
    assert ests["std-none"].calls == {"predict": 0, "predict_with_std": 1}
    assert ests["no-method"].calls == {"predict": 1, "predict_with_std": 0}
    # the errors are the same as without a std
    assert m["estimators"]["with-std"]["whole_motion"]["overall"] == pytest.approx(OFFSET)


def test_report_table_and_reliability_figure(make_synthetic_dataset, tmp_path: Path):
    ds = make_synthetic_dataset(n_grasps=4, seed=2)
    out = tmp_path / "eval"
    m = evaluate(_ests(ds.hand), ds, out_dir=out, config=EvaluationConfig(**FAST))
    png = out / "figures" / "reliability.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert m["figures"]["reliability"] == "figures/reliability.png"
    saved = json.loads((out / "metrics.json").read_text())
    assert list(saved["uncertainty"]["estimators"]) == ["with-std"]
    md = (out / "report.md").read_text()
    assert "### Uncertainty: coverage of the predicted standard deviation" in md
    assert "figures/reliability.png" in md
    section = md.split("### Uncertainty")[1].split("\n## ")[0]
    assert "| with-std | head, not calibrated |" in section
    assert "std-none" not in section and "no-method" not in section
    # per joint: A joint 2 covers 95 % but not 68 %, A joint 3 neither
    assert "| A joint 2 | 0.0 % | 100.0 % |" in section
    assert "| A joint 3 | 0.0 % | 0.0 % |" in section
    assert "| B joint 1 | 100.0 % | 100.0 % |" in section
    assert 'src="data:image/png;base64,' in (out / "report.html").read_text()


def test_no_std_anywhere_means_no_section_and_no_figure(make_synthetic_dataset, tmp_path: Path):
    ds = make_synthetic_dataset(n_grasps=3, seed=0)
    out = tmp_path / "eval"
    m = evaluate(
        {"plain": NoStd(ds.hand, "plain")}, ds, out_dir=out, config=EvaluationConfig(**FAST)
    )
    assert m["uncertainty"]["estimators"] == {}
    assert not (out / "figures" / "reliability.png").exists()
    assert "reliability" not in m["figures"]
    assert "Uncertainty" not in (out / "report.md").read_text()


def test_coverage_pools_seeds_and_checks_shapes(make_synthetic_dataset):
    """Two seeds (as a cross-validation gives): seed 0's std covers everything at both levels,
    seed 1's nothing; pooled, half the samples are covered."""
    ds = make_synthetic_dataset(n_grasps=4, seed=3)
    batch = ds.batch()
    q = np.where(batch.mask, batch.q, 0.0) + OFFSET
    preds = {"net": np.stack([q, q]), "fixed": np.stack([q, q])}
    std = np.stack([np.full(q.shape, 1.0), np.full(q.shape, 0.01)])
    folds = np.array([[0, 0, 1, 1], [1, 0, 0, 1]])
    cfg = EvaluationConfig(**FAST, figures=False)
    m = evaluate_predictions(
        preds, ds, None, None, cfg, folds=folds,
        stds={"net": std, "fixed": np.full(q.shape, 1.0)},  # (N, ...): the same every seed
    )  # fmt: skip
    u = m["uncertainty"]["estimators"]
    assert u["net"]["n_observed"] == u["net"]["n_samples"] == 2 * int(batch.mask.sum())
    assert u["net"]["coverage"]["pooled"] == pytest.approx([0.5, 0.5])
    assert u["fixed"]["coverage"]["pooled"] == pytest.approx([1.0, 1.0])
    # a std missing (NaN) where truth exists is not counted, and says so
    holey = std.copy()
    holey[1] = np.nan
    m = evaluate_predictions({"net": preds["net"]}, ds, None, None, cfg, stds={"net": holey})
    u = m["uncertainty"]["estimators"]["net"]
    assert u["n_samples"] == u["n_observed"] // 2
    assert u["coverage"]["pooled"] == pytest.approx([1.0, 1.0])
    with pytest.raises(ValueError, match="std has shape"):
        evaluate_predictions({"net": preds["net"]}, ds, None, None, cfg, stds={"net": std[:, :2]})
    with pytest.raises(ValueError, match="unknown estimators"):
        evaluate_predictions({"net": preds["net"]}, ds, None, None, cfg, stds={"other": std})


def test_cross_validation_pools_the_folds_out_of_fold_stds(
    make_synthetic_dataset, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    """Each fold's network gives its own std; the coverage pools every fold's held-out grasps.
    Training is replaced by nothing and loading by fakes: fold 0's std covers, the others not."""
    import gripstate.crossval as CV
    import gripstate.estimators as E
    from gripstate.crossval import CrossValConfig, cross_validate
    from gripstate.training import preset

    ds = make_synthetic_dataset(n_grasps=6, seed=4)
    monkeypatch.setattr(CV, "_train_job", lambda *a, **k: {"seconds": 0.0, "cpu_seconds": 0.0})
    loaded: list[str] = []

    def fake_load(spec: Any, hand: Hand) -> Estimator:
        fold = Path(spec).parent.name  # runs/s<S>/f<K>/<name>
        loaded.append(fold)
        return FixedStd(hand, "net", STD if fold == "f0" else np.full_like(STD, 0.01))

    monkeypatch.setattr(E, "load_estimator", fake_load)
    cv = CrossValConfig(folds=3, seeds=1, threads=1)
    m = cross_validate(
        ds, {"fixed": FixedStd(ds.hand, "fixed"), "plain": NoStd(ds.hand, "plain")},
        {"net": preset("entire-hand", epochs=1)}, tmp_path / "cv", cv,
        EvaluationConfig(**FAST, figures=False), progress=False, log=None,
    )  # fmt: skip
    assert sorted(loaded) == ["f0", "f1", "f2"]
    unc = m["uncertainty"]["estimators"]
    assert sorted(unc) == ["fixed", "net"]
    folds = json.loads((tmp_path / "cv" / "folds.json").read_text())["folds"][0]
    batch = ds.batch()
    f0 = np.isin(batch.grasps, folds[0])
    mask = batch.mask
    for i, level in enumerate(m["uncertainty"]["levels"]):
        w0 = mask[f0].sum(axis=(0, 1))  # only fold 0's grasps can be covered
        assert unc["net"]["coverage"]["pooled"][i] == pytest.approx(
            float((w0 * COVERED[level]).sum() / mask.sum())
        )
        assert unc["fixed"]["coverage"]["pooled"][i] == pytest.approx(_expected(mask, level))
    assert unc["net"]["n_samples"] == int(mask.sum())
