"""Issue 21's hardware boundary, one fault injection per item: limits (1), one owner per device and
recording (2), pose-source restarts (3), port URLs (4), storage faults (6), clock jumps (10)."""
from __future__ import annotations

import logging
import sqlite3
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from softkoop.cli import EXIT_CONFIG, EXIT_FAULT, main
from softkoop.hardware import (ControlLoop, FakeClock, FakeFirmware, Fault, LoopSettings, LoopStatus,
                               PressureCalibration, Recorder, SerialRegulator, SimRig, UdpPoseSource, build_rig,
                               read_recording)
from softkoop.hardware.config import ConfigError
from softkoop.hardware.locks import ResourceBusy
from softkoop.hardware.wire import FULL_SCALE, volts_to_counts
from softkoop.systems import FirstOrderLag
from test_fault_injection import Hold3V
from test_hardware_cli import SIM


def hardware_cfg(port, **rig):
    return {"rig": {"kind": "hardware", "port": port, "channels": 2, "ack_timeout": 0.2, "write_timeout": 0.5,
                    **rig}}


# -- 1: the host's limit is not the device's scale ---------------------------------------------------------------
@pytest.mark.timeout(30)
def test_with_v_max_5_the_device_never_holds_more_than_5_volts():
    with FakeFirmware(2) as fw:
        rig = build_rig(hardware_cfg(fw.port, v_max=5.0))
        assert rig.calibration.v_max.tolist() == [5.0, 5.0] and rig.output.full_scale == FULL_SCALE
        assert np.allclose(rig.calibration.to_kpa(np.full(2, 5.0)), 70.0)  # half the regulators' 140 kPa span
        with rig.output as reg:
            for seq, v in enumerate((1.0, 2.5, 5.0)):
                ack = reg.write(np.full(2, v), seq)
                assert ack.ok and np.allclose(ack.volts, v, atol=1e-3)     # decoded with the device's scale
                assert np.allclose(fw.outputs_volts(), v, atol=1e-3)       # what the DAC really holds
                assert fw.counts.tolist() == volts_to_counts(np.full(2, v), FULL_SCALE).tolist()
            with pytest.raises(ValueError, match=r"within \[\[0. 0.\], \[5. 5.\]\]"):
                reg.write(np.full(2, 5.5), 9)                               # never encoded
        assert max(counts.max() for _, counts in fw.events) <= volts_to_counts(5.0, FULL_SCALE)


@pytest.mark.timeout(60)
def test_an_emulated_rig_uses_the_protocols_scale_so_it_tests_the_real_mapping():
    with build_rig({"rig": {"kind": "emulated", "plant": "FirstOrderLag", "v_max": 5.0}}) as rig:
        assert rig.firmware.full_scale == FULL_SCALE == rig.output.full_scale
        with rig.output as reg:
            assert reg.write(np.full(2, 5.0), 1).ok
            assert np.allclose(rig.firmware.outputs_volts(), 5.0, atol=1e-3)
            assert rig.firmware.counts.tolist() == [32768, 32768]           # half the counts, not all of them


@pytest.mark.timeout(120)
def test_collect_with_v_max_5_on_an_emulated_rig_never_puts_more_than_5_volts_on_the_dac(tmp_path, monkeypatch):
    import softkoop.hardware.rigs as rigs

    firmwares = []

    class Watched(FakeFirmware):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            firmwares.append(self)

    monkeypatch.setattr(rigs, "FakeFirmware", Watched)
    cfg = tmp_path / "emu.toml"
    cfg.write_text(f'[rig]\nkind = "emulated"\nplant = "FirstOrderLag"\nv_max = 5.0\n[loop]\nrate = 20.0\n'
                   f'duration = 3.0\n[collect]\noutput = "{(tmp_path / "e.sqlite").as_posix()}"\nramp_time = 0.3\n')
    assert main(["collect", str(cfg), "--no-progress"]) == 0
    (fw,) = firmwares
    held = np.array([counts for _, counts in fw.events], float) * FULL_SCALE / 65535
    recorded = read_recording(tmp_path / "e.sqlite")["u_app"]
    assert held.max() > 4.0 and held.max() <= 5.0 + 1e-3                # driven up to the limit, never past it
    assert np.nanmax(recorded) <= 5.0 and np.nanmax(recorded) > 4.0


