"""The shared model base (softkoop._model.DynamicalModel, issue 10 section 3): one ``predict_trajectory``,
the history contract, ``Ts_`` / ``n_delays``, the divergence and input-range checks, and the file hooks."""
import logging

import numpy as np
import pytest

import softkoop as sk
from softkoop import Trajectory
from softkoop._model import DynamicalModel, ExtrapolationError, ModelFileError, load_model
from softkoop.baselines import ARX, BaselineModel, SubspaceModel
from softkoop.koopman import KoopmanModel
from softkoop.loads.models import LoadedLinearKoopman


class Integrator(DynamicalModel):
    """y[k+1] = y[k] + u[k] - 0.5 (y[k] - y[k-1]) with one past sample (a hand-written model)."""

    n_delays = 1

    def fit(self, data):
        self.Ts_, self.n_outputs_, self.n_inputs_ = 0.1, 1, 1
        self._record_range(data.y, data.u)
        return self

    def simulate(self, y0, u, history=None):
        (y_prev,), _ = self._history_arrays(history, 1)
        u = np.asarray(u, float)
        self._check_input_range(u)
        Y = np.empty((u.shape[0] + 1, 1))
        Y[0], prev = y0, y_prev
        for k in range(u.shape[0]):
            Y[k + 1] = Y[k] + u[k] - 0.5 * (Y[k] - prev)
            prev = Y[k]
        return self._mark_divergence(Y)


