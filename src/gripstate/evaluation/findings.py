"""The seed paper's five findings, checked on a metrics dictionary (``metrics.json``).

Each finding is a list of checks, each with the numbers behind it; a finding **holds** when
every check holds, **fails** when one does not, and is **not tested** when the estimators it
needs are absent (e.g. no analytical estimator was evaluated). Which estimator plays which role
comes from its ``kind`` (see :func:`infer_kind`): ``analytical``, ``equal-finger``,
``entire-hand``, ``learned`` (any other trained model), ``openloop`` or ``other``.

1. The learned models beat the analytical one (every learned vs every analytical estimator,
   overall MAE, whole motion and end state).
2. The entire hand beats equal fingers (every entire-hand vs every equal-finger estimator).
3. Joint 1 is the most and joint 3 the least accurate (first and last joint of the finger,
   per estimator, whole motion and end state).

Findings 3-5 are claims about the paper's approaches (analytical and learned): checks of other
estimators (open-loop, unknown kinds) are listed with ``counted: False`` and do not decide.
4. Error grows as the hand closes (per estimator: mean error of the most closed third of the
   samples, ranked by motor position, above that of the most open third).
5. End-state error is larger than whole-motion error (per estimator, overall MAE).

Where the metrics hold paired bootstrap intervals of the differences (``comparisons`` between
estimators, ``end_minus_whole`` within one), a check says whether its interval excludes zero
(``clear``); the status rests on the means alone.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

__all__ = [
    "KINDS",
    "LEARNED_KINDS",
    "HOLDS",
    "FAILS",
    "NOT_TESTED",
    "infer_kind",
    "check_findings",
]

KINDS = ("analytical", "openloop", "equal-finger", "entire-hand", "learned", "other")
LEARNED_KINDS = frozenset({"equal-finger", "entire-hand", "learned"})
PAPER_KINDS = LEARNED_KINDS | {"analytical"}  # findings 3-5 are about the paper's approaches
HOLDS, FAILS, NOT_TESTED = "holds", "fails", "not tested"
PARTS = ("whole_motion", "end_state")
PART_LABEL = {"whole_motion": "whole motion", "end_state": "end state"}

_PATTERNS = (  # (kind, regex on the normalised text), first match wins
    ("equal-finger", r"equalfinger|perfinger"),
    ("entire-hand", r"entirehand|wholehand"),
    ("openloop", r"openloop"),
    ("analytical", r"analytical|franchi"),
    ("learned", r"lstm|gru|rnn|network|learned|residual|transformer|mlp"),
)


def _norm(text: str) -> str:
    return re.sub(r"[^a-z0-9]", "", text.lower())


def infer_kind(name: str, description: Mapping[str, Any] | None = None) -> str:
    """The role of an estimator in the findings, from its description and its name.

    ``description["kind"]`` wins when it is one of :data:`KINDS`. Otherwise the name and the
    description's ``model``/``architecture``/``type``/``kind`` fields are matched against the
    specific roles ("equal-finger", "entire-hand", "openloop", "analytical"), then against
    generic words for a trained model ("lstm", "network", ...) -> ``"learned"``. A network
    named neither "equal-finger" nor "entire-hand" is ``learned`` (e.g. gripstate's own model).
    """
    d = dict(description or {})
    k = str(d.get("kind", "")).strip().lower()
    if k in KINDS:
        return k
    fields = ("model", "architecture", "type", "kind")
    texts = [_norm(name)] + [_norm(str(d[f])) for f in fields if d.get(f)]
    for kind, pattern in _PATTERNS:
        if any(re.search(pattern, t) for t in texts):
            return kind
    return "learned" if "network" in d else "other"


def _ci_label(metrics: Mapping[str, Any]) -> str:
    return f"{float((metrics.get('config') or {}).get('confidence', 0.95)):.0%} CI"


def _label(key: str) -> str:
    return key.replace("_", " ")


def _fmt(x: float) -> str:
    return f"{x:.3f}"


def _comparison(metrics: Mapping[str, Any], part: str, a: str, b: str) -> dict[str, Any] | None:
    for c in (metrics.get("comparisons") or {}).get(part, []):
        if c.get("a") == a and c.get("b") == b:
            return c
    return None


def _less_check(metrics: Mapping[str, Any], part: str, better: str, worse: str) -> dict[str, Any]:
    est = metrics["estimators"]
    a, b = est[better][part]["overall"], est[worse][part]["overall"]
    holds = bool(a < b)
    check: dict[str, Any] = {
        "text": f"{PART_LABEL[part]}: {better} {_fmt(a)} rad {'<' if holds else '>='} "
        f"{worse} {_fmt(b)} rad",
        "holds": holds,
        "numbers": {better: a, worse: b, "difference": a - b},
        "ci": None,
        "clear": None,
    }
    comp = _comparison(metrics, part, better, worse)
    if comp is not None and comp.get("ci") and None not in comp["ci"]:
        lo, hi = comp["ci"]
        check["ci"] = [lo, hi]
        check["clear"] = bool(hi < 0 or lo > 0)
        check["text"] += (
            f" (difference {a - b:+.3f} rad, {_ci_label(metrics)} [{lo:+.3f}, {hi:+.3f}])"
        )
    return check


def _finding(fid: int, key: str, claim: str, checks: list[dict[str, Any]], missing: str) -> dict:
    for c in checks:
        c.setdefault("counted", True)
    counted = [c for c in checks if c["counted"]]
    if not counted:
        status, summary = NOT_TESTED, missing
    else:
        n_ok = sum(c["holds"] for c in counted)
        status = HOLDS if n_ok == len(counted) else FAILS
        summary = f"{n_ok} of {len(counted)} checks hold"
    extra = len(checks) - len(counted)
    if extra:
        summary += f"; {extra} more shown for estimators the paper did not have, not counted"
    return {
        "id": fid,
        "key": key,
        "claim": claim,
        "status": status,
        "summary": summary,
        "checks": checks,
    }


def _by_kind(metrics: Mapping[str, Any]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {k: [] for k in KINDS}
    for name, e in metrics["estimators"].items():
        out.setdefault(e.get("kind", "other"), []).append(name)
    return out


def _has(metrics: Mapping[str, Any], name: str, part: str) -> bool:
    v = metrics["estimators"][name].get(part, {}).get("overall")
    return v is not None and v == v  # present and not NaN


def check_findings(metrics: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The paper's five findings as checks on ``metrics`` (the ``metrics.json`` dictionary).

    Needs ``metrics["estimators"][name]`` with ``kind`` and ``whole_motion`` / ``end_state``
    -> ``joint_*`` / ``overall`` (rad), optionally ``closing_trend`` (finding 4) and
    ``metrics["comparisons"]`` (confidence intervals of differences).

    Returns:
        five dicts ``{id, key, claim, status, summary, checks: [{text, holds, numbers, ci,
        clear}]}`` with status ``"holds"``, ``"fails"`` or ``"not tested"``.
    """
    est = metrics["estimators"]
    kinds = _by_kind(metrics)
    paper_like = {n for n in est if est[n].get("kind") in PAPER_KINDS}
    learned = [n for n in est if est[n].get("kind") in LEARNED_KINDS]
    joints = list(metrics.get("joints") or [])
    findings = []

    # (1) learned beat analytical
    checks = [
        _less_check(metrics, part, lrn, ana)
        for ana in kinds["analytical"]
        for lrn in learned
        for part in PARTS
        if _has(metrics, lrn, part) and _has(metrics, ana, part)
    ]
    missing = "needs an analytical and at least one learned estimator; evaluated: " + (
        ", ".join(f"{n} ({est[n].get('kind')})" for n in est) or "none"
    )
    findings.append(
        _finding(
            1,
            "learned_beat_analytical",
            "The learned models beat the analytical one.",
            checks,
            missing,
        )
    )

    # (2) entire hand beats equal finger
    checks = [
        _less_check(metrics, part, eh, ef)
        for ef in kinds["equal-finger"]
        for eh in kinds["entire-hand"]
        for part in PARTS
        if _has(metrics, eh, part) and _has(metrics, ef, part)
    ]
    findings.append(
        _finding(
            2,
            "entire_hand_beats_equal_finger",
            "The entire-hand network beats the equal-finger network.",
            checks,
            "needs an entire-hand and an equal-finger estimator",
        )
    )

    # (3) joint 1 most, joint 3 least accurate
    checks = []
    if len(joints) >= 2:
        first, last = joints[0], joints[-1]
        for name in est:
            for part in PARTS:
                if not _has(metrics, name, part):
                    continue
                vals = {j: est[name][part][j] for j in joints}
                lo = min(vals, key=lambda j: vals[j])
                hi = max(vals, key=lambda j: vals[j])
                holds = lo == first and hi == last and vals[first] < vals[last]
                checks.append(
                    {
                        "text": f"{name}, {PART_LABEL[part]}: "
                        + ", ".join(f"{_label(j)} {_fmt(v)}" for j, v in vals.items())
                        + f" rad (most accurate {_label(lo)}, least accurate {_label(hi)})",
                        "holds": bool(holds),
                        "counted": name in paper_like,
                        "numbers": vals,
                        "ci": None,
                        "clear": None,
                    }
                )
    findings.append(
        _finding(
            3,
            "joint_accuracy_order",
            f"Joint 1 is the most and joint {len(joints) or 3} the least accurate.",
            checks,
            "needs an analytical or learned estimator (and two or more joints)",
        )
    )

    # (4) error grows as the hand closes
    checks = []
    for name in est:
        tr = est[name].get("closing_trend")
        if not tr or tr.get("open_mean") is None or tr.get("closed_mean") is None:
            continue
        o, c = tr["open_mean"], tr["closed_mean"]
        if o != o or c != c:  # NaN: too few samples
            continue
        holds = c > o
        rho = tr.get("spearman_rho")
        rho_txt = f", rank correlation of binned error with g {rho:+.2f}" if rho == rho else ""
        checks.append(
            {
                "text": f"{name}: most closed third (g >= {tr['closed_g_min']:.0f}) "
                f"{_fmt(c)} rad {'>' if holds else '<='} most open third "
                f"(g <= {tr['open_g_max']:.0f}) {_fmt(o)} rad{rho_txt}",
                "holds": bool(holds),
                "counted": name in paper_like,
                "numbers": {"open_mean": o, "closed_mean": c, "spearman_rho": rho},
                "ci": None,
                "clear": None,
            }
        )
    findings.append(
        _finding(
            4,
            "error_grows_while_closing",
            "The error grows as the hand closes.",
            checks,
            "needs errors against motor position of an analytical or learned estimator",
        )
    )

    # (5) end state worse than whole motion
    checks = []
    for name in est:
        if not (_has(metrics, name, "whole_motion") and _has(metrics, name, "end_state")):
            continue
        w, e = est[name]["whole_motion"]["overall"], est[name]["end_state"]["overall"]
        holds = e > w
        check = {
            "text": f"{name}: end state {_fmt(e)} rad {'>' if holds else '<='} "
            f"whole motion {_fmt(w)} rad",
            "holds": bool(holds),
            "counted": name in paper_like,
            "numbers": {"end_state": e, "whole_motion": w},
            "ci": None,
            "clear": None,
        }
        d = est[name].get("end_minus_whole") or {}
        ci = d.get("ci")
        if ci and None not in ci:
            check["ci"], check["clear"] = list(ci), bool(ci[0] > 0 or ci[1] < 0)
            check["text"] += (
                f" (difference {e - w:+.3f} rad, {_ci_label(metrics)} [{ci[0]:+.3f}, {ci[1]:+.3f}])"
            )
        checks.append(check)
    findings.append(
        _finding(
            5,
            "end_state_worse",
            "The end-state error is larger than the whole-motion error.",
            checks,
            "needs an analytical or learned estimator",
        )
    )
    return findings