def test_v_max_above_the_devices_full_scale_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"rig.v_max: expected at most the device's full scale 10 V.*received 12"):
        build_rig(hardware_cfg("/dev/ttyACM0", v_max=12.0))
    with pytest.raises(ConfigError, match=r"rig.v_max: expected at most the device's full scale 5 V"):
        build_rig(hardware_cfg("/dev/ttyACM0", v_max=10.0, full_scale=5.0))
    with pytest.raises(ConfigError, match=r"rig.full_scale: only a 'hardware' rig"):
        build_rig({"rig": {"kind": "emulated", "plant": "FirstOrderLag", "full_scale": 5.0}})
    rig = build_rig(hardware_cfg("/dev/ttyACM0", v_max=4.0, full_scale=5.0))   # a firmware documenting 5 V
    assert rig.output.full_scale == 5.0 and rig.calibration.v_max.tolist() == [4.0, 4.0]


# -- 4: rig.port is a device path ----------------------------------------------------------------------------------
@pytest.mark.parametrize("url", ["spy:///dev/ttyACM0?file=/tmp/victim", "socket://example.com:80", "loop://"])
def test_a_pyserial_url_as_port_is_refused_unless_allowed(tmp_path, url):
    with pytest.raises(ConfigError, match=r"rig.port: expected a serial device path.*allow_url = true"):
        build_rig(hardware_cfg(url))
    with pytest.raises(ValueError, match=r"port: expected a serial device path.*allow_url=True"):
        SerialRegulator(url, PressureCalibration.enfield(2))
    assert build_rig(hardware_cfg(url, allow_url=True)).output.port == url
    with pytest.raises(ConfigError, match=r"rig.allow_url: expected true or false, received 'yes'"):
        build_rig(hardware_cfg(url, allow_url="yes"))


def test_an_allowed_loop_url_still_works():
    reg = SerialRegulator("loop://", PressureCalibration.enfield(2), allow_url=True)
    with reg:
        assert reg.is_open


# -- 2: one owner per device --------------------------------------------------------------------------------------
@pytest.mark.timeout(30)
def test_a_second_owner_of_the_serial_port_is_refused_by_name():
    cal = PressureCalibration.enfield(2)
    with FakeFirmware(2) as fw:
        first = SerialRegulator(fw.port, cal, ack_timeout=0.2)
        with first:
            second = SerialRegulator(fw.port, cal, ack_timeout=0.2)
            with pytest.raises(ResourceBusy, match=rf"port: {fw.port} is in use by another owner \(pid \d+"):
                second.open()
            assert not second.is_open and first.write(np.full(2, 1.0), 1).ok
        with second:                                      # free again once the first owner closed it
            assert second.write(np.full(2, 2.0), 2).ok


HOLD_PORT = textwrap.dedent("""
    import sys, time
    from softkoop.hardware import PressureCalibration, SerialRegulator
    reg = SerialRegulator(sys.argv[1], PressureCalibration.enfield(2), ack_timeout=0.2)
    reg.open()
    print("open", flush=True)
    time.sleep(60)
""")


@pytest.mark.timeout(90)
def test_a_second_process_on_the_same_serial_port_exits_64_and_names_it(tmp_path):
    with FakeFirmware(2) as fw:
        holder = subprocess.Popen([sys.executable, "-c", HOLD_PORT, fw.port], stdout=subprocess.PIPE, text=True)
        try:
            assert holder.stdout.readline().strip() == "open"
            cfg = tmp_path / "hw.toml"
            cfg.write_text(f'[rig]\nkind = "hardware"\nport = "{fw.port}"\nchannels = 2\n'
                           '[source]\nkind = "udp"\nn_outputs = 2\n[loop]\nrate = 10.0\nduration = 1.0\n'
                           f'[collect]\noutput = "{(tmp_path / "second.sqlite").as_posix()}"\n')
            second = subprocess.run([sys.executable, "-m", "softkoop", "collect", str(cfg), "--no-progress"],
                                    capture_output=True, text=True, timeout=60)
        finally:
            holder.kill()
            holder.wait(timeout=10)
    assert second.returncode == EXIT_CONFIG, second.stderr
    assert f"port: {fw.port} is in use by another owner (pid {holder.pid}" in second.stderr
    assert "Traceback" not in second.stderr
    assert not [f for _, kind, _, f in fw.received if kind == "set"]   # the second process never sent a command
    assert not (tmp_path / "second.sqlite").exists()                  # refused before its output was touched


