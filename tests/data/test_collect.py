"""The generic trial collector, on the 3-link arm and on a minimal plant without optional hooks."""
import numpy as np
import pytest

from softkoop.data.collect import collect, run_trial
from softkoop.data.inputs import RampAndHold, Sinusoids
from softkoop.systems import Plant, ThreeLinkArm
from softkoop.data.trajectory import Trajectory

REST = np.array([0.0, 1 / 3, 0.0, 2 / 3, 0.0, 1.0])


class FirstOrderLag:
    """y+ = a y + (1 - a) u: a plant with only the required interface (no simulate/sample_initial/w)."""

    Ts = 0.1
    n_outputs = 2
    n_inputs = 2

    def __init__(self):
        self.y = np.zeros(2)
        self.resets = 0

    @property
    def u_bounds(self):
        return -np.ones(2), np.ones(2)

    def reset(self, y0=None):
        self.resets += 1
        self.y = np.zeros(2) if y0 is None else np.asarray(y0, dtype=float)
        return self.y.copy()

    def step(self, u):
        self.y = 0.5 * self.y + 0.5 * np.asarray(u)
        return self.y.copy()


@pytest.fixture(scope="module")
def arm():
    return ThreeLinkArm()


@pytest.fixture(scope="module")
def gen(arm):
    lo, hi = arm.u_bounds
    return RampAndHold(lo, hi, arm.Ts, ramp_time=1.0, hold_time=1.0)


def test_layout_and_sample_count(arm, gen):
    data = collect(arm, gen, n_trials=3, duration=2.0, seed=0, progress=False)
    assert len(data) == 3 and all(isinstance(d, Trajectory) for d in data)
    assert sum(len(d) for d in data) == 3 * 40                  # T = duration / Ts per trial
    for i, d in enumerate(data):
        np.testing.assert_allclose(d.t, 0.05 * np.arange(40))
        assert d.y.shape == (40, 6) and d.u.shape == (40, 3) and d.w.shape == (40, 2)
        assert d.meta["trial"] == i
        lo, hi = arm.u_bounds
        assert np.all(d.u >= lo) and np.all(d.u <= hi)
        # every sample is a pose of the arm: consecutive link ends are 1/3 m apart
        ends = np.concatenate([np.zeros((40, 1, 2)), d.y.reshape(40, 3, 2)], axis=1)
        np.testing.assert_allclose(np.linalg.norm(np.diff(ends, axis=1), axis=2), 1 / 3, atol=1e-12)


def test_seed_determinism_and_random_initial_conditions(arm, gen):
    a = collect(arm, gen, n_trials=2, duration=1.0, seed=7, progress=False)
    b = collect(arm, gen, n_trials=2, duration=1.0, seed=np.random.default_rng(7), progress=False)
    c = collect(arm, gen, n_trials=2, duration=1.0, seed=8, progress=False)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.y, y.y)
        np.testing.assert_array_equal(x.u, y.u)
    assert not np.allclose(a[0].u, c[0].u)
    assert not np.allclose(a[0].y[0], REST) and not np.allclose(a[0].y[0], a[1].y[0])
    fixed = collect(arm, gen, n_trials=2, duration=1.0, seed=7, randomize_initial=False, progress=False)
    for d in fixed:
        np.testing.assert_allclose(d.y[0], REST, atol=1e-15)


def test_replay_matches_plant_simulation(arm, gen):
    d = collect(arm, gen, n_trials=1, duration=1.0, seed=3, randomize_initial=False, progress=False)[0]
    again = arm.simulate(d.u)
    np.testing.assert_array_equal(again.y, d.y)


def test_batched_and_sequential_collection_agree(arm, gen):
    kw = dict(n_trials=5, duration=1.5, seed=11, w=np.c_[np.linspace(0, 1, 5), np.linspace(-1, 1, 5)],
              progress=False)
    one = collect(arm, gen, batch_size=1, **kw)
    grouped = collect(arm, gen, batch_size=2, **kw)            # groups of 2, 2, 1
    for a, b in zip(one, grouped):
        np.testing.assert_array_equal(a.u, b.u)                 # same random draws
        np.testing.assert_array_equal(a.y[0], b.y[0])           # same initial conditions
        np.testing.assert_array_equal(a.w, b.w)
        np.testing.assert_allclose(a.y, b.y, atol=1e-5)           # integration tolerance
    assert [d.meta["trial"] for d in grouped] == list(range(5))


