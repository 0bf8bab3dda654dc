"""Pressure regulators driven through a microcontroller + DAC on a serial port (pyserial).

Each :meth:`SerialRegulator.write` sends one ``command`` frame of :mod:`.wire` and waits up
to ``ack_timeout`` for the acknowledgement echoing its sequence number. The firmware zeroes every
output 150 ms after the last valid frame, which is the only protection that survives a dead host;
:meth:`SerialRegulator.safe_state` zeroes them at once and never raises.
"""
from __future__ import annotations

import logging
import threading
import time

import numpy as np
import serial

from .._validation import check_positive
from .interfaces import Ack, PressureCalibration
from .locks import ResourceBusy, acquire_port_lock, release
from .wire import (ACK, FULL_SCALE, MAX_CHANNELS, STATUS_BAD_LENGTH, STATUS_OK, STATUS_WATCHDOG_FIRED, FrameParser,
                       counts_to_volts, encode_command, encode_zero, volts_to_counts)

__all__ = ["SerialRegulator", "check_encodable"]


def check_encodable(calibration: PressureCalibration, full_scale: float = FULL_SCALE) -> PressureCalibration:
    """Refuse a calibration the protocol cannot carry: more than ``MAX_CHANNELS`` (32) channels, or
    limits outside ``0 .. full_scale`` V (the device's scale: its counts span exactly that range).

    Raises
    ------
    ValueError
        Naming the channel count or the limits received.
    """
    m = calibration.n_channels
    if m > MAX_CHANNELS:
        raise ValueError(f"calibration: expected at most {MAX_CHANNELS} channels (the protocol's cap), received {m}")
    lo, hi = calibration.v_min, calibration.v_max
    if np.any(lo < 0) or np.any(hi > full_scale):
        raise ValueError(f"calibration: expected limits within 0..{full_scale} V (the DAC range), received "
                         f"v_min={lo}, v_max={hi}")
    return calibration

log = logging.getLogger(__name__)


