"""Shared test fixtures: tiny, deterministic datasets built by hand (no simulator needed)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd
import pytest

from gripstate.dataset import Dataset, DatasetMetadata
from gripstate.estimators.analytical import fh_predict
from gripstate.estimators.openloop import FHConstants
from gripstate.hand import ROBOTIQ_3F, Hand


def synthetic_frame(
    n_grasps: int = 6, seed: int = 0, hand: Hand = ROBOTIQ_3F, rows: tuple[int, int] = (40, 60)
) -> pd.DataFrame:
    """A small table in the dataset format, for unit tests only.

    Each finger closes from g = 6 at a random speed; each phalanx meets the object at a random
    motor position (or never); the sensor reading then rises toward a random plateau. The ground
    truth is the analytical model driven by those latent contacts plus a slow drift (standing in
    for object motion), so a learned model has something to learn beyond the analytical one.
    One finger of the last grasp loses its ground truth part-way (occlusion).
    """
    rng = np.random.default_rng(seed)
    records = []
    for i in range(n_grasps):
        T = int(rng.integers(rows[0], rows[1] + 1))
        t = np.arange(T) * 0.02
        cols: dict[str, np.ndarray] = {}
        for f in hand.fingers:
            k = FHConstants.for_finger(f)
            g_end = rng.uniform(150, 240)
            g = np.round(np.minimum(6 + (g_end - 6) * np.linspace(0, 1.2, T), g_end))
            g_contact = rng.uniform(40, 230, size=3)
            g_contact[rng.random(3) < 0.3] = np.inf
            latent = (g[:, None] >= g_contact[None, :]).astype(float)  # (T, 3)
            plateau = rng.uniform(0.75, 1.0, size=3)
            rise = np.cumsum(latent, axis=0) / 5.0
            reading = np.clip(plateau * (1 - np.exp(-rise)) + rng.normal(0, 0.02, (T, 3)), 0, 1)
            q = fh_predict(g[None], latent[None] * 0.9 + 0.05, k)[0]  # (T, 3)
            drift = 0.03 * np.sin(np.linspace(0, 3, T))[:, None] * latent.max(axis=1, keepdims=True)
            q = q + drift
            cols[hand.g_column(f.name)] = g
            for s, name in enumerate(f.sensors):
                cols[hand.c_column(f.name, name)] = reading[:, s]
            for j, joint in enumerate(f.joints):
                cols[hand.q_column(f.name, joint.name)] = q[:, j]
        frame = pd.DataFrame({"grasp": f"grasp-{i:02d}", "object": f"obj-{i % 3}", "t": t, **cols})
        records.append(frame)
    out = pd.concat(records, ignore_index=True)
    last = out["grasp"] == f"grasp-{n_grasps - 1:02d}"
    occluded = last & (out["t"] > out.loc[last, "t"].median())
    out.loc[occluded, hand.q_columns_of(hand.finger_names[-1])] = np.nan
    return out


@pytest.fixture(scope="session")
def make_synthetic_dataset() -> Callable[..., Dataset]:
    """Factory fixture: ``make_synthetic_dataset(n_grasps=6, seed=0) -> Dataset``."""

    def make(n_grasps: int = 6, seed: int = 0, hand: Hand = ROBOTIQ_3F) -> Dataset:
        meta = DatasetMetadata(hand=hand, provenance={"generator": "tests.synthetic_frame"})
        return Dataset(synthetic_frame(n_grasps, seed, hand), meta, "<synthetic>")

    return make
