"""Issue 13's attacks on the hardware stack and the CLI, one test per row of its table.

Each test stages the attack the table describes (rows 1, 1b, 2, 3, 4, 7, 8, 9, 12, 16, 17, 18) and
asserts what must happen instead: the loop stops with a fault and zeroes the outputs, the stream
keeps receiving, the rig or the CLI refuses the input by name. Rows 14, 19, 20 (model files and the
modelling API) and the notebook/newcomer rows are tested by their owners' suites.
"""
from __future__ import annotations

import signal
import socket
import struct
import subprocess
import sys
import textwrap
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

import softkoop as sk
from softkoop.cli import main
from softkoop.hardware import (ControlLoop, FakeClock, FakeFirmware, FakeNatNetServer, Fault, LoopSettings,
                               LoopStatus, MonotonicClock, NatNetSource, PlantEmulator, PressureCalibration,
                               Recorder, SerialRegulator, SimRig, build_rig, read_recording)
from softkoop.hardware.fake_natnet import encode_frame
from softkoop.mpc import ControllerBase
from softkoop.systems import FirstOrderLag


class Scripted(ControllerBase):
    """A Controller whose answer at call ``i`` is ``answers(i)``: a result, or an exception to raise."""

    horizon, n_inputs = 3, 2

    def __init__(self, answers):
        self.answers, self.calls, self.applied = answers, 0, []

    def reset(self, u_init=None):
        self.calls = 0

    def observe_applied(self, u):
        self.applied.append(np.array(u, float))

    def step(self, y, ref):
        a = self.answers(self.calls)
        self.calls += 1
        if isinstance(a, BaseException):
            raise a
        return a


def ok(u=3.0):
    u = np.full(2, u)
    return SimpleNamespace(u=u, u_plan=np.tile(u, (3, 1)), status=None, solve_time=1e-4)


def sim_loop(ctrl, settings=None, n_ref=200):
    clock = FakeClock()
    rig = SimRig(FirstOrderLag(), clock)
    s = settings or LoopSettings(watchdog_thread=False, threaded_controller=False)
    return ControlLoop(20.0, rig.output, rig.source, ctrl, clock=clock, reference=np.full((n_ref, 2), 0.3),
                       settings=s), rig


# -- row 1: persistent controller errors and hangs -------------------------------------------------------------
@pytest.mark.timeout(30)
@pytest.mark.parametrize("attack", ["raises", "hangs"])
def test_row1_persistent_controller_faults_stop_the_run_and_zero_the_outputs(attack):
    release = threading.Event()

    def answers(i):
        if i < 5:
            return ok(3.0)
        if attack == "raises":
            return RuntimeError("solver crashed")
        release.wait(30)                  # a solver that never returns (released at the end of the test)
        return ok(3.0)

    # a 0.5 s real-time budget: a loaded host cannot make the first five (fast) answers overrun
    loop, rig = sim_loop(Scripted(answers), LoopSettings(watchdog_thread=False, threaded_controller=True,
                                                         solve_budget=10.0))
    try:
        with loop:
            rep = loop.run(n_ticks=60)
    finally:
        release.set()
    assert rep.status is LoopStatus.FAULT and rep.fault & Fault.TOO_MANY_ERRORS
    assert rep.ticks == 5 + 3                                      # default limit: 3 periods in a row
    sent = np.array(rig.output.history)
    assert np.allclose(sent[:5], 3.0)
    assert np.allclose(sent[5:7], 3.0) and np.all(sent[7:] == 0.0)  # the held plan ends at the limit
    assert np.all(loop.controller.applied[-1] == 0.0)              # observe_applied saw the zero


