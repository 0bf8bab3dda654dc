"""softkoop.analysis.tracking: short-horizon prediction errors and settling times."""
import numpy as np
import pytest

from softkoop.analysis.tracking import settle_time, tip_error
from softkoop.data.trajectory import Trajectory


class _Shift:
    """y+ = y + u (exact for data generated that way); ``bias`` is added to every prediction step."""
    n_delays = 0

    def __init__(self, bias=0.0):
        self.bias = bias

    def simulate(self, y0, u, history=None, scale=1.0):
        y = [np.asarray(y0, float)]
        for uk in u:
            y.append(y[-1] + scale * uk + self.bias)
        return np.array(y)


def _data(T=60):
    rng = np.random.default_rng(1)
    u = rng.normal(size=(T, 2))
    y = np.vstack([np.zeros(2), np.cumsum(u[:-1], axis=0)])
    return Trajectory(np.arange(T) * 0.05, y, u)


def test_exact_model_has_zero_error_and_bias_accumulates():
    tr = _data()
    assert tip_error(_Shift(), tr, 10) == pytest.approx(0.0, abs=1e-12)
    # a constant bias b per step on both outputs gives |H b [1, 1]| after H steps
    assert tip_error(_Shift(0.01), tr, 10) == pytest.approx(10 * 0.01 * np.sqrt(2))
    assert tip_error(_Shift(0.01), tr, 10, columns=[1]) == pytest.approx(0.1)
    assert tip_error(_Shift(), tr, 5, scale=0.0) > 0          # simulate kwargs are passed through


def test_tip_error_bad_arguments():
    tr = _data(12)
    with pytest.raises(ValueError, match="traj: expected more than"):
        tip_error(_Shift(), tr, 12)
    with pytest.raises(ValueError, match="columns"):
        tip_error(_Shift(), tr, 2, columns=[5])
    with pytest.raises(TypeError, match="traj"):
        tip_error(_Shift(), np.zeros((5, 2)))


def test_settle_time():
    t = np.arange(10.0)
    x = np.array([0, 0, 1, 0.2, 1.1, 0.98, 1.01, 0.99, 1.0, 1.0])
    assert settle_time(t, x, 1.0, 0.025) == 5.0          # last excursion at t = 4
    assert settle_time(t, np.ones(10), 1.0, 0.025) == 0.0
    assert settle_time(t, np.r_[np.ones(9), 0.0], 1.0, 0.025) == np.inf
    with pytest.raises(ValueError, match="x: expected shape"):
        settle_time(t, x[:5], 1.0, 0.1)


class _Recorder:
    """Records the first output of each prediction: the window start, whatever the model's delays."""

    def __init__(self, n_delays):
        self.n_delays, self.starts = n_delays, []

    def simulate(self, y0, u, history=None):
        self.starts.append(float(y0[0]))
        assert (history is None) == (self.n_delays == 0)
        return np.tile(y0, (len(u), 1))


def test_every_model_scored_on_the_same_windows_given_one_history():
    tr = Trajectory(np.arange(40) * 0.05, np.column_stack([np.arange(40.0), np.zeros(40)]), np.zeros((40, 1)))
    plain, delayed = _Recorder(0), _Recorder(3)
    tip_error(plain, tr, 5, history=3)
    tip_error(delayed, tr, 5, history=3)
    assert plain.starts == delayed.starts and plain.starts[0] == 3.0
    with pytest.raises(ValueError, match="history: expected at least the model's 3 delays, received 1"):
        tip_error(_Recorder(3), tr, 5, history=1)
