"""A Python stand-in for the regulator firmware, on a pseudo-terminal.

:class:`FakeFirmware` opens a pty pair; the host opens :attr:`FakeFirmware.port` (the slave side)
with pyserial exactly as it would open ``/dev/ttyACM0``. A thread on the master side decodes
frames, holds the outputs, acknowledges, and zeroes all outputs when no valid frame has arrived
for ``watchdog`` s (150 ms by default), as the firmware contract in ``book/hardware_protocol.md``
requires. Faults to stage: dropped or corrupted acknowledgements, silence, a disconnect. Every
decoded command is logged with the ``time.monotonic()`` at which its bytes were read
(:attr:`FakeFirmware.received`), so that a test or a benchmark can time the host's reaction to an
event from the device's side (``CLOCK_MONOTONIC`` is system-wide on Linux: a time taken in another
process compares).
"""
from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections import deque

import numpy as np

from .._validation import check_int, check_positive
from ._threads import start_daemon, stop_thread
from .wire import (CMD_SET, CMD_ZERO, FULL_SCALE, STATUS_BAD_LENGTH, STATUS_OK, STATUS_WATCHDOG_FIRED, FrameParser,
                       counts_to_volts, encode_ack, volts_to_counts)

__all__ = ["FakeFirmware"]


class FakeFirmware:
    """Emulated microcontroller + DAC.

    Parameters
    ----------
    n_channels : int
        Number of DAC channels.
    watchdog : float, default 0.150
        Outputs go to zero this long after the last valid frame, s.
    log_size : int, default 100000
        Commands kept in :attr:`received` (the newest; 100000 is 2.3 h at 12 Hz).

    Attributes
    ----------
    full_scale : float
        Volts at 65535 counts: always the protocol's :data:`~softkoop.hardware.wire.FULL_SCALE`
        (10 V), so that an emulated rig tests the real counts <-> volts mapping and a host that
        encodes with another scale (or with its own limit) is caught by what the device holds.
    events : list of (float, ndarray)
        ``(time.monotonic(), counts)`` each time the outputs changed.
    watchdog_trips : list of float
        Times the watchdog zeroed the outputs.
    received : deque of (float, str, int, ndarray)
        ``(t_read, kind, seq, counts)`` per decoded command, oldest first: ``t_read`` is
        ``time.monotonic()`` (s) just after the bytes that completed the frame were read, ``kind``
        is ``"set"`` or ``"zero"``, ``counts (n,)`` uint16 what the frame commanded (zeros for a
        zero frame; what a set frame carried, even of the wrong length or when the DAC is stuck).
    drop_acks, corrupt_acks : int
        Number of upcoming acknowledgements to swallow / to send with a wrong CRC.
    silent : bool
        Apply frames but never answer.
    stuck_volts : ndarray (n_channels,) or None
        A failed DAC: the outputs hold these volts whatever is commanded; acknowledgements report
        what is held, as the protocol requires.
    """

    full_scale = FULL_SCALE

    def __init__(self, n_channels: int, watchdog: float = 0.150, log_size: int = 100_000):
        self.n_channels = check_int("n_channels", n_channels, 1)
        self.watchdog = check_positive("watchdog", watchdog)
        self.counts = np.zeros(self.n_channels, dtype=np.uint16)
        self.events: list[tuple[float, np.ndarray]] = []
        self.received: deque[tuple[float, str, int, np.ndarray]] = deque(maxlen=check_int("log_size", log_size, 1))
        self.watchdog_trips: list[float] = []
        self.frames_received = 0
        self.drop_acks = 0
        self.corrupt_acks = 0
        self.silent = False
        self.stuck_volts = None
        self.parser = FrameParser()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master = self._slave = None
        self._last_valid = time.monotonic()
        self._tripped_since_ack = False
        self.port: str | None = None

    # -- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> "FakeFirmware":
        """Open a pseudo-terminal pair and start answering frames on a daemon thread.

        Returns
        -------
        FakeFirmware
            ``self``; :attr:`port` now holds the pty path to give a ``SerialRegulator``.
        """
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        tty.setraw(self._master)
        self.port = os.ttyname(self._slave)
        self._last_valid = time.monotonic()
        self._stop.clear()
        self._thread = start_daemon(self._run, "fake-firmware")
        return self

    def disconnect(self) -> None:
        """Pull the cable: the master side closes, the host's next read/write fails."""
        stop_thread(self._stop, self._thread)
        self._thread = None
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

    stop = disconnect

    def __enter__(self) -> "FakeFirmware":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.disconnect()

    # -- state -------------------------------------------------------------------------------------
    def outputs_volts(self) -> np.ndarray:
        """Volts the DAC holds now, ``(n_channels,)``."""
        with self._lock:
            return counts_to_volts(self.counts, self.full_scale)

    def time_of_zero_after(self, t: float) -> float | None:
        """Earliest time >= ``t`` (``time.monotonic``) at which all outputs were zero, ``None`` if never."""
        with self._lock:
            zero_at_t = True                      # outputs start at zero
            for te, c in self.events:
                if te <= t:
                    zero_at_t = not np.any(c)
                elif zero_at_t:
                    return t
                elif not np.any(c):
                    return te
            return t if zero_at_t else None

    def time_of_zero_command_after(self, t: float) -> float | None:
        """Read time of the first all-zero command at or after ``t`` (``time.monotonic``, s), ``None`` if none.

        A zero frame or a set frame whose counts are all zero, as logged in :attr:`received`. Unlike
        :meth:`time_of_zero_after` this is the host's command, not a watchdog trip, and it is found
        even when the outputs were already zero.
        """
        with self._lock:
            return next((tr for tr, _, _, c in self.received if tr >= t and not np.any(c)), None)

    # -- the firmware ------------------------------------------------------------------------------
    def _set(self, counts: np.ndarray) -> None:
        if self.stuck_volts is not None:
            counts = volts_to_counts(self.stuck_volts, self.full_scale)
        with self._lock:
            if not np.array_equal(counts, self.counts):
                self.counts = counts.copy()
                self.events.append((time.monotonic(), self.counts.copy()))

    def _reply(self, seq: int, status: int) -> None:
        if self.silent:
            return
        if self.drop_acks > 0:
            self.drop_acks -= 1
            return
        frame = bytearray(encode_ack(seq, status, self.counts))
        if self.corrupt_acks > 0:
            self.corrupt_acks -= 1
            frame[-1] ^= 0xFF
        os.write(self._master, bytes(frame))

    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self._master], [], [], 0.002)
            now = time.monotonic()
            if r:
                try:
                    data = os.read(self._master, 4096)
                except OSError:
                    data = b""
                t_read = time.monotonic()
                for f in self.parser.feed(data):
                    self.frames_received += 1
                    self._last_valid = time.monotonic()
                    status = STATUS_WATCHDOG_FIRED if self._tripped_since_ack else STATUS_OK
                    if f.kind in (CMD_ZERO, CMD_SET):
                        commanded = (np.zeros(self.n_channels, np.uint16) if f.kind == CMD_ZERO
                                     else np.array(f.counts, np.uint16))
                        with self._lock:
                            self.received.append((t_read, "zero" if f.kind == CMD_ZERO else "set", f.seq, commanded))
                    if f.kind == CMD_ZERO:
                        self._set(np.zeros(self.n_channels, np.uint16))
                    elif f.kind == CMD_SET and f.counts.size == self.n_channels:
                        self._set(f.counts)
                    elif f.kind == CMD_SET:
                        status |= STATUS_BAD_LENGTH
                    else:
                        continue
                    self._tripped_since_ack = False
                    self._reply(f.seq, status)
            if now - self._last_valid > self.watchdog and np.any(self.counts):
                self._set(np.zeros(self.n_channels, np.uint16))
                self.watchdog_trips.append(time.monotonic())
                self._tripped_since_ack = True
