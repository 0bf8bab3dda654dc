"""softkoop.data.filters: the Sec. 3.3.2 moving-average processing."""
import numpy as np
import pytest

from softkoop.data.filters import thesis_filter
from softkoop.data.snapshots import moving_average
from softkoop.data.trajectory import Trajectory


def _traj(T=200, Ts=0.02, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(T) * Ts
    return Trajectory(t, rng.normal(size=(T, 6)), rng.uniform(0, 10, size=(T, 3)))


def test_positions_once_velocities_twice():
    tr = _traj()
    out = thesis_filter(tr, 1.0)
    once = moving_average(tr, 1.0)
    twice = moving_average(once, 1.0)
    np.testing.assert_allclose(out.y[:, :3], once.y[:, :3])       # Sec. 3.3.2: all outputs once
    np.testing.assert_allclose(out.y[:, 3:], twice.y[:, 3:])      # the velocities a second time
    assert not np.allclose(out.y[:, 3:], once.y[:, 3:])
    np.testing.assert_array_equal(out.u, tr.u)
    np.testing.assert_array_equal(out.t, tr.t)


def test_constant_signal_unchanged_and_list_input():
    t = np.arange(100) * 0.02
    tr = Trajectory(t, np.full((100, 4), 3.0), np.zeros((100, 1)))
    out = thesis_filter([tr, tr], 0.5, velocity_columns=[1])
    assert isinstance(out, list) and len(out) == 2
    np.testing.assert_allclose(out[0].y, 3.0)


def test_noise_is_reduced():
    out = thesis_filter(_traj(T=1000))
    assert out.y.std() < 0.3          # white noise of std 1 averaged over 50 samples (~0.14)


def test_bad_arguments():
    tr = _traj()
    with pytest.raises(ValueError, match="window"):
        thesis_filter(tr, 0.0)
    with pytest.raises(ValueError, match="velocity_columns"):
        thesis_filter(tr, 1.0, velocity_columns=[6])
    with pytest.raises(TypeError, match="data"):
        thesis_filter(np.zeros((3, 3)))
