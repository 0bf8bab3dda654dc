"""The regulator protocol and the serial output, against the fake firmware on a pty."""
from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from softkoop.mpc import ControllerBase
from softkoop.hardware import (ControlLoop, FakeClock, FakeFirmware, Fault, LoopSettings, LoopStatus,
                               PressureCalibration, SerialRegulator, SimRig)
from softkoop.hardware.wire import (ACK, CMD_SET, FrameParser, counts_to_volts, crc16, encode_ack,
                                        encode_command, encode_zero, volts_to_counts)

CAL = PressureCalibration.enfield(3)


def ever_held(fw, volts):
    """Did the firmware's outputs ever equal ``volts``? (robust to its 150 ms watchdog on a loaded machine)"""
    return any(np.allclose(counts_to_volts(c), volts, atol=1e-3) for _, c in fw.events)


@pytest.fixture
def firmware():
    fw = FakeFirmware(3).start()
    yield fw
    fw.stop()


@pytest.fixture
def regulator(firmware):
    reg = SerialRegulator(firmware.port, CAL, ack_timeout=1.0, write_timeout=0.5)   # a loaded host runs the fake late
    reg.open()
    yield reg
    reg.close()


def test_crc_is_ccitt_false():
    assert crc16(b"123456789") == 0x29B1          # the standard check value of CRC-16/CCITT-FALSE


def test_counts_span_full_scale_and_refuse_nan():
    assert volts_to_counts([0.0, 10.0, 5.0]).tolist() == [0, 65535, 32768]
    assert volts_to_counts([-1.0, 11.0]).tolist() == [0, 65535]
    assert np.allclose(counts_to_volts(volts_to_counts([1.234])), 1.234, atol=10 / 65535)
    with pytest.raises(ValueError, match="finite"):
        volts_to_counts([np.nan])


def test_parser_resynchronizes_after_garbage_and_crc_errors():
    good = encode_command(7, [1, 2, 3])
    bad = bytearray(encode_command(8, [4, 5, 6]))
    bad[-2] ^= 0x55
    p = FrameParser()
    frames = p.feed(b"\x00\xA5junk" + bytes(bad) + good[:5])
    frames += p.feed(good[5:] + encode_ack(9, 0, [1, 2, 3]) + encode_zero(10))
    assert [(f.kind, f.seq) for f in frames] == [(CMD_SET, 7), (ACK, 9), (0x02, 10)]
    assert frames[0].counts.tolist() == [1, 2, 3]
    assert p.crc_errors == 1 and p.garbage_bytes > 0


@pytest.mark.timeout(30)
def test_write_is_acknowledged_with_the_sequence_number(regulator, firmware):
    ack = regulator.write(np.array([1.0, 5.0, 10.0]), 41)
    assert ack.ok and ack.seq == 41
    assert np.allclose(ack.volts, [1, 5, 10], atol=1e-3)
    assert np.allclose(firmware.outputs_volts(), [1, 5, 10], atol=1e-3)
    regulator.safe_state()
    regulator.safe_state()                        # idempotent
    assert np.all(firmware.outputs_volts() == 0)


@pytest.mark.timeout(30)
def test_the_firmware_logs_each_command_with_its_read_time(regulator, firmware):
    t0 = time.monotonic()
    regulator.write(np.array([1.0, 2.0, 3.0]), 1)
    regulator.write(np.zeros(3), 2)                  # an all-zero set frame counts as a zero command
    t1 = time.monotonic()
    regulator.safe_state()                            # a zero frame
    log = [e for e in firmware.received if e[0] >= t0]      # (opening the port may have sent a zero frame)
    assert [(kind, seq) for _, kind, seq, _ in log][:2] == [("set", 1), ("set", 2)] and log[2][1] == "zero"
    assert np.allclose(counts_to_volts(log[0][3]), [1.0, 2.0, 3.0], atol=1e-3)
    assert all(t0 <= t <= time.monotonic() for t, *_ in log) and log[0][0] <= log[1][0] <= log[2][0]
    assert firmware.time_of_zero_command_after(t0) == log[1][0]
    assert firmware.time_of_zero_command_after(t1) == log[2][0]
    assert firmware.time_of_zero_command_after(time.monotonic()) is None
    with pytest.raises(ValueError, match="log_size"):
        FakeFirmware(2, log_size=0)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("bad", [[1e6, 0, 0], [-5, 0, 0], [np.nan, 0, 0], [1, 2]])
def test_bad_commands_are_never_encoded(regulator, firmware, bad):
    n = firmware.frames_received
    with pytest.raises(ValueError, match="volts"):
        regulator.write(np.array(bad, dtype=float), 1)
    time.sleep(0.01)
    assert firmware.frames_received == n