# -- row 1b: through the CLI --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    """A linear Koopman model of ThreeLinkArm (6 outputs, 3 inputs) fitted on random inputs."""
    rng = np.random.default_rng(0)
    plant = sk.systems.ThreeLinkArm()
    trajs = []
    for _ in range(3):
        y = [plant.reset()]
        u = rng.uniform(-1, 1, (80, 3))
        y += [plant.step(uk) for uk in u[:-1]]
        trajs.append(sk.Trajectory(np.arange(80) * plant.Ts, np.array(y), u))
    path = tmp_path_factory.mktemp("model") / "m.npz"
    sk.LinearKoopman(sk.Monomials(degree=1)).fit(trajs).save(path)
    return path


RUN = """
[rig]
kind = "sim"
plant = "ThreeLinkArm"
clock = "fake"
[loop]
duration = 1.0
watchdog_thread = false
{loop}
[run]
model = "{model}"
reference = "{ref}"
output = "{out}"
horizon = 5
"""


@pytest.mark.timeout(60)
@pytest.mark.parametrize("attack", ["7 columns", "all NaN", "horizon -3"])
def test_row1b_bad_references_and_horizons_fail_the_cli_by_name(tmp_path, model_file, caplog, attack):
    ref = np.zeros((50, 7 if attack == "7 columns" else 6))
    if attack == "all NaN":
        ref[:] = np.nan
    np.save(tmp_path / "ref.npy", ref)
    cfg = tmp_path / "run.toml"
    cfg.write_text(RUN.format(loop="horizon = -3" if attack == "horizon -3" else "", model=model_file.as_posix(),
                              ref=(tmp_path / "ref.npy").as_posix(), out=(tmp_path / "r.sqlite").as_posix()))
    assert main(["run", str(cfg), "--no-progress"]) != 0
    key = {"7 columns": "run.reference: expected 6 columns", "all NaN": "run.reference: expected finite",
           "horizon -3": "loop.horizon: expected an integer >= 1, received -3"}[attack]
    assert key in caplog.text
    assert not (tmp_path / "r.sqlite").exists()


# -- row 2: a hung solver cannot keep the process alive -------------------------------------------------------------
HUNG = textwrap.dedent("""
    import threading, numpy as np
    from types import SimpleNamespace
    from softkoop.hardware import ControlLoop, FakeClock, LoopSettings, SimRig
    from softkoop.systems import FirstOrderLag
    from softkoop.mpc import ControllerBase
    class Hung(ControllerBase):
        horizon, n_inputs = 1, 2
        def reset(self, u_init=None): pass
        def observe_applied(self, u): pass
        def step(self, y, ref): threading.Event().wait()      # never returns
    clock = FakeClock()
    rig = SimRig(FirstOrderLag(), clock)
    with ControlLoop(20.0, rig.output, rig.source, Hung(), clock=clock, reference=np.zeros((5, 2)),
                     settings=LoopSettings(watchdog_thread=False)) as loop:
        rep = loop.run(n_ticks=10)
    print(rep.status.value, flush=True)
""")


@pytest.mark.timeout(60)
def test_row2_a_hung_solver_does_not_keep_the_process_alive():
    proc = subprocess.run([sys.executable, "-c", HUNG], capture_output=True, text=True, timeout=45)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "fault"


# -- rows 3 and 4: malformed controller answers --------------------------------------------------------------------
MALFORMED = {
    "u='abc'": SimpleNamespace(u="abc", u_plan=None, status=None, solve_time=1e-4),
    "None": None,
    "solve_time=None": SimpleNamespace(u=np.ones(2), u_plan=None, status=None, solve_time=None),
    "u complex": SimpleNamespace(u=np.array([1 + 5j, 1.0]), u_plan=None, status=None, solve_time=1e-4),
}


