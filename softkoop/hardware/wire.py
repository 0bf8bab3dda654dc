"""The wire format between the host and the regulator firmware: framing, CRC, counts <-> volts.

See ``book/hardware_protocol.md`` for the contract a microcontroller must honour. In short (all
integers little-endian, CRC-16/CCITT-FALSE, polynomial 0x1021, initial value 0xFFFF, computed
over everything after the two sync bytes and before the CRC)::

    command  A5 5A | 01 | seq:u16 | n:u8 | counts:u16 * n | crc:u16    host -> device
    zero     A5 5A | 02 | seq:u16 | n:u8 = 0               | crc:u16    host -> device
    ack      A5 5A | 81 | seq:u16 | status:u8 | n:u8 | counts:u16 * n | crc:u16   device -> host

``counts`` 0..65535 span 0..:data:`FULL_SCALE` (10 V) unless a device's firmware documents another
``full_scale``; that is the device's scale, never the host's limit (a rig's ``v_max``). The ack
echoes the sequence number and the counts the device now holds. :class:`FrameParser` finds frames
in a byte stream and resynchronizes after garbage or a CRC error.
"""
from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass

import numpy as np

__all__ = ["SYNC", "CMD_SET", "CMD_ZERO", "ACK", "STATUS_OK", "STATUS_WATCHDOG_FIRED", "STATUS_BAD_LENGTH",
           "MAX_CHANNELS", "COUNTS_MAX", "FULL_SCALE", "crc16", "volts_to_counts", "counts_to_volts",
           "encode_command", "encode_zero", "encode_ack", "Frame", "FrameParser"]

SYNC = b"\xA5\x5A"
CMD_SET = 0x01
CMD_ZERO = 0x02
ACK = 0x81
STATUS_OK = 0x00
STATUS_WATCHDOG_FIRED = 0x01   # outputs were zeroed by the 150 ms watchdog since the last ack
STATUS_BAD_LENGTH = 0x02       # channel count does not match the device: command rejected
MAX_CHANNELS = 32
COUNTS_MAX = 65535
#: volts at ``COUNTS_MAX`` counts, as the firmware contract (``book/hardware_protocol.md``) defines them
FULL_SCALE = 10.0


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (``binascii.crc_hqx`` with initial value 0xFFFF)."""
    return binascii.crc_hqx(bytes(data), 0xFFFF)


def volts_to_counts(volts, full_scale: float = FULL_SCALE) -> np.ndarray:
    """Volts ``(m,)`` -> uint16 counts, rounded and saturated to 0..65535 (``full_scale``: the device's V).

    Raises
    ------
    ValueError
        If any value is NaN or infinite (never encoded).
    """
    v = np.asarray(volts, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"volts: expected finite values, received {v}")
    return np.clip(np.rint(v / full_scale * COUNTS_MAX), 0, COUNTS_MAX).astype(np.uint16)


def counts_to_volts(counts, full_scale: float = FULL_SCALE) -> np.ndarray:
    """uint16 counts -> volts (``full_scale``: the device's volts at 65535 counts)."""
    return np.asarray(counts, dtype=float) * (full_scale / COUNTS_MAX)


def _frame(kind: int, body: bytes) -> bytes:
    payload = bytes([kind]) + body
    return SYNC + payload + struct.pack("<H", crc16(payload))


def encode_command(seq: int, counts) -> bytes:
    """A ``command`` frame setting every channel to ``counts (m,)``."""
    c = np.asarray(counts, dtype=np.uint16)
    return _frame(CMD_SET, struct.pack("<HB", seq & 0xFFFF, c.size) + c.astype("<u2").tobytes())


def encode_zero(seq: int) -> bytes:
    """A ``zero`` frame: all channels to 0 at once."""
    return _frame(CMD_ZERO, struct.pack("<HB", seq & 0xFFFF, 0))


def encode_ack(seq: int, status: int, counts) -> bytes:
    """An ``ack`` frame (device side)."""
    c = np.asarray(counts, dtype=np.uint16)
    return _frame(ACK, struct.pack("<HBB", seq & 0xFFFF, status, c.size) + c.astype("<u2").tobytes())


@dataclass(frozen=True)
class Frame:
    """One decoded frame: ``kind`` (CMD_SET, CMD_ZERO or ACK), ``seq``, ``status`` (acks only), ``counts``."""

    kind: int
    seq: int
    status: int
    counts: np.ndarray


class FrameParser:
    """Incremental decoder: ``feed(bytes)`` returns the complete, CRC-valid frames found so far.

    ``crc_errors`` and ``garbage_bytes`` count what was discarded.
    """

    def __init__(self):
        self._buf = bytearray()
        self.crc_errors = 0
        self.garbage_bytes = 0

    def feed(self, data: bytes) -> list[Frame]:
        self._buf += data
        out = []
        while True:
            i = self._buf.find(SYNC)
            if i < 0:
                keep = 1 if self._buf.endswith(SYNC[:1]) else 0
                self.garbage_bytes += len(self._buf) - keep
                del self._buf[:len(self._buf) - keep]
                return out
            if i:
                self.garbage_bytes += i
                del self._buf[:i]
            if len(self._buf) < 3:
                return out
            kind = self._buf[2]
            head = 5 if kind in (CMD_SET, CMD_ZERO) else 6 if kind == ACK else None
            if head is None:            # not a frame start: skip this sync byte
                self.garbage_bytes += 1
                del self._buf[:1]
                continue
            if len(self._buf) < head + 1:
                return out
            n = self._buf[head]
            if n > MAX_CHANNELS:
                self.garbage_bytes += 1
                del self._buf[:1]
                continue
            total = head + 1 + 2 * n + 2
            if len(self._buf) < total:
                return out
            payload = bytes(self._buf[2:total - 2])
            (crc,) = struct.unpack_from("<H", self._buf, total - 2)
            if crc != crc16(payload):
                self.crc_errors += 1
                del self._buf[:1]
                continue
            seq = struct.unpack_from("<H", payload, 1)[0]
            status = payload[3] if kind == ACK else 0
            counts = np.frombuffer(payload[head - 1:head - 1 + 2 * n], dtype="<u2").astype(np.uint16)
            out.append(Frame(kind, seq, status, counts))
            del self._buf[:total]