def test_loads_per_trial_are_applied_and_recorded(arm, gen):
    loads = np.array([[0.0, 0.0], [1.0, np.pi / 3]])
    data = collect(arm, gen, n_trials=2, duration=1.0, seed=1, w=loads, randomize_initial=False, progress=False)
    for d, w in zip(data, loads):
        np.testing.assert_allclose(d.w, np.tile(w, (20, 1)))
    # gravity turned by pi/3 and a 1 kg payload: the arm swings towards -a
    assert data[1].y[-1, 4] < data[0].y[-1, 4] - 0.1
    one = collect(arm, gen, n_trials=2, duration=1.0, seed=1, w=[0.5, 0.0], progress=False)
    assert all(np.allclose(d.w, [0.5, 0.0]) for d in one)


def test_fixed_array_and_sinusoid_inputs(arm):
    u = Sinusoids(6.0, arm.Ts, amplitude=0.5, offset=0.0)(None, 30)
    data = collect(arm, u, n_trials=2, seed=0, progress=False)       # duration inferred: 30 samples
    assert [len(d) for d in data] == [30, 30]
    np.testing.assert_array_equal(data[0].u, data[1].u)
    data = collect(arm, Sinusoids(6.0, arm.Ts, amplitude=0.5, offset=0.0, random_phase=True),
                   n_trials=2, duration=1.5, seed=0, progress=True)
    assert not np.allclose(data[0].u, data[1].u)


def test_generic_plant_without_hooks():
    plant = FirstOrderLag()
    assert isinstance(plant, Plant)
    gen = RampAndHold(-1.0, 1.0, plant.Ts, ramp_time=0.5, hold_time=0.5, m=2)
    data = collect(plant, gen, n_trials=3, duration=2.0, seed=0, progress=False)
    assert plant.resets == 3
    for d in data:
        assert d.w is None and len(d) == 20
        np.testing.assert_allclose(d.y[0], 0.0)
        np.testing.assert_allclose(d.y[1:], 0.5 * d.y[:-1] + 0.5 * d.u[:-1])
    traj = run_trial(plant, data[0].u, {"y0": [1.0, -1.0]})
    np.testing.assert_allclose(traj.y[0], [1.0, -1.0])


def test_bad_arguments_raise_named_errors(arm, gen):
    with pytest.raises(ValueError, match="duration: required"):
        collect(arm, gen, n_trials=1, progress=False)
    with pytest.raises(ValueError, match="duration: expected at least 2 samples"):
        collect(arm, gen, n_trials=1, duration=0.05, progress=False)
    with pytest.raises(ValueError, match=r"inputs: expected shape \(\?, 3\)"):
        collect(arm, np.zeros((10, 2)), progress=False)
    with pytest.raises(ValueError, match="inputs: expected 20 rows"):
        collect(arm, np.zeros((10, 3)), duration=1.0, progress=False)
    with pytest.raises(ValueError, match=r"inputs\(rng, T\): expected shape"):
        collect(arm, lambda rng, n: np.zeros((n, 2)), duration=1.0, progress=False)
    with pytest.raises(ValueError, match="n_trials"):
        collect(arm, gen, n_trials=0, duration=1.0, progress=False)
    with pytest.raises(ValueError, match=r"w: expected shape \(p,\) or \(2, p\)"):
        collect(arm, gen, n_trials=2, duration=1.0, w=np.zeros((3, 2)), progress=False)
    with pytest.raises(ValueError, match=r"w\[0\]: expected a tip mass"):
        collect(arm, gen, n_trials=1, duration=1.0, w=[-1.0, 0.0], progress=False)
    with pytest.raises(ValueError, match="has no set_load"):
        collect(FirstOrderLag(), np.zeros((5, 2)), w=[1.0], progress=False)
    with pytest.raises(TypeError, match="seed"):
        collect(arm, gen, duration=1.0, seed=1.5, progress=False)
    with pytest.raises(ValueError, match="batch_size"):
        collect(arm, gen, duration=1.0, batch_size=0, progress=False)