@pytest.mark.timeout(30)
@pytest.mark.parametrize("threaded", [False, True], ids=["inline", "threaded"])
@pytest.mark.parametrize("answer", list(MALFORMED))
def test_rows3_4_malformed_answers_apply_zero_with_cmd_invalid(answer, threaded):
    loop, rig = sim_loop(Scripted(lambda i: ok(2.0) if i < 4 else MALFORMED[answer]),
                         LoopSettings(watchdog_thread=False, threaded_controller=threaded, solve_budget=10.0))
    with loop:
        rep = loop.run(n_ticks=30)                        # no exception escapes
    sent = np.array(rig.output.history)
    assert np.allclose(sent[:4], 2.0) and np.all(sent[4:] == 0.0)   # never the real part, never a stale plan
    assert rep.faults["CMD_INVALID"] == 3
    assert rep.status is LoopStatus.FAULT and rep.fault & Fault.CMD_INVALID and rep.fault & Fault.TOO_MANY_ERRORS


@pytest.mark.timeout(30)
@pytest.mark.parametrize("threaded", [False, True], ids=["inline", "threaded"])
@pytest.mark.parametrize("once", ["None", "u complex", "raises"])
def test_row3_a_one_off_bad_answer_completes_with_faults_in_the_status(once, threaded):
    bad = RuntimeError("solver crashed") if once == "raises" else MALFORMED[once]
    loop, rig = sim_loop(Scripted(lambda i: bad if i == 4 else ok(2.0)),
                         LoopSettings(watchdog_thread=False, threaded_controller=threaded, solve_budget=10.0))
    with loop:
        rep = loop.run(n_ticks=12)
    sent = np.array(rig.output.history)
    assert rep.ticks == 12 and rep.fault == Fault.NONE                  # ran to its end ...
    assert rep.status is LoopStatus.COMPLETED_WITH_FAULTS                # ... and the status says so
    name = "CONTROLLER_ERROR" if once == "raises" else "CMD_INVALID"
    assert rep.faults[name] == 1 and f"{name} x1" in rep.message and rep.message.startswith("completed with faults")
    if once == "raises":
        assert np.allclose(sent[4], 2.0)                                 # the previous plan, shifted
    else:
        assert np.all(sent[4] == 0.0) and "last invalid answer:" in rep.message   # zero, never the real part
    assert np.allclose(sent[5:12], 2.0)                                  # and the next answers are used again


@pytest.mark.timeout(30)
def test_row3_a_clean_run_is_completed_without_faults():
    loop, rig = sim_loop(Scripted(lambda i: ok(2.0)))
    with loop:
        rep = loop.run(n_ticks=12)
    assert rep.status is LoopStatus.COMPLETED and rep.message == "completed" and rep.fault == Fault.NONE
    assert not rep.faults["CMD_INVALID"] and not rep.faults["CONTROLLER_ERROR"]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("once", [None, "invalid", "raises"], ids=["clean", "one invalid answer", "one error"])
def test_row3_the_cli_exit_status_tells_a_run_with_faults_from_a_clean_one(tmp_path, model_file, monkeypatch,
                                                                           caplog, once):
    import softkoop.cli as cli
    import softkoop.cli._run as cli_run

    build = cli_run._controller

    def one_bad_answer(c, model, cal):                   # the run's K-MPC, with its 5th answer spoiled
        ctrl = build(c, model, cal)
        step, calls = ctrl.step, []

        def spoiled(y, ref):
            calls.append(1)
            if len(calls) == 5 and once == "raises":
                raise RuntimeError("solver crashed")
            res = step(y, ref)
            return None if len(calls) == 5 and once == "invalid" else res

        ctrl.step = spoiled
        return ctrl

    monkeypatch.setattr(cli_run, "_controller", one_bad_answer)
    np.save(tmp_path / "ref.npy", np.zeros((50, 6)))
    cfg = tmp_path / "run.toml"
    cfg.write_text(RUN.format(loop="", model=model_file.as_posix(), ref=(tmp_path / "ref.npy").as_posix(),
                              out=(tmp_path / "r.sqlite").as_posix()))
    code = main(["run", str(cfg), "--no-progress"])
    if once is None:
        assert code == 0 and "completed with faults" not in caplog.text
    else:
        assert code == cli.EXIT_COMPLETED_WITH_FAULTS == 3
        name = "CMD_INVALID" if once == "invalid" else "CONTROLLER_ERROR"
        assert f"completed with faults: {name} x1" in caplog.text and "exit status 3" in caplog.text
    rows = read_recording(tmp_path / "r.sqlite")
    assert rows["seq"].size == 20                        # 1 s at the model's 20 Hz: every tick ran
    assert bool(int(rows["fault"][4]) & (Fault.CMD_INVALID | Fault.CONTROLLER_ERROR)) == (once is not None)


