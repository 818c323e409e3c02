"""align_to_rows and end_at_first_occlusion: properties on small random arrays."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gripstate.dataset.align import align_to_rows
from gripstate.groundtruth.label import end_at_first_occlusion


@st.composite
def recordings(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    M = draw(st.integers(1, 25))
    gaps = rng.choice([1 / 30, 1 / 30, 1 / 30, 0.02, 0.2], size=M) * rng.uniform(0.8, 1.2, M)
    t_frames = np.cumsum(gaps) - gaps[0] + rng.uniform(-0.1, 0.1)
    q = rng.normal(size=(M, 3))
    q[rng.random((M, 3)) < 0.1] = np.nan
    t_rows = np.sort(rng.uniform(t_frames[0] - 0.1, t_frames[-1] + 0.1, size=40))
    t_rows[:3] = t_frames[: min(3, M)][0]  # some rows exactly on a frame
    max_gap = draw(st.sampled_from([0.04, 0.05, 0.1]))
    return t_frames, q, t_rows, max_gap


@settings(max_examples=60, deadline=None, derandomize=True)
@given(recordings(), st.integers(0, 39))
def test_a_row_never_uses_frames_further_than_the_interval(rec, row) -> None:  # type: ignore[no-untyped-def]
    t_frames, q, t_rows, max_gap = rec
    base = align_to_rows(t_frames, q, t_rows, max_gap)
    t = t_rows[row]
    for far in (t_frames > t + max_gap, t_frames < t - max_gap):  # future, then past
        changed = q.copy()
        changed[far] = 1e6
        again = align_to_rows(t_frames, changed, t_rows, max_gap)
        np.testing.assert_array_equal(again[row], base[row])


@settings(max_examples=60, deadline=None, derandomize=True)
@given(recordings())
def test_values_lie_between_neighbours_and_gaps_stay_nan(rec) -> None:  # type: ignore[no-untyped-def]
    t_frames, q, t_rows, max_gap = rec
    out = align_to_rows(t_frames, q, t_rows, max_gap)
    i = np.searchsorted(t_frames, t_rows, side="right") - 1
    for r, t in enumerate(t_rows):
        if i[r] < 0 or (i[r] == len(t_frames) - 1 and t > t_frames[-1]):
            assert np.isnan(out[r]).all()  # no extrapolation before/after the frames
            continue
        if t == t_frames[i[r]]:
            np.testing.assert_array_equal(out[r], q[i[r]])
            continue
        j = i[r] + 1
        if t_frames[j] - t_frames[i[r]] > max_gap:
            assert np.isnan(out[r]).all()  # gap longer than the limit
            continue
        lo = np.minimum(q[i[r]], q[j])
        hi = np.maximum(q[i[r]], q[j])
        finite = np.isfinite(lo) & np.isfinite(hi)
        assert np.all(np.isnan(out[r][~finite]))
        assert np.all(
            (out[r][finite] >= lo[finite] - 1e-12) & (out[r][finite] <= hi[finite] + 1e-12)
        )


def test_linear_motion_is_interpolated_exactly_onto_50hz_rows() -> None:
    t_frames = np.arange(0, 1.0, 1 / 30)
    q = np.stack([2 * t_frames, -t_frames + 0.5], axis=1)
    t_rows = np.arange(0, 0.96, 0.02)
    out = align_to_rows(t_frames, q, t_rows, max_gap_s=0.05)
    np.testing.assert_allclose(out, np.stack([2 * t_rows, -t_rows + 0.5], axis=1), atol=1e-12)


def test_a_missing_frame_longer_than_the_limit_leaves_rows_nan() -> None:
    t_frames = np.array([0.0, 1 / 30, 3 / 30, 4 / 30])  # frame 2 dropped: a 67 ms gap
    q = np.arange(4.0)[:, None]
    t_rows = np.array([0.02, 0.04, 0.06, 0.10, 0.12])
    out = align_to_rows(t_frames, q, t_rows, max_gap_s=0.05)[:, 0]
    assert np.isfinite(out[[0, 4]]).all() and np.isnan(out[[1, 2]]).all()
    assert out[3] == pytest.approx(2.0)  # 0.1 s is exactly frame 2's slot: frame at 3/30 = 0.1
    wide = align_to_rows(t_frames, q, t_rows, max_gap_s=0.1)[:, 0]
    assert np.isfinite(wide).all()


def test_align_rejects_unsorted_frames() -> None:
    with pytest.raises(ValueError, match="strictly increasing"):
        align_to_rows(np.array([0.0, 0.0]), np.zeros((2, 1)), np.array([0.0]), 0.05)
    with pytest.raises(ValueError, match=r"\(M, K\)"):
        align_to_rows(np.array([0.0]), np.zeros(1), np.array([0.0]), 0.05)


def test_sequence_ends_at_the_first_occlusion_of_any_joint() -> None:
    q = np.ones((10, 3, 3))
    q[6, 1, 2] = np.nan  # finger 1's distal joint unseen in frame 6 (partial occlusion)
    q[8:, 1] = 5.0  # seen again later: still ended
    q[:2, 2] = np.nan  # finger 2 starts unseen: its sequence starts at frame 2
    out = end_at_first_occlusion(q)
    assert np.isnan(out[6:, 1]).all() and np.isfinite(out[:6, 1]).all()
    assert np.isfinite(out[:, 0]).all()
    assert np.isnan(out[:2, 2]).all() and np.isfinite(out[2:, 2]).all()
    assert np.isfinite(q[8:, 1]).all(), "input untouched"


def test_dropouts_up_to_the_tolerance_do_not_end_the_sequence() -> None:
    q = np.ones((10, 1, 3))
    q[3, 0, 0] = np.nan  # one frame lost
    q[6:8, 0, 1] = np.nan  # two frames lost
    one = end_at_first_occlusion(q, max_dropout_frames=1)
    assert np.isnan(one[3]).all() and np.isfinite(one[4:6]).all() and np.isnan(one[6:]).all()
    two = end_at_first_occlusion(q, max_dropout_frames=2)
    assert np.isfinite(two[8:]).all() and np.isnan(two[6:8]).all()


def test_joints_the_layout_cannot_measure_do_not_end_a_finger() -> None:
    q = np.ones((5, 1, 3))
    q[:, 0, 2] = np.nan  # no distal tag at all
    meas = np.array([[True, True, False]])
    out = end_at_first_occlusion(q, meas)
    assert np.isfinite(out[:, 0, :2]).all()