def _recorded(T=30, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.uniform(-0.1, 0.1, (T, 1))
    y = np.zeros((T, 1))
    for k in range(1, T - 1):
        y[k + 1] = y[k] + u[k] - 0.5 * (y[k] - y[k - 1])
    return Trajectory(0.1 * np.arange(T), y, u)


def test_every_model_shares_one_predict_trajectory():
    for cls in (sk.LinearKoopman, sk.BilinearKoopman, sk.NonlinearKoopman, sk.ContinuousKoopman,
                SubspaceModel, ARX, Integrator):
        assert issubclass(cls, DynamicalModel)
        assert cls.predict_trajectory is DynamicalModel.predict_trajectory, cls
    assert issubclass(KoopmanModel, DynamicalModel) and issubclass(BaselineModel, DynamicalModel)
    # the load-aware models only pick the load and defer to the base
    assert LoadedLinearKoopman.predict_trajectory.__qualname__ == "_Loaded.predict_trajectory"


def test_predict_trajectory_is_aligned_with_the_recording():
    tr = _recorded()
    model = Integrator().fit(tr)
    y_hat = model.predict_trajectory(tr)
    assert y_hat.shape == tr.y.shape
    np.testing.assert_array_equal(y_hat[:2], tr.y[:2])            # history and start: recorded
    np.testing.assert_allclose(y_hat, tr.y, atol=1e-15)             # the exact model predicts exactly


def test_start_history_and_steps_select_one_window():
    tr = _recorded()
    model = Integrator().fit(tr)
    y_hat = model.predict_trajectory(tr, start=10, history=4, steps=5)
    assert y_hat.shape == (16, 1)                                   # rows 0..start recorded, then 5 steps
    np.testing.assert_array_equal(y_hat[:11], tr.y[:11])
    np.testing.assert_allclose(y_hat[11:], tr.y[11:16], atol=1e-15)
    # the same window by hand: y[10] and the 4 samples before it
    by_hand = model.simulate(tr.y[10], tr.u[10:15], history=(tr.y[6:10], tr.u[6:10]))
    np.testing.assert_array_equal(y_hat[10:], by_hand)


def test_predict_trajectory_argument_errors():
    tr = _recorded(10)
    model = Integrator().fit(tr)
    with pytest.raises(ValueError, match="history: expected an integer >= 1, received 0"):
        model.predict_trajectory(tr, history=0)
    with pytest.raises(ValueError, match="start: expected an integer >= 3, received 2"):
        model.predict_trajectory(tr, start=2, history=3)
    with pytest.raises(ValueError, match=r"traj: expected at least start \+ steps \+ 1 = 11 samples \(start=5, "
                                         r"history=1\), received 10"):
        model.predict_trajectory(tr, start=5, steps=5)
    with pytest.raises(RuntimeError, match="Integrator: call fit"):
        Integrator().predict_trajectory(tr)


def test_history_may_be_longer_than_needed_and_the_last_rows_are_used():
    tr = _recorded()
    model = sk.LinearKoopman(sk.Monomials(1), n_delays=2).fit(tr)
    short = model.simulate(tr.y[10], tr.u[10:20], history=(tr.y[8:10], tr.u[8:10]))
    long = model.simulate(tr.y[10], tr.u[10:20], history=(tr.y[3:10], tr.u[3:10]))
    np.testing.assert_array_equal(short, long)
    with pytest.raises(TypeError, match="history: expected a pair \\(y_past, u_past\\), received ndarray"):
        model.simulate(tr.y[10], tr.u[10:20], history=tr.y[8:10])


def test_ts_alias_is_read_only_and_equals_ts_():
    tr = _recorded()
    model = sk.LinearKoopman(sk.Monomials(1)).fit(tr)
    assert model.Ts == model.Ts_ == pytest.approx(0.1)
    with pytest.raises(AttributeError):
        model.Ts = 0.2
    with pytest.raises(AttributeError, match=r"LinearKoopman: Ts is learned by fit\(...\); call fit first"):
        sk.LinearKoopman().Ts
    assert getattr(sk.LinearKoopman(), "Ts", None) is None          # what the controllers' getattr relies on


def test_divergence_step_uses_the_stated_multiple_of_the_range(caplog):
    model = Integrator().fit(_recorded())
    lo, hi = model.y_range_
    bound = (hi + lo) / 2 + 10 * (hi - lo)
    Y = np.array([[0.0], [bound[0] * 0.99], [bound[0] * 1.01], [0.0]])
    assert model.divergence_step(Y) == 2
    assert model.divergence_step(np.array([[0.0], [np.nan]])) == 1
    assert model.divergence_step(np.zeros((3, 1))) is None
    model.divergence_factor = None                                  # only non-finite values count
    assert model.divergence_step(Y) is None
    model.divergence_factor = 10.0
    with caplog.at_level(logging.WARNING, logger="softkoop"):
        out = model._mark_divergence(Y.copy())
    assert np.isinf(out[2:]).all() and np.isfinite(out[:2]).all()
    assert "Integrator.simulate: the rollout diverged at step 2 of 3 (the output left 10 x the training output range)" in caplog.text


def test_inputs_far_outside_the_training_range_are_refused():
    tr = _recorded()
    model = Integrator().fit(tr)                                    # trained on |u| <= 0.1
    with pytest.raises(ExtrapolationError, match=r"u: expected inputs within 10 x the training range, u\[:, 0\] in "
                                                  r"\[.*\] \(trained on \[.*\]\), received u\[3, 0\] = 1e\+06"):
        model.simulate(0.0, np.array([[0.0], [0.0], [0.0], [1e6]]), history=(np.zeros((1, 1)), np.zeros((1, 1))))
    model.divergence_factor = None
    assert model.simulate(0.0, np.array([[1e6]]), history=(np.zeros((1, 1)), np.zeros((1, 1)))).shape == (2, 1)


def test_a_model_without_file_hooks_cannot_be_saved(tmp_path):
    model = Integrator().fit(_recorded())
    with pytest.raises(NotImplementedError, match="Integrator cannot be saved"):
        model.save(tmp_path / "m.npz")
    with pytest.raises(ModelFileError, match="class: Integrator cannot be loaded from a file"):
        Integrator._from_file(None, {})


def test_file_round_trip_keeps_ts_history_and_ranges(tmp_path):
    tr = _recorded()
    model = sk.NonlinearKoopman(sk.Monomials(2), n_delays=1, divergence_factor=4.0).fit(tr)
    back = load_model(model.save(tmp_path / "m"))
    assert (back.Ts_, back.n_delays, back.divergence_factor) == (model.Ts_, 1, 4.0)
    np.testing.assert_array_equal(back.y_range_, model.y_range_)
    np.testing.assert_array_equal(back.u_range_, model.u_range_)
    assert sk.load_model is load_model


def test_every_model_answers_history_needed_on_the_base():
    rng = np.random.default_rng(0)
    data = Trajectory(0.1 * np.arange(120), rng.normal(size=(120, 2)), rng.normal(size=(120, 1)))
    assert Integrator().history_needed() == 1                       # the base: n_delays
    assert sk.LinearKoopman(sk.Monomials(1), n_delays=3).history_needed() == 3
    assert ARX(delays=2).history_needed() == 2
    # a state-space model: the samples that make its initial state observable, ceil(order / n) - 1
    assert SubspaceModel(order=5, block_rows=5).fit(data).history_needed() == 2
    assert SubspaceModel(order=4).history_needed(n_outputs=1) == 3
    from softkoop.mpc import StateHistory

    model = sk.LinearKoopman(sk.Monomials(1), n_delays=2).fit(data)
    h = StateHistory.for_model(model)
    assert (h.n, h.m, h.d, h.n_x) == (2, 1, 2, 2 + 3 * 2)