@pytest.mark.timeout(30)
@pytest.mark.parametrize("fault", ["drop", "corrupt", "silent"])
def test_missing_or_corrupted_acks_are_reported(regulator, firmware, fault):
    if fault == "drop":
        firmware.drop_acks = 1
    elif fault == "corrupt":
        firmware.corrupt_acks = 1
    else:
        firmware.silent = True
    ack = regulator.write(np.array([2.0, 2.0, 2.0]), 5)
    assert not ack.ok and ack.status == "timeout"
    assert ever_held(firmware, 2.0)                               # the frame itself arrived
    firmware.silent = False
    assert regulator.write(np.array([3.0, 3.0, 3.0]), 6).ok


@pytest.mark.timeout(30)
def test_a_frame_with_a_crc_error_is_dropped_by_the_firmware(firmware):
    with serial.serial_for_url(firmware.port, timeout=0.05) as ser:
        ser.write(encode_command(1, volts_to_counts([4.0, 4.0, 4.0])))
        time.sleep(0.05)
        bad = bytearray(encode_command(2, volts_to_counts([9.0, 9.0, 9.0])))
        bad[8] ^= 0x01
        ser.write(bytes(bad))
        time.sleep(0.05)
        replies = FrameParser().feed(ser.read(4096))
    assert [f.seq for f in replies] == [1]                      # no ack for the bad frame
    assert firmware.parser.crc_errors == 1
    assert ever_held(firmware, 4.0) and not ever_held(firmware, 9.0)   # it was not applied


@pytest.mark.timeout(30)
def test_host_silence_zeroes_the_outputs_after_150_ms(regulator, firmware):
    regulator.write(np.array([6.0, 6.0, 6.0]), 1)
    t_end = time.monotonic() + 5.0                # a loaded host may run the firmware thread late
    while not firmware.watchdog_trips and time.monotonic() < t_end:
        time.sleep(0.01)
    t_set = [t for t, c in firmware.events if np.any(c)][-1]      # when the firmware applied 6 V
    t_zero = firmware.time_of_zero_after(t_set)
    assert t_zero is not None and firmware.watchdog_trips
    assert t_zero - t_set >= 0.149                # 150 ms after the frame, less the time to apply it
    assert np.all(firmware.outputs_volts() == 0)
    ack = regulator.write(np.array([1.0, 1.0, 1.0]), 2)
    assert ack.ok and ack.status == "watchdog"    # the next ack says the watchdog fired


@pytest.mark.timeout(30)
def test_disconnect_raises_on_write_and_safe_state_never_raises(regulator, firmware):
    regulator.write(np.array([1.0, 1.0, 1.0]), 1)
    firmware.disconnect()
    with pytest.raises((serial.SerialException, OSError)):
        for k in range(5):                        # the first write may still land in a buffer
            regulator.write(np.array([1.0, 1.0, 1.0]), 2 + k)
    regulator.safe_state()
    regulator.close()


class _Hold(ControllerBase):
    horizon, n_inputs = 1, 3

    def reset(self, u_init=None):
        pass

    def observe_applied(self, u):
        pass

    def step(self, y, ref):
        class R:
            u = np.full(3, 2.0)
            u_plan = np.full((1, 3), 2.0)
        return R()


class _Plant3:
    Ts, n_outputs, n_inputs = 0.02, 1, 3
    u_bounds = (np.zeros(3), np.full(3, 10.0))

    def reset(self):
        return np.zeros(1)

    def step(self, u):
        return np.array([float(np.mean(u))])


@pytest.mark.timeout(30)
@pytest.mark.parametrize("fault", ["no_ack", "disconnect"])
def test_the_loop_stops_on_missing_acks_and_on_a_disconnect(firmware, fault):
    clock = FakeClock()
    rig = SimRig(_Plant3(), clock)                # measurements from a simulation, output through the pty
    # the fake firmware's thread shares a loaded host: at 0.1 s one of its acks before the silence came
    # late in 1 of 20 `make test` runs at load 7.7 (3 misses in a row one tick early); the loop runs on a
    # FakeClock, so a long ack timeout costs only the 3 silent ticks' real time
    reg = SerialRegulator(firmware.port, CAL, ack_timeout=1.0)
    calls = {"n": 0}

    def on_tick(k, m, applied, f):
        calls["n"] += 1
        if k == 3:
            if fault == "no_ack":
                firmware.silent = True
            else:
                firmware.disconnect()

    with ControlLoop(50.0, reg, rig.source, _Hold(), clock=clock,
                     settings=LoopSettings(watchdog_thread=False, threaded_controller=False, max_missing_acks=3)) as loop:
        rep = loop.run(n_ticks=40, on_tick=on_tick)
    assert rep.status is LoopStatus.FAULT
    if fault == "no_ack":
        assert rep.fault & Fault.NO_ACK and rep.ticks == 7
        assert np.all(firmware.outputs_volts() == 0)   # zeroed by the host's zero frame, or the watchdog
    else:
        assert rep.fault & Fault.OUTPUT_ERROR and rep.ticks < 10
