"""The underactuated transmission: free closing follows F&H; blocked links stop, the next moves."""

from __future__ import annotations

import numpy as np
import pytest
from sim_testlib import deg, fh_reference_deg, post_in_front_of

from gripstate.hand import ROBOTIQ_3F
from gripstate.sim.grasp import PhysicsParams, run_grasp
from gripstate.sim.mjcf import ModelParams, sample_finger_params

# Documented tolerances (docs/simulator.md): nominal fingers within 1 degree of the quasistatic
# reference at the reported (integer) motor position; with the per-finger variations within 4.
NOMINAL_TOLERANCE_DEG = 1.0
VARIED_TOLERANCE_DEG = 4.0


def _free_closing(mp: ModelParams) -> tuple[np.ndarray, np.ndarray]:
    rec = run_grasp(ROBOTIQ_3F, mp, PhysicsParams(), None)
    q_rows = rec.truth_q[np.searchsorted(rec.truth_t, rec.t)]  # (T, F, J) true angles on rows
    return rec.g, deg(q_rows)


@pytest.fixture(scope="module")
def nominal() -> tuple[np.ndarray, np.ndarray]:
    return _free_closing(ModelParams())


def test_free_closing_matches_reference(nominal):
    g, q = nominal
    for f in range(ROBOTIQ_3F.n_fingers):
        err = np.abs(q[:, f] - fh_reference_deg(g[:, f]))
        assert err.max() < NOMINAL_TOLERANCE_DEG, err.max(axis=0)
    # the phases really happen: joint 3 reaches its stop, joint 2 sweeps its range
    assert q[:, 0, 2].min() == pytest.approx(-55.0, abs=1.0)
    assert q[:, 0, 1].max() == pytest.approx(90.0, abs=1.0)


def test_free_finger_stops_at_240(nominal):
    g, q = nominal
    assert g.max() <= ROBOTIQ_3F.motor_closed
    np.testing.assert_allclose(q[-1, 0], [70.0, 90.0, -55.0], atol=1.0)


def test_varied_fingers_close_within_tolerance_and_differ():
    mp = ModelParams(fingers=sample_finger_params(ROBOTIQ_3F, np.random.default_rng(0)))
    g, q = _free_closing(mp)
    errs = [np.abs(q[:, f] - fh_reference_deg(g[:, f])).max() for f in range(3)]
    assert max(errs) < VARIED_TOLERANCE_DEG, errs
    assert len({round(e, 3) for e in errs}) == 3  # B and C do not behave exactly like A


def _blocked(phalanx: int, g_block: float) -> tuple[np.ndarray, int, int]:
    """Finger A closing onto a fixed post in front of ``phalanx``: (q (T, J) deg, hit, end)."""
    post = post_in_front_of(ROBOTIQ_3F, 0, phalanx, g_block, radius_m=0.012)
    rec = run_grasp(ROBOTIQ_3F, ModelParams(), PhysicsParams(), post, fixed=True)
    force = rec.force[:, 0, phalanx]
    hit = int(np.argmax(force > 0.5))
    assert force[hit] > 0.5, "the post was never touched"
    q = deg(rec.truth_q[np.searchsorted(rec.truth_t, rec.t)])[:, 0]
    end = hit + int(np.argmax(q[hit:, phalanx + 1]))  # until the next joint stops closing
    assert np.ptp(q[: hit + 1, phalanx]) > 10.0 or np.ptp(q[: hit + 1, 0]) > 10.0
    return q, hit, end


def test_blocked_proximal_keeps_its_angle_while_the_medial_closes():
    q, hit, end = _blocked(0, 50.0)
    assert abs(q[end, 0] - q[hit, 0]) < 1.0
    assert np.ptp(q[hit:, 0]) < 1.0
    assert q[end, 1] - q[hit, 1] > 60.0


def test_blocked_medial_lets_the_distal_close():
    # The distal sweeps its range while the medial stays on the post. Joint 1 falls back a few
    # degrees as the medial slides on the post, and joint 2 follows by the same geometry
    # (documented in docs/simulator.md); F&H assume both hold exactly.
    q, hit, end = _blocked(1, 100.0)
    d_next = q[end, 2] - q[hit, 2]
    assert d_next > 60.0
    assert abs(q[end, 1] - q[hit, 1]) < 0.2 * d_next
    assert abs(q[end, 0] - q[hit, 0]) < 5.0
