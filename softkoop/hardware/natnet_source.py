"""OptiTrack motion capture (NatNet over unicast UDP) as a pose source.

Packets are decoded with the parsers of the ``natnet`` PyPI package (pinned ``natnet==0.3.0``:
``PacketBuffer``, ``ServerInfo``, ``DataFrame``, ``Version``); the transport is ours. We do not
use its ``NatNetClient`` because, in 0.3.0, it writes warnings with ``print``, does not reject a
packet whose header size disagrees with its length (it parses it anyway), lets one malformed
packet end its receive thread with an exception, sends a keep-alive before every poll, and gives
no receive time stamp. Its 4.1 frame-suffix parser also ignores the two precision-timestamp
words, so suffix flags it reports for 4.1 are wrong; we use only the frame number, the rigid
body's position and its ``tracking_valid`` flag, which it decodes correctly in 3.0 and 4.1.

Its parsers trust the section and channel counts of a packet (a force-plate count of 0xFFFFFFF0
builds a 4 GB format string; an empty string field advances past the end of the packet and loops
for billions of iterations). They therefore read from :class:`BoundedBuffer`, which refuses any
read past the end of the packet before it allocates and any read after the per-packet time budget,
so one packet costs at most its own length in reads. Packets are accepted only from the server's
address and its command or data port.
"""
from __future__ import annotations

import logging
import select
import socket
import struct
import time

import numpy as np
from natnet import DataFrame, NatNetClient, PacketBuffer, ServerInfo, Version

from .._validation import check_positive
from .interfaces import HardwareFault
from .stream import DatagramPoseSource, MalformedPacket, OverBudget

_PRECISION_TIMESTAMPS = Version(4, 1)

__all__ = ["NatNetSource", "BoundedBuffer"]

log = logging.getLogger(__name__)

NAT_CONNECT, NAT_SERVERINFO = NatNetClient.NAT_CONNECT, NatNetClient.NAT_SERVERINFO
NAT_FRAMEOFDATA, NAT_DISCONNECT = NatNetClient.NAT_FRAMEOFDATA, NatNetClient.NAT_DISCONNECT
NAT_KEEPALIVE = NatNetClient.NAT_KEEPALIVE


class BoundedBuffer(PacketBuffer):
    """A :class:`natnet.PacketBuffer` that raises :class:`MalformedPacket` instead of reading past
    the end of the packet (checked before allocating) or after ``deadline`` (``time.perf_counter``)."""

    def __init__(self, data: bytes, deadline: float):
        super().__init__(data)
        self._size = len(data)
        self._deadline = deadline

    def _check(self, nbytes: int) -> None:
        if nbytes < 0 or self.pointer + nbytes > self._size:
            raise MalformedPacket(f"a field of {nbytes} bytes at offset {self.pointer} runs past the "
                                  f"{self._size}-byte packet")
        if time.perf_counter() > self._deadline:
            raise OverBudget(f"over the per-packet time budget at offset {self.pointer}")

    def read(self, data_type):
        st = data_type if isinstance(data_type, struct.Struct) else struct.Struct(data_type)
        self._check(st.size)
        return super().read(st)

    def read_float32_array(self, count: int):
        self._check(4 * int(count))               # before "f" * count is ever built
        return super().read(f"{int(count)}f")

    def read_string(self, max_length=None, static_length: bool = False) -> str:
        self._check(1 if max_length is None else max_length)
        return super().read_string(max_length, static_length)


def _request(message_id: int, text: str = "") -> bytes:
    body = text.encode() + b"\0"
    return struct.pack("<HH", message_id, len(body)) + body


