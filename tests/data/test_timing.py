"""The one owner of the sample time (softkoop.data.timing): Ts from time stamps, and the agreement check
between model, controller, loop rate and plant."""
import logging

import numpy as np
import pytest

import softkoop as sk
from softkoop.baselines import ARX
from softkoop.data import SampleTimeError, Trajectory, common_sample_time, sample_time, snapshot_pairs
from softkoop.hardware import ControlLoop, FakeClock, SimRig
from softkoop.mpc import KMPC, MPCWeights, run_closed_loop
from softkoop.systems import FirstOrderLag


def jittery(T=60, Ts=0.1, seed=0):
    t = Ts * np.arange(T)
    t[10] += 0.3 * Ts                    # one late sample: a 30 % longer and a 30 % shorter step
    rng = np.random.default_rng(seed)
    return Trajectory(t, rng.normal(size=(T, 1)), rng.normal(size=(T, 1)))


def test_sample_time_is_the_median_step_of_every_sequence_and_never_straddles():
    assert sample_time(0.05 * np.arange(10)) == pytest.approx(0.05)
    # two trials with a gap between them: the gap is no step
    assert sample_time([0.1 * np.arange(5), 100 + 0.1 * np.arange(5)]) == pytest.approx(0.1)
    assert sample_time([np.zeros(1), 0.2 * np.arange(3)]) == pytest.approx(0.2)
    with pytest.raises(ValueError, match=r"t: expected at least 2 samples .* received 1"):
        sample_time([0.0])
    with pytest.raises(ValueError, match=r"t: expected strictly increasing times, received t\[1\] = 1 s followed by t\[2\] = 1 s"):
        sample_time([0.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"times\[1\]: expected finite"):
        sample_time([[0.0, 1.0], [0.0, np.nan]], name="times")


def test_jitter_warns_the_same_way_in_trajectory_snapshots_and_baselines(caplog):
    tr = jittery()
    for what in (lambda: tr.Ts, lambda: snapshot_pairs(tr).Ts, lambda: ARX(delays=1).fit(tr).Ts_):
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="softkoop.data.timing"):
            assert what() == pytest.approx(0.1)
        assert "sampling periods vary by up to 30% around Ts = 0.1 s" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="softkoop.data.timing"):
        Trajectory(0.1 * np.arange(5), np.zeros((5, 1)), np.zeros((5, 1))).Ts
    assert caplog.text == ""


def test_common_sample_time_names_every_source_and_its_value():
    assert common_sample_time(("a", 0.1), ("b", None), ("c", 0.1005)) == 0.1     # 0.5 %: the same
    assert common_sample_time(("a", None)) is None
    with pytest.raises(SampleTimeError, match=r"more than 1 %: model.Ts_ = 0.0833333 s \(12 Hz\); "
                                              r"loop = 0.0416667 s \(24 Hz\)"):
        common_sample_time(("model.Ts_", 1 / 12), ("loop", 1 / 24))
    with pytest.raises(ValueError, match=r"plant.Ts: expected a sampling period > 0 s, received -1"):
        common_sample_time(("plant.Ts", -1))
    assert issubclass(SampleTimeError, ValueError)


def model_12hz():
    """A fitted linear Koopman model on data sampled at 12 Hz."""
    Ts, rng = 1 / 12, np.random.default_rng(1)
    u = rng.uniform(-1, 1, size=(200, 2))
    y = np.zeros((200, 2))
    for k in range(199):
        y[k + 1] = 0.9 * y[k] + 0.1 * u[k]
    return sk.LinearKoopman(lift=sk.Monomials(1)).fit(Trajectory(Ts * np.arange(200), y, u))


def test_the_model_sample_time_travels_into_the_controller():
    model = model_12hz()
    assert KMPC(model, 5).Ts == pytest.approx(1 / 12)
    assert KMPC(model, 5, Ts=0.0835).Ts == model.Ts_            # within 1 %: the model's
    with pytest.raises(SampleTimeError, match=r"model.Ts_ of the LinearKoopman = 0.0833333 s \(12 Hz\); "
                                              r"KMPC\(Ts=...\) = 0.05 s \(20 Hz\)"):
        KMPC(model, 5, Ts=0.05)


def test_run_closed_loop_refuses_a_plant_at_another_sample_time():
    ctrl = KMPC(model_12hz(), 5, MPCWeights())
    with pytest.raises(SampleTimeError, match=r"controller.Ts of the KMPC = 0.0833333 s \(12 Hz\); "
                                              r"plant.Ts of the FirstOrderLag = 0.04 s \(25 Hz\)"):
        run_closed_loop(FirstOrderLag(n_channels=2, Ts=0.04), ctrl, np.zeros((10, 2)), progress=False)
    out = run_closed_loop(FirstOrderLag(n_channels=2, Ts=1 / 12), ctrl, np.zeros((10, 2)), progress=False)
    assert out.trajectory.t[1] == pytest.approx(1 / 12)


def test_control_loop_takes_its_rate_from_the_controller_and_refuses_a_mismatch():
    ctrl = KMPC(model_12hz(), 5)
    rig = SimRig(FirstOrderLag(n_channels=2, Ts=1 / 12), FakeClock())
    loop = ControlLoop(None, rig.output, rig.source, ctrl, None, rig.clock)
    assert loop.rate == pytest.approx(12.0) and loop.period == pytest.approx(1 / 12)
    assert ControlLoop(12.05, rig.output, rig.source, ctrl, None, rig.clock).rate == 12.05   # 0.4 %
    with pytest.raises(SampleTimeError, match=r"ControlLoop\(rate=24\) = 0.0416667 s \(24 Hz\); "
                                              r"KMPC.Ts = 0.0833333 s \(12 Hz\)"):
        ControlLoop(24, rig.output, rig.source, ctrl, None, rig.clock)
    bare = KMPC.from_matrices(np.eye(2), np.eye(2), np.eye(2), 5)          # no model, no Ts
    assert ControlLoop(24, rig.output, rig.source, bare, None, rig.clock).rate == 24.0
    with pytest.raises(ValueError, match=r"rate: expected a loop rate in Hz or a sampling period to take it from, "
                                         r"received rate=None and KMPC.Ts = None"):
        ControlLoop(None, rig.output, rig.source, bare, None, rig.clock)
