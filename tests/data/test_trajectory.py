"""Tests of softkoop.data.trajectory: the one data convention (samples are rows, u[k] held on [t[k], t[k+1]))."""
import numpy as np
import pytest

from softkoop.data.trajectory import Trajectory, as_trajectories


def _traj(T=6, n=2, m=3, **kw):
    rng = np.random.default_rng(0)
    return Trajectory(0.05 * np.arange(T), rng.normal(size=(T, n)), rng.normal(size=(T, m)), **kw)


def test_fields_dimensions_and_period():
    tr = _traj(w=np.ones((6, 1)), meta={"trial": 3})
    assert (len(tr), tr.n_outputs, tr.n_inputs) == (6, 2, 3)
    assert tr.Ts == pytest.approx(0.05)
    assert tr.y.dtype == float and tr.w.shape == (6, 1)
    # lists are accepted and converted
    tl = Trajectory([0, 1, 2], [[1], [2], [3]], [[0], [0], [0]])
    assert isinstance(tl.y, np.ndarray) and tl.y.shape == (3, 1)


def test_slice_keeps_rows_load_and_meta():
    tr = _traj(w=np.arange(6.0)[:, None], meta={"trial": 3})
    s = tr.slice(2, 5)
    np.testing.assert_array_equal(s.t, tr.t[2:5])
    np.testing.assert_array_equal(s.y, tr.y[2:5])
    np.testing.assert_array_equal(s.u, tr.u[2:5])
    np.testing.assert_array_equal(s.w.ravel(), [2, 3, 4])
    assert s.meta == {"trial": 3}


def test_frozen():
    tr = _traj()
    with pytest.raises(AttributeError):
        tr.y = np.zeros((6, 2))


def test_rows_of_y_and_u_must_match_t():
    t = np.arange(5.0)
    with pytest.raises(ValueError, match=r"u: expected shape \(5, \?\), received \(4, 1\)"):
        Trajectory(t, np.zeros((5, 2)), np.zeros((4, 1)))
    with pytest.raises(ValueError, match=r"y: expected shape \(5, \?\), received \(6, 2\)"):
        Trajectory(t, np.zeros((6, 2)), np.zeros((5, 1)))
    with pytest.raises(ValueError, match=r"w: expected shape \(5, \?\), received \(3, 1\)"):
        Trajectory(t, np.zeros((5, 2)), np.zeros((5, 1)), w=np.zeros((3, 1)))


def test_wrong_dimensions_are_not_promoted():
    t = np.arange(5.0)
    with pytest.raises(ValueError, match=r"y: expected shape \(5, \?\), received \(5,\)"):
        Trajectory(t, np.zeros(5), np.zeros((5, 1)))
    with pytest.raises(ValueError, match=r"t: expected shape \(\?,\), received \(5, 1\)"):
        Trajectory(t[:, None], np.zeros((5, 1)), np.zeros((5, 1)))


def test_nan_and_inf_are_rejected():
    t = np.arange(4.0)
    y = np.zeros((4, 2))
    y[2, 1] = np.nan
    with pytest.raises(ValueError, match="y: expected finite values, received 1 NaN or infinite entries"):
        Trajectory(t, y, np.zeros((4, 1)))
    u = np.zeros((4, 1))
    u[0] = np.inf
    with pytest.raises(ValueError, match="u: expected finite values"):
        Trajectory(t, np.zeros((4, 2)), u)


@pytest.mark.parametrize("t", [[0.0, 0.1, 0.1, 0.2], [0.0, 0.2, 0.1, 0.3]])
def test_times_must_strictly_increase(t):
    with pytest.raises(ValueError, match="t: expected strictly increasing times"):
        Trajectory(t, np.zeros((4, 1)), np.zeros((4, 1)))


def test_single_sample_has_no_period():
    tr = Trajectory([0.0], [[1.0]], [[0.0]])
    with pytest.raises(ValueError, match="Ts: a trajectory needs at least 2 samples"):
        tr.Ts


def test_as_trajectories():
    tr = _traj()
    assert as_trajectories("data", tr) == [tr]
    assert len(as_trajectories("data", (tr, tr))) == 2
    with pytest.raises(ValueError, match="data: expected at least one Trajectory"):
        as_trajectories("data", [])
    with pytest.raises(TypeError, match=r"data\[0\]: expected a softkoop.Trajectory, received ndarray"):
        as_trajectories("data", [np.zeros((3, 3))])
    with pytest.raises(ValueError, match=r"data\[1\]: expected n=2 outputs and m=3 inputs like data\[0\], "
                                         r"received n=2, m=1"):
        as_trajectories("data", [tr, _traj(m=1)])


@pytest.mark.parametrize("field", ["y", "u", "t", "w"])
def test_complex_data_is_refused_not_truncated_to_its_real_part(field):
    kw = {"t": 0.1 * np.arange(4), "y": np.zeros((4, 2)), "u": np.zeros((4, 1)), "w": np.zeros((4, 1))}
    kw[field] = kw[field] + 1j
    with pytest.raises(TypeError, match=rf"{field}: expected real values, received a complex array"):
        Trajectory(**kw)


def test_empty_trajectory_is_refused():
    with pytest.raises(ValueError, match=r"t: expected at least 1 sample, received an empty trajectory \(0 samples\)"):
        Trajectory(np.zeros(0), np.zeros((0, 2)), np.zeros((0, 1)))
    tr = _traj()
    with pytest.raises(ValueError, match="t: expected at least 1 sample"):
        tr.slice(3, 3)
