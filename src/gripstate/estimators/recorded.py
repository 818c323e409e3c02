"""Predictions read back from a file: the ``qhat_*`` columns ``gripstate predict`` (or
``gripstate live --record``) wrote, as an estimator, so ``gripstate evaluate`` can score them.

The file's ``q_*`` columns are never read as predictions (they hold the ground truth, or NaN).
Where the file also has every ``qstd_*`` column (a learned estimator's standard deviation, as
``gripstate predict`` writes it), :meth:`RecordedEstimator.predict_with_std` serves it, so
``gripstate evaluate`` reports the recorded std's coverage too.
Rows are matched to the evaluated data by grasp id and position within the grasp, and their
times must agree, so predictions made on other rows are an error rather than a silent score.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gripstate.dataset.io import Dataset
from gripstate.dataset.schema import GRASP, TIME, estimate_columns, std_columns
from gripstate.dataset.sequences import SequenceBatch
from gripstate.estimators.base import Estimator, Stream

__all__ = ["RecordedEstimator", "has_estimates"]


def has_estimates(dataset: Dataset) -> bool:
    """True when the dataset carries an estimate in every ``qhat_*`` column."""
    return all(c in dataset.frame for c in estimate_columns(dataset.hand))


class RecordedEstimator(Estimator):
    """The ``qhat_*`` columns of a dataset, served through the estimator interface.

    Args:
        dataset: a dataset holding ``qhat_*`` (see :mod:`gripstate.dataset.schema`).
    Raises:
        ValueError: the dataset has no ``qhat_*`` columns.
    """

    def __init__(self, dataset: Dataset) -> None:
        hand = dataset.hand
        cols = estimate_columns(hand)
        missing = [c for c in cols if c not in dataset.frame]
        if missing:
            raise ValueError(
                f"{dataset.source}: no predictions to read (missing columns {missing[:3]}...; "
                "gripstate predict writes them as qhat_*)"
            )
        self.hand = hand
        self.source = dataset.source
        prov = dataset.metadata.provenance
        self.original: dict[str, Any] = dict(prov.get("estimator") or {})
        self.name = str(self.original.get("name") or Path(dataset.source).stem)
        F, J = hand.n_fingers, hand.n_joints
        std_cols = std_columns(hand)
        self.has_std = all(c in dataset.frame for c in std_cols)
        self._q: dict[str, np.ndarray] = {}
        self._s: dict[str, np.ndarray] = {}
        self._t: dict[str, np.ndarray] = {}
        for g, rows in dataset.frame.groupby(GRASP, sort=False):
            self._q[str(g)] = rows[cols].to_numpy(np.float64).reshape(len(rows), F, J)
            if self.has_std:
                self._s[str(g)] = rows[std_cols].to_numpy(np.float64).reshape(len(rows), F, J)
            self._t[str(g)] = rows[TIME].to_numpy(np.float64)

    def _gather(self, batch: SequenceBatch, table: dict[str, np.ndarray]) -> np.ndarray:
        """``table``'s rows of the batch's grasps, ``(N, T, F, J)``, NaN on padding."""
        N, T = batch.g.shape[:2]
        out = np.full((N, T, self.hand.n_fingers, self.hand.n_joints), np.nan)
        for n, g in enumerate(batch.grasps):
            if g not in table:
                raise ValueError(f"{self.source}: holds no predictions for grasp {g!r}")
            L = int(batch.lengths[n])
            t = self._t[g]
            if len(t) != L or not np.allclose(t, batch.t[n, :L], atol=1e-6):
                raise ValueError(
                    f"{self.source}: the predictions of grasp {g!r} were made on other rows "
                    f"({len(t)} rows, the data has {L}, or their times differ)"
                )
            out[n, :L] = table[g]
        return out

    def predict(self, batch: SequenceBatch) -> np.ndarray:
        """The recorded ``q (N, T, F, J)`` of the batch's grasps, rad, NaN on padding."""
        return self._gather(batch, self._q)

    def predict_with_std(self, batch: SequenceBatch) -> tuple[np.ndarray, np.ndarray | None]:
        """The recorded ``q`` and, when the file has every ``qstd_*`` column, the recorded std
        ``(N, T, F, J)`` rad (else None); NaN on padding."""
        q = self._gather(batch, self._q)
        return q, (self._gather(batch, self._s) if self.has_std else None)

    def stream(self) -> Stream:
        raise ValueError(f"{self.source}: recorded predictions cannot run live")

    def describe(self) -> dict[str, Any]:
        """The original estimator's description, plus where its predictions were read."""
        return {
            **self.original,
            "name": self.name,
            "hand": self.hand.name,
            "recorded_in": self.source,
        }
