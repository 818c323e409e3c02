"""Network input features: ``cmax`` is the running maximum of a closing motion and starts over
when the motor retreats (an opening), and the batch and live forms of the features agree."""

from __future__ import annotations

import numpy as np
import pytest
from network_runs import cycle_path

from gripstate.dataset.sequences import SequenceBatch
from gripstate.estimators.networks.config import NetworkConfig
from gripstate.estimators.networks.features import (
    CMAX_RETREAT_COUNTS,
    FeatureStream,
    batch_features,
    contact_max,
)
from gripstate.hand import ROBOTIQ_3F


def test_cmax_is_the_running_maximum_while_the_motor_never_retreats_far():
    rng = np.random.default_rng(0)
    g = np.cumsum(rng.integers(0, 3, (2, 80, 3)), axis=1).astype(float)
    g[:, 40:50] -= np.linspace(0, CMAX_RETREAT_COUNTS - 1, 10)[None, :, None]  # a dip, not more
    c = rng.uniform(0, 1, (2, 80, 3, 3))
    np.testing.assert_array_equal(contact_max(g, c), np.maximum.accumulate(c, axis=1))


def test_cmax_starts_over_when_the_motor_retreats_and_a_reclose_does_not_inherit_it():
    g, c = cycle_path(np.random.default_rng(1), n=1)
    m = contact_max(g, c)
    opening_end = 110  # close 60 + dip 10 + opening 40
    # during the first closing, the contacts of 20..60 are remembered after they end
    assert (m[0, 65] >= 0.7).all()
    # after the opening, the re-close's cmax is the maximum since the opening ended (within
    # the last retreat's window), not the first closing's contacts
    assert (m[0, opening_end + 5 :] < 0.25).all()
    # and it is the running maximum of the re-close from then on
    t0 = opening_end + 5
    np.testing.assert_array_equal(
        m[0, t0 + 1 :], np.maximum(m[0, t0], np.maximum.accumulate(c[0, t0 + 1 :], axis=0))
    )


@pytest.mark.parametrize("layout", ["finger", "hand", "shared"])
def test_batch_and_live_features_agree_over_cycles_with_nan(layout):
    rng = np.random.default_rng(2)
    g, c = cycle_path(rng)
    c[1, 30, 2, 1] = np.nan  # a dropped reading: NaN in cmax until the motor retreats
    cfg = NetworkConfig(layout=layout, features=("g", "c", "dg", "cmax"))
    N, T = g.shape[:2]
    batch = SequenceBatch.from_arrays(g, c, ROBOTIQ_3F.finger_names)
    whole = batch_features(batch, cfg, ROBOTIQ_3F)  # (N, T, F, D)
    assert np.isnan(whole[1, 40:100, 2]).any() and not np.isnan(whole[1, -1]).any()
    live = FeatureStream(cfg, ROBOTIQ_3F)
    for n in range(N):
        live.reset()
        for t in range(T):
            feats, _ = live.step(g[n, t], c[n, t])
            np.testing.assert_array_equal(feats, whole[n, t])


def test_cmax_starts_over_only_strictly_beyond_the_retreat_and_never_without_one():
    g = np.array([[[100.0], [100 - CMAX_RETREAT_COUNTS], [100 - CMAX_RETREAT_COUNTS - 1]]])
    c = np.array([[[[0.9]], [[0.1]], [[0.2]]]])  # (1, 3, 1, 1)
    m = contact_max(g, c)[0, :, 0, 0]
    assert m.tolist() == [0.9, 0.9, 0.2]  # a tie is not a retreat; one count more is
    assert contact_max(g, c, None)[0, :, 0, 0].tolist() == [0.9, 0.9, 0.9]


def test_a_run_config_from_before_the_retreat_rule_keeps_the_running_maximum():
    from gripstate.training import preset

    new = preset("gripstate").network
    assert new.cmax_retreat_counts == CMAX_RETREAT_COUNTS
    old = {k: v for k, v in new.to_dict().items() if k != "cmax_retreat_counts"}
    assert NetworkConfig.from_dict(old).cmax_retreat_counts is None
    assert NetworkConfig.from_dict(new.to_dict()) == new
    with pytest.raises(ValueError, match="cmax_retreat_counts"):
        NetworkConfig(cmax_retreat_counts=-1.0)
