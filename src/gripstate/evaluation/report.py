"""The evaluation report's content: what it says, built from ``metrics.json``.

:func:`build_report` turns the metrics dictionary and the figure files into a
:class:`~gripstate.evaluation.markup.Document` -- setup, data, the protocol (single split or
cross-validation, with the per-fold table), the Table II of this run beside the paper's,
the coverage of the predicted standard deviations (estimators that give one), statistics, per
finger and per object, the five findings with their numbers, the figures, the worst grasps.
Rendering it (Markdown, HTML) is :mod:`gripstate.evaluation.markup`'s job.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from gripstate.evaluation.markup import (
    STATUS_MARK,
    Document,
    to_html,
    to_markdown,
    write_report,
)
from gripstate.evaluation.paper import PAPER_ESTIMATOR_LABELS, PAPER_TABLE_II

__all__ = [
    "Document",
    "build_report",
    "summary_markdown",
    "write_report",
    "to_markdown",
    "to_html",
]

PARTS = (("whole_motion", "Whole closing motion"), ("end_state", "End state"))


# ---- content --------------------------------------------------------------------------------


def _r(x: Any, nd: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{nd}f}"


def _deg(x: Any, nd: int = 2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{math.degrees(x):.{nd}f}"


def _table_ii(doc: Document, metrics: Mapping[str, Any], unit: str) -> None:
    joints = metrics["joints"]
    conv = _r if unit == "rad" else _deg
    rows = []
    for part, label in PARTS:
        rows.append([f"**{label}**"] + [""] * (len(joints) + 1))
        for name, e in metrics["estimators"].items():
            best = _best(metrics, part)
            cells = []
            for key in [*joints, "overall"]:
                cell = conv(e[part][key])
                cells.append(f"**{cell}**" if best.get(key) == name else cell)
            rows.append([name] + cells)
    header = ["", *(j.replace("_", " ").capitalize() for j in joints), "Overall"]
    doc.table(header, rows, f"Mean absolute joint error ({unit}); best of each column in bold")


def _best(metrics: Mapping[str, Any], part: str) -> dict[str, str]:
    out = {}
    for key in [*metrics["joints"], "overall"]:
        vals = {
            n: e[part][key]
            for n, e in metrics["estimators"].items()
            if e[part][key] is not None and e[part][key] == e[part][key]
        }
        if len(vals) > 1:
            out[key] = min(vals, key=lambda n: vals[n])
    return out


def _paper_table(doc: Document, metrics: Mapping[str, Any]) -> None:
    joints = metrics["joints"]
    if list(joints) != ["joint_1", "joint_2", "joint_3"]:
        doc.p("The paper's Table II is for three joints per finger; this hand differs.")
        return
    rows = []
    for part, label in PARTS:
        rows.append([f"**{label}**"] + [""] * 9)
        kinds_here = {e["kind"]: n for n, e in metrics["estimators"].items()}
        for name, e in metrics["estimators"].items():
            paper = PAPER_TABLE_II.get(e["kind"], {}).get(part)
            ours = [_r(e[part][k]) for k in [*joints, "overall"]]
            theirs = [_r(paper[k]) for k in [*joints, "overall"]] if paper else ["--"] * 4
            rows.append([name] + ours + [PAPER_ESTIMATOR_LABELS.get(e["kind"], "--")] + theirs)
        for kind, parts in PAPER_TABLE_II.items():
            if kind not in kinds_here:
                paper = parts[part]
                rows.append(
                    ["(not evaluated)"]
                    + ["--"] * 4
                    + [PAPER_ESTIMATOR_LABELS[kind]]
                    + [_r(paper[k]) for k in [*joints, "overall"]]
                )
    header = ["ours", "J1", "J2", "J3", "overall", "paper", "J1", "J2", "J3", "overall"]
    doc.table(header, rows, "This run beside the paper's Table II (rad), matched by kind")


def _stats_table(doc: Document, metrics: Mapping[str, Any], part: str, label: str) -> None:
    conf = metrics.get("config", {}).get("confidence", 0.95)
    rows = []
    for name, e in metrics["estimators"].items():
        for key in [*metrics["joints"], "overall"]:
            s = e["stats"][part][key]
            rows.append(
                [
                    name,
                    key.replace("_", " "),
                    f"{_r(s['mean'])} [{_r(s['ci'][0])}, {_r(s['ci'][1])}]",
                    f"{_deg(s['mean'])} [{_deg(s['ci'][0])}, {_deg(s['ci'][1])}]",
                    _r(s["median"]),
                    f"{_r(s['q25'])} - {_r(s['q75'])}",
                    _r(s["max"]),
                    s["n_grasps"],
                    s["n"],
                ]
            )
    header = [
        "estimator",
        "joint",
        f"mean [{conf:.0%} CI] (rad)",
        f"mean [{conf:.0%} CI] (deg)",
        "median (rad)",
        "IQR (rad)",
        "max (rad)",
        "grasps",
        "errors",
    ]
    doc.table(header, rows, f"{label}: statistics (CI: BCa bootstrap over {_unit(metrics)})")


def _per_finger_table(doc: Document, metrics: Mapping[str, Any]) -> None:
    names = list(metrics["estimators"])
    fingers = metrics["dataset"]["fingers"]
    header = ["estimator"] + [f"{f} whole" for f in fingers] + [f"{f} end" for f in fingers]
    rows = []
    for n in names:
        pf = metrics["estimators"][n]["per_finger"]
        rows.append(
            [n]
            + [_r(pf[f]["whole_motion"]["overall"]) for f in fingers]
            + [_r(pf[f]["end_state"]["overall"]) for f in fingers]
        )
    doc.table(header, rows, "Per finger: overall mean absolute error (rad)")


def _per_object_table(doc: Document, metrics: Mapping[str, Any]) -> None:
    names = list(metrics["estimators"])
    objects = sorted(
        {o for e in metrics["estimators"].values() for o in e["per_object"]},
        key=lambda o: (
            -max(
                metrics["estimators"][n]["per_object"]
                .get(o, {})
                .get("whole_motion", {})
                .get("overall", 0.0)
                or 0.0
                for n in names
            )
        ),
    )
    rows = []
    for o in objects:
        row: list[Any] = [o]
        n_grasps = 0
        for n in names:
            d = metrics["estimators"][n]["per_object"].get(o)
            if d is None:
                row += ["--", "--"]
                continue
            n_grasps = d["n_grasps"]
            row += [_r(d["whole_motion"]["overall"]), _r(d["end_state"]["overall"])]
        rows.append([row[0], n_grasps, *row[1:]])
    header = ["object", "grasps"]
    for n in names:
        header += [f"{n} whole", f"{n} end"]
    doc.table(header, rows, "Per object: overall mean absolute error (rad), worst first")


def _worst_table(doc: Document, metrics: Mapping[str, Any]) -> None:
    rows = []
    for n, e in metrics["estimators"].items():
        for w in e["worst_grasps"]:
            rows.append(
                [
                    n,
                    w["grasp"],
                    w["object"],
                    _r(w["whole_motion"]),
                    _r(w["end_state"]),
                    w["worst_finger"],
                    _r(w["worst_finger_error"]),
                ]
            )
    header = [
        "estimator",
        "grasp",
        "object",
        "whole (rad)",
        "end (rad)",
        "worst finger",
        "its whole (rad)",
    ]
    doc.table(header, rows, "Worst grasps of each estimator (by whole-motion overall error)")


def _ci(ci: Any, nd: int = 3) -> str:
    if not ci or any(v is None for v in ci):
        return "n/a"
    return f"[{ci[0]:+.{nd}f}, {ci[1]:+.{nd}f}]"


def _comparison_table(doc: Document, metrics: Mapping[str, Any]) -> None:
    comps = metrics.get("comparisons") or {}
    rows = []
    names = list(metrics["estimators"])
    for part, label in PARTS:
        for c in comps.get(part, []):
            if names.index(c["a"]) < names.index(c["b"]):
                lo, hi = c["ci"]
                clear = lo is not None and hi is not None and (hi < 0 or lo > 0)
                d = c["difference"]
                rows.append(
                    [
                        label,
                        f"{c['a']} - {c['b']}",
                        "n/a" if d is None else f"{d:+.4f}",
                        _ci(c["ci"], 4),
                        "yes" if clear else "no",
                    ]
                )
    if rows:
        conf = metrics.get("config", {}).get("confidence", 0.95)
        doc.table(
            ["part", "difference", "mean (rad)", f"{conf:.0%} CI (rad)", "CI excludes 0"],
            rows,
            f"Paired differences of overall error (the same {_unit(metrics)} resampled for both)",
        )


def _unit(metrics: Mapping[str, Any]) -> str:
    return "objects" if metrics.get("config", {}).get("cluster", "object") == "object" else "grasps"


def _headline_table(doc: Document, metrics: Mapping[str, Any]) -> None:
    conf = metrics.get("config", {}).get("confidence", 0.95)
    seeds = (metrics.get("protocol") or {}).get("seeds") or 1
    rows = []
    for name, e in metrics["estimators"].items():
        row = [name, e["kind"]]
        for part, _ in PARTS:
            st = e["stats"][part]["overall"]
            row.append(f"{_r(st['mean'])} {_ci(st['ci'])}")
            if seeds > 1:
                sp = e.get("seeds", {}).get(part, {}).get("overall", {})
                row.append(f"{_r(sp.get('std'))} ({_r(sp.get('min'))}-{_r(sp.get('max'))})")
        rows.append(row)
    header = ["estimator", "kind", f"whole motion, mean [{conf:.0%} CI]"]
    if seeds > 1:
        header.append("whole: sd over seeds (range)")
    header.append(f"end state, mean [{conf:.0%} CI]")
    if seeds > 1:
        header.append("end: sd over seeds (range)")
    doc.table(
        header,
        rows,
        f"Overall mean absolute error (rad), BCa bootstrap intervals over {_unit(metrics)}",
    )


def _pct(x: Any, nd: int = 1) -> str:
    """A fraction in [0, 1] as percent; ``n/a`` for None or NaN."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{100 * x:.{nd}f} %"