# -- 2: one writer per recording --------------------------------------------------------------------------------------
def row(k):
    return {"seq": k, "t_mono": 0.1 * k, "deadline": 0.1 * k, "u_req": [1.0, 1.0], "u_app": [1.0, 1.0],
            "y": [0.1 * k, 0.0]}


def test_a_second_writer_of_a_recording_is_refused_and_touches_nothing(tmp_path):
    path = tmp_path / "shared.sqlite"
    with Recorder(path, 2, 2) as first:
        for k in range(5):
            first.append(row(k))
        for overwrite in (False, True):
            with pytest.raises((ResourceBusy, FileExistsError)):
                Recorder(path, 2, 2, overwrite=overwrite)
        with pytest.raises(ResourceBusy, match=r"path: the recording .*shared.sqlite' is held by another owner"):
            Recorder(path, 2, 2, overwrite=True)
        first.append(row(5))
    assert read_recording(path)["seq"].tolist() == [0, 1, 2, 3, 4, 5]
    with Recorder(path, 2, 2, overwrite=True) as again:                # the writer closed: replaced
        again.append(row(0))
    assert read_recording(path)["seq"].tolist() == [0]


def test_a_symbolic_link_as_recording_is_refused(tmp_path):
    target = tmp_path / "model.npz"
    target.write_bytes(b"precious")
    (tmp_path / "link.sqlite").symlink_to(target)
    with pytest.raises(ConfigError, match=r"path: expected a regular file or a new path"):
        Recorder(tmp_path / "link.sqlite", 2, 2, overwrite=True)
    assert target.read_bytes() == b"precious"


@pytest.mark.timeout(90)
def test_collect_overwrite_onto_a_recording_another_process_writes_exits_64_and_keeps_its_rows(tmp_path):
    path = tmp_path / "shared.sqlite"
    cfg = tmp_path / "sim.toml"
    cfg.write_text(SIM.format(duration=2.0, out=path.as_posix()))
    with Recorder(path, 2, 2) as first:                  # "the first run", still recording
        for k in range(5):
            first.append(row(k))
        second = subprocess.run([sys.executable, "-m", "softkoop", "collect", str(cfg), "--no-progress",
                                 "--overwrite"], capture_output=True, text=True, timeout=60)
        first.append(row(5))
    assert second.returncode == EXIT_CONFIG, second.stderr
    assert "is held by another owner" in second.stderr and "Traceback" not in second.stderr
    assert read_recording(path)["seq"].tolist() == [0, 1, 2, 3, 4, 5]


# -- 6: storage faults --------------------------------------------------------------------------------------------
class FullDisk:
    """An sqlite connection whose INSERTs fail with 'database or disk is full' after ``rows`` of them."""

    def __init__(self, db, rows):
        self.db, self.rows = db, rows

    def execute(self, sql, *args):
        if sql.startswith("INSERT"):
            if self.rows <= 0:
                raise sqlite3.OperationalError("database or disk is full")
            self.rows -= 1
        return self.db.execute(sql, *args)

    def close(self):
        self.db.close()


def full_disk_recorder(rows):
    class FullDiskRecorder(Recorder):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self._db = FullDisk(self._db, rows)
    return FullDiskRecorder


