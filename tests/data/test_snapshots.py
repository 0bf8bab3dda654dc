"""Tests of softkoop.data.snapshots: snapshot pairs (3.14-3.16), delay embedding (3.18/4.15), filtering
and splitting."""
import logging

import numpy as np
import pytest

from softkoop.data.snapshots import (delay_states, embed, moving_average, shift_state, snapshot_pairs,
                                split_trajectory, state_dim, state_names)
from softkoop.data.trajectory import Trajectory


def _tiny(T=5, t0=0.0):
    """n = 2 outputs y[k] = (10k, 10k + 1), m = 1 input u[k] = 100 + k: every entry tells its origin."""
    k = np.arange(T, dtype=float)
    return Trajectory(t0 + 0.1 * k, np.column_stack([10 * k, 10 * k + 1]), (100 + k)[:, None])


def test_pairs_without_delays():
    p = snapshot_pairs(_tiny())
    np.testing.assert_array_equal(p.x, [[0, 1], [10, 11], [20, 21], [30, 31]])
    np.testing.assert_array_equal(p.x_next, [[10, 11], [20, 21], [30, 31], [40, 41]])
    np.testing.assert_array_equal(p.u, [[100], [101], [102], [103]])     # u[k] drives x[k] -> x[k+1]
    assert (len(p), p.n_outputs, p.n_inputs, p.n_delays, p.w) == (4, 2, 1, 0, None)
    assert p.Ts == pytest.approx(0.1)


def test_pairs_with_one_delay_by_hand():
    # x[k] = [y[k], y[k-1], u[k-1]] for k = 1 .. 4; pairs k = 1 .. 3
    p = snapshot_pairs(_tiny(), n_delays=1)
    np.testing.assert_array_equal(p.x, [[10, 11, 0, 1, 100],
                                        [20, 21, 10, 11, 101],
                                        [30, 31, 20, 21, 102]])
    np.testing.assert_array_equal(p.x_next, [[20, 21, 10, 11, 101],
                                             [30, 31, 20, 21, 102],
                                             [40, 41, 30, 31, 103]])
    np.testing.assert_array_equal(p.u, [[101], [102], [103]])


def test_pairs_with_two_delays_by_hand():
    # x[k] = [y[k], y[k-1], y[k-2], u[k-1], u[k-2]] for k = 2 .. 4; pairs k = 2, 3
    p = snapshot_pairs(_tiny(), n_delays=2)
    np.testing.assert_array_equal(p.x, [[20, 21, 10, 11, 0, 1, 101, 100],
                                        [30, 31, 20, 21, 10, 11, 102, 101]])
    np.testing.assert_array_equal(p.x_next, [[30, 31, 20, 21, 10, 11, 102, 101],
                                             [40, 41, 30, 31, 20, 21, 103, 102]])
    np.testing.assert_array_equal(p.u, [[102], [103]])
    assert p.x.shape[1] == state_dim(2, 1, 2) == 8


def test_state_names_follow_the_layout():
    assert state_names(2, 1, 2) == ["y1", "y2", "y1[-1]", "y2[-1]", "y1[-2]", "y2[-2]", "u1[-1]", "u1[-2]"]
    assert state_names(3, 2, 0) == ["y1", "y2", "y3"]
    assert state_dim(6, 3, 1) == 6 + 9


@pytest.mark.parametrize("d", [0, 1, 2, 3])
def test_embed_and_shift_state_agree_with_delay_states(d):
    rng = np.random.default_rng(d)
    T, n, m = 9, 2, 3
    y, u = rng.normal(size=(T, n)), rng.normal(size=(T, m))
    X = delay_states(y, u, d)                                      # rows k = d .. T-1
    for k in range(d, T - 1):
        x = embed(y[k - d: k + 1], u[k - d: k], d)
        np.testing.assert_array_equal(x, X[k - d])
        np.testing.assert_array_equal(shift_state(x, y[k + 1], u[k], n, m, d), X[k - d + 1])


def test_embed_checks_history_lengths():
    with pytest.raises(ValueError, match=r"y_hist: expected shape \(3, \?\), received \(2, 2\)"):
        embed(np.zeros((2, 2)), np.zeros((2, 1)), 2)
    with pytest.raises(ValueError, match=r"u_hist: expected shape \(2, \?\), received \(1, 1\)"):
        embed(np.zeros((3, 2)), np.zeros((1, 1)), 2)


def test_pairs_never_straddle_trajectories_and_skip_short_ones():
    a, b = _tiny(4), _tiny(3, t0=10.0)
    short = _tiny(2, t0=20.0)                                      # < n_delays + 2 = 3 samples
    p = snapshot_pairs([a, short, b], n_delays=1)
    assert len(p) == 2 + 1
    # no pair maps the end of a to the start of b
    np.testing.assert_array_equal(p.x_next[:, :2], [[20, 21], [30, 31], [20, 21]])
    with pytest.raises(ValueError, match="data: expected trajectories of at least n_delays \\+ 2 = 4"):
        snapshot_pairs([short, b], n_delays=2)


def test_loads_are_carried_and_must_be_consistent():
    tr = _tiny()
    loaded = Trajectory(tr.t, tr.y, tr.u, w=np.arange(5.0)[:, None])
    p = snapshot_pairs([loaded, loaded], n_delays=1)
    np.testing.assert_array_equal(p.w.ravel(), [1, 2, 3, 1, 2, 3])
    with pytest.raises(ValueError, match="every trajectory or none to carry a load w"):
        snapshot_pairs([loaded, tr])


def test_argument_errors():
    with pytest.raises(ValueError, match="n_delays: expected an integer >= 0, received -1"):
        snapshot_pairs(_tiny(), n_delays=-1)
    with pytest.raises(ValueError, match="data: expected at least one Trajectory"):
        snapshot_pairs([])
    with pytest.raises(TypeError, match=r"data\[1\]: expected a softkoop.Trajectory"):
        snapshot_pairs([_tiny(), np.zeros((3, 2))])
    other = Trajectory(np.arange(3.0), np.zeros((3, 3)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"data\[1\]: expected n=2 outputs and m=1 inputs"):
        snapshot_pairs([_tiny(), other])


def test_uneven_sampling_is_reported(caplog):
    tr = Trajectory([0.0, 0.1, 0.2, 0.5, 0.6], np.zeros((5, 1)), np.zeros((5, 1)))
    with caplog.at_level(logging.WARNING, logger="softkoop.data.snapshots"):
        p = snapshot_pairs(tr)
    assert p.Ts == pytest.approx(0.1)
    assert "sampling periods vary" in caplog.text


def test_moving_average_by_hand():
    tr = Trajectory(np.arange(5.0), np.array([[0.0], [3.0], [6.0], [3.0], [0.0]]), np.zeros((5, 1)))
    f = moving_average(tr, window=3.0)
    # centred 3-sample mean, shrinking at the ends
    np.testing.assert_allclose(f.y.ravel(), [1.5, 3.0, 4.0, 3.0, 1.5])
    np.testing.assert_array_equal(f.u, tr.u)
    np.testing.assert_array_equal(f.t, tr.t)


def test_split_trajectory():
    tr = _tiny(10)
    a, b = split_trajectory(tr, [0.3, 0.5])
    np.testing.assert_array_equal(a.y[:, 0], [0, 10, 20])
    np.testing.assert_array_equal(b.y[:, 0], [30, 40, 50, 60, 70])
    with pytest.raises(ValueError, match="lengths: expected pieces totalling at most"):
        split_trajectory(tr, [0.5, 0.6])