# -- rows 7, 8, 9: motion capture ---------------------------------------------------------------------------------
def wait_for(pred, timeout=5.0):
    t = time.monotonic() + timeout
    while time.monotonic() < t:
        if pred():
            return True
        time.sleep(0.005)
    return False


@pytest.fixture
def natnet():
    srv = FakeNatNetServer(version=(3, 0)).start()
    src = NatNetSource(command_port=srv.command_port, rigid_body_id=1)
    src.open()
    yield srv, src
    src.close()
    srv.stop()


def huge_force_plate_packet(frame: int = 5) -> bytes:
    """A NatNet 3.0 frame whose force plate announces 0xFFFFFFF0 samples in its one channel."""
    pkt = bytearray(encode_frame(frame, {}, (3, 0)))
    payload = pkt[4:]
    # sections after the frame number: marker sets, unlabeled, rigid bodies, skeletons, labeled, force plates
    off = 4 + 5 * 4
    plate = struct.pack("<IIII", 1, 1, 1, 0xFFFFFFF0)     # 1 plate: id 1, 1 channel of 0xFFFFFFF0 floats
    payload = payload[:off] + plate + payload[off + 4:]
    return struct.pack("<HH", 7, len(payload)) + bytes(payload)


@pytest.mark.timeout(30)
def test_row7_a_huge_channel_count_is_contained_and_the_stream_lives_on(natnet):
    srv, src = natnet
    bad = huge_force_plate_packet()
    assert src.handle(bad, 0.0) is None                    # no MemoryError, nothing accepted
    srv.send_raw(bad)
    srv.send_frame(6, {1: [0.1, 0.2, 0.3]})
    assert wait_for(lambda: src.latest() is not None and src.latest().frame == 6)
    assert src.stats["malformed"] == 2 and src._thread.is_alive()


@pytest.mark.timeout(30)
def test_row8_spoofed_packets_and_frame_jumps_do_not_take_over(natnet):
    srv, src = natnet
    srv.send_frame(1, {1: [0.1, 0.0, 0.0]})
    assert wait_for(lambda: src.latest() is not None)
    spoof = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        addr = src._sock.getsockname()
        spoof.sendto(encode_frame(2, {1: [9.0, 9.0, 9.0]}, (3, 0)), addr)
        assert wait_for(lambda: src.stats["foreign"] == 1)
    finally:
        spoof.close()
    srv.send_frame(1000, {1: [5.0, 5.0, 5.0]})            # one frame number 999 ahead
    for f in range(2, 12):
        srv.send_frame(f, {1: [0.01 * f, 0.0, 0.0]})
    assert wait_for(lambda: src.latest().frame == 11)
    assert src.stats["jumps"] == 1 and src.stats["accepted"] == 11
    assert np.allclose(src.latest().y, [0.11, 0.0, 0.0], atol=1e-6)


@pytest.mark.timeout(30)
def test_row9_a_pose_outside_the_workspace_is_invalid(natnet):
    srv, src = natnet
    srv.send_frame(1, {1: [1e30, 0.0, 0.0]})
    assert wait_for(lambda: src.latest() is not None)
    assert not src.latest().valid and src.stats["outside"] == 1


# -- row 12: the command path -------------------------------------------------------------------------------------
class Hold3V(ControllerBase):
    horizon, n_inputs = 1, 2

    def reset(self, u_init=None):
        pass

    def observe_applied(self, u):
        pass

    def step(self, y, ref):
        return ok(2.0)


