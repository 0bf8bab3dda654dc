"""The control loop on a simulated rig: timing, fallbacks, safety filter, watchdog, SIGINT, and the
whole stack (fake firmware on a pty + fake NatNet server) end to end."""
from __future__ import annotations

import enum
import signal
import time
from dataclasses import dataclass

import numpy as np
import pytest

from softkoop.hardware import (ControlLoop, FakeClock, FakeFirmware, FakeNatNetServer, Fault, FaultSpec,
                               HardwareFault, LoopSettings, LoopStatus, MonotonicClock, NatNetSource,
                               PlantEmulator, PressureCalibration, Recorder, SafetyFilter, SerialRegulator,
                               SimRig, to_trajectories, Watchdog)
from softkoop.mpc import ControllerBase
from softkoop.systems import FirstOrderLag


class Status(enum.Enum):
    OPTIMAL = "optimal"


@dataclass(frozen=True)
class Result:
    u: np.ndarray
    u_plan: np.ndarray
    status: Status
    solve_time: float


class PController(ControllerBase):
    """u = 10 y_ref (feed-forward) + gain (y_ref - y); the plan adds 0.01 V per step so shifts are visible.

    ``script`` maps a call index to an action: a number of real seconds to sleep, "raise", "sigint",
    ("fake", dt) to advance a fake clock, or ("u", value) to return that command."""

    horizon = 4
    n_inputs = 2

    def __init__(self, gain: float = 5.0, script: dict | None = None, clock=None):
        self.gain, self.script, self.clock = gain, dict(script or {}), clock
        self.calls = 0
        self.plans = []
        self.applied = []

    def reset(self, u_init=None):
        self.calls, self.plans, self.applied = 0, [], []

    def observe_applied(self, u):
        self.applied.append(np.asarray(u).copy())

    def step(self, y, ref):
        action = self.script.get(self.calls)
        self.calls += 1
        r = np.asarray(ref)[0]
        u = 10.0 * r + self.gain * (r - np.asarray(y))
        plan = u + 0.01 * np.arange(self.horizon)[:, None]
        if isinstance(action, (int, float)):
            time.sleep(action)
        elif action == "raise":
            raise RuntimeError("solver crashed")
        elif action == "sigint":
            signal.raise_signal(signal.SIGINT)
        elif isinstance(action, tuple) and action[0] == "fake":
            self.clock.advance(action[1])
        elif isinstance(action, tuple) and action[0] == "u":
            u = np.asarray(action[1], dtype=float) if not np.isscalar(action[1]) else np.full(2, action[1])
            plan = np.tile(u, (self.horizon, 1)) if u.shape == (2,) else plan
        self.plans.append(plan)
        return Result(u, plan, Status.OPTIMAL, 1e-4)


REF = np.full((400, 2), 0.3)


def make(clock=None, faults=None, script=None, settings=None, recorder=None, rate=20.0):
    clock = FakeClock() if clock is None else clock
    rig = SimRig(FirstOrderLag(Ts=1.0 / rate), clock, faults=faults)
    ctrl = PController(script=script, clock=clock)
    # inline controller: under a fake clock a threaded one's real-time budget would make a loaded host's
    # scheduling, not the loop, decide the outcome
    s = settings or LoopSettings(watchdog_thread=False, threaded_controller=False)
    loop = ControlLoop(rate, rig.output, rig.source, ctrl, recorder, clock, reference=REF, settings=s)
    return loop, rig, ctrl


def assert_safe(rig):
    assert np.all(rig.output.history[-1] == 0.0)


@pytest.mark.timeout(30)
def test_loop_tracks_a_constant_reference_and_records_applied_inputs(tmp_path):
    rec = Recorder(tmp_path / "run.sqlite", 2, 2, metadata={"test": 1})
    loop, rig, ctrl = make(recorder=rec)
    with loop:
        rep = loop.run(n_ticks=120)
    rec.close()
    assert rep.status is LoopStatus.COMPLETED and rep.ticks == 120 and rep.deadline_misses == 0
    assert np.allclose(rig.plant.y, 0.3, atol=0.02)
    assert_safe(rig)
    (traj,) = to_trajectories(tmp_path / "run.sqlite")
    assert len(traj) == 120
    sent = np.array(rig.output.history[:120])
    assert np.allclose(traj.u, sent)          # u = applied input, exactly what reached the rig
    assert np.allclose(traj.t, np.arange(120) / 20.0)


