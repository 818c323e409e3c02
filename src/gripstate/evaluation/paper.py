"""The seed paper's Table II ("Average joint state estimation errors in radians"), verbatim.

Source: the seed paper, Section VI and Table II (``shared/paper/``): mean absolute error of each
joint and overall, for the whole closing motion and for the end state of the grasp, on the
paper's test split (20 % of 60 real grasps of 20 objects). Keys are gripstate's estimator kinds.
"""

from __future__ import annotations

from typing import Any

__all__ = ["PAPER_TABLE_II", "PAPER_ESTIMATOR_LABELS", "paper_metrics"]

PAPER_TABLE_II: dict[str, dict[str, dict[str, float]]] = {
    "analytical": {
        "whole_motion": {"joint_1": 0.084, "joint_2": 0.145, "joint_3": 0.196, "overall": 0.142},
        "end_state": {"joint_1": 0.140, "joint_2": 0.275, "joint_3": 0.329, "overall": 0.248},
    },
    "equal-finger": {
        "whole_motion": {"joint_1": 0.057, "joint_2": 0.093, "joint_3": 0.117, "overall": 0.089},
        "end_state": {"joint_1": 0.088, "joint_2": 0.149, "joint_3": 0.163, "overall": 0.133},
    },
    "entire-hand": {
        "whole_motion": {"joint_1": 0.026, "joint_2": 0.048, "joint_3": 0.047, "overall": 0.040},
        "end_state": {"joint_1": 0.045, "joint_2": 0.085, "joint_3": 0.107, "overall": 0.079},
    },
}

PAPER_ESTIMATOR_LABELS = {
    "analytical": "Analytical",
    "equal-finger": "RNN equal finger",
    "entire-hand": "RNN entire hand",
}


def paper_metrics() -> dict[str, Any]:
    """Table II in the shape of ``metrics.json`` (means only), so the findings can run on it."""
    return {
        "joints": ["joint_1", "joint_2", "joint_3"],
        "estimators": {
            PAPER_ESTIMATOR_LABELS[kind]: {"kind": kind, **{p: dict(v) for p, v in parts.items()}}
            for kind, parts in PAPER_TABLE_II.items()
        },
    }