#: how far (percentage points) an observed coverage may lie from nominal and count as met
COVERAGE_TOLERANCE = 5.0


def _uncertainty(doc: Document, metrics: Mapping[str, Any]) -> None:
    """Coverage of the nominal intervals, pooled and per joint; nothing when no estimator
    gives a standard deviation."""
    from gripstate.evaluation.calibration import coverage_table

    unc = metrics.get("uncertainty") or {}
    est = unc.get("estimators") or {}
    if not est:
        return
    levels = unc.get("levels") or []
    protocol = metrics.get("protocol") or {}
    pooled_over = (
        "every fold's held-out grasps and every seed"
        if protocol.get("folds")
        else "the evaluated grasps"
    )
    doc.h(3, "Uncertainty: coverage of the predicted standard deviation")
    doc.p(
        "For each estimator that gives a per-joint standard deviation, the share of observed "
        "true angles inside its central Gaussian interval qhat +- z std of nominal probability "
        "p (z = 1 for 68.27 %, 1.96 for 95 %; the Student-t interval of the same std where the "
        "calibration names a tail shape, nu, shown with the source), pooled over joints and "
        f"{pooled_over}. A calibrated std covers what it claims; below nominal it is "
        f"overconfident, above it too cautious. Within +-{COVERAGE_TOLERANCE:g} points of "
        "nominal counts as calibrated here. Estimators without a std are not listed."
    )
    rows = []
    for name, u in est.items():
        cov = u["coverage"]
        within = [
            c is not None and abs(100 * (c - p)) <= COVERAGE_TOLERANCE
            for p, c in zip(levels, cov["pooled"], strict=True)
        ]
        source = u.get("std_source") or "--"
        if u.get("calibrated") is not None:
            source += ", calibrated" if u["calibrated"] else ", not calibrated"
        if u.get("std_nu") is not None:
            source += f", t nu={u['std_nu']:g}"
        rows.append(
            [
                name,
                source,
                f"{u['n_samples']} of {u['n_observed']}",
                _r(u.get("mean_std"), 4),
                *(_pct(c) for c in cov["pooled"]),
                "yes" if all(within) else "no",
            ]
        )
    header = [
        "estimator",
        "std source",
        "samples (with std, of observed)",
        "mean std (rad)",
        *(f"{_pct(p)} interval" for p in levels),
        f"all within +-{COVERAGE_TOLERANCE:g} points",
    ]
    doc.table(header, rows, "Observed coverage of the nominal intervals, pooled over joints")
    fingers = metrics["dataset"]["fingers"]
    joints = [j.replace("_", " ") for j in metrics["joints"]]
    labels = [f"{f} {j}" for f in fingers for j in joints]
    tables = {n: coverage_table(u["coverage"], labels) for n, u in est.items()}
    keys = [f"cov{round(100 * p)}" for p in levels]
    per_rows = []
    for i, label in enumerate([*labels, "pooled"]):
        row: list[Any] = [label]
        for t in tables.values():
            row += [_pct(t[i][k] / 100) for k in keys]
        per_rows.append(row)
    per_header = ["finger, joint"]
    for n in tables:
        per_header += [f"{n} {_pct(p, 0)}" for p in levels]
    doc.table(per_header, per_rows, "Observed coverage per joint (nominal in the header)")