@pytest.mark.timeout(30)
def test_refuses_to_start_without_a_valid_measurement():
    loop, rig, _ = make(faults=FaultSpec(stalled=True))
    with loop, pytest.raises(HardwareFault, match="no valid measurement"):
        loop.run(n_ticks=10)
    assert_safe(rig)
    assert not np.any(rig.output.history)     # nothing but the safe state was ever written


@pytest.mark.timeout(30)
def test_late_wakeup_is_counted_and_skipped_not_burst():
    clock = FakeClock()
    loop, rig, ctrl = make(clock=clock)
    # wake-up 0: startup wait is exact; tick 5 wakes 2.4 periods late
    clock.add_lateness(*([0.0] * 6), 0.12)
    with loop:
        rep = loop.run(n_ticks=20)
    assert rep.status is LoopStatus.COMPLETED
    assert rep.deadline_misses == 1 and rep.skipped_periods == 2
    assert rep.ticks == 20 - 2                 # the missed periods are not run afterwards
    assert ctrl.calls == rep.ticks


@pytest.mark.timeout(30)
def test_k_consecutive_misses_stop_the_loop_with_a_fault():
    clock = FakeClock()
    loop, rig, _ = make(clock=clock, settings=LoopSettings(watchdog_thread=False, threaded_controller=False, max_consecutive_misses=3,
                                                           max_age=10.0))
    clock.add_lateness(0.0, 0.0, 0.03, 0.03, 0.03, 0.03)
    with loop:
        rep = loop.run(n_ticks=50)
    assert rep.status is LoopStatus.FAULT and rep.fault & Fault.TOO_MANY_MISSES
    assert rep.ticks == 5 and rep.deadline_misses == 3     # ticks 2, 3, 4 were late
    assert_safe(rig)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("threaded", [True, False])
def test_controller_overrun_applies_the_shifted_previous_plan(threaded, tmp_path):
    clock = FakeClock()
    script = {5: 0.2} if threaded else {5: ("fake", 0.04)}
    rec = Recorder(tmp_path / "r.sqlite", 2, 2)
    loop, rig, ctrl = make(clock=clock, script=script, recorder=rec,
                           settings=LoopSettings(watchdog_thread=False, threaded_controller=threaded,
                                                 solve_budget=2.0 if threaded else 0.5))   # real 0.1 s < 0.2 s
    with loop:
        rep = loop.run(n_ticks=8)
    rec.close()
    assert rep.faults["OVERRUN"] >= 1
    if not threaded:      # one overrun (threaded, the fake clock runs on while the 0.2 s solve blocks 3 ticks)
        # overruns alone leave the status COMPLETED (a loaded host overruns once in a while), counted in the message
        assert rep.status is LoopStatus.COMPLETED
        assert rep.message == "completed (OVERRUN x1: the shifted previous plan applied)"
    row5 = rig.output.history[5]
    assert np.allclose(row5, ctrl.plans[4][1])            # plan of tick 4, shifted by one period
    from softkoop.hardware import read_recording
    r = read_recording(tmp_path / "r.sqlite")
    assert int(r["fault"][5]) & Fault.OVERRUN


@pytest.mark.timeout(30)
def test_controller_exception_falls_back_to_the_previous_plan():
    loop, rig, ctrl = make(script={3: "raise"})
    with loop:
        rep = loop.run(n_ticks=6)
    assert rep.status is LoopStatus.COMPLETED_WITH_FAULTS and rep.faults["CONTROLLER_ERROR"] == 1
    assert rep.message == "completed with faults: CONTROLLER_ERROR x1"
    assert np.allclose(rig.output.history[3], ctrl.plans[2][1])