def test_a_full_disk_stops_the_loop_with_storage_error_outputs_zeroed_rows_kept(tmp_path):
    clock = FakeClock()
    rig = SimRig(FirstOrderLag(), clock)
    settings = LoopSettings(watchdog_thread=False, threaded_controller=False)
    rec = full_disk_recorder(7)(tmp_path / "full.sqlite", 2, 2)
    loop = ControlLoop(20.0, rig.output, rig.source, Hold3V(), rec, clock, settings=settings)
    with loop:
        report = loop.run(n_ticks=50)
    rec.close()
    assert report.status is LoopStatus.FAULT and report.fault & Fault.STORAGE_ERROR
    assert report.ticks == 8 and "STORAGE_ERROR at tick 7" in report.message and "disk is full" in report.message
    assert np.all(rig._u == 0)                                 # safe state
    r = read_recording(tmp_path / "full.sqlite")
    assert r["seq"].tolist() == list(range(7)) and np.allclose(r["u_app"], 2.0)


@pytest.mark.timeout(60)
def test_collect_on_a_full_disk_exits_2_with_a_named_fault_and_no_traceback(tmp_path, monkeypatch, caplog):
    import softkoop.hardware as hardware

    monkeypatch.setattr(hardware, "Recorder", full_disk_recorder(10))
    cfg = tmp_path / "sim.toml"
    cfg.write_text(SIM.format(duration=3.0, out=(tmp_path / "c.sqlite").as_posix()))
    with caplog.at_level(logging.ERROR):
        assert main(["collect", str(cfg), "--no-progress"]) == EXIT_FAULT
    assert "stopped by STORAGE_ERROR at tick 10" in caplog.text and "database or disk is full" in caplog.text
    assert read_recording(tmp_path / "c.sqlite")["seq"].size == 10


def test_a_full_disk_when_the_recording_is_created_is_a_storage_error(tmp_path, monkeypatch):
    import softkoop.hardware.recording as recording
    from softkoop.hardware import HardwareFault, StorageError

    def full(*args, **kwargs):
        raise sqlite3.OperationalError("database or disk is full")

    monkeypatch.setattr(recording.sqlite3, "connect", full)
    with pytest.raises(StorageError, match=r"new.sqlite: cannot be created \(database or disk is full\)"):
        Recorder(tmp_path / "new.sqlite", 2, 2)
    assert issubclass(StorageError, HardwareFault)                     # the CLI's exit 2
    monkeypatch.undo()
    with Recorder(tmp_path / "new.sqlite", 2, 2, overwrite=True) as rec:  # the lock was released
        rec.append(row(0))


# -- 10: clock jumps ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("which, dt", [("wall", 3600.0), ("wall", -3600.0), ("monotonic", 3600.0),
                                       ("monotonic", 1.0)])
def test_a_clock_jump_mid_run_is_a_named_fault_and_a_stop(tmp_path, which, dt):
    clock = FakeClock()
    rig = SimRig(FirstOrderLag(), clock)
    settings = LoopSettings(watchdog_thread=False, threaded_controller=False)
    with Recorder(tmp_path / "j.sqlite", 2, 2) as rec:
        loop = ControlLoop(20.0, rig.output, rig.source, Hold3V(), rec, clock, settings=settings)

        def on_tick(k, m, applied, fault):
            if k == 11:
                clock.jump(dt, which)

        with loop:
            report = loop.run(n_ticks=100, on_tick=on_tick)
    assert report.status is LoopStatus.FAULT and report.fault == Fault.CLOCK_JUMP
    assert report.ticks == 13 and report.skipped_periods == 0
    assert "stopped by CLOCK_JUMP at tick 12" in report.message
    assert ("wall clock jumped" if which == "wall" else "loop's clock jumped") in report.message
    assert np.all(rig._u == 0)
    r = read_recording(tmp_path / "j.sqlite")
    assert r["seq"].size == 13 and np.all(r["u_app"][-1] == 0) and int(r["fault"][-1]) & Fault.CLOCK_JUMP


