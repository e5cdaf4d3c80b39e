"""Section 4 equations against values computed by hand, and fusion invariants."""

import math

import numpy as np
import pytest

from uav_marl.sim import belief

LN9 = math.log(9.0)  # ln(0.9 / 0.1)


def test_increment_eq14_by_hand():
    sensed = np.array([[[True, True, False]]])
    detections = np.array([[[True, False, True]]])  # a detection outside S is ignored
    inc = belief.log_odds_increment(detections, sensed, 0.9, 0.1)
    np.testing.assert_allclose(inc, [[[-LN9, LN9, 0.0]]])
    # P_D = 0.8, P_F = 0.3: ln(0.3/0.8), ln(0.7/0.2)
    inc = belief.log_odds_increment(detections, sensed, 0.8, 0.3)
    np.testing.assert_allclose(inc[0, 0, :2], [math.log(0.3 / 0.8), math.log(0.7 / 0.2)])


def test_increment_clipped_when_infinite():
    sensed = np.ones((1, 1, 2), bool)
    detections = np.array([[[True, False]]])
    inc = belief.log_odds_increment(detections, sensed, 1.0, 0.0)
    assert np.isfinite(inc).all()
    assert inc[0, 0, 0] == -belief.Q_MAX and inc[0, 0, 1] == belief.Q_MAX
    assert belief.Q_MAX >= 10


def test_weights_eq17_by_hand():
    adjacency = np.array([[1, 1, 0], [1, 1, 0], [0, 0, 1]], bool)
    w = belief.fusion_weights(adjacency)
    expected = np.array([[2 / 3, 1 / 3, 0], [1 / 3, 2 / 3, 0], [0, 0, 1]])
    np.testing.assert_allclose(w, expected)


@pytest.mark.parametrize("seed", range(5))
def test_weight_rows_sum_to_one(seed):
    rng = np.random.default_rng(seed)
    n = rng.integers(1, 12)
    a = rng.random((n, n)) < 0.4
    a = a | a.T | np.eye(n, dtype=bool)
    w = belief.fusion_weights(a)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    assert (w[~a] == 0).all() and (w >= 0).all()


def test_fuse_log_odds_eq15_16_by_hand():
    # Two connected UAVs and one alone, maps of 1 x 2 cells, N_U = 3.
    q = np.array([[[1.0, 2.0]], [[3.0, -1.0]], [[5.0, 0.0]]])
    d = np.array([[[0.5, 0.0]], [[-1.0, 2.0]], [[1.0, 1.0]]])
    a = np.array([[1, 1, 0], [1, 1, 0], [0, 0, 1]], bool)
    eta = 0.1
    r0 = eta * q[0] + d[0] + d[1]  # [0.1 - 0.5, 0.2 + 2.0] = [-0.4, 2.2]
    r1 = eta * q[1] + d[0] + d[1]  # [0.3 - 0.5, -0.1 + 2.0] = [-0.2, 1.9]
    r2 = eta * q[2] + d[2]  # [1.5, 1.0]
    expected = np.stack([2 / 3 * r0 + 1 / 3 * r1, 1 / 3 * r0 + 2 / 3 * r1, r2])
    np.testing.assert_allclose(expected[0, 0], [-1 / 3, 6.3 / 3])
    np.testing.assert_allclose(belief.fuse_log_odds(q, d, a, eta), expected)


def test_fuse_log_odds_does_not_clip():
    q = np.full((1, 1, 1), 30.0)
    out = belief.fuse_log_odds(q, np.full((1, 1, 1), 15.0), np.ones((1, 1), bool), 1.0)
    assert out[0, 0, 0] == 45.0


def test_fuse_search_status_eq19_20_by_hand():
    e = np.array([[[0, 2, 0]], [[1, 0, 0]], [[0, 0, 3]]])
    sensed = np.array([[[True, False, False]], [[False, False, False]], [[False, True, False]]])
    a = np.array([[1, 1, 0], [1, 1, 1], [0, 1, 1]], bool)  # chain 0 - 1 - 2
    out = belief.fuse_search_status(e, sensed, a, t=5)
    # After own updates: E0 = [5,2,0], E1 = [1,0,0], E2 = [0,5,3]; one max round over N_i.
    np.testing.assert_array_equal(out, [[[5, 2, 0]], [[5, 5, 3]], [[1, 5, 3]]])


def test_fuse_search_status_never_decreases():
    rng = np.random.default_rng(0)
    e = rng.integers(0, 10, (6, 5, 4))
    for t in range(10, 20):
        a = rng.random((6, 6)) < 0.3
        a = a | a.T | np.eye(6, dtype=bool)
        new = belief.fuse_search_status(e, rng.random(e.shape) < 0.2, a, t)
        assert (new >= e).all()
        e = new


def test_fuse_uav_locations_two_hops():
    positions = np.array([[0, 0], [1, 0], [2, 0], [3, 0]])
    a = np.eye(4, dtype=bool)
    for i in range(3):
        a[i, i + 1] = a[i + 1, i] = True  # chain 0 - 1 - 2 - 3
    loc = belief.fuse_uav_locations(positions, a, (4, 2))
    # (21): UAV 1 marks 0, 1, 2; (22): UAV 0 takes the max with UAV 1's map -> 0, 1, 2 but not 3.
    np.testing.assert_array_equal(loc[0, :, 0], [1, 1, 1, 0])
    np.testing.assert_array_equal(loc[1, :, 0], [1, 1, 1, 1])
    np.testing.assert_array_equal(loc[3, :, 0], [0, 1, 1, 1])
    assert loc[:, :, 1].sum() == 0


def test_bad_adjacency_rejected():
    with pytest.raises(ValueError, match="true diagonal"):
        belief.fusion_weights(np.zeros((2, 2), bool))


def test_neighbour_table_pads_with_self():
    a = np.array([[1, 0, 1], [0, 1, 0], [1, 0, 1]], bool)
    table = belief.neighbour_table(a)
    assert table.shape == (3, 2)
    assert set(table[0]) == {0, 2} and set(table[1]) == {1}
