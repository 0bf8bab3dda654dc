"""The fixed-rate control loop that drives a rig.

Each tick ``k`` has the absolute deadline ``t0 + k / rate``. A wake-up later than
``miss_tolerance`` periods is a deadline miss: the loop skips to the current period (it never
runs the missed ticks in a burst), and ``max_consecutive_misses`` misses in a row stop it with a
fault. Per tick it reads the newest measurement (refusing a missing, invalid, non-finite or stale
one), asks the controller for a command within ``solve_budget``, validates the answer
(:func:`~softkoop.hardware._plan.check_result`: an invalid one applies zero with ``CMD_INVALID``),
falls back to the previous plan shifted to the current tick when the controller overruns or
raises, passes the command through the :class:`~softkoop.hardware.SafetyFilter`, writes it,
checks the acknowledged value, and records the row. ``max_consecutive_errors`` ticks in a row
with a controller error, an overrun, an invalid command or a stale measurement stop the run with
``TOO_MANY_ERRORS``. A run that reaches its last tick ends ``COMPLETED``, or
``COMPLETED_WITH_FAULTS`` if on any tick the controller's answer was invalid, the controller
raised, or the device's own watchdog zeroed the outputs
(:data:`~softkoop.hardware.settings.COMPLETION_FAULTS`); overruns alone leave it
``COMPLETED`` (a loaded host overruns once in a while, and the shifted plan is the designed answer)
and are counted in the report and its message. A :class:`~softkoop.hardware.Watchdog` zeroes the
pressures when the heartbeat or the measurements go stale. A jump of the loop's clock or of the
wall clock between two ticks (:class:`~softkoop.hardware.clock.ClockGuard`) stops the run with
``CLOCK_JUMP`` (no periods are skipped on its account), and a row that cannot be recorded (disk
full, I/O error) with ``STORAGE_ERROR``; the rows before it are kept. ``safe_state()`` is called in
``finally``: after every run, on every exception and on SIGINT (``KeyboardInterrupt``; the CLI
turns SIGTERM and SIGHUP into one too).

The controller meets :class:`softkoop.mpc.Controller` (checked at construction): ``step(y,
reference_window) -> result`` with ``result.u (m,)``, optionally ``result.u_plan (Nh, m)``,
``result.status`` (an Enum) and ``result.solve_time`` (s); ``observe_applied(u)`` is told the
command actually applied each tick (after clamping, slew limiting, a fallback or a stop), so that
its input history matches the rig's. The controller runs on a daemon thread: a hung solver can
neither block the loop nor keep the process alive.
"""
from __future__ import annotations

import concurrent.futures as cf
import logging
import time

import numpy as np

from .._validation import as_matrix, check_int, check_positive
from ..data.timing import loop_rate
from ..data.tracking import window
from ..mpc.protocol import check_controller
from ._plan import Plan, check_result
from ._threads import DaemonWorker, close_quietly
from .clock import ClockGuard, MonotonicClock
from .interfaces import HardwareFault
from .recording import StorageError
from .safety import Fault, SafetyFilter
from .settings import PERSISTENT, LoopReport, LoopSettings, LoopStatus, _completion, _Run
from .watchdog import Watchdog

__all__ = ["LoopSettings", "LoopStatus", "LoopReport", "ControlLoop"]

log = logging.getLogger(__name__)

