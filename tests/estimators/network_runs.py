"""Tiny network configs for the estimator tests (a few epochs each: seconds to train), and a
grasp cycle's inputs."""

from __future__ import annotations

import dataclasses

import numpy as np


def tiny_configs() -> dict:
    from gripstate.training import preset

    def small(name: str, epochs: int, **net):
        cfg = preset(name, epochs=epochs, eval_every=epochs, checkpoint_every=epochs)
        return dataclasses.replace(cfg, network=dataclasses.replace(cfg.network, **net))

    g = small("gripstate", 3, hidden=16, head=(16,))
    return {
        "equal-finger": small("equal-finger", 5, hidden=16),
        "entire-hand": small("entire-hand", 5),
        "entire-hand-gru": small("entire-hand-gru", 5),
        "gripstate": g,  # an ensemble of 4 (the preset's), shared layout, dg and cmax
        # two GRU layers, an uncertainty head, an ensemble: every branch of the step
        "gru2-uncertainty": dataclasses.replace(
            g,
            name="gru2-uncertainty",
            network=dataclasses.replace(g.network, cell="gru", layers=2, uncertainty=True),
        ),
    }


TINY_RUNS = tuple(tiny_configs())


def cycle_path(rng: np.random.Generator, n: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Motor positions ``(n, T, 3)`` of a close, a dip under load, an opening and a re-close,
    with random contacts ``(n, T, 3, 3)`` (a fresh contact pattern in each phase)."""
    close = np.linspace(6, 150, 60)
    dip = 150 - np.arange(10) * 0.9  # a dip of less than the retreat under load
    opening = np.linspace(150, 40, 40)  # a partial opening
    reclose = np.linspace(40, 160, 50)
    g1 = np.concatenate([close, dip, opening, reclose])
    g = np.stack([g1 + rng.integers(-1, 2, g1.shape) for _ in range(3 * n)], axis=-1)
    g = g.reshape(len(g1), n, 3).transpose(1, 0, 2)
    c = rng.uniform(0, 0.2, (n, len(g1), 3, 3))
    c[:, 20:60] += 0.7  # contacts of the first closing
    return g.astype(np.float64), c