def _protocol(doc: Document, metrics: Mapping[str, Any]) -> None:
    p = metrics.get("protocol") or {}
    doc.h(2, "Protocol")
    if p.get("folds"):
        doc.p(
            f"Cross-validated: {p['folds']} folds of whole "
            f"{'objects' if p.get('by_object') else 'grasps'}, {p.get('seeds', 1)} training "
            f"seed(s). Every trainable estimator was trained on each fold's training grasps "
            f"(its validation grasps inside them) and scored on the fold's held-out grasps, so "
            f"every grasp is a test grasp exactly once per seed. Means pool every seed; "
            f"intervals resample whole {_unit(metrics)} (a grasp's copies under all seeds "
            f"together)."
        )
    else:
        doc.p(
            f"Single split: the {metrics['dataset']['n_grasps']} evaluated grasps, "
            f"{p.get('seeds', 1)} training seed."
        )
    rows = []
    for f in metrics.get("folds") or []:
        rows.append(
            [
                f["seed"],
                f["fold"],
                f["estimator"],
                f["n_grasps"],
                len(f["objects"]),
                _r(f["whole_motion"]["overall"]),
                _r(f["end_state"]["overall"]),
            ]
        )
    if rows:
        doc.table(
            ["seed", "fold", "estimator", "grasps", "objects", "whole (rad)", "end (rad)"],
            rows,
            "Per fold: overall mean absolute error on the fold's held-out grasps",
        )


