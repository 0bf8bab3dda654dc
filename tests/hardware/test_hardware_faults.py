"""The fault stager used for dress rehearsals, and the playback controller used for data collection."""
from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from softkoop.hardware.faults import FaultEvent, FaultSchedule, SlowController
from softkoop.hardware.playback import Playback
from softkoop.mpc import ControllerBase, MPCResult, SolveStatus


class _Echo(ControllerBase):
    horizon, n_inputs = 2, 2

    def __init__(self):
        self.applied = []

    def reset(self, u_init=None):
        self.applied = []

    def step(self, y, ref):
        return SimpleNamespace(u=np.asarray(y), u_plan=np.tile(y, (2, 1)))

    def observe_applied(self, u):
        self.applied.append(u)


@pytest.mark.timeout(30)
def test_fault_schedule_applies_each_kind_once_at_its_time():
    rig = SimpleNamespace(emulator=SimpleNamespace(stalled=False, tracking_valid=True),
                          firmware=SimpleNamespace(drop_acks=0, corrupt_acks=0))
    ctrl = SlowController(_Echo())
    events = [FaultEvent(0.0, "drop_ack", n=2), FaultEvent(0.0, "corrupt_ack"), FaultEvent(0.0, "invalid", 0.05),
              FaultEvent(0.0, "stall", None), FaultEvent(0.0, "overrun", 0.05), FaultEvent(10.0, "late_wakeup", 1.0)]
    sched = FaultSchedule(rig, events, ctrl)
    sched(0, None, None, 0)
    assert rig.firmware.drop_acks == 2 and rig.firmware.corrupt_acks == 1
    assert rig.emulator.stalled and not rig.emulator.tracking_valid
    assert [e.kind for e, _, _ in sched.log][-1] == "overrun" and len(sched.pending) == 1
    t = time.perf_counter()
    ctrl.step(np.ones(2), None)
    assert time.perf_counter() - t >= 0.05          # the staged overrun
    time.sleep(0.1)
    assert rig.emulator.tracking_valid and rig.emulator.stalled   # invalid ends, the open-ended stall does not
    ctrl.observe_applied(np.zeros(2))
    assert len(ctrl.inner.applied) == 1
    sched.cancel()
    with pytest.raises(ValueError, match="kind"):
        FaultEvent(1.0, "meteor")


def test_playback_hands_out_rows_by_tick_index():
    u = np.arange(12.0).reshape(6, 2)
    p = Playback(u, horizon=3)
    assert np.array_equal(p.window(4), u[[4, 5, 5]])
    res = p.step(None, p.window(2))
    assert np.array_equal(res.u, u[2]) and res.u_plan.shape == (3, 2)
    assert type(res) is MPCResult and res.status is SolveStatus.OPTIMAL and res.solve_time == 0.0
    assert isinstance(p, ControllerBase) and (p.n_ref, p.output_selection, p.Ts) == (None, None, None)
    with pytest.raises(ValueError, match="u"):
        Playback(np.arange(3.0))
