"""Session fixtures of the groundtruth tests: one synthetic rig, rendered once."""

from __future__ import annotations

import numpy as np
import pytest
from groundtruth_rig import Rig

from gripstate.groundtruth.apriltag import TagLayout, default_layout, make_detector
from gripstate.groundtruth.synthetic import rig_cameras
from gripstate.hand import ROBOTIQ_3F


@pytest.fixture(scope="session")
def rig() -> Rig:
    hand = ROBOTIQ_3F
    layout = default_layout(hand)
    rng = np.random.default_rng(7)
    # Tags stuck on at arbitrary angles: the offsets the calibration must find.
    true_offsets = {t.id: float(rng.uniform(-60, 60)) for t in layout.tags}
    return Rig(hand, layout, true_offsets, rig_cameras(), make_detector())


@pytest.fixture(scope="session")
def calibrated_layout(rig: Rig) -> TagLayout:
    from gripstate.groundtruth.angles import calibrate_offsets

    rng = np.random.default_rng(1)
    frames = [rig.observe(rig.known_pose(), rng) for _ in range(2)]
    return calibrate_offsets(rig.layout, frames, list(rig.cameras), rig.known_pose())
