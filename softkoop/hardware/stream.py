"""The receive side shared by the UDP pose sources: a socket thread, frame-order guards, counters.

:class:`DatagramPoseSource` reads datagrams on its own thread, stamps them with the host clock,
hands them to ``_decode`` (a subclass's parser, returning ``(frame, device_time, y, valid)`` or
``None``) and keeps the newest sample. A sample is dropped when its frame number is not newer
than the last one kept (repeated or out-of-order packets); frame gaps are counted. A parser error
(truncated or garbage packet) is counted and the packet dropped: nothing a sender does can stop
the thread. Staleness is the reader's business: ``Measurement.receive_time`` tells the age.
"""
from __future__ import annotations

import logging
import select
import socket
import threading
from collections import Counter

import numpy as np

from .clock import MonotonicClock
from .interfaces import Measurement

__all__ = ["DatagramPoseSource", "MalformedPacket"]

log = logging.getLogger(__name__)


class MalformedPacket(ValueError):
    """A datagram that cannot be decoded (truncated, wrong size or garbage)."""


class DatagramPoseSource:
    """Base class of the UDP pose sources (see the module docstring).

    Parameters
    ----------
    n_outputs : int
        Length of ``Measurement.y``.
    clock : Clock, optional
        Stamps receive times; use the loop's clock (default: monotonic).
    restart_gap : int, default 1000
        A frame number this far below the last one is taken as a restarted server, not as an
        out-of-order packet.

    Attributes
    ----------
    stats : collections.Counter
        ``packets``, ``accepted``, ``malformed``, ``repeated``, ``out_of_order``, ``gap_frames``,
        ``invalid``, ``ignored``, ``restarts``.
    """

    def __init__(self, n_outputs: int, clock=None, restart_gap: int = 1000):
        self.n_outputs = int(n_outputs)
        self.restart_gap = int(restart_gap)
        self.clock = MonotonicClock() if clock is None else clock
        self.stats: Counter = Counter()
        self._latest: Measurement | None = None
        self._last_frame: int | None = None
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()

    # -- for subclasses ----------------------------------------------------------------------------
    def _make_socket(self) -> socket.socket:
        raise NotImplementedError

    def _decode(self, data: bytes):
        """``(frame, device_time, y (n,), valid)``, ``None`` to ignore, or raise MalformedPacket."""
        raise NotImplementedError

    def _idle(self) -> None:
        """Called about every 50 ms from the receive thread (keep-alives)."""

    # -- the receive thread ------------------------------------------------------------------------
    def open(self) -> None:
        if self._thread is not None:
            return
        self._sock = self._make_socket()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._thread.start()

    def _recv(self, timeout: float) -> bytes | None:
        """One message, or ``None`` after ``timeout`` s (subclasses with other transports override this)."""
        r, _, _ = select.select([self._sock], [], [], timeout)
        return self._sock.recv(65536) if r else None

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._recv(0.05)
                if data is not None:
                    self.handle(data, self.clock.now())
                self._idle()
            except OSError as exc:
                if not self._stop.is_set():
                    log.warning("%s: socket error %s", type(self).__name__, exc)
                    self._stop.wait(0.05)

    def handle(self, data: bytes, receive_time: float) -> Measurement | None:
        """Decode one datagram received at ``receive_time`` and keep it if it is newer."""
        self.stats["packets"] += 1
        try:
            out = self._decode(data)
        except MalformedPacket as exc:
            self.stats["malformed"] += 1
            log.debug("dropped malformed packet: %s", exc)
            return None
        if out is None:
            self.stats["ignored"] += 1
            return None
        frame, device_time, y, valid = out
        y = np.asarray(y, dtype=float)
        if y.shape != (self.n_outputs,):
            self.stats["malformed"] += 1
            return None
        with self._lock:
            last = self._last_frame
            if last is not None and frame == last:
                self.stats["repeated"] += 1
                return None
            if last is not None and frame < last - self.restart_gap:
                self.stats["restarts"] += 1       # the server restarted its frame count
                last = None
            if last is not None and frame < last:
                self.stats["out_of_order"] += 1
                return None
            if last is not None and frame > last + 1:
                self.stats["gap_frames"] += frame - last - 1
            valid = bool(valid) and bool(np.all(np.isfinite(y)))
            if not valid:
                self.stats["invalid"] += 1
            self._last_frame = frame
            self.stats["accepted"] += 1
            self._latest = Measurement(int(frame), float(device_time), float(receive_time), y, valid)
            return self._latest

    def latest(self) -> Measurement | None:
        """The newest accepted sample (``None`` before the first); never blocks on the network."""
        with self._lock:
            return self._latest

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
