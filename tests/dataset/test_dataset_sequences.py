import numpy as np
import pytest

from gripstate.dataset import split_grasps


def test_batch_pads_inputs_with_last_sample_and_targets_with_nan(make_synthetic_dataset):
    ds = make_synthetic_dataset(n_grasps=5)
    b = ds.batch()
    N, T, F = b.g.shape
    assert (N, F) == (5, 3) and T == b.lengths.max()
    assert b.c.shape == (N, T, 3, 3) and b.q.shape == (N, T, 3, 3)
    short = int(np.argmin(b.lengths))
    n = b.lengths[short]
    assert n < T
    assert (b.g[short, n:] == b.g[short, n - 1]).all()
    assert np.isnan(b.q[short, n:]).all() and not b.mask[short, n:].any()
    assert b.mask.sum() == np.isfinite(ds.frame[ds.hand.q_columns].to_numpy()).sum()


def test_per_finger_round_trip(make_synthetic_dataset):
    b = make_synthetic_dataset(n_grasps=3).batch()
    pf = b.per_finger()
    assert pf.g.shape == (9, b.g.shape[1], 1)
    assert pf.grasps[4] == f"{b.grasps[1]}/B"
    np.testing.assert_array_equal(pf.c[4, :, 0], b.c[1, :, 1])
    np.testing.assert_array_equal(b.join_fingers(pf.q, 3), b.q)


def test_subset_trims_padding(make_synthetic_dataset):
    b = make_synthetic_dataset(n_grasps=4).batch()
    i = int(np.argmin(b.lengths))
    s = b.subset([i])
    assert s.g.shape[1] == b.lengths[i] and s.grasps == [b.grasps[i]]


def test_split_is_seeded_whole_grasps_and_order_free():
    ids = [f"g{i:02d}" for i in range(20)]
    train, test = split_grasps(ids, seed=3)
    assert len(test) == 4 and set(train) | set(test) == set(ids) and not set(train) & set(test)
    assert split_grasps(ids, seed=3) == (train, test)
    rev_train, rev_test = split_grasps(ids[::-1], seed=3)
    assert sorted(rev_test) == sorted(test)
    assert split_grasps(ids, seed=4)[1] != test


def test_split_by_object_keeps_test_objects_unseen():
    ids = [f"g{i:02d}" for i in range(30)]
    objects = [f"o{i // 3}" for i in range(30)]
    train, test = split_grasps(ids, objects, seed=0, by_object=True)
    of = dict(zip(ids, objects, strict=True))
    assert {of[g] for g in train}.isdisjoint({of[g] for g in test})
    assert len({of[g] for g in test}) == 2


def test_split_rejects_bad_fractions():
    with pytest.raises(ValueError, match="test_fraction"):
        split_grasps(["a", "b"], test_fraction=1.0)


def test_a_batch_from_arrays_has_whole_sequences_at_the_rate_and_refuses_bad_shapes():
    from gripstate.dataset.sequences import SequenceBatch

    g, c = np.zeros((2, 5, 3)), np.zeros((2, 5, 3, 3))
    b = SequenceBatch.from_arrays(g, c, ("A", "B", "C"), rate_hz=25.0)
    assert b.lengths.tolist() == [5, 5] and b.valid.all() and not b.mask.any()
    np.testing.assert_allclose(b.t[1], np.arange(5) * 0.04)
    assert b.q.shape == (2, 5, 3, 3) and b.grasps == ["grasp-0", "grasp-1"]
    with pytest.raises(ValueError, match="c \\(N, T, F, S\\)"):
        SequenceBatch.from_arrays(g, c[:, :4], ("A", "B", "C"))
    with pytest.raises(ValueError, match="2 finger names for 3"):
        SequenceBatch.from_arrays(g, c, ("A", "B"))