@pytest.mark.timeout(30)
def test_a_device_watchdog_trip_mid_run_is_reported_as_completed_with_faults(monkeypatch):
    # the firmware's ack says its own watchdog zeroed the outputs since the last ack: the plant lost
    # its pressures for a while, so the run must not be reported as a clean one
    from softkoop.hardware import Ack

    loop, rig, ctrl = make()
    write, n = rig.output.write, {"calls": 0}

    def acks_a_trip_once(volts, seq):
        ack = write(volts, seq)
        n["calls"] += 1
        return Ack(ack.seq, ack.ok, ack.volts, "watchdog") if n["calls"] == 4 else ack
    monkeypatch.setattr(rig.output, "write", acks_a_trip_once)
    with loop:
        rep = loop.run(n_ticks=8)
    assert rep.ticks == 8 and rep.faults["DEVICE_WATCHDOG"] == 1
    assert rep.status is LoopStatus.COMPLETED_WITH_FAULTS
    assert rep.message == "completed with faults: DEVICE_WATCHDOG x1"
    assert_safe(rig)


@pytest.mark.timeout(30)
def test_absurd_commands_never_reach_the_device(tmp_path):
    script = {2: ("u", 1e6), 3: ("u", -5.0), 4: ("u", np.nan), 5: ("u", [1.0, 2.0, 3.0]), 6: ("u", np.inf)}
    rec = Recorder(tmp_path / "r.sqlite", 2, 2)
    loop, rig, _ = make(script=script, recorder=rec)
    with loop:
        rep = loop.run(n_ticks=8)
    rec.close()
    sent = np.array(rig.output.history)
    assert np.all(np.isfinite(sent)) and sent.min() >= 0.0 and sent.max() <= 10.0
    assert np.allclose(sent[2], 10.0) and np.allclose(sent[3], 0.0) and np.allclose(sent[4], 0.0)
    assert rep.faults["CMD_CLAMPED"] == 2 and rep.faults["CMD_INVALID"] == 3
    from softkoop.hardware import read_recording
    r = read_recording(tmp_path / "r.sqlite")
    assert r["u_req"][2, 0] == 1e6 and np.isnan(r["u_req"][4]).all()   # requested kept beside applied
    assert np.allclose(r["u_app"][2], 10.0)


def test_safety_filter_slew_limit_and_errors():
    f = SafetyFilter([0, 0], [10, 10], max_slew=1.0)
    assert np.allclose(f.step([5, 0.5]).applied, [1.0, 0.5])
    res = f.step([5, 0.0])
    assert np.allclose(res.applied, [2.0, 0.0]) and res.fault & Fault.SLEW_LIMITED
    assert np.allclose(f.step([0, 0]).applied, 0.0)        # venting is never slew-limited
    with pytest.raises(ValueError, match="max_slew"):
        SafetyFilter([0], [1], max_slew=-1)
    with pytest.raises(ValueError, match="hi"):
        SafetyFilter([0, 0], [1, -1])


def test_calibration_maps_volts_to_kpa_and_checks_arguments():
    cal = PressureCalibration.enfield(3, full_scale_kpa=275.0)        # Ch. 5.3 manipulator
    assert np.allclose(cal.to_kpa([0, 5, 10]), [0, 137.5, 275.0])
    assert np.allclose(cal.to_volts(cal.to_kpa([1.0, 2.0, 3.0])), [1, 2, 3])
    with pytest.raises(ValueError, match="v_max"):
        PressureCalibration([0, 0], [10, 0], [14, 14])


@pytest.mark.timeout(30)
@pytest.mark.parametrize("fault", ["nan", "invalid_stall"])
def test_bad_measurements_fall_back_then_stop(fault):
    clock = FakeClock()
    spec = FaultSpec()
    loop, rig, ctrl = make(clock=clock, faults=spec)
    seen = []

    def on_tick(k, m, applied, f):
        seen.append(f)
        if k == 5:
            if fault == "nan":
                spec.nan = 1.0
            else:
                spec.stalled = True

    with loop:
        rep = loop.run(n_ticks=30, on_tick=on_tick)
    assert rep.status is LoopStatus.FAULT
    assert rep.ticks < 12
    bits = Fault.MEAS_INVALID if fault == "nan" else Fault.MEAS_STALE
    assert any(f & bits for f in seen)
    assert_safe(rig)