def _findings(doc: Document, metrics: Mapping[str, Any]) -> None:
    paper = {f["id"]: f for f in metrics.get("paper_findings", [])}
    for f in metrics["findings"]:
        doc.h(3, f"({f['id']}) {f['claim']}")
        line = f"**{STATUS_MARK[f['status']]}** on this data: {f['summary']}."
        if f["id"] in paper:
            pf = paper[f["id"]]
            counted = [c for c in pf["checks"] if c.get("counted", True)]
            if counted:
                agree = sum(c["means_agree"] for c in counted)
                line += (
                    f" The paper's own Table II gives means only (no intervals, so "
                    f"{pf['status']} under this rule); its means point its way in {agree} of "
                    f"{len(counted)} checks."
                )
        doc.p(line)
        if f["checks"]:
            doc.bullets([_check_line(c) for c in f["checks"]])


def _check_line(c: Mapping[str, Any]) -> str:
    line = f"{c['verdict']}: " + c["text"]
    if not c.get("counted", True):
        line = "(not counted, not one of the paper's approaches) " + line
    return line


def _setup(doc: Document, metrics: Mapping[str, Any]) -> None:
    ds = metrics["dataset"]
    doc.h(2, "Setup")
    items = []
    for name, e in metrics["estimators"].items():
        items.append(f"**{name}** (kind `{e['kind']}`): {_describe(e.get('description', {}))}")
    doc.p("Estimators, each through the common `Estimator.predict` interface on the same grasps:")
    doc.bullets(items)
    cfg = metrics.get("config", {})
    doc.p(
        f"Errors are absolute joint-angle errors |q_pred - q_true| wherever ground truth exists "
        f"(missing or occluded samples and padding are excluded). **Whole motion**: every "
        f"observed sample of every finger pooled. **End state**: the last sample with ground "
        f"truth of each finger of each grasp. Overall = all joints pooled. Confidence "
        f"intervals: BCa bootstrap (scipy.stats.bootstrap) over whole {_unit(metrics)}, "
        f"{cfg.get('n_bootstrap')} resamples, seed {cfg.get('seed')}; paired for differences."
    )
    v = metrics.get("versions", {})
    doc.p("Versions: " + ", ".join(f"{k} {val}" for k, val in v.items()) + ".")
    doc.h(2, "Data")
    doc.bullets(
        [
            f"dataset: `{ds['source']}` (hand `{ds['hand']}`, fingers {', '.join(ds['fingers'])})",
            f"grasps evaluated: {ds['n_grasps']} of {ds['n_grasps_in_dataset']} "
            f"({ds['grasp_selection']}); objects: {ds['n_objects']}",
            f"samples: {ds['n_samples']}; ground-truth values: {ds['n_observed']} "
            f"({ds['observed_fraction']:.1%} of finger-joint samples)",
            f"sensor rate: {_hz(ds['sensor_rate_hz'])}; ground-truth rate: "
            f"{_hz(ds['ground_truth_rate_hz'])}",
            "split: `" + _short(ds.get("split") or {"note": "not recorded"}) + "`",
            "provenance: `" + _short(ds.get("provenance", {})) + "`",
        ]
    )


