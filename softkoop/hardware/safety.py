"""The safety filter between a controller and a pressure output, and the loop's fault codes.

Every requested command passes :class:`SafetyFilter` before it reaches a device: the type, shape
and finiteness are checked (a complex, non-numeric, malformed or non-finite command is replaced
by zero, the vented state, which needs no slew limit), values are clamped to the calibration's
per-channel limits, and the change per tick can be limited. The filter reports the command it
*applied*; models are fitted on applied inputs, never on requested ones.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from .._validation import as_vector

__all__ = ["Fault", "SafetyFilter", "SafetyResult"]


class Fault(enum.IntFlag):
    """Fault bits recorded per tick (a tick may carry several)."""

    NONE = 0
    DEADLINE_MISS = 1
    MEAS_MISSING = 2
    MEAS_STALE = 4
    MEAS_INVALID = 8
    CMD_INVALID = 16
    CMD_CLAMPED = 32
    SLEW_LIMITED = 64
    OVERRUN = 128
    CONTROLLER_ERROR = 256
    NO_ACK = 512
    OUTPUT_ERROR = 1024
    WATCHDOG = 2048
    TOO_MANY_MISSES = 4096
    INTERRUPTED = 8192
    DEVICE_WATCHDOG = 16384   # the device reports its own watchdog zeroed the outputs since the last ack
    TOO_MANY_ERRORS = 32768   # max_consecutive_errors ticks in a row with a controller/command/staleness error
    ACK_MISMATCH = 65536      # the device acknowledged a value differing from the command beyond the tolerance
    LOOP_ERROR = 131072       # an unexpected exception ended the loop (recorder, callback, driver)
    CLOCK_JUMP = 262144       # the loop's clock or the wall clock jumped by more than max_clock_jump periods
    STORAGE_ERROR = 524288    # a tick could not be recorded (disk full, I/O error): stopped, earlier rows kept


@dataclass(frozen=True)
class SafetyResult:
    """What the filter did to one command.

    Parameters
    ----------
    applied : ndarray, shape (m,)
        The command sent to the device, V.
    fault : Fault
        ``CMD_INVALID``, ``CMD_CLAMPED`` and/or ``SLEW_LIMITED`` bits, or ``Fault.NONE``.
    """

    applied: np.ndarray
    fault: Fault


class SafetyFilter:
    """Check, clamp and optionally slew-limit commands.

    Parameters
    ----------
    lo, hi : array_like, shape (m,)
        Per-channel limits in V.
    max_slew : float or array_like (m,), optional
        Largest change of the applied command per tick in V (``None``: unlimited). Decreases
        towards zero are never limited: venting is always allowed.
    tolerance : float, default 1e-6
        Clamping by less than this (V, e.g. a solver's feasibility tolerance) is not flagged.
    """

    def __init__(self, lo, hi, max_slew=None, tolerance: float = 1e-6):
        self.tolerance = float(tolerance)
        self.lo = as_vector("lo", lo)
        self.hi = as_vector("hi", hi, self.lo.size)
        if np.any(self.hi < self.lo):
            raise ValueError(f"hi: expected hi >= lo on every channel, received lo={self.lo}, hi={self.hi}")
        if max_slew is None:
            self.max_slew = None
        else:
            s = np.broadcast_to(np.asarray(max_slew, float), self.lo.shape).copy()
            if not np.all(np.isfinite(s)) or np.any(s <= 0):
                raise ValueError(f"max_slew: expected positive finite values, received {max_slew!r}")
            self.max_slew = s
        self.previous = np.zeros(self.lo.size)

    @classmethod
    def from_calibration(cls, calibration, max_slew=None) -> "SafetyFilter":
        """Limits taken from a :class:`~softkoop.hardware.PressureCalibration`."""
        return cls(calibration.v_min, calibration.v_max, max_slew)

    @property
    def n_channels(self) -> int:
        """Number of channels ``m`` the limits cover."""
        return int(self.lo.size)

    def reset(self, applied=None) -> None:
        """Forget the slew history; the next command is limited relative to ``applied`` (default 0)."""
        self.previous = np.zeros(self.n_channels) if applied is None else as_vector("applied", applied, self.n_channels)

    def step(self, requested) -> SafetyResult:
        """Filter one requested command ``(m,)`` and return what is applied."""
        fault = Fault.NONE
        try:
            u = np.asarray(requested)
            u = u.astype(float) if u.dtype.kind in "iuf" else None   # complex, text, objects: invalid
        except (TypeError, ValueError):
            u = None
        if u is None or u.shape != (self.n_channels,) or not np.all(np.isfinite(u)):
            applied = np.clip(np.zeros(self.n_channels), self.lo, self.hi)
            self.previous = applied
            return SafetyResult(applied, Fault.CMD_INVALID)
        applied = np.clip(u, self.lo, self.hi)
        if np.max(np.abs(applied - u)) > self.tolerance:
            fault |= Fault.CMD_CLAMPED
        if self.max_slew is not None:
            up = self.previous + self.max_slew
            limited = np.minimum(applied, up)
            if not np.array_equal(limited, applied):
                fault |= Fault.SLEW_LIMITED
            applied = limited
        self.previous = applied
        return SafetyResult(applied, fault)
