"""Generic pose sources for trackers without NatNet (a webcam laser-dot tracker, a PhaseSpace bridge).

The sender pushes one message per sample, over UDP to the host's port (:class:`UdpPoseSource`) or
over a ZeroMQ PUB socket (:class:`ZmqPoseSource` subscribes), all little-endian::

    magic "SKP1" | frame:u32 | device_time:f64 | valid:u8 | n:u8 | y:f64 * n

:func:`encode_pose` builds one; any language can produce it with a few lines. The host side is
:class:`UdpPoseSource`, which inherits the guards of :class:`~softkoop.hardware.stream.DatagramPoseSource`
(foreign senders, truncated/garbage packets, repeated, out-of-order and jumping frames dropped,
gaps counted, poses outside the workspace invalid).
"""
from __future__ import annotations

import ipaddress
import logging
import socket
import struct

import numpy as np

from .stream import DatagramPoseSource, MalformedPacket

__all__ = ["MAGIC", "encode_pose", "decode_pose", "UdpPoseSource", "ZmqPoseSource"]

log = logging.getLogger(__name__)

MAGIC = b"SKP1"
_HEAD = struct.Struct("<4sIdBB")


def encode_pose(frame: int, device_time: float, y, valid: bool = True) -> bytes:
    """One pose datagram: ``frame`` (uint32), ``device_time`` (s), ``y (n,)`` (m), ``valid``."""
    yv = np.asarray(y, dtype="<f8").ravel()
    return _HEAD.pack(MAGIC, frame & 0xFFFFFFFF, float(device_time), 1 if valid else 0, yv.size) + yv.tobytes()


class UdpPoseSource(DatagramPoseSource):
    """Listen on ``host:port`` for pose datagrams of ``n_outputs`` values.

    Parameters
    ----------
    n_outputs : int
        Expected length of ``y``.
    port : int, default 0
        0 picks a free port (read :attr:`port` after ``open()``).
    host : str, default "127.0.0.1"
    clock : Clock, optional
        Receive time stamps (the loop's clock).
    sender : str or (str, int), optional
        Accept datagrams only from this host (and port). Required unless ``host`` is a loopback
        address; without it (loopback only) any local process can send poses, and a warning says so.
    **guards
        ``workspace``, ``max_frame_jump``, ``restart_gap``, ``restart_silence``, ``restart_frames``,
        ``packet_budget`` of
        :class:`~softkoop.hardware.stream.DatagramPoseSource`.
    """

    def __init__(self, n_outputs: int, port: int = 0, host: str = "127.0.0.1", clock=None, sender=None,
                 **guards):
        super().__init__(n_outputs, clock, sender=sender, **guards)
        self.host, self._port = host, int(port)
        if sender is None:
            try:
                loopback = ipaddress.ip_address(socket.gethostbyname(str(host))).is_loopback
            except (OSError, ValueError) as exc:
                raise ValueError(f"host: cannot resolve {host!r}: {exc}") from exc
            if not loopback:
                raise ValueError(f"sender: a UdpPoseSource listening on {host!r} needs the tracker's address "
                                 "(sender = 'host' or ('host', port)), received None; only a loopback host may "
                                 "go without one")
            log.warning("UdpPoseSource on %s without a sender: any local process can send poses; set sender "
                        "to the tracker's address", host)

    @property
    def port(self) -> int:
        """The UDP port: the bound one after ``open()``, else the requested one (0 = any free port)."""
        return self._sock.getsockname()[1] if self._sock is not None else self._port

    def _make_socket(self) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((self.host, self._port))
        return sock

    def _decode(self, data: bytes):
        return decode_pose(data)


class ZmqPoseSource(DatagramPoseSource):
    """Subscribe to pose messages (the :func:`encode_pose` format) published on a ZeroMQ endpoint.

    Parameters
    ----------
    n_outputs : int
        Expected length of ``y``.
    endpoint : str
        The publisher's address, e.g. ``"tcp://127.0.0.1:5556"``.
    clock : Clock, optional
        Receive time stamps (the loop's clock).
    **guards
        ``workspace``, ``max_frame_jump``, ``restart_gap``, ``restart_silence``, ``restart_frames``,
        ``packet_budget`` of
        :class:`~softkoop.hardware.stream.DatagramPoseSource` (the publisher is the ``endpoint``).
    """

    def __init__(self, n_outputs: int, endpoint: str, clock=None, **guards):
        super().__init__(n_outputs, clock, **guards)
        self.endpoint = str(endpoint)
        self._ctx = None

    def _make_socket(self):
        import zmq

        self._ctx = zmq.Context.instance()
        sock = self._ctx.socket(zmq.SUB)
        sock.setsockopt(zmq.SUBSCRIBE, b"")
        sock.setsockopt(zmq.RCVHWM, 10)          # keep only recent samples if the reader falls behind
        sock.setsockopt(zmq.LINGER, 0)
        sock.connect(self.endpoint)
        self._poller = zmq.Poller()
        self._poller.register(sock, zmq.POLLIN)
        return sock

    def _recv(self, timeout: float):
        if self._poller.poll(int(timeout * 1000)):
            return self._sock.recv(), None
        return None

    def _decode(self, data: bytes):
        return decode_pose(data)


def decode_pose(data: bytes):
    """``(frame, device_time, y (n,), valid)`` from one message; raises MalformedPacket."""
    if len(data) < _HEAD.size:
        raise MalformedPacket(f"{len(data)} bytes: shorter than the {_HEAD.size}-byte header")
    magic, frame, t_dev, valid, n = _HEAD.unpack_from(data)
    if magic != MAGIC:
        raise MalformedPacket(f"bad magic {magic!r}")
    if len(data) != _HEAD.size + 8 * n:
        raise MalformedPacket(f"{n} values announced, {len(data) - _HEAD.size} payload bytes received")
    y = np.frombuffer(data, dtype="<f8", count=n, offset=_HEAD.size).astype(float)
    return frame, t_dev, y, bool(valid)