@pytest.mark.timeout(60)
def test_row12_a_firmware_holding_the_wrong_value_stops_the_loop():
    with FakeFirmware(2) as fw, FakeNatNetServer() as srv:
        emu = PlantEmulator(FirstOrderLag(), fw, srv, frame_rate=100.0).start()
        try:
            fw.stuck_volts = np.full(2, 10.0)              # acks OK, holds 10 V
            clock = MonotonicClock()
            reg = SerialRegulator(fw.port, PressureCalibration.enfield(2), ack_timeout=0.1)
            src = NatNetSource(command_port=srv.command_port, components=(0, 1), clock=clock)
            settings = LoopSettings(max_age=10.0, max_consecutive_misses=20, heartbeat_timeout=20.0,
                                    max_missing_acks=10)
            with ControlLoop(20.0, reg, src, Hold3V(), clock=clock, reference=np.zeros((5, 2)),
                             settings=settings) as loop:
                rep = loop.run(n_ticks=40)
        finally:
            emu.stop()
    assert rep.status is LoopStatus.FAULT and rep.fault & Fault.ACK_MISMATCH
    assert rep.ticks == 1 and "acknowledged" in rep.message


def test_row12_a_calibration_over_the_channel_cap_is_refused_when_the_rig_is_built():
    with pytest.raises(ValueError, match="at most 32 channels"):
        SerialRegulator("loop://", PressureCalibration.enfield(40))
    with pytest.raises(ValueError, match="at most 32 channels"):
        build_rig({"rig": {"kind": "hardware", "port": "loop://", "channels": 40}})


# -- row 16: SIGTERM and SIGHUP -----------------------------------------------------------------------------------
@pytest.mark.timeout(90)
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_row16_sigterm_and_sighup_zero_the_outputs_from_the_host(tmp_path, sig, emulated_collect_config):
    with FakeFirmware(2, watchdog=0.5) as fw, FakeNatNetServer() as srv:     # 0.5 s: a loaded host's ticks
        emu = PlantEmulator(FirstOrderLag(), fw, srv, frame_rate=60.0).start()
        try:
            cfg = emulated_collect_config(fw, srv)
            proc = subprocess.Popen([sys.executable, "-m", "softkoop", "collect", str(cfg), "--no-progress"],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            try:
                if not wait_for(lambda: np.any(fw.outputs_volts() > 0.5), 40):
                    proc.kill()
                    pytest.fail("the CLI never drove the regulators: " + proc.communicate(timeout=10)[1])
                t_sig = time.monotonic()
                proc.send_signal(getattr(signal, sig))
                proc.wait(timeout=30)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait(timeout=10)
                err = proc.stderr.read()
                proc.stderr.close()
            time.sleep(0.8)    # zero from the host within 2 ms of the signal (measured beside a CPU hog); on a
            wait_for(lambda: fw.time_of_zero_after(t_sig) is not None, 5.0)   # loaded host this thread may run late
            t_zero = fw.time_of_zero_after(t_sig)
        finally:
            emu.stop()
    assert proc.returncode == 128 + getattr(signal, sig), err
    assert t_zero is not None and np.all(fw.outputs_volts() == 0)
    assert not [t for t in fw.watchdog_trips if t >= t_sig]    # the host zeroed them, not the firmware
    assert sig in err


# -- row 17: the recorder's sidecar and WAL -----------------------------------------------------------------------
def test_row17_the_sidecar_never_collides_with_the_database(tmp_path):
    from softkoop.hardware.recording import export_recording, read_sidecar, sidecar_path

    with pytest.raises(ValueError, match=r"not ending in \.json"):
        Recorder(tmp_path / "rec.json", 2, 2)
    for name in ("rec.sqlite", "rec.db"):                      # same stem, two recordings, two sidecars
        with Recorder(tmp_path / name, 2, 2, metadata={"name": name}) as rec:
            rec.append({"seq": 0, "u_req": [0, 0], "u_app": [0, 0], "y": [0, 0]})
    assert sidecar_path(tmp_path / "rec.sqlite") == tmp_path / "rec.sqlite.json"
    assert read_sidecar(tmp_path / "rec.sqlite")["metadata"]["name"] == "rec.sqlite"
    assert read_sidecar(tmp_path / "rec.db")["metadata"]["name"] == "rec.db"
    assert export_recording(tmp_path / "rec.db") == tmp_path / "rec.db"


WRITER = textwrap.dedent("""
    import os, signal, sys
    from softkoop.hardware import Recorder
    rec = Recorder(sys.argv[1], 1, 1)
    for k in range(300):
        rec.append({"seq": k, "u_req": [0.0], "u_app": [0.0], "y": [float(k)]})
    os.kill(os.getpid(), signal.SIGKILL)
""")


@pytest.mark.timeout(60)
def test_row17_export_makes_the_sqlite_file_alone_complete_after_a_kill(tmp_path):
    from softkoop.hardware.recording import export_recording

    path = tmp_path / "killed.sqlite"
    proc = subprocess.run([sys.executable, "-c", WRITER, str(path)], timeout=45)
    assert proc.returncode == -signal.SIGKILL
    assert (tmp_path / "killed.sqlite-wal").exists()            # the rows live in the WAL for now
    assert main(["recording", "export", str(path)]) == 0
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "copy.sqlite").write_bytes(path.read_bytes())      # the .sqlite file only
    assert read_recording(alone / "copy.sqlite")["seq"].size == 300
    assert export_recording(path, tmp_path / "copy2.sqlite") == tmp_path / "copy2.sqlite"


