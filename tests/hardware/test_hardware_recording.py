"""Crash-safe recording: a killed writer loses nothing committed; conversion to trajectories uses applied inputs."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from softkoop.hardware import Fault, Recorder, read_recording, read_sidecar, to_trajectories
from softkoop.hardware.interfaces import PressureCalibration
from softkoop.data.trajectory import Trajectory


def _row(k, fault=0, skipped=0, y=None):
    return {"seq": k, "t_mono": 0.1 * k, "t_wall": 1e9 + 0.1 * k, "deadline": 0.1 * k, "lateness": 1e-4,
            "skipped": skipped, "meas_age": 0.05, "frame": 2 * k, "miss": int(skipped > 0), "fault": fault,
            "solve_time": 1e-3, "status": "OPTIMAL", "u_req": [k + 100.0, -1.0], "u_app": [k * 0.1, 0.0],
            "y": [0.01 * k, 0.02 * k] if y is None else y}


def test_rows_round_trip_with_a_sidecar(tmp_path):
    cal = PressureCalibration.enfield(2)
    path = tmp_path / "rec.sqlite"
    with Recorder(path, 2, 2, metadata={"rate": 12.0, "calibration": cal.as_dict()}) as rec:
        for k in range(5):
            rec.append(_row(k))
    r = read_recording(path)
    assert r["u_req"].shape == (5, 2) and r["u_app"][3].tolist() == pytest.approx([0.3, 0.0])
    assert r["frame"].tolist() == [0, 2, 4, 6, 8] and list(r["status"]) == ["OPTIMAL"] * 5
    side = read_sidecar(path)
    assert side["metadata"]["calibration"]["kpa_per_volt"] == [14.0, 14.0]
    assert side["softkoop_version"] and side["columns"][-1] == "y_1"
    with pytest.raises(FileExistsError, match="exists"):
        Recorder(path, 2, 2)


def test_trajectories_use_applied_inputs_and_split_at_faults(tmp_path):
    path = tmp_path / "rec.sqlite"
    with Recorder(path, 2, 2) as rec:
        for k in range(16):
            fault = {4: Fault.MEAS_STALE, 2: Fault.CMD_CLAMPED, 13: Fault.NO_ACK}.get(k, Fault.NONE)
            rec.append(_row(k, fault=int(fault), skipped=1 if k == 8 else 0))
    trajs = to_trajectories(path)
    # rows 0-3 | 5-7 | 8-11 (8 follows a skipped period); row 13 (unacknowledged) ends the last one
    assert [len(t) for t in trajs] == [4, 3, 5, 2]
    assert all(isinstance(t, Trajectory) for t in trajs)
    assert np.allclose(trajs[0].u[:, 0], [0.0, 0.1, 0.2, 0.3])   # applied, not the requested k + 100
    assert trajs[1].t[0] == 0.0 and trajs[1].Ts == pytest.approx(0.1)
    with pytest.raises(ValueError, match="min_length"):
        to_trajectories(path, min_length=1)


WRITER = textwrap.dedent("""
    import sys
    from softkoop.hardware import Recorder
    rec = Recorder(sys.argv[1], 2, 2)
    k = 0
    while True:
        rec.append({"seq": k, "t_mono": 0.01 * k, "deadline": 0.01 * k, "skipped": 0, "fault": 0,
                    "u_req": [1.0, 2.0], "u_app": [1.0, 2.0], "y": [float(k), float(-k)]})
        print(k, flush=True)
        k += 1
""")


@pytest.mark.timeout(30)
def test_kill_9_of_the_writer_loses_no_committed_row(tmp_path):
    path = tmp_path / "killed.sqlite"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        last = -1
        for line in proc.stdout:
            last = int(line)
            if last >= 200:
                break
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    r = read_recording(path)
    n = r["seq"].size
    assert n >= last + 1                              # every row reported as written is there
    assert r["seq"].tolist() == list(range(n))        # and nothing is torn or out of order
    assert np.allclose(r["y"][:, 0], np.arange(n)) and np.isfinite(r["y"]).all()
