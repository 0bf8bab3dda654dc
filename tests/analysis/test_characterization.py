"""Tests of softkoop.analysis.characterization: repeated sinusoids (4.13, Fig. 4.4) and windowed errors (Table 4.1)."""
import numpy as np
import pytest

import softkoop as sk
from softkoop.analysis.characterization import repeated_sinusoids, window_errors
from softkoop.data.trajectory import Trajectory


class NoisyFilter:
    """y+ = a y + (1 - a) c u + noise: a stable linear plant with the Plant interface."""

    Ts, n_inputs, n_outputs = 0.1, 3, 2

    def __init__(self, noise=0.0, a=0.8):
        self.noise, self.a = noise, a
        self.c = np.array([[1.0, -0.5, -0.5], [0.0, 0.8, -0.8]]) * 0.01

    @property
    def u_bounds(self):
        return np.zeros(3), np.full(3, 10.0)

    def reset(self, seed=None):
        self.rng = np.random.default_rng(seed)
        self.y = np.zeros(2)
        return self.y.copy()

    def step(self, u):
        assert np.all(u >= 0) and np.all(u <= 10)          # the clip to u_bounds happened
        self.y = self.a * self.y + (1 - self.a) * self.c @ u + self.noise * self.rng.standard_normal(2)
        return self.y.copy()


def test_noise_free_periodic_plant_repeats_exactly():
    res = repeated_sinusoids(NoisyFilter(0.0), [2.0, 3.0], n_periods=4, skip=3, progress=False, seed=0)
    assert [r.period for r in res] == [2.0, 3.0]
    for r in res:
        assert r.n_periods >= 4
        assert np.max(r.distances) < 1e-6 * np.ptp(r.mean)       # every period equals the mean
        assert r.runs.shape == r.deviations.shape


def test_scatter_grows_with_noise_like_fig_4_4():
    quiet = repeated_sinusoids(NoisyFilter(1e-4), [2.0], 6, progress=False, seed=1)[0]
    loud = repeated_sinusoids(NoisyFilter(1e-3), [2.0], 6, progress=False, seed=1)[0]
    s_q, s_l = np.std(quiet.deviations), np.std(loud.deviations)
    assert 5 < s_l / s_q < 15                                     # linear plant: scatter scales with noise


def test_inputs_are_eq_4_13_clipped_to_bounds():
    r = repeated_sinusoids(NoisyFilter(), [2.0], 2, progress=False, seed=0)[0]
    u = r.trajectory.u
    assert u.min() == 0.0 and np.isclose(u.max(), 9.0, atol=0.05)  # 6 sin + 3 in [-3, 9], clipped at 0
    assert np.allclose(u[:, 0][:5], np.clip(6 * np.sin(2 * np.pi * np.arange(5) * 0.1 / 2.0) + 3, 0, 10))


def _filter_run(T, seed):
    """The noise-free NoisyFilter under T uniformly random inputs."""
    plant = NoisyFilter(0.0)
    u = np.random.default_rng(seed).uniform(0, 10, (T, 3))
    y = np.zeros((T, 2))
    plant.reset(0)
    for k in range(T - 1):
        y[k + 1] = plant.step(u[k])
    return Trajectory(plant.Ts * np.arange(T), y, u)


def test_window_errors_zero_for_the_true_model_and_positive_for_a_wrong_one():
    traj = _filter_run(400, 0)
    exact = sk.LinearKoopman(sk.Monomials(1)).fit(traj)
    e = window_errors(exact, traj, 2.0)
    # windows start at max(0, h) = 1, 21, ..., 361 (h = 1 past sample before the first)
    assert e.shape == (19,)
    assert np.max(e) < 1e-8
    delayed = sk.LinearKoopman(sk.Monomials(1), n_delays=1).fit(traj)
    assert np.max(window_errors(delayed, traj, 2.0, start=0.5)) < 1e-8
    biased = sk.LinearKoopman(sk.Monomials(1)).fit(Trajectory(traj.t, traj.y * 1.1, traj.u))
    assert np.mean(window_errors(biased, traj, 2.0)) > 1e-4


def test_windows_do_not_shift_with_the_delay_count():
    # issue 12: window_errors used to start at s = d, so models with more delays got other windows.
    # A model that predicts the measured trajectory exactly except at the samples right after s = 2 would
    # score 0 if its windows started at d = 2 and > 0 on the common grid.
    traj = _filter_run(200, 1)
    d0 = sk.LinearKoopman(sk.Monomials(1)).fit(traj)
    d2 = sk.LinearKoopman(sk.Monomials(1), n_delays=2).fit(traj)
    e0 = window_errors(d0, traj, 1.0, start=0.1, history=2)
    e2 = window_errors(d2, traj, 1.0, start=0.1, history=2)
    # same grid for both (start max(1, h=2) = 2, 12, ..., 182), whatever the model's own delays
    assert e0.shape == e2.shape == (19,)
    assert np.max(e2) < 1e-8 and np.max(e0) < 1e-8
    e_default = window_errors(d0, traj, 1.0, start=0.1)          # h = 1: windows 1, 11, ..., 181
    assert e_default.shape == (19,)
    with pytest.raises(ValueError, match="history: expected at least the model's n_delays=2 past samples, received 1"):
        window_errors(d2, traj, 1.0, history=1)


def test_window_errors_named_errors():
    traj = Trajectory(0.1 * np.arange(10), np.zeros((10, 2)), np.zeros((10, 3)))
    model = sk.LinearKoopman(sk.Monomials(1))
    with pytest.raises(ValueError, match="window"):
        window_errors(model, traj, 0.0)
    with pytest.raises(ValueError, match="complete window"):
        window_errors(model, traj, 5.0)
    with pytest.raises(ValueError, match="n_periods"):
        repeated_sinusoids(NoisyFilter(), [2.0], 1, progress=False)