@pytest.mark.timeout(30)
def test_watchdog_trips_on_stale_heartbeat_and_measurements():
    clock = FakeClock()
    spec = FaultSpec()
    rig = SimRig(FirstOrderLag(), clock, faults=spec)
    rig.output.open()
    wd = Watchdog(rig.output, rig.source, clock, heartbeat_timeout=0.15, measurement_timeout=0.1)
    wd.arm()
    rig.output.write(np.array([3.0, 3.0]), 0)
    spec.stalled = True                     # the tracker freezes
    clock.advance(0.05)
    wd.beat()
    assert wd.check() == Fault.NONE
    clock.advance(0.06)                     # newest valid measurement is 0.11 s old
    wd.beat()
    assert wd.check() & Fault.MEAS_STALE and wd.tripped
    assert_safe(rig)
    spec.stalled = False
    wd.arm()
    rig.output.write(np.array([1.0, 1.0]), 1)
    for _ in range(4):
        clock.advance(0.05)                 # fresh measurements keep coming, the loop never beats
        assert clock.now() - rig.source.latest().receive_time < 0.05 + 1e-9
    assert wd.check() == Fault.WATCHDOG
    assert_safe(rig)


@pytest.mark.timeout(30)
def test_sigint_goes_to_the_safe_state():
    loop, rig, _ = make(script={4: "sigint"}, settings=LoopSettings(watchdog_thread=False, threaded_controller=False))
    with pytest.raises(KeyboardInterrupt):
        with loop:
            loop.run(n_ticks=50)
    assert loop.report.status is LoopStatus.INTERRUPTED
    assert len(rig.output.history) >= 4 and np.any(rig.output.history[3] > 0)
    assert_safe(rig)


@pytest.mark.timeout(60)
def test_whole_stack_serial_and_natnet_then_a_stalled_stream_zeroes_at_the_firmware():
    """25 Hz for about 1 s through the pty firmware and the NatNet server, then the stream stalls."""
    rate = 25.0
    cal = PressureCalibration.enfield(2)
    with FakeFirmware(2) as fw, FakeNatNetServer(version=(4, 1)) as srv:
        emu = PlantEmulator(FirstOrderLag(Ts=1.0 / rate), fw, srv, frame_rate=100.0).start()
        try:
            clock = MonotonicClock()
            reg = SerialRegulator(fw.port, cal, ack_timeout=0.2, write_timeout=0.5)   # a loaded host's pty
            src = NatNetSource(command_port=srv.command_port, components=(0, 1), clock=clock)
            ctrl = PController()
            stall = {}

            def on_tick(k, m, applied, f):
                if k >= 25 and "t" not in stall:          # >=: a late tick may skip period 25
                    emu.stalled = True
                    stall["t"], stall["ticks"] = time.monotonic(), len(seen)
                seen.append(k)

            # generous limits: this machine is shared, and a scheduler hiccup is not the fault under test
            settings = LoopSettings(max_age=5.0, max_consecutive_misses=10, heartbeat_timeout=50.0,
                                    max_missing_acks=10, solve_budget=0.9, max_consecutive_errors=10)
            seen = []
            with ControlLoop(rate, reg, src, ctrl, clock=clock, reference=REF, settings=settings) as loop:
                rep = loop.run(n_ticks=150, on_tick=on_tick)
        finally:
            emu.stop()
        assert rep.status is LoopStatus.FAULT and rep.fault & Fault.MEAS_STALE
        assert "t" in stall and rep.ticks - stall["ticks"] < 20     # stopped soon after the stall
        assert np.all(fw.outputs_volts() == 0.0)
        t_zero = fw.time_of_zero_after(stall["t"])
        assert t_zero is not None
        # zeroed by the host after the stall (its latency is measured in benchmarks, not asserted here;
        # 2 s only catches "never", since a loaded host was seen to take 0.77 s)
        assert t_zero - stall["t"] <= 2.0
        assert any(np.any(c) for _, c in fw.events)   # it was actually driving the regulators