# -- row 18: CLI configuration values ----------------------------------------------------------------------------
COLLECT = """
[rig]
kind = "sim"
plant = "ThreeLinkArm"
clock = "fake"
[loop]
watchdog_thread = false
{loop}
[collect]
output = "{out}"
{collect}
"""

ROW18 = {
    "rate = 0": ("rate = 0", "", "loop.rate: expected a finite number > 0 and <= 10000 (Hz), received 0"),
    "rate = nan": ("rate = nan", "", "loop.rate: expected a finite number > 0 and <= 10000 (Hz), received nan"),
    "rate = inf": ("rate = inf", "", "loop.rate: expected a finite number > 0 and <= 10000 (Hz), received inf"),
    "duration = 1e300": ("duration = 1e300", "", "loop.duration: expected a finite number > 0 and <= 1e+07 (s)"),
    "seed = -1": ("", "seed = -1", "collect.seed: expected an integer >= 0, received -1"),
    "threaded_controller = 'no'": ("threaded_controller = 'no'", "",
                                   "loop.threaded_controller: expected true or false, received 'no'"),
}


@pytest.mark.timeout(30)
@pytest.mark.parametrize("attack", list(ROW18))
def test_row18_bad_config_values_are_named_errors(tmp_path, caplog, attack):
    loop, coll, message = ROW18[attack]
    cfg = tmp_path / "c.toml"
    cfg.write_text(COLLECT.format(loop=loop, collect=coll, out=(tmp_path / "c.sqlite").as_posix()))
    assert main(["collect", str(cfg), "--no-progress"]) == 64
    assert message in caplog.text
    assert not (tmp_path / "c.sqlite").exists()


@pytest.mark.timeout(60)
def test_row18_an_empty_reference_is_a_named_error(tmp_path, model_file, caplog):
    np.save(tmp_path / "ref.npy", np.zeros((0, 6)))
    cfg = tmp_path / "run.toml"
    cfg.write_text(RUN.format(loop="", model=model_file.as_posix(), ref=(tmp_path / "ref.npy").as_posix(),
                              out=(tmp_path / "r.sqlite").as_posix()))
    assert main(["run", str(cfg), "--no-progress"]) == 64
    assert "run.reference: expected at least one row" in caplog.text
