"""The settings, statuses and report of a :class:`~softkoop.hardware.ControlLoop` run.

All durations are in loop periods unless stated; :class:`LoopSettings` checks its own fields, so a
configuration file with ``rate``-like nonsense (``max_age = 0``, ``threaded_controller = "no"``,
``horizon = -3``) is refused with the field's name before any device is opened.
"""
from __future__ import annotations

import enum
import logging
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .._validation import check_int, check_positive
from .safety import Fault

if TYPE_CHECKING:
    from ._plan import Plan

__all__ = ["PERSISTENT", "COMPLETION_FAULTS", "LoopSettings", "LoopStatus", "LoopReport"]

log = logging.getLogger("softkoop.hardware.loop")

#: fault bits that count towards ``max_consecutive_errors``
PERSISTENT = Fault.CONTROLLER_ERROR | Fault.OVERRUN | Fault.CMD_INVALID | Fault.MEAS_STALE


@dataclass(frozen=True)
class LoopSettings:
    """Timing and fault limits of a :class:`ControlLoop` (durations in periods unless stated).

    Parameters
    ----------
    miss_tolerance : float, default 0.5
        A wake-up later than this many periods after its deadline is a deadline miss.
    max_consecutive_misses : int, default 3
        K: this many misses in a row stop the loop with ``TOO_MANY_MISSES``.
    max_age : float, default 1.5
        Oldest usable measurement, periods; the watchdog trips at this age too.
    solve_budget : float, default 0.5
        Time the controller may take, periods; later answers are overruns.
    max_bad_measurements : int, default 3
        Ticks in a row without a usable measurement before the loop stops.
    max_missing_acks : int, default 3
        Unacknowledged writes in a row before the loop stops.
    max_consecutive_errors : int, default 3
        Ticks in a row with a controller error, an overrun, an invalid command or a stale
        measurement before the loop stops with ``TOO_MANY_ERRORS`` (outputs zeroed that tick).
    ack_tolerance : float, default 0.05
        Largest difference between the acknowledged and the commanded value, V; more stops the
        loop with ``ACK_MISMATCH`` (the 16-bit quantization of the protocol is 0.15 mV at 10 V).
    heartbeat_timeout : float, default 3.0
        Watchdog heartbeat limit, periods.
    startup_timeout : float, default 1.0
        Seconds (clock time) to wait for a first valid measurement before refusing to start.
    threaded_controller : bool, default True
        Run the controller on a daemon worker thread and stop waiting at the budget (real time);
        if False it runs inline and the budget is checked afterwards on the loop's clock.
    watchdog_thread : bool, default True
        Also run the watchdog on its own thread (off for fake-clock tests: it is still checked every tick).
    max_slew : float, optional
        Largest increase of any command per tick, V.
    horizon : int, optional
        Reference window length (default ``controller.horizon``).
    max_clock_jump : float, default 3.0
        Between two ticks the loop's clock and the wall clock may disagree by this many periods
        (beyond the uncertainty of reading them) before the loop stops with ``CLOCK_JUMP``: a clock
        stepped by NTP or by hand, a suspended host, a broken clock. A late wake-up moves both
        clocks alike and stays a deadline miss.
    """

    miss_tolerance: float = 0.5
    max_consecutive_misses: int = 3
    max_age: float = 1.5
    solve_budget: float = 0.5
    max_bad_measurements: int = 3
    max_missing_acks: int = 3
    max_consecutive_errors: int = 3
    ack_tolerance: float = 0.05
    heartbeat_timeout: float = 3.0
    startup_timeout: float = 1.0
    threaded_controller: bool = True
    watchdog_thread: bool = True
    max_slew: float | None = None
    horizon: int | None = None
    max_clock_jump: float = 3.0

    def __post_init__(self) -> None:
        for name in ("max_consecutive_misses", "max_bad_measurements", "max_missing_acks", "max_consecutive_errors"):
            check_int(f"settings.{name}", getattr(self, name), 1)
        for name in ("miss_tolerance", "max_age", "solve_budget", "heartbeat_timeout", "startup_timeout",
                     "ack_tolerance", "max_clock_jump"):
            check_positive(f"settings.{name}", getattr(self, name))
        for name in ("threaded_controller", "watchdog_thread"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise TypeError(f"settings.{name}: expected true or false, received {getattr(self, name)!r}")
        if self.horizon is not None:
            check_int("settings.horizon", self.horizon, 1)
        if self.max_slew is not None:
            check_positive("settings.max_slew", self.max_slew)


#: fault bits that, seen on any tick of a run that otherwise ran to its end, make its status
#: ``COMPLETED_WITH_FAULTS``: the controller's answer could not be used (an invalid answer applied
#: zero, an error applied the shifted previous plan), or the device's own watchdog zeroed the
#: outputs mid-run (``DEVICE_WATCHDOG``: the plant lost its pressures for a while, so the recorded
#: run is not the commanded one). Overruns, deadline misses, stale or invalid measurements and
#: missing acknowledgements are timing and transport hiccups that a loaded host or a lossy link
#: produce once in a while: they are counted in ``LoopReport.faults`` (and stop the run when they
#: persist) but leave the status ``COMPLETED``.
COMPLETION_FAULTS = Fault.CMD_INVALID | Fault.CONTROLLER_ERROR | Fault.DEVICE_WATCHDOG


class LoopStatus(enum.Enum):
    """How a :meth:`ControlLoop.run` ended.

    Attributes
    ----------
    COMPLETED
        Every tick ran and the controller's answer was used on every tick (overruns, deadline
        misses and one-off measurement or acknowledgement faults may still be counted in
        ``LoopReport.faults``).
    COMPLETED_WITH_FAULTS
        Every tick ran, but on at least one tick the controller's answer was invalid
        (``CMD_INVALID``: zero applied) or the controller raised (``CONTROLLER_ERROR``: the shifted
        previous plan applied), fewer times in a row than ``max_consecutive_errors``, or the device
        reported that its own watchdog zeroed the outputs (``DEVICE_WATCHDOG``); the message counts
        them.
    FAULT
        A fault stopped the run early (``LoopReport.fault`` says which); outputs zeroed.
    INTERRUPTED
        SIGINT (or SIGTERM / SIGHUP under the CLI) ended the run; outputs zeroed.
    """

    COMPLETED = "completed"
    COMPLETED_WITH_FAULTS = "completed with faults"
    FAULT = "fault"
    INTERRUPTED = "interrupted"


@dataclass(frozen=True)
class LoopReport:
    """Summary of one :meth:`ControlLoop.run`.

    ``lateness`` (wake-up time minus the tick's original deadline, before any skip) and
    ``solve_times`` are per tick (s); ``faults`` counts every fault bit seen;
    ``fault`` is what stopped the loop (``Fault.NONE`` if it ran to its end: ``status`` is then
    ``COMPLETED`` or, if a bit of :data:`COMPLETION_FAULTS` was seen, ``COMPLETED_WITH_FAULTS``).
    """

    status: LoopStatus
    ticks: int
    deadline_misses: int
    skipped_periods: int
    fault: Fault
    message: str
    lateness: np.ndarray
    solve_times: np.ndarray
    faults: Counter = field(default_factory=Counter)


# -- the tally of one run and the status it completes with (used by ControlLoop) --------------------
@dataclass
class _Run:
    """Counters of one run."""

    plan: Plan
    lateness: list = field(default_factory=list)
    solve_times: list = field(default_factory=list)
    counts: Counter = field(default_factory=Counter)
    misses: int = 0
    skipped: int = 0
    consec_miss: int = 0
    consec_bad: int = 0
    consec_err: int = 0
    consec_noack: int = 0
    problem: str | None = None


def _completion(run: _Run) -> tuple[LoopStatus, str]:
    """Status and message of a run that reached its last tick (see :data:`COMPLETION_FAULTS`)."""
    faulty = [f.name for f in Fault if f and f in COMPLETION_FAULTS]
    counted = {n: run.counts[n] for n in faulty + ["OVERRUN"] if run.counts[n]}
    text = ", ".join(f"{n} x{c}" for n, c in counted.items())
    if any(run.counts[n] for n in faulty):
        message = f"completed with faults: {text}"
        if run.problem:
            message += f" (last invalid answer: {run.problem})"
        log.warning(message)
        return LoopStatus.COMPLETED_WITH_FAULTS, message
    return LoopStatus.COMPLETED, f"completed ({text}: the shifted previous plan applied)" if counted else "completed"