class SerialRegulator:
    """A :class:`~softkoop.hardware.PressureOutput` over a serial port.

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyACM0``, a pty path). A pyserial URL (``loop://``, ``socket://``,
        ``spy://``, ...) is refused unless ``allow_url`` (``spy://`` writes a log to any file and
        ``socket://`` opens a TCP connection: never from a configuration by accident).
    calibration : PressureCalibration
        Channel count (at most 32) and the host's limits ``v_min .. v_max`` (within
        ``0 .. full_scale``), volts <-> kPa map.
    baudrate : int, default 115200
    ack_timeout : float, default 0.02
        Longest wait for an acknowledgement, s.
    full_scale : float, default 10.0
        The DEVICE's volts at 65535 counts (:data:`~softkoop.hardware.wire.FULL_SCALE` unless its
        firmware documents another). Commands are encoded and acknowledgements decoded with it;
        the host's limit is ``calibration.v_max``, never this.
    write_timeout : float, default 0.05
        Longest time one frame may take to leave the host, s (pyserial's ``write_timeout``; a
        longer wait raises, and the loop stops with ``OUTPUT_ERROR``).
    allow_url : bool, default False
        Accept a pyserial URL as ``port`` (emulators and tests).

    Notes
    -----
    The port is opened exclusively (pyserial's ``exclusive=True`` and a lock file, see
    :mod:`.locks`): a second owner, in this process or another, gets :class:`ResourceBusy`.
    """

    def __init__(self, port: str, calibration: PressureCalibration, baudrate: int = 115200,
                 ack_timeout: float = 0.02, full_scale: float = FULL_SCALE, write_timeout: float = 0.05,
                 allow_url: bool = False):
        self.port = str(port)
        self.baudrate = int(baudrate)
        self.ack_timeout = check_positive("ack_timeout", ack_timeout)
        self.full_scale = check_positive("full_scale", full_scale)
        self.write_timeout = check_positive("write_timeout", write_timeout)
        self.calibration = check_encodable(calibration, self.full_scale)
        self.allow_url = bool(allow_url)
        if "://" in self.port and not self.allow_url:
            raise ValueError(f"port: expected a serial device path (e.g. /dev/ttyACM0), received the URL "
                             f"{self.port!r}; pass allow_url=True (rig.allow_url = true) to use pyserial URLs")
        self._port_lock: int | None = None
        self._ser: serial.Serial | None = None
        self._parser = FrameParser()
        self._lock = threading.RLock()
        self._zero_seq = 0xF000
        self.acks_missing = 0

    def open(self) -> None:
        """Open the port (if not open yet) and drop any bytes waiting in its input buffer.

        Raises
        ------
        ResourceBusy
            Another owner (process or object) holds the port.
        serial.SerialException
            The port cannot be opened.
        """
        with self._lock:
            if self._ser is None:
                url = "://" in self.port
                self._port_lock = None if url else acquire_port_lock(self.port)
                try:
                    opener = serial.serial_for_url if url else serial.Serial
                    self._ser = opener(self.port, baudrate=self.baudrate, timeout=0.001,
                                       write_timeout=self.write_timeout, exclusive=True)
                    self._ser.reset_input_buffer()
                except serial.SerialException as exc:
                    release(self._port_lock)
                    self._port_lock, self._ser = None, None
                    if "exclusively lock" in str(exc):
                        raise ResourceBusy(f"port: {self.port} is held by another program ({exc})") from exc
                    raise

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close`."""
        return self._ser is not None

    def _exchange(self, frame: bytes, seq: int, timeout: float) -> Ack:
        ser = self._ser
        if ser is None:
            raise serial.SerialException(f"{self.port}: not open")
        ser.write(frame)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            data = ser.read(max(1, ser.in_waiting))
            for f in self._parser.feed(data):
                if f.kind == ACK and f.seq == (seq & 0xFFFF):
                    ok = f.status & STATUS_BAD_LENGTH == 0
                    text = "ok" if f.status == STATUS_OK else "watchdog" if f.status == STATUS_WATCHDOG_FIRED \
                        else f"status=0x{f.status:02x}"
                    return Ack(int(seq), ok, counts_to_volts(f.counts, self.full_scale), text)
        self.acks_missing += 1
        return Ack(-1, False, np.zeros(0), "timeout")

    def write(self, volts: np.ndarray, seq: int) -> Ack:
        """Send ``volts (m,)`` with sequence number ``seq``; returns the acknowledgement.

        Raises
        ------
        ValueError
            For a wrong length, non-finite values or values outside the calibration limits (these
            are never encoded; the safety filter should have stopped them).
        serial.SerialException
            When the port is gone.
        """
        v = np.asarray(volts, dtype=float)
        m = self.calibration.n_channels
        if v.shape != (m,) or not np.all(np.isfinite(v)):
            raise ValueError(f"volts: expected {m} finite values, received {volts!r}")
        if np.any(v < self.calibration.v_min) or np.any(v > self.calibration.v_max):
            raise ValueError(f"volts: expected values within [{self.calibration.v_min}, {self.calibration.v_max}], "
                             f"received {v}")
        with self._lock:
            return self._exchange(encode_command(seq, volts_to_counts(v, self.full_scale)), seq, self.ack_timeout)

    def safe_state(self) -> None:
        """Zero every channel now (a ``zero`` frame, sent up to 3 times until acknowledged). Never raises."""
        try:
            with self._lock:
                for _ in range(3):
                    self._zero_seq = 0xF000 + (self._zero_seq + 1) % 0x1000
                    if self._exchange(encode_zero(self._zero_seq), self._zero_seq, self.ack_timeout).ok:
                        return
                log.warning("%s: zero command not acknowledged; relying on the firmware watchdog", self.port)
        except Exception as exc:  # never raise from the safe state
            log.warning("%s: safe_state failed (%s); relying on the firmware watchdog", self.port, exc)

    def close(self) -> None:
        """``safe_state()`` then close the port. Never raises."""
        self.safe_state()
        with self._lock:
            if self._ser is not None:
                try:
                    self._ser.close()
                except Exception as exc:
                    log.warning("%s: close failed (%s)", self.port, exc)
                self._ser = None
                release(self._port_lock)
                self._port_lock = None

    def __enter__(self) -> "SerialRegulator":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
