"""Excitation signals: ramp-and-hold (3.66, 4.14, thesis code) and sinusoids (4.13)."""
import numpy as np
import pytest

from softkoop.data.inputs import RampAndHold, Sinusoids, as_generator, ramp_and_hold, sinusoids

TS = 0.05


def test_shape_bounds_and_seed_determinism():
    lo, hi = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 10.0, 3.0])
    u = ramp_and_hold(500, lo, hi, Ts=TS, ramp_time=1.0, hold_time=1.0, seed=0)
    assert u.shape == (500, 3)
    assert np.all(u >= lo) and np.all(u <= hi)
    np.testing.assert_array_equal(u, ramp_and_hold(500, lo, hi, Ts=TS, ramp_time=1.0, hold_time=1.0, seed=0))
    assert not np.allclose(u, ramp_and_hold(500, lo, hi, Ts=TS, ramp_time=1.0, hold_time=1.0, seed=1))
    # the targets cover the range (uniform draws): 2-3 s per target over 25 s
    u = ramp_and_hold(20000, 0.0, 10.0, Ts=TS, ramp_time=1.0, hold_time=1.0, m=1, seed=2)
    assert u.min() < 1.0 and u.max() > 9.0


def test_generator_object_is_consumed_and_callable_form():
    gen = RampAndHold([-1, -1], [1, 1], TS, ramp_time=0.5, hold_time=0.5)
    rng = np.random.default_rng(3)
    a, b = gen(rng, 100), gen(rng, 100)
    assert not np.allclose(a, b)                       # the generator advanced
    np.testing.assert_array_equal(gen(np.random.default_rng(3), 100), a)
    assert gen.n_inputs == 2
    assert as_generator(rng) is rng


def test_thesis_code_pattern_ramp_then_hold():
    # the thesis code: ramp over T, hold for T (Arm.simulate_rampNhold)
    u = ramp_and_hold(200, -1.0, 1.0, Ts=TS, ramp_time=1.0, hold_time=1.0, m=2, seed=4)
    t = TS * np.arange(200)
    for period_start in (0.0, 2.0, 4.0, 6.0):
        ramp = (t >= period_start - 1e-9) & (t <= period_start + 1.0 + 1e-9)
        hold = (t >= period_start + 1.0 - 1e-9) & (t <= period_start + 2.0 - 1e-9)
        np.testing.assert_allclose(np.diff(u[ramp], 2, axis=0), 0.0, atol=1e-12)   # linear
        np.testing.assert_allclose(u[hold] - u[hold][0], 0.0, atol=1e-15)          # constant
    # continuity: no jumps beyond the ramp slope
    assert np.abs(np.diff(u, axis=0)).max() <= 2.0 * TS / 1.0 + 1e-12


def test_equation_3_66_continuous_staggered_ramps():
    # (3.66)/(4.14): no hold, channel i shifted by (i - 1) T_u / 3
    Tu = 3.0
    u = RampAndHold(0.0, 10.0, TS, ramp_time=Tu, hold_time=0.0, stagger=Tu / 3, m=3)(5, 600)
    t = TS * np.arange(600)
    for i in range(3):
        second = np.abs(np.diff(u[:, i], 2))
        kinks = np.flatnonzero(second > 1e-9) + 1                 # sample indices of slope changes
        knot_times = (t[kinks] + i * Tu / 3) % Tu                  # on this channel's own clock
        assert np.all(np.minimum(knot_times, Tu - knot_times) < TS + 1e-9)
        assert len(kinks) >= 5
    assert np.abs(np.diff(u, axis=0)).max() <= 10.0 * TS / Tu + 1e-12


def test_steps_with_random_holds():
    u = ramp_and_hold(4000, -1.0, 1.0, Ts=TS, ramp_time=0.0, hold_time=(0.5, 1.5), m=1, seed=6)[:, 0]
    change = np.flatnonzero(np.diff(u) != 0) + 1
    runs = np.diff(change) * TS
    assert runs.min() >= 0.5 - TS - 1e-9 and runs.max() <= 1.5 + TS + 1e-9
    assert runs.max() - runs.min() > 0.5                       # holds really vary


def test_sinusoids_equation_4_13():
    T, Ts = 6.0, 0.05
    u = sinusoids(240, period=T, Ts=Ts)
    assert u.shape == (240, 3)
    np.testing.assert_allclose(u[0], [3.0, 3.0 - 6 * np.sin(2 * np.pi / 3), 3.0 + 6 * np.sin(2 * np.pi / 3)], atol=1e-12)
    np.testing.assert_allclose(u[120:], u[:120], atol=1e-12)         # period T = 120 samples
    np.testing.assert_allclose((u - 3.0).sum(axis=1), 0.0, atol=1e-12)   # balanced three-phase
    np.testing.assert_allclose(u[40, 1], u[0, 0], atol=1e-12)         # channel 2 lags by T/3
    assert u.max() == pytest.approx(9.0, abs=1e-3) and u.min() == pytest.approx(-3.0, abs=1e-3)
    gen = Sinusoids(T, Ts, amplitude=[1, 2], offset=0.0, m=2, random_phase=True)
    a = gen(0, 50)
    np.testing.assert_array_equal(a, gen(0, 50))
    assert not np.allclose(a, gen(1, 50))
    np.testing.assert_allclose(np.abs(a).max(axis=0) <= [1, 2], True)


def test_bad_arguments_raise_named_errors():
    with pytest.raises(ValueError, match="ramp_time"):
        RampAndHold(0, 1, TS, ramp_time=-1.0, m=1)
    with pytest.raises(ValueError, match="upper"):
        RampAndHold([0, 0], [1, -1], TS, ramp_time=1.0)
    with pytest.raises(ValueError, match="upper: expected shape"):
        RampAndHold([0, 0], [1, 1, 1], TS, ramp_time=1.0)
    with pytest.raises(ValueError, match="hold_time"):
        RampAndHold(0, 1, TS, ramp_time=0.0, hold_time=0.0, m=1)
    with pytest.raises(ValueError, match="hold_time"):
        RampAndHold(0, 1, TS, ramp_time=1.0, hold_time=(1.0, 0.5), m=1)
    with pytest.raises(ValueError, match="Ts"):
        RampAndHold(0, 1, 0.0, ramp_time=1.0, m=1)
    with pytest.raises(ValueError, match="m: expected"):
        RampAndHold([0, 0], [1, 1], TS, ramp_time=1.0, m=3)
    with pytest.raises(ValueError, match="lower: expected finite"):
        RampAndHold(np.nan, 1, TS, ramp_time=1.0, m=1)
    with pytest.raises(ValueError, match="n_samples"):
        RampAndHold(0, 1, TS, ramp_time=1.0, m=1)(0, 0)
    with pytest.raises(TypeError, match="seed"):
        ramp_and_hold(10, 0, 1, Ts=TS, ramp_time=1.0, m=1, seed="abc")
    with pytest.raises(ValueError, match="period"):
        Sinusoids(0.0, TS)
    with pytest.raises(ValueError, match="amplitude: expected shape"):
        Sinusoids(6.0, TS, amplitude=[1.0, 2.0], m=3)
