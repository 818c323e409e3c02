"""``evaluate``: run estimators on the same grasps, compute the metrics, write figures + report.

The jobs live in their own modules: :mod:`.results` (the numbers), :mod:`.findings` (the
paper's claims), :mod:`.figure_set` (which figures, of what), :mod:`.output` (the files),
:mod:`.report` (the report's content), :mod:`.progress` (the bar). This module runs them in
order: :func:`evaluate` predicts with each estimator, :func:`evaluate_predictions` takes
predictions made elsewhere (one per seed, e.g. the out-of-fold predictions of a
cross-validation, :mod:`gripstate.crossval`).

Output folder (each file written atomically; nothing else in the folder is touched)::

    OUT/
      metrics.json        every number (schema in docs/evaluation.md), config, versions, data
      per_grasp.csv       estimator, seed, fold, grasp, object, finger, joint, errors
      report.md           the report, figures linked
      report.html         the same, figures embedded
      figures/*.png       Fig. 6, 7, 8, 9 of the paper, error over time, errors per object,
                          and reliability.png when an estimator gives a std

An estimator with a ``predict_with_std(batch) -> (q, std)`` method (the networks, the blend)
is asked once for both (:func:`predict_with_std`); the coverage of its nominal 68 % and 95 %
intervals and its reliability curve go into ``metrics["uncertainty"]`` and the report.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gripstate.dataset.io import Dataset
from gripstate.estimators.base import KINDS, Estimator
from gripstate.evaluation.figure_set import FIGURES
from gripstate.evaluation.findings import check_findings
from gripstate.evaluation.paper import paper_metrics
from gripstate.evaluation.progress import Ticker

__all__ = [
    "EvaluationConfig",
    "evaluate",
    "evaluate_predictions",
    "predict_with_std",
    "std_info",
    "SCHEMA",
    "SCHEMA_VERSION",
    "FIGURES",
]

SCHEMA = "gripstate-evaluation"
SCHEMA_VERSION = 2


@dataclass
class EvaluationConfig:
    """Settings of an evaluation (stored in ``metrics.json``).

    Attributes:
        n_bootstrap: bootstrap resamples for the confidence intervals (BCa,
            :func:`scipy.stats.bootstrap`).
        confidence: level of the intervals, in (0, 1).
        seed: seed of the bootstrap (same seed -> same intervals).
        cluster: what the bootstrap resamples: ``"object"`` (whole objects with all their
            grasps, the default: an object's grasps are not independent) or ``"grasp"``.
        motor_bins: bins of the motor position for Fig. 8 and the closing trend.
        example_grasp: grasp of Fig. 9 and the error-over-time figure; default the grasp of
            median error (mean over estimators).
        worst_k: worst grasps listed per estimator.
        trajectory_estimators: estimators drawn in Fig. 9; default all when three or fewer,
            else the best overall, the first analytical one and the next best (the paper
            draws two: entire hand and analytical).
        figures: draw the figures (off: metrics and report only).
        embed_figures: embed the PNGs in report.html (else link them).
        dpi: resolution of the PNGs.
        title: report title.
    """

    n_bootstrap: int = 1000
    confidence: float = 0.95
    seed: int = 0
    cluster: str = "object"
    motor_bins: int = 24
    example_grasp: str | None = None
    worst_k: int = 5
    trajectory_estimators: list[str] | None = None
    figures: bool = True
    embed_figures: bool = True
    dpi: int = 110
    title: str = "gripstate evaluation"

    def __post_init__(self) -> None:
        if not (isinstance(self.n_bootstrap, int) and self.n_bootstrap >= 1):
            raise ValueError(f"n_bootstrap: expected an integer >= 1, got {self.n_bootstrap!r}")
        if not 0.0 < float(self.confidence) < 1.0:
            raise ValueError(f"confidence: expected a number in (0, 1), got {self.confidence!r}")
        if self.cluster not in ("object", "grasp"):
            raise ValueError(f"cluster: expected 'object' or 'grasp', got {self.cluster!r}")
        if not (isinstance(self.motor_bins, int) and self.motor_bins >= 2):
            raise ValueError(f"motor_bins: expected an integer >= 2, got {self.motor_bins!r}")
        if not (isinstance(self.worst_k, int) and self.worst_k >= 1):
            raise ValueError(f"worst_k: expected an integer >= 1, got {self.worst_k!r}")
        if not (isinstance(self.dpi, int) and 30 <= self.dpi <= 600):
            raise ValueError(f"dpi: expected an integer in [30, 600], got {self.dpi!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---- helpers --------------------------------------------------------------------------------


def _named(estimators: Mapping[str, Estimator] | Sequence[Estimator]) -> dict[str, Estimator]:
    if isinstance(estimators, Mapping):
        items = list(estimators.items())
    else:
        items = [(getattr(e, "name", type(e).__name__), e) for e in estimators]
    out: dict[str, Estimator] = {}
    for name, est in items:
        if not isinstance(est, Estimator):
            raise TypeError(f"estimator {name!r}: expected an Estimator, got {type(est).__name__}")
        key, k = str(name), 2
        while key in out:  # two runs of the same name: keep both, numbered
            key, k = f"{name} #{k}", k + 1
        out[key] = est
    if not out:
        raise ValueError("evaluate needs at least one estimator")
    return out


def check_hand(name: str, est: Estimator, dataset: Dataset) -> None:
    """An estimator for another hand (fingers, joints) is an error naming both."""
    h, d = est.hand, dataset.hand
    if h.finger_names != d.finger_names or h.n_joints != d.n_joints:
        raise ValueError(
            f"estimator {name!r} is for hand {h.name!r} (fingers {list(h.finger_names)}, "
            f"{h.n_joints} joints), the dataset {dataset.source} has hand {d.name!r} (fingers "
            f"{list(d.finger_names)}, {d.n_joints} joints)"
        )


def predict_with_std(est: Estimator, batch: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """One prediction of ``est`` on ``batch`` and its standard deviation, from one call.

    Returns:
        ``q (N, T, F, J)`` rad and its std ``(N, T, F, J)`` rad, both float64, or None for an
        estimator without ``predict_with_std`` or one that returns no std (a network with
        neither a variance head, an ensemble nor a calibration).
    """
    if hasattr(est, "predict_with_std"):
        q, std = est.predict_with_std(batch)
        return np.asarray(q, dtype=np.float64), (
            None if std is None else np.asarray(std, dtype=np.float64)
        )
    return np.asarray(est.predict(batch), dtype=np.float64), None


def std_info(est: Estimator) -> dict[str, Any]:
    """What ``metrics["uncertainty"]`` records of where an estimator's std comes from:
    ``std_source`` (a network's: ``"head"``, ``"spread"``, ``"total"``, ...; None when it
    does not say), ``calibrated`` (a fitted scale is applied; None when it does not say) and
    ``std_nu`` (the calibration's tail shape, :attr:`Calibration.nu`; None: Gaussian)."""
    cal = getattr(est, "calibration", _NOT_SAID)
    return {
        "std_source": getattr(est, "std_source", None),
        "calibrated": None if cal is _NOT_SAID else cal is not None,
        "std_nu": getattr(cal, "nu", None),
    }


_NOT_SAID = object()


def _grasp_ids(
    dataset: Dataset, grasps: Sequence[str] | None, example_grasp: str | None = None
) -> list[str]:
    ids = list(grasps) if grasps is not None else dataset.grasp_ids
    if not ids:
        raise ValueError("no grasps to evaluate")
    if len(set(ids)) != len(ids):
        raise ValueError("grasp ids to evaluate must be unique")
    if example_grasp is not None and example_grasp not in ids:  # before any work, figures or not
        raise ValueError(
            f"example_grasp {example_grasp!r} is not among the {len(ids)} evaluated grasps "
            f"(e.g. {ids[:3]})"
        )
    return ids


def _kinds(names: list[str], recorded: Mapping[str, str], given: Mapping[str, str] | None):
    given = dict(given or {})
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise ValueError(f"kinds given for unknown estimators {unknown}; estimators: {names}")
    out = {n: given.get(n) or recorded.get(n) or "other" for n in names}
    bad = {n: k for n, k in out.items() if k not in KINDS}
    if bad:
        raise ValueError(f"unknown estimator kinds {bad}; expected one of {list(KINDS)}")
    return out


def _dataset_info(dataset: Dataset, ids: list[str], grasps, batch, provenance) -> dict[str, Any]:
    hand = dataset.hand
    mask = batch.mask
    objects = sorted(set(batch.objects))
    return {
        "source": dataset.source,
        "hand": hand.name,
        "fingers": list(hand.finger_names),
        "n_grasps": len(ids),
        "n_grasps_in_dataset": len(dataset.grasp_ids),
        "grasp_selection": "given grasp ids" if grasps is not None else "all grasps",
        "n_objects": len(objects),
        "objects": objects,
        "n_samples": int(batch.lengths.sum()),
        "n_observed": int(mask.sum()),
        "observed_fraction": float(
            mask.sum() / (batch.lengths.sum() * hand.n_fingers * hand.n_joints)
        ),
        "sensor_rate_hz": dataset.metadata.sensor_rate_hz,
        "ground_truth_rate_hz": dataset.metadata.ground_truth_rate_hz,
        "provenance": dataset.metadata.provenance,
        "split": dict(provenance or {}),
        "grasps": list(ids),
    }


# ---- the evaluation -------------------------------------------------------------------------


def evaluate(
    estimators: Mapping[str, Estimator] | Sequence[Estimator],
    dataset: Dataset,
    grasps: Sequence[str] | None = None,
    out_dir: str | Path | None = None,
    config: EvaluationConfig | None = None,
    kinds: Mapping[str, str] | None = None,
    provenance: Mapping[str, Any] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Compare estimators on the same grasps; optionally write metrics, figures and report.

    Args:
        estimators: name -> estimator, or a list (named by ``Estimator.name``; duplicates get
            `` #2``...). Each ``predict(batch)`` must return (N, T, F, J) rad, finite wherever
            ground truth exists.
        dataset: the data with ground truth (``q_*`` columns).
        grasps: grasp ids to evaluate (e.g. the test split); default every grasp.
        out_dir: where to write ``metrics.json``, ``per_grasp.csv``, ``report.md``,
            ``report.html`` and ``figures/``; None computes and returns the metrics only.
        config: :class:`EvaluationConfig` (default settings if None).
        kinds: name -> kind override (one of :data:`gripstate.estimators.base.KINDS`);
            default each estimator's recorded ``kind``.
        provenance: extra facts stored under ``metrics["dataset"]["split"]`` (e.g. the split
            file and how the grasps were chosen).
        progress: show a rich progress bar on stderr.
    Returns:
        the metrics dictionary written as ``metrics.json`` (schema in docs/evaluation.md).
    Raises:
        ValueError: no estimator, a hand mismatch, unknown grasp ids, predictions of the wrong
            shape or NaN where ground truth exists.
    """
    named = _named(estimators)
    for name, est in named.items():
        check_hand(name, est, dataset)
    ids = _grasp_ids(dataset, grasps, (config or EvaluationConfig()).example_grasp)
    batch = dataset.batch(ids)
    preds, stds, seconds = {}, {}, {}
    with Ticker(len(named), progress, "predict") as bar:
        for name, est in named.items():
            bar.tick(name)
            t0 = time.perf_counter()
            preds[name], stds[name] = predict_with_std(est, batch)
            seconds[name] = time.perf_counter() - t0
    return evaluate_predictions(
        preds,
        dataset,
        grasps,
        out_dir,
        config,
        kinds=_kinds(list(named), {n: e.kind for n, e in named.items()}, kinds),
        descriptions={n: e.describe() for n, e in named.items()},
        provenance=provenance,
        progress=progress,
        predict_seconds=seconds,
        stds=stds,
        std_infos={n: std_info(e) for n, e in named.items() if stds[n] is not None},
    )


def evaluate_predictions(
    predictions: Mapping[str, np.ndarray],
    dataset: Dataset,
    grasps: Sequence[str] | None = None,
    out_dir: str | Path | None = None,
    config: EvaluationConfig | None = None,
    kinds: Mapping[str, str] | None = None,
    descriptions: Mapping[str, Mapping[str, Any]] | None = None,
    folds: np.ndarray | None = None,
    protocol: Mapping[str, Any] | None = None,
    provenance: Mapping[str, Any] | None = None,
    progress: bool = False,
    predict_seconds: Mapping[str, float] | None = None,
    stds: Mapping[str, np.ndarray | None] | None = None,
    std_infos: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """:func:`evaluate` on predictions made elsewhere.

    Args:
        predictions: name -> (S, N, T, F, J) (one per seed) or (N, T, F, J) rad, on the grasps
            ``grasps`` in that order (``dataset.batch(grasps)``).
        kinds: name -> kind (one of :data:`gripstate.estimators.base.KINDS`); default
            ``"other"``.
        descriptions: name -> the estimator's description (stored in ``metrics.json``).
        folds: (S, N) fold of each grasp per seed (cross-validation), or None.
        protocol: how the predictions were made (single split or K folds, seeds), stored
            under ``metrics["protocol"]``.
        stds: name -> the standard deviation of that estimator's prediction, rad, the
            prediction's shape (or (N, T, F, J) for every seed); None or absent = no std.
            Those given get coverage and a reliability curve (``metrics["uncertainty"]``).
        std_infos: name -> facts stored with its coverage (see :func:`std_info`).
        Other arguments as :func:`evaluate`.
    """
    from gripstate.evaluation import results as R

    cfg = config or EvaluationConfig()
    names = list(predictions)
    if not names:
        raise ValueError("evaluate needs at least one estimator")
    kinds = _kinds(names, {}, kinds)
    ids = _grasp_ids(dataset, grasps, cfg.example_grasp)
    batch = dataset.batch(ids)
    if not batch.mask.any():
        raise ValueError(f"{dataset.source}: the evaluated grasps have no ground truth (q_*)")
    hand = dataset.hand
    joint_names = [j.name for j in hand.fingers[0].joints]
    joint_keys = [f"joint_{j}" for j in joint_names]
    edges = np.linspace(hand.motor_open, hand.motor_closed, cfg.motor_bins + 1)
    n_fig = len(FIGURES) if (cfg.figures and out_dir is not None) else 0
    t0 = time.perf_counter()
    with Ticker(len(names) + n_fig + 1, progress) as bar:
        bar.tick("errors")
        sc = R.score(predictions, batch, folds)
        proto = dict(protocol or {"kind": "single split", "folds": None, "seeds": sc.n_seeds})
        result: dict[str, Any] = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION}
        descs = {n: (descriptions or {}).get(n, {"name": n}) for n in names}
        for n in names:
            bar.tick(f"metrics {n}")
        result.update(
            R.metrics_dict(
                sc,
                kinds,
                descs,
                joint_keys,
                edges,
                cfg,
                _dataset_info(dataset, ids, grasps, batch, provenance),
                proto,
            )  # fmt: skip
        )
        for n, sec in (predict_seconds or {}).items():
            result["estimators"][n]["predict_seconds"] = sec
        result["uncertainty"] = R.uncertainty_metrics(batch, predictions, stds or {}, std_infos)
        result["findings"] = check_findings(result)
        result["paper_findings"] = check_findings(paper_metrics())
        result = R.clean(result)
        sensors = list(hand.fingers[0].sensors)
        # ---- grasp cycles (issue 12): per-phase errors and the cycle figure, in
        # gripstate.evaluation.phases; nothing happens on data without a phase column
        from gripstate.evaluation.phases import add_phase_results

        N = len(sc.batch)
        phase_figures = add_phase_results(
            result,
            dataset.frame,
            sc.batch,
            {n: (q[0] if np.ndim(q) == 5 else q) for n, q in predictions.items()},
            {n: e[:N] for n, e in sc.errors.items()},
            joint_keys,
            cfg,
            out_dir if (out_dir is not None and cfg.figures) else None,
            joint_labels=[f"joint {j}" for j in joint_names],
            sensor_labels=sensors,
        )
        # ---- end of the grasp-cycle hook
        if out_dir is not None:
            _write(
                Path(out_dir), result, sc, predictions, joint_names, sensors, cfg, bar.tick, t0,
                phase_figures,
            )  # fmt: skip
        bar.tick("done")
    return result


def _write(
    out: Path,
    result: dict[str, Any],
    sc: Any,
    predictions: Mapping[str, np.ndarray],
    joint_names: list[str],
    sensors: list[str],
    cfg: EvaluationConfig,
    tick: Callable[[str], None],
    t0: float,
    extra_figures: Mapping[str, tuple[str, str]] | None = None,
) -> None:
    from gripstate.evaluation import figure_set as FS
    from gripstate.evaluation import results as R
    from gripstate.evaluation.output import write_evaluation

    out.mkdir(parents=True, exist_ok=True)
    figures: dict[str, tuple[str, str]] = {}
    if cfg.figures:
        N = len(sc.batch)
        first = {n: (q[0] if np.ndim(q) == 5 else q) for n, q in predictions.items()}
        example, worst = FS.pick_example(
            sc.batch, {n: e[:N] for n, e in sc.errors.items()}, cfg.example_grasp
        )
        result["example_grasp"] = sc.batch.grasps[example]
        result["worst_grasp"] = sc.batch.grasps[worst]
        hand_joints = [f"joint {j}" for j in joint_names]
        figures = FS.draw_figures(
            out, sc.names, sc.batch, first, sc.errors, sc.ends, result, hand_joints, sensors,
            example, worst, cfg, lambda: tick("figures"),
        )  # fmt: skip
        figures.update(FS.draw_reliability(out, result, cfg))
    figures.update(extra_figures or {})  # e.g. the grasp-cycle figure
    result["figures"] = {k: v[0] for k, v in figures.items()}
    result["seconds"] = time.perf_counter() - t0
    write_evaluation(out, result, R.grasp_table(sc, joint_names), figures, cfg.embed_figures)