@pytest.mark.timeout(30)
def test_dropped_samples_are_ridden_through(tmp_path):
    """30% of the samples never arrive; with max_age 3.5 periods up to two drops in a row are harmless."""
    rec = Recorder(tmp_path / "d.sqlite", 2, 2)
    loop, rig, _ = make(faults=FaultSpec(dropout=0.3), recorder=rec,
                        settings=LoopSettings(watchdog_thread=False, threaded_controller=False, max_age=3.5,
                                              max_bad_measurements=5))
    with loop:
        rep = loop.run(n_ticks=200)
    rec.close()
    from softkoop.hardware import read_recording
    r = read_recording(tmp_path / "d.sqlite")
    gaps = np.diff(r["frame"])
    assert rep.status is LoopStatus.COMPLETED
    assert np.sum(gaps == 0) > 20                 # ticks that saw no new sample
    assert np.allclose(rig.plant.y, 0.3, atol=0.03)


def test_loop_arguments_are_checked():
    with pytest.raises(ValueError, match="settings.max_age"):
        make(settings=LoopSettings(max_age=0.0))
    with pytest.raises(TypeError, match="settings.max_missing_acks"):
        make(settings=LoopSettings(max_missing_acks=1.5))
    rig = SimRig(FirstOrderLag(), FakeClock())
    with pytest.raises(ValueError, match="rate"):
        ControlLoop(-1.0, rig.output, rig.source, PController())
    loop, _, _ = make()
    with pytest.raises(RuntimeError, match="context manager"):
        loop.run(n_ticks=3)
    with loop, pytest.raises(ValueError, match="n_ticks"):
        loop.run()


def test_simrig_delay_shows_in_frame_numbers_not_in_receive_age():
    clock = FakeClock()
    rig = SimRig(FirstOrderLag(Ts=0.05), clock, faults=FaultSpec(delay=2))
    rig.output.open()
    clock.advance(0.5)                              # 10 plant steps
    m = rig.source.latest()
    assert m.frame == 8 and m.device_time == pytest.approx(0.4)
    assert clock.now() - m.receive_time == pytest.approx(0.0)   # it arrived just now, two periods late


def test_simrig_noise_is_seeded_and_has_the_requested_spread():
    def run(seed):
        clock = FakeClock()
        rig = SimRig(FirstOrderLag(Ts=0.05), clock, faults=FaultSpec(noise=0.01), seed=seed)
        rig.output.open()
        ys = []
        for _ in range(400):
            clock.advance(0.05)
            ys.append(rig.source.latest().y)
        return np.array(ys)

    a, b = run(1), run(1)
    assert np.array_equal(a, b)                      # deterministic given the seed
    assert 0.008 < a.std() < 0.012                   # the plant sits at 0, so this is the noise
    assert not np.array_equal(a, run(2))


@pytest.mark.timeout(30)
def test_a_signal_during_a_write_still_records_that_commands_row(tmp_path):
    """SIGINT lands after the device took the command but before its row was written: the row is kept,
    marked INTERRUPTED, so the recording never misses a command that reached the rig."""
    from softkoop.hardware import read_recording

    rec = Recorder(tmp_path / "i.sqlite", 2, 2)
    loop, rig, _ = make(recorder=rec)
    write = rig.output.write

    def write_then_sigint(volts, seq):
        ack = write(volts, seq)
        if seq == 3:
            signal.raise_signal(signal.SIGINT)
        return ack

    rig.output.write = write_then_sigint
    with pytest.raises(KeyboardInterrupt):
        with loop:
            loop.run(n_ticks=20)
    rec.close()
    r = read_recording(tmp_path / "i.sqlite")
    assert r["seq"].tolist() == [0, 1, 2, 3]
    assert int(r["fault"][3]) & Fault.INTERRUPTED
    assert np.allclose(r["u_app"][3], rig.output.history[3])     # what reached the device
