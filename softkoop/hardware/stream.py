"""The receive side shared by the UDP pose sources: a socket thread, sender and frame-order guards, counters.

:class:`DatagramPoseSource` reads datagrams on its own thread, stamps them with the host clock,
hands them to ``_decode`` (a subclass's parser, returning ``(frame, device_time, y, valid)`` or
``None``) and keeps the newest sample. Nothing a sender does can stop the thread or fool the loop:

- datagrams from any address but the configured ``sender`` are dropped (``foreign``);
- every exception a parser raises (``MalformedPacket``, but also ``MemoryError``, ``RecursionError``,
  anything) is contained: counted (``malformed`` / ``parser_errors``), the packet dropped;
- a packet whose decoding took longer than ``packet_budget`` is dropped (``over_budget``); the
  NatNet parser also checks the budget while it reads, so it cannot be kept busy;
- a frame number not newer than the last one kept is dropped (``repeated``, ``out_of_order``);
  one that jumps more than ``max_frame_jump`` ahead (or ``restart_gap`` back) is a possible source
  restart: it is dropped (``jumps``), and the sequence restarts from such frames (``restarts``)
  only when they come from the configured sender, the old stream has been silent for
  ``restart_silence`` s and the new one has sent ``restart_frames`` consecutive frame numbers, so
  neither a corrupt frame number nor another process's packets take the stream over while the
  real source is streaming;
- a pose outside the ``workspace`` box, non-finite, or flagged untracked is kept but invalid
  (``invalid``; ``outside`` counts the first reason).

Staleness is the reader's business: ``Measurement.receive_time`` tells the age.
"""
from __future__ import annotations

import logging
import select
import socket
import threading
import time
from collections import Counter, deque

import numpy as np

from .._validation import check_int, check_positive
from ._threads import close_quietly, start_daemon, stop_thread
from .clock import MonotonicClock
from .interfaces import Measurement

__all__ = ["DatagramPoseSource", "MalformedPacket", "OverBudget", "DEFAULT_WORKSPACE"]

log = logging.getLogger(__name__)

#: half-width of the default workspace box, m (every component within +-10 m of the tracker's origin)
DEFAULT_WORKSPACE = 10.0


def _workspace(value, n: int):
    """``(lo (n,), hi (n,))`` from a half-width, a ``(lo, hi)`` pair, or ``None`` (no box)."""
    if value is None:
        return None
    if np.ndim(value) == 0:
        w = float(value)
        if not np.isfinite(w) or w <= 0:
            raise ValueError(f"workspace: expected a positive half-width in m or (lo, hi), received {value!r}")
        return np.full(n, -w), np.full(n, w)
    try:
        lo, hi = (np.broadcast_to(np.asarray(b, float), (n,)).copy() for b in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"workspace: expected (lo, hi) with {n} values each, received {value!r}") from exc
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
        raise ValueError(f"workspace: expected finite lo < hi, received lo={lo}, hi={hi}")
    return lo, hi


def _sender(value):
    """``(ip, port or None)`` from ``"host"``, ``("host", port)`` or ``None`` (any sender)."""
    if value is None:
        return None
    host, port = (value, None) if isinstance(value, str) else (value[0], value[1])
    try:
        ip = socket.gethostbyname(str(host))
    except OSError as exc:
        raise ValueError(f"sender: cannot resolve {host!r}: {exc}") from exc
    return ip, None if port is None else int(port)


class MalformedPacket(ValueError):
    """A datagram that cannot be decoded (truncated, wrong size or garbage)."""


class OverBudget(MalformedPacket):
    """A parser gave up on a datagram because it exceeded the per-packet time budget."""