class ControlLoop:
    """Drive ``output`` from ``source`` with ``controller`` at ``rate`` Hz.

    Parameters
    ----------
    rate : float or None
        Loop rate in Hz (12 Hz in the thesis's experiments, Ch. 4.3 and 5.3); ``None`` takes
        ``1 / controller.Ts`` (the model's ``Ts_``). A rate whose period differs from a
        controller's ``Ts`` by more than 1 % raises :class:`softkoop.data.SampleTimeError`.
    output : PressureOutput
    source : PoseSource
    controller : Controller
        A :class:`softkoop.mpc.Controller` (see the module docstring).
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

    def __init__(self, rate: float | None, output, source, controller, recorder=None, clock=None, *,
                 reference=None, settings: LoopSettings | None = None, safety: SafetyFilter | None = None):
        self.controller = check_controller(controller)
        self.rate = loop_rate(rate, (f"{type(controller).__name__}.Ts", controller.Ts))
        self.period = 1.0 / self.rate
        self.output, self.source, self.recorder = output, source, recorder
        self.clock = MonotonicClock() if clock is None else clock
        self.settings = s = LoopSettings() if settings is None else settings
        self.safety = SafetyFilter.from_calibration(output.calibration, s.max_slew) if safety is None else safety
        self.m = self.safety.n_channels
        self.horizon = check_int("horizon", s.horizon if s.horizon is not None else controller.horizon, 1)
        if reference is not None and not callable(reference):
            ref = np.asarray(reference)
            reference = as_matrix("reference", ref[:, None] if ref.ndim == 1 else ref)
            if reference.shape[0] == 0:
                raise ValueError("reference: expected at least one row, received 0")
        self.reference = reference
        self.watchdog = Watchdog(output, source, self.clock, s.heartbeat_timeout * self.period,
                                 s.max_age * self.period)
        self._clocks = ClockGuard(self.clock, s.max_clock_jump * self.period)
        self._worker: DaemonWorker | None = None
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
            close_quietly(self.source, self.output)
            if self._worker is not None:
                self._worker.shutdown()        # a hung solve keeps only a daemon thread
                self._worker, self._pending = None, None
            self._opened = False

    # -- helpers -----------------------------------------------------------------------------------
    def _window(self, k: int):
        ref = self.reference
        if ref is None:
            return None
        if callable(ref):
            return ref(k, self.horizon)
        return window(ref, k, self.horizon)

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

    def _accept(self, res, k: int, run: _Run, elapsed: float, late: bool):
        """Validate an answer computed for period ``k``; returns (u_requested, fault, solve_time, status)."""
        u, st, status, problem = check_result(res, self.m)
        if problem is not None:
            log.warning("tick %d: invalid controller answer (%s); zero applied", k, problem)
            run.problem = problem
            run.plan.drop()
            return np.full(self.m, np.nan), Fault.CMD_INVALID, elapsed, status   # recorded as NaN, applied as 0
        fallback = run.plan.at(k)
        run.plan.adopt(res, k)
        dt = elapsed if st is None else st
        return (fallback, Fault.OVERRUN, dt, status) if late else (u, Fault.NONE, dt, status)

    def _solve(self, y, k: int, run: _Run):
        """Returns (u_requested, fault, solve_time, status_name)."""
        plan, budget = run.plan, self.settings.solve_budget * self.period
        try:
            window = self._window(k)
        except Exception as exc:
            log.warning("reference(%d) raised %r; shifted previous plan applied", k, exc)
            return plan.at(k), Fault.CONTROLLER_ERROR, np.nan, "ERROR"
        if not self.settings.threaded_controller:
            t = self.clock.now()
            try:
                res = self.controller.step(y, window)
            except Exception as exc:
                log.warning("controller raised %r; shifted previous plan applied", exc)
                return plan.at(k), Fault.CONTROLLER_ERROR, self.clock.now() - t, "ERROR"
            elapsed = self.clock.now() - t
            return self._accept(res, k, run, elapsed, elapsed > budget)
        if self._worker is None:
            self._worker = DaemonWorker("controller")
        if self._pending is not None:          # the previous solve is still running or just ended
            fut, k_sub = self._pending
            if not fut.done():
                return plan.at(k), Fault.OVERRUN, np.nan, "BUSY"
            self._pending = None
            if fut.exception() is None and check_result(fut.result(), self.m)[3] is None:
                plan.adopt(fut.result(), k_sub)   # a late plan, shifted to its own period
        t = time.perf_counter()
        fut = self._worker.submit(self.controller.step, y, window)
        try:
            res = fut.result(timeout=budget)
        except cf.TimeoutError:
            self._pending = (fut, k)
            return plan.at(k), Fault.OVERRUN, time.perf_counter() - t, "OVERRUN"
        except Exception as exc:
            log.warning("controller raised %r; shifted previous plan applied", exc)
            return plan.at(k), Fault.CONTROLLER_ERROR, time.perf_counter() - t, "ERROR"
        return self._accept(res, k, run, time.perf_counter() - t, False)

    def _write(self, applied: np.ndarray, run: _Run):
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
        if not (ack.ok and ack.seq == self.seq):
            run.consec_noack += 1
            stop = Fault.NO_ACK if run.consec_noack >= self.settings.max_missing_acks else Fault.NONE
            return Fault.NO_ACK, stop, None
        run.consec_noack = 0
        held = np.asarray(ack.volts, float).reshape(-1)
        if held.size and (held.shape != applied.shape
                          or not np.max(np.abs(held - applied)) <= self.settings.ack_tolerance):
            return Fault.ACK_MISMATCH, Fault.ACK_MISMATCH, (f"the device acknowledged {held} V for the command "
                                                            f"{applied} V (tolerance {self.settings.ack_tolerance} V)")
        return (Fault.DEVICE_WATCHDOG if ack.status == "watchdog" else Fault.NONE), Fault.NONE, None

    # -- the loop ----------------------------------------------------------------------------------
    def _tick(self, k: int, t0: float, run: _Run, message: str):
        """One period: returns (k after any skip, stopping fault, message, row fault, measurement, applied, skipped)."""
        s, T = self.settings, self.period
        deadline = t0 + k * T
        self.clock.sleep_until(deadline)
        now, wall, jump = self._clocks.read()
        late = now - deadline
        fault, skipped = Fault.NONE, 0
        if jump:                            # never skip periods on a clock that cannot be trusted
            fault |= Fault.CLOCK_JUMP
            message = f"stopped by CLOCK_JUMP at tick {k}: {jump}"
        elif late > s.miss_tolerance * T:
            fault |= Fault.DEADLINE_MISS
            run.misses += 1
            run.consec_miss += 1
            skipped = int(late // T)
            run.skipped += skipped
            k += skipped                    # `late` stays relative to the missed deadline
            deadline = t0 + k * T
        else:
            run.consec_miss = 0
        self.watchdog.beat()
        m, mfault, age = self._measurement(now)
        fault |= mfault
        solve_time, ctrl_status = np.nan, ""
        if mfault == Fault.NONE:
            run.consec_bad = 0
            u_req, cfault, solve_time, ctrl_status = self._solve(np.asarray(m.y, float), k, run)
            fault |= cfault
        else:
            run.consec_bad += 1
            u_req = run.plan.at(k)
        safe = self.safety.step(u_req)
        fault |= safe.fault
        applied = safe.applied
        run.consec_err = run.consec_err + 1 if fault & PERSISTENT else 0
        stopping = Fault.NONE
        if jump:
            stopping = Fault.CLOCK_JUMP
        elif run.consec_miss >= s.max_consecutive_misses:
            stopping = Fault.TOO_MANY_MISSES
        elif run.consec_bad >= s.max_bad_measurements:
            stopping = mfault
        elif run.consec_err >= s.max_consecutive_errors:
            stopping = Fault.TOO_MANY_ERRORS | (fault & PERSISTENT)
        recorded = []

        def record(bits):
            if self.recorder is not None:
                self.recorder.append({
                    "seq": self.seq, "t_mono": now, "t_wall": wall, "deadline": deadline,
                    "lateness": late, "skipped": skipped, "meas_age": age,
                    "frame": None if m is None else m.frame, "miss": int(bool(bits & Fault.DEADLINE_MISS)),
                    "fault": int(bits), "solve_time": solve_time, "status": ctrl_status,
                    "u_req": u_req, "u_app": applied, "y": None if m is None else m.y})
            recorded.append(True)
            self.seq += 1

        try:
            if not stopping:
                wfault, stopping, error = self._write(applied, run)
                fault |= wfault
                message = message if error is None else error
            if stopping:
                fault |= stopping
                applied = np.zeros(self.m)
            run.plan.last = applied
            try:
                self.controller.observe_applied(applied)
            except Exception as exc:
                log.warning("controller.observe_applied raised %r", exc)
                fault |= Fault.CONTROLLER_ERROR
            run.counts.update(f.name for f in Fault if f and f in fault)
            run.lateness.append(late)
            run.solve_times.append(solve_time)
            try:
                record(fault)
            except (StorageError, OSError) as exc:      # disk full, I/O error: stop, earlier rows kept
                log.error("%s", exc)
                stopping, fault = stopping | Fault.STORAGE_ERROR, fault | Fault.STORAGE_ERROR
                run.counts["STORAGE_ERROR"] += 1
                message = f"stopped by STORAGE_ERROR at tick {k}: {exc}"
        except KeyboardInterrupt:
            if not recorded:                  # the command may have reached the device: keep its row
                record(fault | Fault.INTERRUPTED)
            raise
        return k, stopping, message, fault, m, applied, skipped

    def run(self, n_ticks: int | None = None, duration: float | None = None, progress: bool = False,
            on_tick=None) -> LoopReport:
        """Run ``n_ticks`` ticks (or ``duration`` s); returns a :class:`LoopReport`.

        Raises
        ------
        HardwareFault
            If no valid measurement arrives within ``settings.startup_timeout``.
        KeyboardInterrupt
            Re-raised after the safe state on SIGINT (or a signal the caller turned into one).
        """
        if n_ticks is None:
            if duration is None:
                raise ValueError("n_ticks: give n_ticks or duration, received neither")
            ticks = check_positive("duration", duration) * self.rate
            if ticks > 2**40:
                raise ValueError(f"duration: expected at most {2**40 / self.rate:.3g} s, received {duration!r}")
            n_ticks = int(round(ticks))
        n_ticks = check_int("n_ticks", n_ticks, 1)
        if not self._opened:
            raise RuntimeError("run: use the loop as a context manager (`with ControlLoop(...) as loop:`)")
        run = _Run(Plan(self.m))
        self.safety.reset()
        stop_fault, message, status = Fault.NONE, "completed", LoopStatus.COMPLETED
        bar = None
        if progress:
            from tqdm.auto import tqdm
            bar = tqdm(total=n_ticks, desc="loop", unit="tick")
        try:
            self._wait_for_measurement()
            self.watchdog.arm()
            if self.settings.watchdog_thread:
                self.watchdog.start()
            t0, k = self.clock.now(), 0
            self._clocks.reset()
            while k < n_ticks:
                k, stopping, message, fault, m, applied, skipped = self._tick(k, t0, run, message)
                if on_tick is not None:
                    on_tick(k, m, applied, fault)
                if bar is not None:
                    bar.update(1 + skipped)
                if stopping:
                    stop_fault, status = stopping, LoopStatus.FAULT
                    if message == "completed":
                        message = f"stopped by {Fault(stopping)!r} at tick {k}"
                        if run.problem and stopping & Fault.CMD_INVALID:
                            message += f" (last: {run.problem})"
                    log.error(message)
                    break
                k += 1
            if status is LoopStatus.COMPLETED:
                status, message = _completion(run)
        except KeyboardInterrupt as exc:
            name = getattr(exc, "signal_name", "SIGINT")
            status, stop_fault, message = LoopStatus.INTERRUPTED, Fault.INTERRUPTED, f"interrupted ({name})"
            raise
        except BaseException as exc:
            status, stop_fault, message = LoopStatus.FAULT, Fault.LOOP_ERROR, f"loop ended by {exc!r}"
            raise
        finally:
            self.watchdog.stop()
            self.output.safe_state()
            if bar is not None:
                bar.close()
            self._report = LoopReport(status, len(run.lateness), run.misses, run.skipped, stop_fault, message,
                                      np.asarray(run.lateness), np.asarray(run.solve_times, float), run.counts)
        return self._report

    @property
    def report(self) -> LoopReport | None:
        """The report of the last run (also set when it ended with an exception)."""
        return getattr(self, "_report", None)