def test_a_clock_within_the_tolerance_and_late_wakeups_are_not_jumps():
    clock = FakeClock(lateness=[0.0] * 5 + [0.4])          # one wake-up 8 periods late: both clocks move
    rig = SimRig(FirstOrderLag(), clock)
    settings = LoopSettings(watchdog_thread=False, threaded_controller=False, max_consecutive_misses=3)
    loop = ControlLoop(20.0, rig.output, rig.source, Hold3V(), None, clock, settings=settings)

    def on_tick(k, m, applied, fault):
        if k == 20:
            clock.jump(0.1, "wall")                          # 2 periods: within max_clock_jump = 3

    with loop:
        report = loop.run(n_ticks=60, on_tick=on_tick)
    assert report.status is LoopStatus.COMPLETED and report.deadline_misses == 1 and report.skipped_periods == 8


# -- 3: pose-source restarts --------------------------------------------------------------------------------------
SERVER = ("127.0.0.1", 1511)


def stream(src, frames, t0, dt=0.01, address=SERVER, y=0.1):
    from softkoop.hardware.udp_source import encode_pose

    for i, f in enumerate(frames):
        src.handle(encode_pose(f, t0 + i * dt, [y, 0.0]), t0 + i * dt, address)


def test_frames_far_ahead_never_take_over_a_live_stream():
    src = UdpPoseSource(2, sender=SERVER)
    stream(src, range(1, 11), 0.0)
    stream(src, range(5000, 5010), 0.101, dt=0.001, y=9.0)           # ten "restart" frames, same address
    stream(src, range(11, 111), 0.2)                                  # the real server streams on
    assert src.latest().frame == 110 and np.allclose(src.latest().y, [0.1, 0.0])
    assert src.stats["restarts"] == 0 and src.stats["restarts_refused"] == 10 and src.stats["accepted"] == 110


def test_a_real_restart_is_accepted_after_silence_and_consecutive_frames():
    src = UdpPoseSource(2, sender=SERVER[0], restart_silence=0.5, restart_frames=3)
    stream(src, range(5000, 5010), 0.0)
    stream(src, [1, 2], 1.0)                                          # two frames: not yet
    assert src.latest().frame == 5009
    stream(src, [3], 1.02, address=("127.0.0.1", 40000))              # the restarted sender's new port
    assert src.latest().frame == 3 and src.stats["restarts"] == 1
    stream(src, range(4, 8), 1.03)
    assert src.latest().frame == 7


def test_a_udp_source_needs_a_sender_unless_it_listens_on_loopback(caplog):
    with pytest.raises(ValueError, match=r"sender: a UdpPoseSource listening on '0.0.0.0' needs the tracker's"):
        UdpPoseSource(2, host="0.0.0.0")
    with caplog.at_level(logging.WARNING):
        UdpPoseSource(2)
    assert "without a sender: any local process can send poses" in caplog.text
    assert UdpPoseSource(2, host="0.0.0.0", sender="192.0.2.7").sender == ("192.0.2.7", None)


@pytest.mark.timeout(30)
def test_another_local_process_on_the_data_port_cannot_restart_the_natnet_stream():
    import socket

    from softkoop.hardware import FakeNatNetServer, NatNetSource
    from softkoop.hardware.fake_natnet import encode_frame

    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))                                   # the data port nobody else bound
    with FakeNatNetServer(version=(3, 0)) as srv:
        src = NatNetSource(command_port=srv.command_port, data_port=attacker.getsockname()[1])
        with src:
            for f in range(1, 6):
                srv.send_frame(f, {1: [0.1, 0.0, 0.0]})
            deadline = time.monotonic() + 5
            while (src.latest() is None or src.latest().frame < 5) and time.monotonic() < deadline:
                time.sleep(0.005)
            for f in (100_000, 100_001, 100_002):
                attacker.sendto(encode_frame(f, {1: [9.0, 9.0, 9.0]}, (3, 0)), src._sock.getsockname())
            for f in range(6, 106):
                srv.send_frame(f, {1: [0.2, 0.0, 0.0]})
                time.sleep(0.001)
            while src.latest().frame < 105 and time.monotonic() < deadline + 5:
                time.sleep(0.005)
        attacker.close()
    assert src.latest().frame == 105 and np.allclose(src.latest().y, [0.2, 0.0, 0.0])
    assert src.stats["restarts"] == 0 and src.stats["restarts_refused"] == 3
