"""One owner per device and per recording: exclusive advisory locks that a second owner meets as a named error.

A serial port is held through a lock file named after the device's real path (in the temporary
folder, holding the owner's pid, so that ``/dev/serial/by-id/...`` and ``/dev/ttyACM0`` share it)
and, by :class:`~softkoop.hardware.SerialRegulator`, through pyserial's ``exclusive=True`` on the
device itself. A recording is held by its writer through a lock on the database file. Both are
``flock`` locks (POSIX; on other systems only pyserial's own locking applies): they go away with
the process, so a killed owner never leaves a stale lock behind, and they are per open file, so a
second owner inside the same process is refused too. The refusal is :class:`ResourceBusy`, a
:class:`~softkoop.hardware.config.ConfigError` (the CLI exits 64: nothing was started).
"""
from __future__ import annotations

import logging
import os
import re
import tempfile
from pathlib import Path

from .config import ConfigError

try:  # POSIX only
    import fcntl
except ImportError:  # pragma: no cover  (Windows: pyserial opens ports exclusively there anyway)
    fcntl = None

__all__ = ["ResourceBusy", "lock_open_file", "acquire_port_lock", "release"]

log = logging.getLogger(__name__)


class ResourceBusy(ConfigError):
    """A device or a file another owner holds (another process, or another object of this one)."""


def lock_open_file(fd: int, what: str) -> None:
    """Take an exclusive, non-blocking ``flock`` on the open file ``fd``.

    Raises
    ------
    ResourceBusy
        If another open file (of any process) holds it; the message starts with ``what``.
    """
    if fcntl is None:  # pragma: no cover
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise ResourceBusy(f"{what} is held by another owner (another process, or another open of it in "
                           "this one); stop that first") from None


def _lock_path(port: str) -> Path:
    real = os.path.realpath(port)
    return Path(tempfile.gettempdir()) / ("softkoop-port" + re.sub(r"[^A-Za-z0-9._-]", "_", real) + ".lock")


def acquire_port_lock(port: str) -> int | None:
    """Hold the lock file of serial device ``port``; returns its descriptor (``None`` if it cannot be made).

    Raises
    ------
    ResourceBusy
        Naming the port, the holder's pid and the lock file, if another owner holds it.
    """
    if fcntl is None:  # pragma: no cover
        return None
    path = _lock_path(port)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0),
                     0o666)
    except OSError as exc:       # another user's lock file, a read-only /tmp: the device lock still applies
        log.warning("port %s: cannot use the lock file %s (%s); relying on the device's own lock", port, path, exc)
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        finally:
            os.close(fd)
        raise ResourceBusy(f"port: {port} is in use by another owner (pid {holder}, lock file {path}); "
                           "stop it first") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def release(fd: int | None) -> None:
    """Release a lock taken by this module (close its descriptor); ``None`` is ignored. Never raises."""
    if fd is not None:
        try:
            os.close(fd)
        except OSError:
            pass
