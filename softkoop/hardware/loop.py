"""The fixed-rate control loop that drives a rig.

Each tick ``k`` has the absolute deadline ``t0 + k / rate``. A wake-up later than
``miss_tolerance`` periods is a deadline miss: the loop skips to the current period (it never
runs the missed ticks in a burst), and ``max_consecutive_misses`` misses in a row stop it with a
fault. Per tick it reads the newest measurement (refusing a missing, invalid, non-finite or stale
one), asks the controller for a command within ``solve_budget``, falls back to the previous plan
shifted to the current tick when the controller overruns, raises or has no usable measurement,
passes the command through the :class:`~softkoop.hardware.SafetyFilter`, writes it, and records
the row. A :class:`~softkoop.hardware.Watchdog` zeroes the pressures when the heartbeat or the
measurements go stale. ``safe_state()`` is called in ``finally``: after every run, on every
exception and on SIGINT (``KeyboardInterrupt``).

The controller contract: ``controller.step(y, reference_window) -> result`` with ``result.u (m,)``,
optionally ``result.u_plan (Nh, m)``, ``result.status`` (an Enum) and ``result.solve_time`` (s). If
the controller has ``observe_applied(u)``, it is told the command actually applied each tick
(after clamping, slew limiting or a fallback), so that its input history matches the rig's.
"""
from __future__ import annotations

import concurrent.futures as cf
import enum
import logging
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .._validation import check_int, check_positive
from .clock import MonotonicClock
from .interfaces import HardwareFault
from .safety import Fault, SafetyFilter
from .watchdog import Watchdog

__all__ = ["LoopSettings", "LoopStatus", "LoopReport", "ControlLoop"]

