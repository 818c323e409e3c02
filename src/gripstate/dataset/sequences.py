"""Sequences for estimators: per grasp (entire hand) and per finger (equal finger), with masks.

Shapes (N grasps, T time steps, F fingers, S sensors per finger, J joints per finger):

* ``GraspSequence``: ``t (T,)`` s, ``g (T, F)`` counts, ``c (T, F, S)`` in [0, 1],
  ``q (T, F, J)`` rad with NaN where ground truth is missing.
* ``SequenceBatch``: the same padded to the longest grasp, ``(N, T_max, ...)``, with
  ``lengths (N,)``; inputs are padded by repeating the last sample, targets with NaN, so
  ``mask`` (finite target inside the sequence) is all a loss or a metric needs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from gripstate.dataset.schema import GRASP, OBJECT, TIME, DatasetError
from gripstate.hand import Hand

__all__ = [
    "GraspSequence",
    "SequenceBatch",
    "sequences_from_frame",
    "split_grasps",
    "fold_grasps",
]


@dataclass
class GraspSequence:
    """One grasp of the whole hand.

    Attributes:
        grasp: grasp id.
        object: object name.
        t: (T,) seconds since the grasp started.
        g: (T, F) motor positions, register counts.
        c: (T, F, S) contact readings in [0, 1].
        q: (T, F, J) ground-truth joint angles, rad; NaN where not observed.
    """

    grasp: str
    object: str
    t: np.ndarray
    g: np.ndarray
    c: np.ndarray
    q: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def mask(self) -> np.ndarray:
        """(T, F, J) bool, True where ground truth exists."""
        return np.isfinite(self.q)


def sequences_from_frame(frame: pd.DataFrame, hand: Hand) -> list[GraspSequence]:
    """Split a validated table into per-grasp arrays, grasps in order of first appearance."""
    F, S, J = hand.n_fingers, hand.n_sensors, hand.n_joints
    g_all = frame[hand.g_columns].to_numpy(np.float64)
    c_all = frame[hand.c_columns].to_numpy(np.float64).reshape(-1, F, S)
    if all(c in frame for c in hand.q_columns):
        q_all = frame[hand.q_columns].to_numpy(np.float64).reshape(-1, F, J)
    else:
        q_all = np.full((len(frame), F, J), np.nan)
    t_all = frame[TIME].to_numpy(np.float64)
    ids = frame[GRASP].astype(str).to_numpy()
    objects = frame[OBJECT].astype(str).to_numpy()
    codes, uniques = pd.factorize(ids, sort=False)
    out = []
    for k, name in enumerate(uniques):
        rows = np.flatnonzero(codes == k)
        out.append(
            GraspSequence(
                grasp=str(name),
                object=str(objects[rows[0]]),
                t=t_all[rows],
                g=g_all[rows],
                c=c_all[rows],
                q=q_all[rows],
            )
        )
    return out


@dataclass
class SequenceBatch:
    """Padded arrays of N sequences.

    Attributes:
        grasps: (N,) ids (per-finger batches use ``"grasp/F"``).
        objects: (N,) object names.
        fingers: finger names of axis F.
        t: (N, T) s.
        g: (N, T, F) counts.
        c: (N, T, F, S) in [0, 1].
        q: (N, T, F, J) rad, NaN where missing or padded.
        lengths: (N,) number of real samples of each sequence.
    """

    grasps: list[str]
    objects: list[str]
    fingers: tuple[str, ...]
    t: np.ndarray
    g: np.ndarray
    c: np.ndarray
    q: np.ndarray
    lengths: np.ndarray
    _valid: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.grasps)

    @property
    def valid(self) -> np.ndarray:
        """(N, T) bool, True inside each sequence (False on padding)."""
        if self._valid is None:
            T = self.t.shape[1]
            self._valid = np.arange(T)[None, :] < self.lengths[:, None]
        return self._valid

    @property
    def mask(self) -> np.ndarray:
        """(N, T, F, J) bool, True where a ground-truth target exists."""
        return np.isfinite(self.q) & self.valid[:, :, None, None]

    @classmethod
    def from_arrays(
        cls,
        g: np.ndarray,
        c: np.ndarray,
        fingers: tuple[str, ...],
        q: np.ndarray | None = None,
        rate_hz: float = 50.0,
        grasps: list[str] | None = None,
        objects: list[str] | None = None,
    ) -> SequenceBatch:
        """N whole sequences of equal length from arrays (e.g. for a live step's test).

        Args:
            g: ``(N, T, F)`` counts. c: ``(N, T, F, S)`` in [0, 1].
            q: ``(N, T, F, J)`` rad, or None (no ground truth: NaN with J = 3).
            rate_hz: the sample rate; ``t`` is ``k / rate_hz``.
            grasps, objects: ids (default ``grasp-0``, ... and ``unknown``).
        """
        g, c = np.asarray(g, dtype=np.float64), np.asarray(c, dtype=np.float64)
        if g.ndim != 3 or c.ndim != 4 or c.shape[:3] != g.shape:
            raise ValueError(
                f"from_arrays: g (N, T, F) and c (N, T, F, S), got {g.shape}, {c.shape}"
            )
        N, T, F = g.shape
        if len(fingers) != F:
            raise ValueError(f"from_arrays: {len(fingers)} finger names for {F} fingers")
        q = np.full((N, T, F, 3), np.nan) if q is None else np.asarray(q, dtype=np.float64)
        return cls(
            grasps=list(grasps) if grasps is not None else [f"grasp-{i}" for i in range(N)],
            objects=list(objects) if objects is not None else ["unknown"] * N,
            fingers=tuple(fingers),
            t=np.tile(np.arange(T) / rate_hz, (N, 1)),
            g=g,
            c=c,
            q=q,
            lengths=np.full(N, T, dtype=np.int64),
        )

    @classmethod
    def from_sequences(
        cls, seqs: list[GraspSequence], fingers: tuple[str, ...] = ()
    ) -> SequenceBatch:
        if not seqs:
            raise DatasetError("cannot build a batch from zero sequences")
        N = len(seqs)
        T = max(len(s) for s in seqs)
        F, S = seqs[0].c.shape[1:]
        J = seqs[0].q.shape[2]
        t = np.zeros((N, T))
        g = np.zeros((N, T, F))
        c = np.zeros((N, T, F, S))
        q = np.full((N, T, F, J), np.nan)
        lengths = np.zeros(N, dtype=np.int64)
        for i, s in enumerate(seqs):
            n = len(s)
            lengths[i] = n
            t[i, :n], g[i, :n], c[i, :n], q[i, :n] = s.t, s.g, s.c, s.q
            if n < T:  # repeat the last input sample; time keeps its step
                dt = s.t[-1] - s.t[-2] if n > 1 else 0.0
                t[i, n:] = s.t[-1] + dt * np.arange(1, T - n + 1)
                g[i, n:] = s.g[-1]
                c[i, n:] = s.c[-1]
        return cls(
            grasps=[s.grasp for s in seqs],
            objects=[s.object for s in seqs],
            fingers=fingers or tuple(str(k) for k in range(F)),
            t=t,
            g=g,
            c=c,
            q=q,
            lengths=lengths,
        )

    def per_finger(self) -> SequenceBatch:
        """Each finger as its own sequence: (N*F, T, 1, ...), ids ``"grasp/F"``.

        Order is grasp-major: row ``i * F + f`` is finger ``f`` of grasp ``i``.
        """
        N, T, F = self.g.shape
        S, J = self.c.shape[3], self.q.shape[3]

        def split(a: np.ndarray, *tail: int) -> np.ndarray:
            # (N, T, F, *tail) -> (N, F, T, *tail) -> (N*F, T, 1, *tail)
            return np.moveaxis(a, 2, 1).reshape(N * F, T, 1, *tail)

        return SequenceBatch(
            grasps=[f"{g}/{f}" for g in self.grasps for f in self.fingers],
            objects=[o for o in self.objects for _ in range(F)],
            fingers=("*",),
            t=np.repeat(self.t, F, axis=0),
            g=split(self.g),
            c=split(self.c, S),
            q=split(self.q, J),
            lengths=np.repeat(self.lengths, F),
        )

    def join_fingers(self, pred: np.ndarray, n_fingers: int) -> np.ndarray:
        """Inverse of :meth:`per_finger` for predictions: (N*F, T, 1, J) -> (N, T, F, J)."""
        NF, T, _, J = pred.shape
        return np.moveaxis(pred.reshape(NF // n_fingers, n_fingers, T, J), 1, 2)

    def subset(self, idx: np.ndarray | list[int]) -> SequenceBatch:
        idx = np.asarray(idx, dtype=np.int64)
        T = int(self.lengths[idx].max()) if idx.size else 0
        return SequenceBatch(
            grasps=[self.grasps[i] for i in idx],
            objects=[self.objects[i] for i in idx],
            fingers=self.fingers,
            t=self.t[idx, :T],
            g=self.g[idx, :T],
            c=self.c[idx, :T],
            q=self.q[idx, :T],
            lengths=self.lengths[idx],
        )


def _object_of(grasps: list[str], objects: list[str] | None) -> dict[str, str]:
    """Grasp id -> object name for the ``by_object`` splits (one object name per grasp)."""
    if objects is None or len(objects) != len(grasps):
        raise ValueError("by_object needs one object name per grasp")
    return dict(zip(grasps, objects, strict=True))


def split_grasps(
    grasps: list[str],
    objects: list[str] | None = None,
    test_fraction: float = 0.2,
    seed: int = 0,
    by_object: bool = False,
) -> tuple[list[str], list[str]]:
    """Seeded split of whole grasps into (train, test) ids, default 80/20 as in the paper.

    With ``by_object`` whole objects go to the test side, so test objects are unseen.
    The order of the inputs does not change the result (ids are sorted before shuffling).
    """
    if not 0.0 < test_fraction < 1.0:
        raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
    if len(set(grasps)) != len(grasps):
        raise ValueError("grasp ids must be unique")
    rng = np.random.default_rng(seed)
    if by_object:
        of = _object_of(grasps, objects)
        names = sorted(set(of.values()))
        if len(names) < 2:
            raise ValueError("by_object needs at least two objects")
        rng.shuffle(names)
        n_test = min(len(names) - 1, max(1, round(test_fraction * len(names))))
        test_objects = set(names[:n_test])
        test = sorted(g for g in grasps if of[g] in test_objects)
    else:
        ids = sorted(grasps)
        if len(ids) < 2:
            raise ValueError("need at least two grasps to split")
        rng.shuffle(ids)
        n_test = min(len(ids) - 1, max(1, round(test_fraction * len(ids))))
        test = sorted(ids[:n_test])
    test_set = set(test)
    train = [g for g in grasps if g not in test_set]
    test = [g for g in grasps if g in test_set]
    return train, test


def fold_grasps(
    grasps: list[str],
    objects: list[str] | None = None,
    folds: int = 5,
    seed: int = 0,
    by_object: bool = False,
) -> list[list[str]]:
    """Seeded K-fold partition of whole grasps (or whole objects): ``folds`` lists of test ids.

    Every grasp is in exactly one fold; a fold's training grasps are all the others. With
    ``by_object`` an object's grasps are always in the same fold (its test objects are unseen in
    its training). Objects or grasps are shuffled, then dealt round-robin, so fold sizes differ
    by at most one object or grasp. The order of the inputs does not change the result.
    """
    if not (isinstance(folds, int) and folds >= 2):
        raise ValueError(f"folds: expected an integer >= 2, got {folds!r}")
    if len(set(grasps)) != len(grasps):
        raise ValueError("grasp ids must be unique")
    rng = np.random.default_rng(seed)
    if by_object:
        of = _object_of(grasps, objects)
        units = sorted(set(of.values()))
        what = "objects"
    else:
        of = {g: g for g in grasps}
        units = sorted(grasps)
        what = "grasps"
    if len(units) < folds:
        raise ValueError(f"{folds} folds need at least {folds} {what}, the data has {len(units)}")
    rng.shuffle(units)
    fold_of = {u: i % folds for i, u in enumerate(units)}
    return [sorted(g for g in grasps if fold_of[of[g]] == k) for k in range(folds)]