class NatNetSource(DatagramPoseSource):
    """One rigid body's position from a NatNet server.

    Parameters
    ----------
    server : str, default "127.0.0.1"
        Motive host.
    command_port : int, default 1510
        NatNet command port.
    rigid_body_id : int, default 1
        The streamed rigid body to follow.
    components : sequence of int, default (0, 1, 2)
        Which position components make ``y`` (e.g. ``(0, 2)`` for a planar task).
    scale : float, default 1.0
        Multiplies positions (Motive streams m; use 1e-3 for a server set to mm).
    clock : Clock, optional
        Receive time stamps (the loop's clock).
    local : str, default "127.0.0.1"
        Local address to bind.
    connect_timeout : float, default 2.0
        s to wait for ``NAT_SERVERINFO``.
    keepalive : float, default 1.0
        Keep-alive period, s.
    data_port : int, default 1511
        The server's data port: frames are accepted from ``server`` on ``command_port`` or this
        port only.
    **guards
        ``workspace`` (default +-10 m, after ``scale``), ``max_frame_jump``, ``restart_gap``,
        ``restart_silence``, ``restart_frames``, ``packet_budget`` of
        :class:`~softkoop.hardware.stream.DatagramPoseSource` (a restart is accepted from the
        server's address and ports only, after the old stream fell silent).
    """

    def __init__(self, server: str = "127.0.0.1", command_port: int = 1510, rigid_body_id: int = 1,
                 components=(0, 1, 2), scale: float = 1.0, clock=None, local: str = "127.0.0.1",
                 connect_timeout: float = 2.0, keepalive: float = 1.0, data_port: int = 1511, **guards):
        self.components = [int(c) for c in components]
        if not self.components or any(c not in (0, 1, 2) for c in self.components):
            raise ValueError(f"components: expected indices in {{0, 1, 2}}, received {components!r}")
        super().__init__(len(self.components), clock, sender=server, **guards)
        self.server = (server, int(command_port))
        self.ports = {int(command_port), int(data_port)}
        self.rigid_body_id = int(rigid_body_id)
        self.scale = float(scale)
        self.local = local
        self.connect_timeout = check_positive("connect_timeout", connect_timeout)
        self.keepalive = check_positive("keepalive", keepalive)
        self.server_info: ServerInfo | None = None
        self.protocol: Version | None = None
        self._last_keepalive = 0.0

    def _make_socket(self) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((self.local, 0))
        sock.sendto(_request(NAT_CONNECT, "Ping"), self.server)
        deadline = time.monotonic() + self.connect_timeout
        while self.server_info is None:
            left = deadline - time.monotonic()
            if left <= 0:
                sock.close()
                raise HardwareFault(f"NatNet server {self.server[0]}:{self.server[1]} did not answer "
                                    f"NAT_CONNECT within {self.connect_timeout} s")
            r, _, _ = select.select([sock], [], [], min(left, 0.1))
            if r:
                data, address = sock.recvfrom(65536)
                if not self._from_sender(address):
                    continue
                try:
                    self._decode(data)
                except Exception as exc:  # a bad answer is retried until the timeout
                    log.debug("NatNet connect: dropped %r", exc)
        self._last_keepalive = time.monotonic()
        return sock

    def _from_sender(self, address) -> bool:
        return address is None or (address[0] == self.sender[0] and address[1] in self.ports)

    def _idle(self) -> None:
        now = time.monotonic()
        if now - self._last_keepalive >= self.keepalive:
            self._last_keepalive = now
            self._sock.sendto(_request(NAT_KEEPALIVE), self.server)

    def _decode(self, data: bytes):
        if len(data) < 4:
            raise MalformedPacket(f"{len(data)} bytes: shorter than the 4-byte header")
        message_id, size = struct.unpack_from("<HH", data)
        if size != len(data) - 4:
            raise MalformedPacket(f"header says {size} payload bytes, received {len(data) - 4} (truncated?)")
        buf = BoundedBuffer(bytes(data[4:]), time.perf_counter() + self.packet_budget)
        try:
            if message_id == NAT_SERVERINFO:
                self.server_info = ServerInfo.read_from_buffer(buf, self.protocol)
                self.protocol = self.server_info.nat_net_protocol_version
                return None
            if message_id != NAT_FRAMEOFDATA or self.protocol is None:
                return None
            frame = DataFrame.read_from_buffer(buf, self.protocol)
        except MalformedPacket:
            raise
        except (struct.error, ValueError, UnicodeDecodeError, TypeError, AttributeError, AssertionError) as exc:
            raise MalformedPacket(f"NatNet message {message_id}: {exc}") from exc
        # natnet 0.3.0 leaves the two 4-byte precision-timestamp words of a >= 4.1 frame suffix unread
        # (see above); any other difference between what it read and the packet means a short or long frame
        unread = len(data) - 4 - buf.pointer
        if unread != (8 if self.protocol >= _PRECISION_TIMESTAMPS else 0):
            raise MalformedPacket(f"frame of protocol {self.protocol}: {unread} payload bytes left unread "
                                  "(truncated or padded frame)")
        for rb in frame.rigid_bodies or ():
            if rb.id_num == self.rigid_body_id:
                y = self.scale * np.asarray(rb.pos, dtype=float)[self.components]
                valid = rb.tracking_valid is not False
                return frame.prefix.frame_number, float(frame.suffix.timestamp), y, valid
        return frame.prefix.frame_number, float(frame.suffix.timestamp), np.full(self.n_outputs, np.nan), False

    def close(self) -> None:
        """Send a NatNet disconnect to the server (errors ignored), then stop receiving; idempotent."""
        if self._sock is not None:
            try:
                self._sock.sendto(_request(NAT_DISCONNECT), self.server)
            except OSError:
                pass
        super().close()
