"""Issue 21's hardware boundary, one fault injection per item: limits (1), one owner per device and
recording (2), pose-source restarts (3), port URLs (4), storage faults (6), clock jumps (10)."""
from __future__ import annotations

import logging
import sqlite3
import subprocess
import sys
import textwrap
import time
from types import SimpleNamespace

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


def hardware_cfg(port, **rig):
    return {"rig": {"kind": "hardware", "port": port, "channels": 2, "ack_timeout": 0.2, "write_timeout": 0.5,
                    **rig}}


# -- 1: the host's limit is not the device's scale ---------------------------------------------------------------
@pytest.mark.timeout(30)
def test_with_v_max_5_the_device_never_holds_more_than_5_volts():
    with FakeFirmware(2) as fw:
        rig = build_rig(hardware_cfg(fw.port, v_max=5.0))
        assert rig.calibration.v_max.tolist() == [5.0, 5.0] and rig.output.full_scale == FULL_SCALE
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