class DatagramPoseSource:
    """Base class of the UDP pose sources (see the module docstring).

    Parameters
    ----------
    n_outputs : int
        Length of ``Measurement.y``.
    clock : Clock, optional
        Stamps receive times; use the loop's clock (default: monotonic).
    restart_gap : int, default 1000
        A frame number this far below the last one is a possible restart of the server, not an
        out-of-order packet.
    max_frame_jump : int, default 100
        A frame number more than this far ahead of the last one is a possible source reset.
    workspace : float or (array_like, array_like) or None, default 10.0
        Poses outside this box (a half-width in m, or ``(lo (n,), hi (n,))``) are invalid.
    sender : str or (str, int) or None, default None
        Accept datagrams only from this host (and port); ``None`` accepts any.
    packet_budget : float, default 0.02
        Longest time one packet may take to decode, s; a slower one is dropped.
    restart_silence : float, default 0.5
        A source restart is accepted only when no frame of the old stream was kept for this long,
        s (on ``clock``).
    restart_frames : int, default 3
        ... and the new stream has sent this many consecutive frame numbers.

    Attributes
    ----------
    stats : collections.Counter
        ``packets``, ``accepted``, ``malformed``, ``parser_errors``, ``over_budget``, ``foreign``,
        ``repeated``, ``out_of_order``, ``gap_frames``, ``jumps``, ``restarts``,
        ``restarts_refused`` (jump frames that arrived while the old stream was still live),
        ``invalid``, ``outside``, ``ignored``.
    decode_times : collections.deque
        Decode time of the last 1000 packets, s (for benchmarks; never asserted on).
    """

    def __init__(self, n_outputs: int, clock=None, restart_gap: int = 1000, max_frame_jump: int = 100,
                 workspace=DEFAULT_WORKSPACE, sender=None, packet_budget: float = 0.02,
                 restart_silence: float = 0.5, restart_frames: int = 3):
        self.n_outputs = check_int("n_outputs", n_outputs, 1)
        self.restart_gap = check_int("restart_gap", restart_gap, 1)
        self.max_frame_jump = check_int("max_frame_jump", max_frame_jump, 1)
        self.restart_silence = check_positive("restart_silence", restart_silence)
        self.restart_frames = check_int("restart_frames", restart_frames, 2)
        self.workspace = _workspace(workspace, self.n_outputs)
        self.sender = _sender(sender)
        self.packet_budget = check_positive("packet_budget", packet_budget)
        self.clock = MonotonicClock() if clock is None else clock
        self.stats: Counter = Counter()
        self.decode_times: deque = deque(maxlen=1000)
        self._latest: Measurement | None = None
        self._last_frame: int | None = None
        self._candidate: tuple[int, int] | None = None      # (last frame, count) of a possible new stream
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
        """Open the socket and start the receive thread; does nothing if already open.

        Raises
        ------
        OSError
            The UDP socket cannot be created or bound (e.g. the port is in use);
            :class:`~softkoop.hardware.ZmqPoseSource` raises ``zmq.ZMQError`` instead.
        """
        if self._thread is not None:
            return
        self._sock = self._make_socket()
        self._stop.clear()
        self._thread = start_daemon(self._run, type(self).__name__)

    def _recv(self, timeout: float):
        """``(message, sender address)``, or ``None`` after ``timeout`` s (other transports override this)."""
        r, _, _ = select.select([self._sock], [], [], timeout)
        return self._sock.recvfrom(65536) if r else None

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                got = self._recv(0.05)
                if got is not None:
                    self.handle(got[0], self.clock.now(), got[1])
                self._idle()
            except Exception as exc:  # nothing may end this thread but close()
                if not self._stop.is_set():
                    self.stats["receive_errors"] += 1
                    log.warning("%s: receive error %r", type(self).__name__, exc)
                    self._stop.wait(0.05)

    def _from_sender(self, address) -> bool:
        if self.sender is None or address is None:
            return True
        ip, port = self.sender
        return address[0] == ip and (port is None or address[1] == port)

    def handle(self, data: bytes, receive_time: float, address=None) -> Measurement | None:
        """Decode one datagram received at ``receive_time`` from ``address`` and keep it if it is newer."""
        self.stats["packets"] += 1
        if not self._from_sender(address):
            self.stats["foreign"] += 1
            return None
        t = time.perf_counter()
        try:
            out = self._decode(data)
        except MalformedPacket as exc:
            self.stats["over_budget" if isinstance(exc, OverBudget) else "malformed"] += 1
            log.debug("dropped malformed packet: %s", exc)
            return None
        except Exception as exc:  # MemoryError, RecursionError, a parser bug: contained, never fatal
            self.stats["parser_errors"] += 1
            log.warning("dropped a packet the parser failed on: %r", exc)
            return None
        finally:
            self.decode_times.append(time.perf_counter() - t)
        if self.decode_times[-1] > self.packet_budget:
            self.stats["over_budget"] += 1
            return None
        if out is None:
            self.stats["ignored"] += 1
            return None
        try:
            frame, device_time, y, valid = out
            frame, device_time = int(frame), float(device_time)
            y = np.asarray(y, dtype=float)
        except (TypeError, ValueError):
            self.stats["malformed"] += 1
            return None
        if y.shape != (self.n_outputs,):
            self.stats["malformed"] += 1
            return None
        with self._lock:
            if not self._in_order(frame, float(receive_time)):
                return None
            valid = bool(valid) and bool(np.all(np.isfinite(y)))
            if valid and self.workspace is not None and not np.all((y >= self.workspace[0]) & (y <= self.workspace[1])):
                self.stats["outside"] += 1
                valid = False
            if not valid:
                self.stats["invalid"] += 1
            self._last_frame, self._candidate = frame, None
            self.stats["accepted"] += 1
            self._latest = Measurement(int(frame), float(device_time), float(receive_time), y, valid)
            return self._latest

    def _in_order(self, frame: int, receive_time: float) -> bool:
        """Frame-order guard (under the lock; the sender was checked before); counts what it drops."""
        last = self._last_frame
        if last is None:
            return True
        if frame == last:
            self.stats["repeated"] += 1
            return False
        if frame > last + self.max_frame_jump or frame < last - self.restart_gap:
            cand = self._candidate
            count = cand[1] + 1 if cand is not None and frame == cand[0] + 1 else 1
            self._candidate = (frame, count)
            silent = receive_time - self._latest.receive_time >= self.restart_silence
            if count >= self.restart_frames and silent:
                self.stats["restarts"] += 1       # the old stream is gone and the new one is consistent
                return True
            self.stats["jumps"] += 1              # never moves the high-water mark on its own
            if not silent:
                self.stats["restarts_refused"] += 1
            return False
        if frame < last:
            self.stats["out_of_order"] += 1
            return False
        if frame > last + 1:
            self.stats["gap_frames"] += frame - last - 1
        return True

    def latest(self) -> Measurement | None:
        """The newest accepted sample (``None`` before the first); never blocks on the network."""
        with self._lock:
            return self._latest

    def close(self) -> None:
        """Stop the receive thread and close the socket; idempotent. ``latest()`` keeps the last sample."""
        stop_thread(self._stop, self._thread)
        self._thread = None
        close_quietly(self._sock)
        self._sock = None

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
