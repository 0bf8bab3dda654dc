"""Atomic file writes: every file the library writes appears complete or not at all.

A write goes to a temporary file in the destination's folder (same file system, so the final
:func:`os.replace` is atomic), is flushed and fsynced, renamed over the destination, and the folder
is fsynced so the rename itself survives a power cut. On any exception (a full disk, an I/O error,
``KeyboardInterrupt``) the temporary file is removed and the previous file at the destination is
untouched; a ``SIGKILL`` at any point leaves the previous file intact and at most a hidden
``.<name>.<random>.tmp`` beside it.

:func:`atomic_write` yields an open file object; :func:`atomic_path` yields a temporary *path* for
writers that want a file name (SQLite's backup, a plotting library); :func:`write_text` and
:func:`write_bytes` are the one-line forms. :func:`check_output_path` is the check a command makes on
an output path before it starts (the final name, not a folder or a dangling link, not one of its inputs).
"""
from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path
from typing import IO, Any, Iterable, Iterator

__all__ = ["atomic_write", "atomic_path", "write_text", "write_bytes", "fsync_folder", "OutputPathError",
           "check_output_path"]

_TMP_SUFFIX = ".tmp"


def fsync_folder(folder: str | os.PathLike) -> None:
    """fsync a folder so that a rename inside it is durable (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:          # Windows, or a folder we may not open: the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass                 # some file systems do not support fsync on a folder
    finally:
        os.close(fd)


def _create_temp(path: Path) -> tuple[int, Path]:
    """A new file ``.<name>.<random>.tmp`` beside ``path``, created exclusively with the usual
    permissions (0666 minus the umask, as ``open(path, "w")`` would give)."""
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}{_TMP_SUFFIX}")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"path: could not create a temporary file beside {str(path)!r}")


def _target(path: str | os.PathLike) -> Path:
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"path: expected a file name, received the folder {str(path)!r}")
    return path


def _commit(tmp: Path, path: Path) -> None:
    os.replace(tmp, path)
    fsync_folder(path.parent if str(path.parent) else ".")


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb", *, encoding: str | None = None,
                 newline: str | None = None) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` for writing; on a clean exit it replaces ``path``.

    Parameters
    ----------
    path : str or path
        The destination. Its folder must exist; an existing file there is replaced only when the
        block completes without an exception.
    mode : {"wb", "w"}
        Binary or text.
    encoding, newline : str, optional
        For text mode (default encoding UTF-8).

    Yields
    ------
    file object
        Write to it; do not close it (closing is part of the commit).
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode: expected 'wb' or 'w', received {mode!r}")
    path = _target(path)
    fd, tmp = _create_temp(path)
    try:
        text = mode == "w"
        with os.fdopen(fd, mode, encoding=(encoding or "utf-8") if text else None,
                       newline=newline if text else None) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        _commit(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` (an empty file exists there) for writers that take a file
    name; on a clean exit it is fsynced and renamed to ``path``, on an exception it is removed."""
    path = _target(path)
    fd, tmp = _create_temp(path)
    os.close(fd)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY | getattr(os, "O_BINARY", 0))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        _commit(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """``Path(path).write_text(text)``, atomically."""
    with atomic_write(path, "w", encoding=encoding) as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """``Path(path).write_bytes(data)``, atomically."""
    with atomic_write(path, "wb") as fh:
        fh.write(data)
    return Path(path)


class OutputPathError(ValueError):
    """An output path that must not be written: a folder, a dangling link, a missing folder, an
    existing file without ``overwrite``, or one of the command's own inputs."""


def check_output_path(path: str | os.PathLike, *, overwrite: bool = False,
                      inputs: Iterable[str | os.PathLike] = (), suffix: str | None = None,
                      name: str = "output") -> Path:
    """The final output path, checked before anything is written.

    Parameters
    ----------
    path : str or path
        The output as given.
    overwrite : bool
        Whether an existing file may be replaced.
    inputs : iterable of path
        The command's inputs (model, reference, config, recordings): the output may not be any of them.
    suffix : str, optional
        Appended when ``path`` lacks it (as :meth:`DynamicalModel.save` appends ``.npz``), so that the
        existence check is made on the name that will be written.
    name : str
        The argument's name in messages (e.g. ``"-o"`` or ``"run.output"``).

    Raises
    ------
    OutputPathError
        Naming the argument, the path and the reason.
    """
    p = Path(path)
    if suffix and p.suffix != suffix and not p.is_dir():
        p = p.with_name(p.name + suffix)
    if p.is_dir():
        raise OutputPathError(f"{name}: expected a file name, received the folder {str(p)!r}")
    if p.is_symlink() and not p.exists():
        raise OutputPathError(f"{name}: expected a file name, received a dangling symbolic link {str(p)!r}")
    if not p.parent.is_dir():
        raise OutputPathError(f"{name}: expected an existing folder for {str(p)!r}, received a missing "
                              f"folder {str(p.parent)!r}")
    for q in inputs:
        q = Path(q)
        if (q.exists() and p.exists() and os.path.samefile(p, q)) or p.resolve() == q.resolve():
            raise OutputPathError(f"{name}: expected an output other than the inputs, received {str(p)!r}, "
                                  f"which is the input {str(q)!r}")
    if p.exists() and not overwrite:
        raise OutputPathError(f"{name}: {str(p)!r} exists; pass overwrite (--overwrite) to replace it")
    return p
