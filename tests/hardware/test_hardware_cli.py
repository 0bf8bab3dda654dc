"""`softkoop collect` and `softkoop run` from TOML files, on a simulated and on an emulated rig."""
from __future__ import annotations

import numpy as np
import pytest

import softkoop as sk
from softkoop.cli import EXIT_CONFIG, main
from softkoop.hardware import read_recording, read_sidecar, to_trajectories
from softkoop.systems import FirstOrderLag

SIM = """
[rig]
kind = "sim"
plant = "ThreeLinkArm"
clock = "fake"
[loop]
duration = {duration}
watchdog_thread = false
[collect]
output = "{out}"
ramp_time = 1.0
stagger = 0.3
seed = 3
"""


@pytest.mark.timeout(60)
def test_collect_then_fit_then_run(tmp_path):
    cfg = tmp_path / "sim.toml"
    cfg.write_text(SIM.format(duration=6.0, out=(tmp_path / "c.sqlite").as_posix()))
    assert main(["collect", str(cfg), "--no-progress"]) == 0
    r = read_recording(tmp_path / "c.sqlite")
    assert r["seq"].size == 120 and np.isfinite(r["y"]).all()
    assert np.ptp(r["u_app"], axis=0).min() > 0.3                      # the inputs were excited
    side = read_sidecar(tmp_path / "c.sqlite")
    assert side["metadata"]["mode"] == "collect" and side["metadata"]["config"]["rig"]["plant"] == "ThreeLinkArm"
    assert main(["collect", str(cfg), "--no-progress"]) == EXIT_CONFIG     # "use --overwrite"
    assert main(["collect", str(cfg), "--no-progress", "--overwrite"]) == 0

    trajs = to_trajectories(tmp_path / "c.sqlite")
    model = sk.LinearKoopman(sk.Monomials(degree=1)).fit(trajs)
    model.save(tmp_path / "m.npz")
    target = trajs[0].y[60]
    np.save(tmp_path / "ref.npy", np.tile(target, (200, 1)))
    run_cfg = tmp_path / "run.toml"
    run_cfg.write_text(f"""
[rig]
kind = "sim"
plant = "ThreeLinkArm"
clock = "fake"
[loop]
duration = 4.0
watchdog_thread = false
[run]
model = "{(tmp_path / 'm.npz').as_posix()}"
reference = "{(tmp_path / 'ref.npy').as_posix()}"
output = "{(tmp_path / 'r.sqlite').as_posix()}"
horizon = 10
weights = {{ running = 10.0, input = 0.001 }}
""")
    assert main(["run", str(run_cfg), "--no-progress"]) == 0
    rr = read_recording(tmp_path / "r.sqlite")
    err0 = np.linalg.norm(rr["y"][0] - target)
    err1 = np.linalg.norm(rr["y"][-1] - target)
    assert err1 < 0.5 * err0                                           # it moved towards the reference


@pytest.mark.timeout(60)
def test_collect_on_the_emulated_rig_goes_through_pty_and_natnet(tmp_path):
    cfg = tmp_path / "emu.toml"
    cfg.write_text(f"""
[rig]
kind = "emulated"
plant = "SoftArm"
natnet_version = [3, 0]
[loop]
rate = 20.0
duration = 1.0
[collect]
output = "{(tmp_path / 'e.sqlite').as_posix()}"
ramp_time = 0.5
""")
    assert main(["collect", str(cfg), "--no-progress"]) == 0          # the emulated rig's own defaults
    r = read_recording(tmp_path / "e.sqlite")
    assert r["seq"].size >= 10 and r["y"].shape[1] == 3   # 20 ticks less those a loaded host skips; 3 NatNet components
    assert np.isfinite(r["y"]).all() and (r["frame"] > 0).all()


def test_bad_configurations_are_named(tmp_path, caplog):
    cfg = tmp_path / "bad.toml"
    out = ["--output", str(tmp_path / "x.sqlite")]
    for text, match in (('[rig]\nkind = "sim"\nplant = "NoSuchArm"\n', "rig.plant"),
                        ('[rig]\nkind = "sim"\nplant = "ThreeLinkArm"\n[loop]\nfrobnicate = 1\n', "unknown keys"),
                        ('[rig]\nkind = "hardware"\n', "rig.port")):
        cfg.write_text(text)
        caplog.clear()
        assert main(["collect", str(cfg), *out]) == EXIT_CONFIG
        assert match in caplog.text
    assert not (tmp_path / "x.sqlite").exists()            # nothing was recorded


def _rows(path) -> int:
    """Rows committed so far to a recording being written (0 before it exists)."""
    import sqlite3

    try:
        return read_recording(path)["seq"].size if path.exists() else 0
    except sqlite3.Error:
        return 0


@pytest.mark.timeout(60)
@pytest.mark.parametrize("sig", ["SIGINT", "SIGKILL"])
def test_a_cli_process_on_hardware_leaves_the_pressures_at_zero_when_stopped(tmp_path, sig, emulated_collect_config):
    """`softkoop collect` in its own process drives the emulated hardware of this process; SIGINT
    makes it zero the outputs itself (exit 130), SIGKILL leaves it to the firmware's 150 ms watchdog."""
    import signal
    import subprocess
    import sys
    import time

    from softkoop.hardware import FakeFirmware, FakeNatNetServer, PlantEmulator

    # a 0.5 s firmware watchdog: on a loaded host the CLI's own ticks may be 150 ms apart, and a trip
    # before the signal is not what this test is about
    with FakeFirmware(2, watchdog=0.5) as fw, FakeNatNetServer() as srv:
        emu = PlantEmulator(FirstOrderLag(), fw, srv, frame_rate=60.0).start()
        try:
            cfg = emulated_collect_config(fw, srv)
            rec = tmp_path / "hw.sqlite"
            proc = subprocess.Popen([sys.executable, "-m", "softkoop.cli", "collect", str(cfg), "--no-progress"],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            try:
                deadline = time.monotonic() + 40           # driving, and at least one row committed
                while time.monotonic() < deadline and not (np.any(fw.outputs_volts() > 0.5) and _rows(rec) > 0):
                    time.sleep(0.02)
                if not np.any(fw.outputs_volts() > 0.5):
                    proc.kill()
                    pytest.fail("the CLI never drove the regulators: " + proc.communicate(timeout=10)[1])
                t_sig = time.monotonic()
                proc.send_signal(getattr(signal, sig))
                proc.wait(timeout=20)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait(timeout=10)
                err = proc.stderr.read()
                proc.stderr.close()
            time.sleep(0.8)    # zero from the host within 2 ms of the signal, from the 0.5 s firmware watchdog
            deadline = time.monotonic() + 5.0    # 0.46-0.50 s after a SIGKILL (beside a CPU hog); this process's
            while fw.time_of_zero_after(t_sig) is None and time.monotonic() < deadline:   # firmware thread may run late
                time.sleep(0.02)
            t_zero = fw.time_of_zero_after(t_sig)
        finally:
            emu.stop()
        assert t_zero is not None and np.all(fw.outputs_volts() == 0)
        if sig == "SIGINT":
            assert proc.returncode == 130, err
            assert not [t for t in fw.watchdog_trips if t >= t_sig]    # the host zeroed them, not the firmware
        else:
            assert proc.returncode == -signal.SIGKILL
            assert fw.watchdog_trips and fw.watchdog_trips[-1] > t_sig   # only the firmware could
        r = read_recording(tmp_path / "hw.sqlite")
        assert r["seq"].size > 0 and (np.diff(r["seq"]) == 1).all(), err
