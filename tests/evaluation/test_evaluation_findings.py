"""The five findings on constructed metrics: holds, fails, not tested."""

from __future__ import annotations

import pytest

from gripstate.evaluation.findings import FAILS, HOLDS, NOT_TESTED, check_findings, infer_kind
from gripstate.evaluation.paper import PAPER_TABLE_II, paper_metrics

JOINTS = ["joint_1", "joint_2", "joint_3"]


def _est(kind: str, whole: list[float], end: list[float], trend=None) -> dict:
    def part(v):
        d = dict(zip(JOINTS, v, strict=True))
        d["overall"] = sum(v) / len(v)
        return d

    e = {"kind": kind, "whole_motion": part(whole), "end_state": part(end)}
    if trend is not None:
        e["closing_trend"] = {
            "open_mean": trend[0],
            "closed_mean": trend[1],
            "open_g_max": 80.0,
            "closed_g_min": 160.0,
            "spearman_rho": 0.9,
        }
    return e


def _metrics(**estimators) -> dict:
    return {"joints": JOINTS, "estimators": estimators}


def _status(findings) -> dict[int, str]:
    return {f["id"]: f["status"] for f in findings}


def test_all_findings_hold_on_paper_like_metrics():
    m = _metrics(
        analytical=_est("analytical", [0.08, 0.14, 0.19], [0.14, 0.27, 0.33], (0.01, 0.3)),
        ef=_est("equal-finger", [0.05, 0.09, 0.11], [0.08, 0.15, 0.16], (0.01, 0.2)),
        eh=_est("entire-hand", [0.02, 0.04, 0.05], [0.04, 0.08, 0.10], (0.01, 0.1)),
    )
    f = check_findings(m)
    assert [x["id"] for x in f] == [1, 2, 3, 4, 5]
    assert _status(f) == {i: HOLDS for i in range(1, 6)}
    # finding 1: two learned x one analytical x two parts
    assert len(f[0]["checks"]) == 4
    assert all("rad" in c["text"] for x in f for c in x["checks"])


def test_findings_fail_when_the_numbers_disagree():
    m = _metrics(
        analytical=_est("analytical", [0.03, 0.04, 0.05], [0.02, 0.03, 0.04], (0.2, 0.1)),
        ef=_est("equal-finger", [0.02, 0.05, 0.04], [0.08, 0.15, 0.16], (0.01, 0.2)),
        eh=_est("entire-hand", [0.05, 0.06, 0.07], [0.09, 0.10, 0.20], (0.01, 0.1)),
    )
    s = _status(check_findings(m))
    assert s[1] == FAILS  # entire hand worse than analytical
    assert s[2] == FAILS  # entire hand worse than equal finger
    assert s[3] == FAILS  # equal finger: joint 2 least accurate
    assert s[4] == FAILS  # analytical: error falls while closing
    assert s[5] == FAILS  # analytical: end state below whole motion


def test_findings_not_tested_without_their_estimators():
    ol = _est("openloop", [0.3, 0.2, 0.1], [0.2, 0.3, 0.4], (0.01, 0.2))
    f = check_findings(_metrics(ol=ol))
    # open-loop is not one of the paper's approaches: its checks are shown, not counted
    assert _status(f) == {i: NOT_TESTED for i in range(1, 6)}
    assert len(f[2]["checks"]) == 2 and not any(c["counted"] for c in f[2]["checks"])
    only_learned = _metrics(eh=_est("entire-hand", [0.1, 0.2, 0.3], [0.2, 0.3, 0.4]))
    s = _status(check_findings(only_learned))
    assert s[1] == NOT_TESTED and s[2] == NOT_TESTED
    assert s[4] == NOT_TESTED  # no closing_trend in these metrics
    assert s[3] == HOLDS and s[5] == HOLDS


def test_uncounted_estimators_do_not_decide_a_finding():
    m = _metrics(
        ol=_est("openloop", [0.3, 0.2, 0.1], [0.1, 0.1, 0.1]),  # would fail 3 and 5
        ana=_est("analytical", [0.1, 0.2, 0.3], [0.2, 0.3, 0.4]),
    )
    f = check_findings(m)
    assert f[2]["status"] == HOLDS and f[4]["status"] == HOLDS
    assert "not counted" in f[2]["summary"]
    assert [c["holds"] for c in f[4]["checks"] if not c["counted"]] == [False]


def test_confidence_interval_of_a_comparison_is_reported():
    m = _metrics(
        ana=_est("analytical", [0.1, 0.2, 0.3], [0.2, 0.3, 0.4]),
        net=_est("learned", [0.05, 0.1, 0.15], [0.1, 0.2, 0.3]),
    )
    m["comparisons"] = {
        "whole_motion": [{"a": "net", "b": "ana", "difference": -0.1, "ci": [-0.15, 0.01]}]
    }
    f1 = check_findings(m)[0]
    assert f1["status"] == HOLDS
    whole = next(c for c in f1["checks"] if c["text"].startswith("whole"))
    assert whole["ci"] == [-0.15, 0.01] and whole["clear"] is False
    end = next(c for c in f1["checks"] if c["text"].startswith("end"))
    assert end["ci"] is None and end["clear"] is None
    m["estimators"]["net"]["end_minus_whole"] = {"difference": 0.05, "ci": [0.02, 0.08]}
    f5 = check_findings(m)[4]
    net = next(c for c in f5["checks"] if c["text"].startswith("net"))
    assert net["holds"] and net["clear"] is True and "[+0.020, +0.080]" in net["text"]
    ana = next(c for c in f5["checks"] if c["text"].startswith("ana"))
    assert ana["ci"] is None


def test_paper_table_ii_through_the_findings():
    f = {x["id"]: x for x in check_findings(paper_metrics())}
    assert f[1]["status"] == HOLDS and f[2]["status"] == HOLDS and f[5]["status"] == HOLDS
    assert f[4]["status"] == NOT_TESTED
    # Table II: entire hand, whole motion has joint 2 (0.048) above joint 3 (0.047)
    assert PAPER_TABLE_II["entire-hand"]["whole_motion"]["joint_2"] > 0.047
    assert f[3]["status"] == FAILS
    failing = [c for c in f[3]["checks"] if not c["holds"]]
    assert len(failing) == 1 and "entire hand" in failing[0]["text"].lower()


@pytest.mark.parametrize(
    ("name", "description", "kind"),
    [
        ("analytical", {"kind": "analytical"}, "analytical"),
        ("openloop", {}, "openloop"),
        ("entire-hand", {"kind": "network"}, "entire-hand"),
        ("equal_finger_gru", {"kind": "network"}, "equal-finger"),
        ("mine", {"kind": "network", "network": {"layout": "hand"}}, "learned"),
        ("something", {"model": "Entire Hand LSTM"}, "entire-hand"),
        ("something", {}, "other"),
    ],
)
def test_infer_kind(name, description, kind):
    assert infer_kind(name, description) == kind
