"""Evaluation: error metrics, the paper's figures and findings, and the report.

``evaluate(estimators, dataset, grasps, out_dir, config)`` runs every estimator on the same
grasps and writes ``metrics.json``, the figures and ``report.md`` / ``report.html``; the parts
are plain functions in :mod:`.metrics`, :mod:`.figures`, :mod:`.findings` and :mod:`.report`.
"""

from gripstate.evaluation.findings import check_findings, infer_kind
from gripstate.evaluation.pipeline import (
    FIGURES,
    SCHEMA,
    SCHEMA_VERSION,
    EvaluationConfig,
    evaluate,
)

__all__ = [
    "EvaluationConfig",
    "FIGURES",
    "SCHEMA",
    "SCHEMA_VERSION",
    "check_findings",
    "evaluate",
    "infer_kind",
]
