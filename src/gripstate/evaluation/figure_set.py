"""Which figures an evaluation draws, of which grasps and estimators, and drawing them.

The drawing primitives are in :mod:`gripstate.evaluation.figures`; this module chooses: the
example grasp (median error over estimators, or the one asked for), the worst grasp, and the
estimators drawn in Fig. 9. Figures of a cross-validated evaluation show seed 0's predictions
(each grasp predicted by the networks that held it out); the box plots pool every seed. The
reliability diagram (:func:`draw_reliability`) is drawn only when an estimator gives a std.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from gripstate.dataset.sequences import SequenceBatch
from gripstate.evaluation import metrics as M

__all__ = [
    "FIGURES",
    "RELIABILITY_FIGURE",
    "pick_example",
    "trajectory_names",
    "draw_figures",
    "draw_reliability",
]

# key -> (file name under figures/, caption); the report shows them in this order
FIGURES: dict[str, tuple[str, str]] = {
    "boxplot_whole_motion": (
        "fig6_boxplot_whole_motion.png",
        "Fig. 6: error per joint over the whole closing motion (box: quartiles, line: median, "
        "diamond: mean, whiskers: 1.5 IQR)",
    ),
    "boxplot_end_state": (
        "fig7_boxplot_end_state.png",
        "Fig. 7: error per joint at the end state of each finger",
    ),
    "error_vs_motor": (
        "fig8_error_vs_motor.png",
        "Fig. 8: error against motor position g, binned (solid mean, dashed median)",
    ),
    "example_grasp": ("fig9_example_grasp.png", "Fig. 9: one grasp"),
    "error_over_time": ("error_over_time_example.png", "Error over time, same grasp"),
    "error_over_time_worst": ("error_over_time_worst.png", "Error over time, worst grasp"),
    "errors_per_object": ("errors_per_object.png", "Mean error per object (whole motion)"),
}

#: (file name under figures/, caption) of the reliability diagram; not in :data:`FIGURES`,
#: which every evaluation draws: this one needs an estimator with a std
RELIABILITY_FIGURE = (
    "reliability.png",
    "Reliability of the predicted standard deviations: observed coverage of the central "
    "intervals qhat +- z std (Gaussian, or the Student-t of the estimator's calibrated tail "
    "shape) against their nominal probability, pooled over joints "
    "and evaluated grasps (every seed); the dashed diagonal is a calibrated std, the band "
    "+-5 points",
)


def pick_example(
    batch: SequenceBatch, errs: dict[str, np.ndarray], requested: str | None
) -> tuple[int, int]:
    """(example grasp index, worst grasp index)."""
    per = []
    for e in errs.values():
        s, c = M.grasp_sums(e)
        with np.errstate(invalid="ignore", divide="ignore"):
            per.append(s.sum(1) / c.sum(1))
    score = np.nanmean(np.stack(per), axis=0) if per else np.zeros(len(batch))
    score = np.where(np.isfinite(score), score, np.nan)
    finite = np.flatnonzero(np.isfinite(score))
    if finite.size == 0:
        return 0, 0
    ranked = finite[np.argsort(score[finite], kind="stable")]
    worst = int(ranked[-1])
    if requested is not None:
        if requested not in batch.grasps:
            raise ValueError(
                f"example_grasp {requested!r} is not among the evaluated grasps "
                f"(e.g. {batch.grasps[:3]})"
            )
        return batch.grasps.index(requested), worst
    return int(ranked[(ranked.size - 1) // 2]), worst


def trajectory_names(names: list[str], result: dict[str, Any], cfg: Any) -> list[str]:
    if cfg.trajectory_estimators is not None:
        unknown = [n for n in cfg.trajectory_estimators if n not in names]
        if unknown:
            raise ValueError(f"trajectory_estimators: unknown {unknown}; estimators: {names}")
        return list(cfg.trajectory_estimators)
    if len(names) <= 3:
        return list(names)
    est = result["estimators"]

    def overall(n: str) -> float:
        v = est[n]["whole_motion"]["overall"]
        return math.inf if v is None else v

    ranked = sorted(names, key=overall)
    pick = [ranked[0]]
    pick += [n for n in names if est[n]["kind"] == "analytical" and n not in pick][:1]
    pick += [n for n in ranked if n not in pick][: 3 - len(pick)]
    return [n for n in names if n in pick]


def draw_figures(
    out_dir: Path,
    names: list[str],
    batch: SequenceBatch,
    preds: dict[str, np.ndarray],
    errs: dict[str, np.ndarray],
    ends: dict[str, np.ndarray],
    result: dict[str, Any],
    joint_labels: list[str],
    sensor_labels: list[str],
    example: int,
    worst: int,
    cfg: Any,
    tick,
) -> dict[str, tuple[str, str]]:
    from gripstate.evaluation import figures as FIG

    fig_dir = out_dir / "figures"
    J = len(joint_labels)
    done: dict[str, tuple[str, str]] = {}

    def rel(key: str) -> Path:
        return fig_dir / FIGURES[key][0]

    def add(key: str, caption: str | None = None) -> None:
        done[key] = (f"figures/{FIGURES[key][0]}", caption or FIGURES[key][1])
        tick()

    FIG.error_boxplots(
        {n: errs[n].reshape(-1, J) for n in names},
        joint_labels,
        rel("boxplot_whole_motion"),
        "Error per joint, whole closing motion",
        dpi=cfg.dpi,
    )
    add("boxplot_whole_motion")
    FIG.error_boxplots(
        {n: ends[n].reshape(-1, J) for n in names},
        joint_labels,
        rel("boxplot_end_state"),
        "Error per joint, end state",
        dpi=cfg.dpi,
    )
    add("boxplot_end_state")
    FIG.error_vs_motor(
        {n: result["estimators"][n]["by_motor_position"] for n in names},
        joint_labels,
        rel("error_vs_motor"),
        dpi=cfg.dpi,
    )
    add("error_vs_motor")
    for key, i in (("example", example), ("worst", worst)):
        L = int(batch.lengths[i])
        t = batch.t[i, :L]
        label = f"grasp {batch.grasps[i]} ({batch.objects[i]})"
        if key == "example":
            truth = np.where(batch.mask[i, :L], batch.q[i, :L], np.nan)
            drawn = trajectory_names(names, result, cfg)
            FIG.grasp_trajectories(
                t,
                truth,
                {n: preds[n][i, :L] for n in drawn},
                batch.c[i, :L],
                batch.fingers,
                joint_labels,
                sensor_labels,
                rel("example_grasp"),
                f"Joint angles and contacts, {label}",
                dpi=cfg.dpi,
            )
            add(
                "example_grasp",
                f"Fig. 9: joint angles of {label}: truth solid (pale), "
                f"{', '.join(drawn)} dashed/dotted as in the legend; its contact readings "
                "below, with the analytical model's contact threshold",
            )
            FIG.error_over_time(
                t,
                {n: errs[n][i, :L] for n in names},
                batch.fingers,
                joint_labels,
                rel("error_over_time"),
                f"Absolute error over time, {label}",
                dpi=cfg.dpi,
            )
            add("error_over_time", f"Absolute error over time, {label}")
        else:
            FIG.error_over_time(
                t,
                {n: errs[n][i, :L] for n in names},
                batch.fingers,
                joint_labels,
                rel("error_over_time_worst"),
                f"Absolute error over time, worst grasp: {label}",
                dpi=cfg.dpi,
            )
            add(
                "error_over_time_worst",
                f"Absolute error over time of the grasp with the "
                f"largest mean error over all estimators: {label}",
            )
    FIG.object_errors(
        {
            n: {
                o: d["whole_motion"]["overall"]
                for o, d in result["estimators"][n]["per_object"].items()
            }
            for n in names
        },
        rel("errors_per_object"),
        dpi=cfg.dpi,
    )
    add("errors_per_object")
    return {k: done[k] for k in FIGURES if k in done}


def draw_reliability(out_dir: Path, result: dict[str, Any], cfg: Any) -> dict[str, tuple[str, str]]:
    """The reliability diagram of every estimator in ``result["uncertainty"]``, one line each.

    Returns:
        ``{"reliability": (relative PNG path, caption)}``, or ``{}`` (nothing drawn) when no
        estimator gives a std.
    """
    from gripstate.evaluation.calibration import plot_reliability

    unc = (result.get("uncertainty") or {}).get("estimators") or {}
    curves = {n: u["reliability"] for n, u in unc.items() if u.get("reliability")}
    if not curves:
        return {}
    name, caption = RELIABILITY_FIGURE
    plot_reliability(
        curves, out_dir / "figures" / name, "Reliability of the predicted std", dpi=cfg.dpi
    )
    return {"reliability": (f"figures/{name}", caption)}
