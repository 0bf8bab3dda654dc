"""Staging faults on an emulated rig during a real-time run (for dress rehearsals and the book).

:class:`FaultSchedule` is an ``on_tick`` callback for :meth:`ControlLoop.run`: at given times
after the first tick it applies one of these faults to a :class:`~softkoop.hardware.rigs.Rig` of
kind "emulated" and logs when it did:

``"stall"``
    the motion-capture stream stops for ``duration`` s (``None``: for good);
``"invalid"``
    frames carry ``tracking_valid = False`` for ``duration`` s;
``"drop_ack"`` / ``"corrupt_ack"``
    the firmware swallows / garbles its next ``n`` acknowledgements;
``"overrun"``
    the controller's next solve takes ``duration`` s longer (via :class:`SlowController`);
``"late_wakeup"``
    the loop thread is blocked for ``duration`` s, as if the host had descheduled it.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from ..mpc.protocol import ControllerWrapper

__all__ = ["FaultEvent", "FaultSchedule", "SlowController"]

KINDS = ("stall", "invalid", "drop_ack", "corrupt_ack", "overrun", "late_wakeup")


class SlowController(ControllerWrapper):
    """Wrap a controller (kept as ``inner``); :meth:`stall_next` makes its next ``step`` sleep first
    (a solver overrun)."""

    def __init__(self, controller):
        super().__init__(controller)
        self._delay = 0.0

    def reset(self, u_init=None) -> None:
        """Cancel a pending stall and reset the wrapped controller (``u_init (m,)`` in V, optional)."""
        self._delay = 0.0
        self.inner.reset(u_init)

    def stall_next(self, seconds: float) -> None:
        """Make the next :meth:`step` sleep ``seconds`` s (real time) before it solves."""
        self._delay = float(seconds)

    def step(self, y, reference):
        """The wrapped controller's ``step(y (n,), reference (Nh, n_ref) or None)``, after any stall.

        Returns
        -------
        MPCResult
            Whatever the wrapped controller returns.
        """
        if self._delay > 0:
            d, self._delay = self._delay, 0.0
            time.sleep(d)
        return self.inner.step(y, reference)


@dataclass(frozen=True)
class FaultEvent:
    """Apply fault ``kind`` ``at`` s after the first tick (``duration`` in s, ``n`` for acks)."""

    at: float
    kind: str
    duration: float | None = None
    n: int = 1

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind: expected one of {KINDS}, received {self.kind!r}")


class FaultSchedule:
    """An ``on_tick`` callback that stages :class:`FaultEvent` s on an emulated rig.

    Parameters
    ----------
    rig : Rig
        From :func:`~softkoop.hardware.rigs.build_rig` with ``kind = "emulated"``.
    events : sequence of FaultEvent
    controller : SlowController, optional
        Needed for ``"overrun"`` events.

    Attributes
    ----------
    log : list of (FaultEvent, float, int)
        Each applied event with the ``time.monotonic()`` and the tick index at which it was applied.
    """

    def __init__(self, rig, events, controller: SlowController | None = None):
        self.rig, self.controller = rig, controller
        self.pending = sorted(events, key=lambda e: e.at)
        self.log: list[tuple[FaultEvent, float, int]] = []
        self._t0: float | None = None
        self._timers: list[threading.Timer] = []

    def _later(self, seconds: float, fn) -> None:
        t = threading.Timer(seconds, fn)
        t.daemon = True
        t.start()
        self._timers.append(t)

    def _apply(self, e: FaultEvent) -> None:
        emu, fw = self.rig.emulator, self.rig.firmware
        if e.kind == "stall":
            emu.stalled = True
            if e.duration is not None:
                self._later(e.duration, lambda: setattr(emu, "stalled", False))
        elif e.kind == "invalid":
            emu.tracking_valid = False
            self._later(e.duration or 0.0, lambda: setattr(emu, "tracking_valid", True))
        elif e.kind == "drop_ack":
            fw.drop_acks += e.n
        elif e.kind == "corrupt_ack":
            fw.corrupt_acks += e.n
        elif e.kind == "overrun":
            if self.controller is None:
                raise ValueError("controller: an 'overrun' event needs a SlowController, received none")
            self.controller.stall_next(e.duration or 0.0)
        elif e.kind == "late_wakeup":
            time.sleep(e.duration or 0.0)

    def __call__(self, k, m, applied, fault) -> None:
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        while self.pending and now - self._t0 >= self.pending[0].at:
            e = self.pending.pop(0)
            self.log.append((e, time.monotonic(), k))
            self._apply(e)

    def cancel(self) -> None:
        """Stop pending timers (restores nothing)."""
        for t in self._timers:
            t.cancel()