log = logging.getLogger(__name__)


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
    heartbeat_timeout : float, default 3.0
        Watchdog heartbeat limit, periods.
    startup_timeout : float, default 1.0
        Seconds (clock time) to wait for a first valid measurement before refusing to start.
    threaded_controller : bool, default True
        Run the controller on a worker thread and stop waiting at the budget (real time); if
        False it runs inline and the budget is checked afterwards on the loop's clock.
    watchdog_thread : bool, default True
        Also run the watchdog on its own thread (off for fake-clock tests: it is still checked every tick).
    max_slew : float, optional
        Largest increase of any command per tick, V.
    horizon : int, optional
        Reference window length (default ``controller.horizon`` or 1).
    """

    miss_tolerance: float = 0.5
    max_consecutive_misses: int = 3
    max_age: float = 1.5
    solve_budget: float = 0.5
    max_bad_measurements: int = 3
    max_missing_acks: int = 3
    heartbeat_timeout: float = 3.0
    startup_timeout: float = 1.0
    threaded_controller: bool = True
    watchdog_thread: bool = True
    max_slew: float | None = None
    horizon: int | None = None


class LoopStatus(enum.Enum):
    COMPLETED = "completed"
    FAULT = "fault"
    INTERRUPTED = "interrupted"


@dataclass(frozen=True)
class LoopReport:
    """Summary of one :meth:`ControlLoop.run`.

    ``lateness`` (wake-up time minus the tick's original deadline, before any skip) and
    ``solve_times`` are per tick (s); ``faults`` counts every fault bit seen;
    ``fault`` is what stopped the loop (``Fault.NONE`` if it completed).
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


class _Plan:
    """The last controller plan and the period it was computed for."""

    def __init__(self, m: int):
        self.u = None
        self.k0 = 0
        self.last = np.zeros(m)

    def adopt(self, result, k: int) -> None:
        """Keep ``result.u_plan`` (or ``result.u``) as the plan of period ``k``; a malformed one is dropped."""
        plan = getattr(result, "u_plan", None)
        try:
            p = np.asarray(result.u if plan is None else plan, float)
            p = p.reshape(-1, self.last.size)
        except (TypeError, ValueError):
            p = None
        if p is not None and (p.shape[0] == 0 or not np.all(np.isfinite(p))):
            p = None
        self.u, self.k0 = p, k

    def at(self, k: int) -> np.ndarray:
        if self.u is None:
            return self.last
        return self.u[min(max(k - self.k0, 0), self.u.shape[0] - 1)]


class ControlLoop:
    """Drive ``output`` from ``source`` with ``controller`` at ``rate`` Hz.

    Parameters
    ----------
    rate : float
        Loop rate in Hz (12 Hz in the thesis's experiments, Ch. 4.3 and 5.3).
    output : PressureOutput
    source : PoseSource
    controller : object
        ``step(y, reference_window) -> result`` (see the module docstring).
    recorder : Recorder, optional
        Gets one row per tick.
    clock : Clock, optional
        Default :class:`MonotonicClock`.
    reference : array_like (K, p) or callable, optional
        Reference rows per tick; the controller gets rows ``k+1 .. k+Nh`` (the last row repeats),
        or ``reference(k, horizon)`` if callable; ``None`` passes ``None``.
    settings : LoopSettings, optional
    safety : SafetyFilter, optional
        Default: the output calibration's limits and ``settings.max_slew``.
    """

    def __init__(self, rate: float, output, source, controller, recorder=None, clock=None, *,
                 reference=None, settings: LoopSettings | None = None, safety: SafetyFilter | None = None):
        self.rate = check_positive("rate", rate)
        self.period = 1.0 / self.rate
        self.output, self.source, self.controller, self.recorder = output, source, controller, recorder
        self.clock = MonotonicClock() if clock is None else clock
        self.settings = LoopSettings() if settings is None else settings
        s = self.settings
        for name in ("max_consecutive_misses", "max_bad_measurements", "max_missing_acks"):
            check_int(f"settings.{name}", getattr(s, name), 1)
        for name in ("miss_tolerance", "max_age", "solve_budget", "heartbeat_timeout", "startup_timeout"):
            check_positive(f"settings.{name}", getattr(s, name))
        self.safety = SafetyFilter.from_calibration(output.calibration, s.max_slew) if safety is None else safety
        self.m = self.safety.n_channels
        self.horizon = int(s.horizon or getattr(controller, "horizon", 1) or 1)
        if reference is not None and not callable(reference):
            reference = np.asarray(reference, float)
            if reference.ndim == 1:
                reference = reference[:, None]
        self.reference = reference
        self.watchdog = Watchdog(output, source, self.clock, s.heartbeat_timeout * self.period,
                                 s.max_age * self.period)
        self._pool: cf.ThreadPoolExecutor | None = None
        self._pending: tuple[cf.Future, int] | None = None
        self._opened = False
        self.seq = 0

    # -- lifecycle ---------------------------------------------------------------------------------
    def __enter__(self) -> "ControlLoop":
        self.output.open()
        self.source.open()
        self._opened = True
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.watchdog.stop()
            self.output.safe_state()
        finally:
            for dev in (self.source, self.output):
                try:
                    dev.close()
                except Exception as e:  # closing must not mask the original exception
                    log.warning("close failed: %s", e)
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
            self._opened = False

    # -- helpers -----------------------------------------------------------------------------------
    def _window(self, k: int):
        ref = self.reference
        if ref is None:
            return None
        if callable(ref):
            return ref(k, self.horizon)
        idx = np.clip(np.arange(k + 1, k + 1 + self.horizon), 0, ref.shape[0] - 1)
        return ref[idx]

    def _measurement(self, now: float):
        m = self.source.latest()
        if m is None:
            return None, Fault.MEAS_MISSING, np.nan
        age = now - m.receive_time
        y = np.asarray(m.y, float)
        if not m.valid or not np.all(np.isfinite(y)):
            return m, Fault.MEAS_INVALID, age
        if age > self.settings.max_age * self.period:
            return m, Fault.MEAS_STALE, age
        return m, Fault.NONE, age

    def _wait_for_measurement(self) -> None:
        t_end = self.clock.now() + self.settings.startup_timeout
        while True:
            now = self.clock.now()
            _, fault, _ = self._measurement(now)
            if fault == Fault.NONE:
                return
            if now >= t_end:
                raise HardwareFault(f"no valid measurement within {self.settings.startup_timeout} s "
                                    f"({fault.name}); refusing to start")
            self.clock.sleep_until(now + min(self.period, 0.02))

    def _solve(self, y, window, k: int, plan: _Plan):
        """Returns (u_requested, fault, solve_time, status_name)."""
        s = self.settings
        budget = s.solve_budget * self.period
        if not s.threaded_controller:
            t = self.clock.now()
            try:
                res = self.controller.step(y, window)
            except Exception as exc:
                log.warning("controller raised %r; shifted previous plan applied", exc)
                return plan.at(k), Fault.CONTROLLER_ERROR, self.clock.now() - t, "ERROR"
            dt = float(getattr(res, "solve_time", self.clock.now() - t))
            late = (self.clock.now() - t) > budget
            plan_u = plan.at(k)
            plan.adopt(res, k)
            status = getattr(getattr(res, "status", None), "name", "")
            return (plan_u, Fault.OVERRUN, dt, status) if late else (np.asarray(res.u, float), Fault.NONE, dt, status)
        if self._pool is None:
            self._pool = cf.ThreadPoolExecutor(1, thread_name_prefix="controller")
        if self._pending is not None:          # the previous solve is still running or just ended
            fut, k_sub = self._pending
            if not fut.done():
                return plan.at(k), Fault.OVERRUN, np.nan, "BUSY"
            self._pending = None
            try:
                plan.adopt(fut.result(), k_sub)   # a late plan, shifted to its own period
            except Exception as exc:
                log.warning("late controller call raised %r", exc)
        t = time.perf_counter()
        fut = self._pool.submit(self.controller.step, y, window)
        try:
            res = fut.result(timeout=budget)
        except cf.TimeoutError:
            self._pending = (fut, k)
            return plan.at(k), Fault.OVERRUN, time.perf_counter() - t, "OVERRUN"
        except Exception as exc:
            log.warning("controller raised %r; shifted previous plan applied", exc)
            return plan.at(k), Fault.CONTROLLER_ERROR, time.perf_counter() - t, "ERROR"
        plan.adopt(res, k)
        dt = float(getattr(res, "solve_time", time.perf_counter() - t))
        return np.asarray(res.u, float), Fault.NONE, dt, getattr(getattr(res, "status", None), "name", "")

    def _write(self, applied: np.ndarray):
        """Write under the watchdog's lock unless it has tripped. Returns (fault bits, stopping fault, error text)."""
        try:
            with self.watchdog.lock:
                tripped = self.watchdog.check()
                if tripped:
                    return Fault.NONE, tripped, None
                ack = self.output.write(applied, self.seq)
        except Exception as exc:
            log.error("output write failed: %r", exc)
            return Fault.NONE, Fault.OUTPUT_ERROR, f"output error: {exc!r}"
        if ack.ok and ack.seq == self.seq:
            self._consec_noack = 0
            return (Fault.DEVICE_WATCHDOG if ack.status == "watchdog" else Fault.NONE), Fault.NONE, None
        self._consec_noack += 1
        stop = Fault.NO_ACK if self._consec_noack >= self.settings.max_missing_acks else Fault.NONE
        return Fault.NO_ACK, stop, None

    # -- the loop ----------------------------------------------------------------------------------
    def run(self, n_ticks: int | None = None, duration: float | None = None, progress: bool = False,
            on_tick=None) -> LoopReport:
        """Run ``n_ticks`` ticks (or ``duration`` s); returns a :class:`LoopReport`.

        Raises
        ------
        HardwareFault
            If no valid measurement arrives within ``settings.startup_timeout``.
        KeyboardInterrupt
            Re-raised after the safe state on SIGINT.
        """
        if n_ticks is None:
            if duration is None:
                raise ValueError("n_ticks: give n_ticks or duration, received neither")
            n_ticks = int(round(check_positive("duration", duration) * self.rate))
        n_ticks = check_int("n_ticks", n_ticks, 1)
        if not self._opened:
            raise RuntimeError("run: use the loop as a context manager (`with ControlLoop(...) as loop:`)")
        s, T = self.settings, self.period
        plan = _Plan(self.m)
        self.safety.reset()
        lateness, solve_times, counts = [], [], Counter()
        misses = skipped_total = consec_miss = consec_bad = 0
        self._consec_noack = 0
        stop_fault, message, status = Fault.NONE, "completed", LoopStatus.COMPLETED
        bar = None
        if progress:
            from tqdm.auto import tqdm
            bar = tqdm(total=n_ticks, desc="loop", unit="tick")
        try:
            self._wait_for_measurement()
            self.watchdog.arm()
            if s.watchdog_thread:
                self.watchdog.start()
            t0 = self.clock.now()
            k = 0
            while k < n_ticks:
                deadline = t0 + k * T
                self.clock.sleep_until(deadline)
                now = self.clock.now()
                late = now - deadline
                fault, skipped = Fault.NONE, 0
                if late > s.miss_tolerance * T:
                    fault |= Fault.DEADLINE_MISS
                    misses += 1
                    consec_miss += 1
                    skipped = int(late // T)
                    skipped_total += skipped
                    k += skipped                    # `late` stays relative to the missed deadline
                    deadline = t0 + k * T
                else:
                    consec_miss = 0
                self.watchdog.beat()
                m, mfault, age = self._measurement(now)
                fault |= mfault
                window = self._window(k)
                solve_time, ctrl_status = np.nan, ""
                if mfault == Fault.NONE:
                    consec_bad = 0
                    u_req, cfault, solve_time, ctrl_status = self._solve(np.asarray(m.y, float), window, k, plan)
                    fault |= cfault
                else:
                    consec_bad += 1
                    u_req = plan.at(k)
                stopping = Fault.NONE
                if consec_miss >= s.max_consecutive_misses:
                    stopping = Fault.TOO_MANY_MISSES
                elif consec_bad >= s.max_bad_measurements:
                    stopping = mfault
                safe = self.safety.step(u_req)
                fault |= safe.fault
                applied = safe.applied
                if not stopping:
                    wfault, stopping, error = self._write(applied)
                    fault |= wfault
                    message = message if error is None else error
                if stopping:
                    fault |= stopping
                    applied = np.zeros(self.m)
                plan.last = applied
                hook = getattr(self.controller, "observe_applied", None)
                if callable(hook):
                    hook(applied)
                counts.update(f.name for f in Fault if f and f in fault)
                lateness.append(late)
                solve_times.append(solve_time)
                if self.recorder is not None:
                    self.recorder.append({
                        "seq": self.seq, "t_mono": now, "t_wall": time.time(), "deadline": deadline,
                        "lateness": late, "skipped": skipped, "meas_age": age,
                        "frame": None if m is None else m.frame, "miss": int(bool(fault & Fault.DEADLINE_MISS)),
                        "fault": int(fault), "solve_time": solve_time, "status": ctrl_status,
                        "u_req": u_req, "u_app": applied, "y": None if m is None else m.y})
                if on_tick is not None:
                    on_tick(k, m, applied, fault)
                if bar is not None:
                    bar.update(1 + skipped)
                self.seq += 1
                if stopping:
                    stop_fault, status = stopping, LoopStatus.FAULT
                    if message == "completed":
                        message = f"stopped by {Fault(stopping)!r} at tick {k}"
                    log.error(message)
                    break
                k += 1
        except KeyboardInterrupt:
            status, stop_fault, message = LoopStatus.INTERRUPTED, Fault.INTERRUPTED, "interrupted (SIGINT)"
            raise
        finally:
            self.watchdog.stop()
            self.output.safe_state()
            if bar is not None:
                bar.close()
            self._report = LoopReport(status, len(lateness), misses, skipped_total, stop_fault, message,
                                      np.asarray(lateness), np.asarray(solve_times, float), counts)
        return self._report

    @property
    def report(self) -> LoopReport | None:
        """The report of the last run (also set when it ended with an exception)."""
        return getattr(self, "_report", None)
