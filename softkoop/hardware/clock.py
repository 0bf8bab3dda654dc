"""Clocks: the host's monotonic clock and a fake one for tests.

:class:`MonotonicClock` sleeps with ``time.sleep`` until shortly before the deadline and then
yields in short slices, which on a desktop Linux host keeps wake-ups within about 0.1 ms of the
deadline without a real-time kernel. :class:`FakeClock` never sleeps: ``sleep_until`` jumps the
time forward, optionally by an extra, scripted lateness to stage late wake-ups; :meth:`FakeClock.jump`
steps one of its two clocks to stage a clock jump. :class:`ClockGuard` is how the loop notices
one: between two ticks the loop's clock and the wall clock must advance alike.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from typing import Iterable

from .._validation import check_positive

__all__ = ["MonotonicClock", "FakeClock", "ClockGuard"]


class MonotonicClock:
    """``time.monotonic`` with an accurate ``sleep_until``.

    Parameters
    ----------
    spin : float, default 0.0005
        The last ``spin`` seconds before a deadline are slept in 0.1 ms slices (s).
    """

    def __init__(self, spin: float = 0.0005):
        self.spin = check_positive("spin", spin, strict=False)

    def now(self) -> float:
        """Monotonic time in s."""
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        """Return at (or just after) time ``t``; returns at once if ``t`` has passed."""
        while True:
            left = t - time.monotonic()
            if left <= 0:
                return
            time.sleep(left - self.spin if left > self.spin else min(left, 1e-4))

    def sleep(self, dt: float) -> None:
        """Sleep for ``dt`` s (``sleep_until(now() + dt)``)."""
        self.sleep_until(self.now() + dt)

    @staticmethod
    def wall() -> float:
        """Wall-clock time in s since the epoch (``time.time``; it may be stepped, ``now()`` may not)."""
        return time.time()


class FakeClock:
    """A clock that only moves when told to.

    Parameters
    ----------
    start : float, default 0.0
        Initial time in s.
    lateness : iterable of float, optional
        Extra delays (s) added to successive ``sleep_until`` wake-ups, to stage late wake-ups.
        When used up, wake-ups are exact.
    """

    def __init__(self, start: float = 0.0, lateness: Iterable[float] = ()):
        self._t = float(start)
        self._late = deque(float(x) for x in lateness)
        self._lock = threading.Lock()
        self._wall_offset = time.time() - self._t
        self.wakeups = 0

    def now(self) -> float:
        """The fake time in s (moves only through ``sleep_until``, ``sleep`` and ``advance``)."""
        with self._lock:
            return self._t

    def sleep_until(self, t: float) -> None:
        """Jump to ``max(now(), t)`` plus the next scripted lateness (s), without sleeping.

        Counts the wake-up in ``wakeups``.
        """
        with self._lock:
            extra = self._late.popleft() if self._late else 0.0
            self._t = max(self._t, float(t)) + extra
            self.wakeups += 1

    def sleep(self, dt: float) -> None:
        """Move time forward by ``dt`` s (same as ``advance``; no scripted lateness)."""
        self.advance(dt)

    def advance(self, dt: float) -> None:
        """Move time forward by ``dt`` s (e.g. a controller that takes time to solve)."""
        with self._lock:
            self._t += float(dt)

    def wall(self) -> float:
        """Fake wall-clock time in s since the epoch: the real time at construction plus the fake time elapsed."""
        with self._lock:
            return self._t + self._wall_offset

    def jump(self, dt: float, clock: str = "wall") -> None:
        """Step one clock by ``dt`` s without the other: ``"wall"`` (an NTP or manual step) or
        ``"monotonic"`` (a broken or suspended clock under ``now()``)."""
        if clock not in ("wall", "monotonic"):
            raise ValueError(f"clock: expected 'wall' or 'monotonic', received {clock!r}")
        with self._lock:
            if clock == "wall":
                self._wall_offset += float(dt)
            else:
                self._t += float(dt)
                self._wall_offset -= float(dt)

    def add_lateness(self, *delays: float) -> None:
        """Append scripted wake-up delays (s)."""
        with self._lock:
            self._late.extend(float(x) for x in delays)


class ClockGuard:
    """Reads the loop's clock and the wall clock together and reports a jump of either between reads.

    Parameters
    ----------
    clock : Clock
        The loop's clock. Its ``wall()`` (``time.time`` if it has none) is the second clock; a clock
        without ``wall()`` is only checked for going backwards.
    tolerance : float
        Largest disagreement of the two clocks between two reads, s (beyond the time the reads
        themselves took: a thread descheduled between them never counts as a jump).
    """

    def __init__(self, clock, tolerance: float):
        self.clock = clock
        self.tolerance = check_positive("tolerance", tolerance)
        self._wall = getattr(clock, "wall", None)
        self._last: tuple[float, float, float] | None = None

    def reset(self) -> None:
        """Forget the previous read (the next one starts a new baseline)."""
        self._last = None

    def read(self) -> tuple[float, float, str | None]:
        """``(now, wall, problem)``: both clocks in s, and ``None`` or a text naming the jump since the last read."""
        wall_clock = self._wall if self._wall is not None else time.time
        w0 = wall_clock()
        now = self.clock.now()
        w1 = wall_clock()
        wall, spread = 0.5 * (w0 + w1), abs(w1 - w0)
        problem, last = None, self._last
        self._last = (now, wall, spread)
        if last is None:
            return now, wall, None
        d_now, d_wall = now - last[0], wall - last[1]
        slack = self.tolerance + spread + last[2]
        if self._wall is None:
            if d_now < -slack:
                problem = f"the loop's clock went back by {-d_now:.6g} s"
        elif abs(d_now - d_wall) > slack:
            which = "wall clock" if abs(d_wall) > abs(d_now) else "loop's clock"
            problem = (f"the {which} jumped: {d_now:.6g} s passed on the loop's clock and {d_wall:.6g} s on the "
                       f"wall clock since the previous tick (tolerance {self.tolerance:.3g} s)")
        return now, wall, problem