def _hz(x: Any) -> str:
    return "unknown" if x is None else f"{x:g} Hz"


def _describe(desc: Mapping[str, Any], limit: int = 14) -> str:
    """Scalar settings of an estimator's description (one level of nesting), as ``k=v``."""

    def show(v: Any) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    flat: list[str] = []
    for k, v in desc.items():
        if k in ("name", "kind"):
            continue
        if isinstance(v, Mapping):
            flat += [
                f"{k}.{kk}={show(vv)}" for kk, vv in v.items() if isinstance(vv, str | int | float)
            ]
        elif isinstance(v, str | int | float | bool) or v is None:
            flat.append(f"{k}={show(v)}")
    more = f" (+{len(flat) - limit} more in metrics.json)" if len(flat) > limit else ""
    return ("`" + ", ".join(flat[:limit]) + "`" + more) if flat else "(no settings)"


def _short(obj: Any, limit: int = 400) -> str:
    text = json.dumps(obj, default=str)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def build_report(
    metrics: Mapping[str, Any], figures: Mapping[str, tuple[str, str]] | None = None
) -> Document:
    """The report of an evaluation.

    Args:
        metrics: the ``metrics.json`` dictionary made by :func:`gripstate.evaluation.evaluate`.
        figures: key -> (relative PNG path, caption), in display order.
    """
    doc = Document()
    doc.h(1, metrics.get("config", {}).get("title") or "gripstate evaluation")
    doc.p(
        "Joint-state estimation of an underactuated hand, evaluated as in the seed paper "
        "(Table II, Fig. 6-9). Numbers in radians unless marked; degrees beside."
    )
    _setup(doc, metrics)
    _protocol(doc, metrics)

    doc.h(2, "Results")
    _headline_table(doc, metrics)
    doc.h(3, "Table II")
    _table_ii(doc, metrics, "rad")
    _table_ii(doc, metrics, "deg")
    _paper_table(doc, metrics)
    doc.p(
        "The paper's numbers come from 60 real grasps of 20 objects (20 % test split) with "
        "AprilTag ground truth; differences in data (simulation vs hardware), sensors and split "
        "size mean the two columns compare orderings and magnitudes, not equal values."
    )

    if metrics.get("phases"):  # grasp cycles (gripstate.evaluation.phases, issue 12)
        from gripstate.evaluation.phases import phase_section

        phase_section(doc, metrics["phases"])

    _uncertainty(doc, metrics)

    doc.h(2, "Findings of the paper, checked on this data")
    doc.p(
        "One rule for every check: it **holds** when the confidence interval of the difference "
        "excludes 0 in the paper's direction, **fails** when it excludes 0 the other way, and is "
        "**inconclusive** otherwise. A finding holds when every counted check holds, fails when "
        "any fails, is inconclusive otherwise, and is not tested when the estimators it needs "
        "were not evaluated."
    )
    _findings(doc, metrics)

    doc.h(2, "Figures")
    for rel, caption in (figures or {}).values():
        doc.image(rel, caption)

    doc.h(2, "Statistics")
    for part, label in PARTS:
        _stats_table(doc, metrics, part, label)
    _comparison_table(doc, metrics)
    _per_finger_table(doc, metrics)
    doc.h(2, "Where the estimators fail worst")
    _worst_table(doc, metrics)
    _per_object_table(doc, metrics)
    doc.p(
        "All numbers above are in `metrics.json` beside this report (schema in "
        "docs/evaluation.md); per-grasp errors in `per_grasp.csv`."
    )
    return doc


def summary_markdown(metrics: Mapping[str, Any]) -> str:
    """Table II (rad), the paper's beside it, and one line per finding: for a README."""
    doc = Document()
    _table_ii(doc, metrics, "rad")
    _paper_table(doc, metrics)
    doc.bullets(
        [
            f"({f['id']}) {f['claim']} **{STATUS_MARK[f['status']]}**: {f['summary']}"
            for f in metrics["findings"]
        ]
    )
    return to_markdown(doc)
