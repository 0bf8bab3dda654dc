"""Crash-safe recording of a loop: one SQLite row per tick (WAL mode, one commit per row).

A process killed with ``kill -9`` loses nothing it has committed: in WAL mode each commit is
appended to the ``-wal`` file before ``append`` returns, and the next reader recovers it. With
the default ``synchronous="NORMAL"`` this survives a crash of the process, not a power cut; pass
``synchronous="FULL"`` to survive that too at a cost of an fsync per row. A JSON sidecar
``<path>.json`` (``rec.sqlite`` -> ``rec.sqlite.json``; a database path ending in ``.json`` is
refused) holds the configuration, calibration and package version.

Until the WAL is checkpointed, committed rows may live in ``<path>-wal`` only. A clean
:meth:`Recorder.close` checkpoints; after a crash, :func:`export_recording` (the command
``softkoop recording export PATH``) folds the WAL into the database, so that the ``.sqlite`` file
alone is complete and can be copied or archived.

Columns: ``seq, t_mono, t_wall, deadline, lateness, skipped, meas_age, frame, miss, fault,
solve_time, status``, then ``u_req_i``, ``u_app_i`` (V) and ``y_j`` (m).
:func:`to_trajectories` turns a recording into :class:`~softkoop.data.trajectory.Trajectory` segments
with ``u`` = the APPLIED input.
"""
from __future__ import annotations

import json
import logging
import os
import sqlite3
import stat
import time
from pathlib import Path

import numpy as np

from .. import __version__
from .._io import atomic_path, write_text
from .._validation import check_int
from ..data.trajectory import Trajectory
from .config import ConfigError
from .interfaces import HardwareFault
from .locks import lock_open_file, release
from .safety import Fault

__all__ = ["Recorder", "StorageError", "read_recording", "read_sidecar", "to_trajectories", "sidecar_path",
           "export_recording"]

log = logging.getLogger(__name__)

_SCALARS = [("seq", "INTEGER"), ("t_mono", "REAL"), ("t_wall", "REAL"), ("deadline", "REAL"),
            ("lateness", "REAL"), ("skipped", "INTEGER"), ("meas_age", "REAL"), ("frame", "INTEGER"),
            ("miss", "INTEGER"), ("fault", "INTEGER"), ("solve_time", "REAL"), ("status", "TEXT")]
# rows whose measurement is unusable, or whose applied input is uncertain (unacknowledged, not written)
_SPLIT = (Fault.MEAS_MISSING | Fault.MEAS_STALE | Fault.MEAS_INVALID | Fault.WATCHDOG | Fault.NO_ACK
          | Fault.OUTPUT_ERROR | Fault.TOO_MANY_MISSES | Fault.INTERRUPTED)


def sidecar_path(path: str | os.PathLike) -> Path:
    """``rec.sqlite`` -> ``rec.sqlite.json`` (never the database path itself)."""
    return Path(str(path) + ".json")


class StorageError(HardwareFault):
    """A recording could not be created or a tick not recorded (disk full, I/O error); the loop stops
    with ``STORAGE_ERROR``, the CLI exits 2."""


def _hold(path: Path) -> int:
    """Open (or create) the database file ``path`` and lock it for this writer; returns the descriptor.

    Raises
    ------
    ResourceBusy
        Another writer (process or object) holds the recording.
    ConfigError
        ``path`` is a symbolic link or not a regular file.
    """
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        if path.is_symlink() or path.exists():
            raise ConfigError(f"path: expected a regular file or a new path for the recording, received "
                              f"{str(path)!r} ({exc.strerror})") from exc
        raise
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ConfigError(f"path: expected a regular file or a new path for the recording, received {str(path)!r}")
        lock_open_file(fd, f"path: the recording {str(path)!r}")
    except BaseException:
        release(fd)
        raise
    return fd


def _check_db_path(path) -> Path:
    p = Path(path)
    if p.suffix.lower() == ".json":
        raise ValueError(f"path: expected a database path not ending in .json (that name is for sidecars), "
                         f"received {str(p)!r}")
    return p


class Recorder:
    """Append one row per tick to an SQLite file.

    Parameters
    ----------
    path : str or path
        The ``.sqlite`` file (created; an existing file is refused unless ``overwrite``).
    n_inputs, n_outputs : int
        Widths of ``u_req``/``u_app`` and ``y``.
    metadata : dict, optional
        JSON-serializable configuration written to the sidecar (e.g. the TOML config, the
        calibration's ``as_dict()``).
    synchronous : {"NORMAL", "FULL"}, default "NORMAL"
    overwrite : bool, default False

    Notes
    -----
    The writer holds a lock on the database file from before it replaces anything until
    :meth:`close`: a second writer (another process, or another ``Recorder`` of this one) gets
    :class:`~softkoop.hardware.locks.ResourceBusy` and never deletes or truncates the file, even with
    ``overwrite``. :meth:`append` raises :class:`StorageError` when the disk is full or fails.

    Raises
    ------
    ValueError
        For a path ending in ``.json`` (the sidecar's name) or a bad ``synchronous``.
    FileExistsError
        If ``path`` exists and ``overwrite`` is False.
    ResourceBusy
        If another writer holds ``path`` (a :class:`~softkoop.hardware.config.ConfigError`).
    StorageError
        If the database or its sidecar cannot be created (disk full, I/O error).
    """

    def __init__(self, path, n_inputs: int, n_outputs: int, metadata: dict | None = None,
                 synchronous: str = "NORMAL", overwrite: bool = False):
        self.path = _check_db_path(path)
        self.n_inputs = check_int("n_inputs", n_inputs, 1)
        self.n_outputs = check_int("n_outputs", n_outputs, 1)
        if synchronous not in ("NORMAL", "FULL"):
            raise ValueError(f"synchronous: expected 'NORMAL' or 'FULL', received {synchronous!r}")
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"path: {self.path} exists; pass overwrite=True to replace it")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock_fd, self._db = _hold(self.path), None   # locked before anything is replaced
        try:
            self._create(metadata, synchronous)
        except (sqlite3.Error, OSError) as exc:  # a full disk or an I/O error before the first row
            self.close()
            raise StorageError(f"recording {self.path}: cannot be created ({exc})") from exc
        except BaseException:
            self.close()
            raise

    def _create(self, metadata: dict | None, synchronous: str) -> None:
        os.ftruncate(self._lock_fd, 0)           # the old recording (overwrite) goes only under our lock
        for p in (Path(str(self.path) + "-wal"), Path(str(self.path) + "-shm"), sidecar_path(self.path)):
            if p.exists():
                p.unlink()
        self.columns = [c for c, _ in _SCALARS] + [f"u_req_{i}" for i in range(self.n_inputs)] \
            + [f"u_app_{i}" for i in range(self.n_inputs)] + [f"y_{j}" for j in range(self.n_outputs)]
        types = [t for _, t in _SCALARS] + ["REAL"] * (2 * self.n_inputs + self.n_outputs)
        self._db = sqlite3.connect(str(self.path), isolation_level=None, check_same_thread=False)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute(f"PRAGMA synchronous={synchronous}")
        self._db.execute("CREATE TABLE ticks (" + ", ".join(f"{c} {t}" for c, t in zip(self.columns, types)) + ")")
        self._insert = f"INSERT INTO ticks VALUES ({', '.join('?' * len(self.columns))})"
        side = {"format": "softkoop.hardware.recording/1", "softkoop_version": __version__,
                "created_wall": time.time(), "n_inputs": self.n_inputs, "n_outputs": self.n_outputs,
                "columns": self.columns, "metadata": metadata or {}}
        write_text(sidecar_path(self.path), json.dumps(side, indent=1, default=str))
        self.rows_written = 0

    def append(self, row: dict) -> None:
        """Commit one tick. ``row`` has the scalar columns plus ``u_req (m,)``, ``u_app (m,)``, ``y (n,)``."""
        vals = [row.get(c) for c, _ in _SCALARS]
        vals[-1] = None if vals[-1] is None else str(vals[-1])
        for key, n in (("u_req", self.n_inputs), ("u_app", self.n_inputs), ("y", self.n_outputs)):
            v = row.get(key)
            a = np.full(n, np.nan) if v is None else np.asarray(v, float).reshape(-1)
            if a.size != n:
                a = np.full(n, np.nan)   # a malformed request is recorded as NaN, never dropped
            vals += [None if not np.isfinite(x) else float(x) for x in a]
        for i, v in enumerate(vals):
            if isinstance(v, (np.integer, np.floating, np.bool_)):
                vals[i] = v.item()
        try:
            self._db.execute(self._insert, vals)
        except (sqlite3.Error, OSError) as exc:
            raise StorageError(f"recording {self.path}: tick {row.get('seq')} could not be written ({exc}); "
                               f"the {self.rows_written} rows before it are kept") from exc
        self.rows_written += 1

    def close(self) -> None:
        """Checkpoint the WAL into the database file and close it."""
        if self._db is not None:
            try:
                self._db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            except sqlite3.Error as exc:  # another reader holds it: the WAL is kept, nothing is lost
                log.warning("%s: checkpoint on close failed (%s)", self.path, exc)
            self._db.close()
            self._db = None
        release(self._lock_fd)                   # after the database: the writer's lock lasts its whole life
        self._lock_fd = None

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_recording(path) -> dict[str, np.ndarray]:
    """All columns of a recording as arrays (``u_req``, ``u_app``, ``y`` stacked to ``(T, m)``/``(T, n)``;
    missing values are NaN). Readable while the writer runs or after it was killed."""
    db = sqlite3.connect(f"file:{Path(path)}?mode=ro", uri=True)
    try:
        cur = db.execute("SELECT * FROM ticks ORDER BY rowid")
        names = [d[0] for d in cur.description]
        rows = cur.fetchall()
    finally:
        db.close()
    out: dict[str, np.ndarray] = {}
    cols = list(zip(*rows)) if rows else [[] for _ in names]
    for name, col in zip(names, cols):
        if name == "status":
            out[name] = np.array(col, dtype=object)
        elif not any(name.startswith(p) for p in ("u_req_", "u_app_", "y_")):
            out[name] = np.array([np.nan if v is None else v for v in col], dtype=float)
    for prefix in ("u_req", "u_app", "y"):
        keys = [n for n in names if n.startswith(prefix + "_")]
        idx = [names.index(k) for k in keys]
        out[prefix] = np.array([[np.nan if r[i] is None else r[i] for i in idx] for r in rows],
                               dtype=float).reshape(len(rows), len(keys))
    return out


def read_sidecar(path) -> dict:
    """The JSON sidecar of a recording (``<path>.json``; recordings made before that name are found
    at the old ``<stem>.json``)."""
    side = sidecar_path(path)
    legacy = Path(path).with_suffix(".json")
    if not side.exists() and legacy.exists() and legacy != Path(path):
        side = legacy
    return json.loads(side.read_text())


def export_recording(path, dest=None) -> Path:
    """Make a recording self-contained: fold its WAL into the database file.

    Parameters
    ----------
    path : str or path
        The recording (its writer closed or killed).
    dest : str or path, optional
        Write a complete copy here (with its sidecar ``<dest>.json``) instead of checkpointing in place.

    Returns
    -------
    Path
        The file that now holds every committed row on its own.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    RuntimeError
        If a writer still holds the WAL (the checkpoint could not complete).
    """
    src = _check_db_path(path)
    if not src.exists():
        raise FileNotFoundError(f"path: no recording at {str(src)!r}")
    db = sqlite3.connect(str(src), isolation_level=None)
    try:
        if dest is None:
            busy, _, _ = db.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()
            if busy:
                raise RuntimeError(f"path: {src} is still being written; stop the writer first")
            db.execute("PRAGMA journal_mode=DELETE")     # no -wal file needed any more
            return src
        out = _check_db_path(dest)
        if out.exists():
            raise FileExistsError(f"dest: {out} exists")
        with atomic_path(out) as tmp:               # a kill mid-copy leaves no partial recording at dest
            copy = sqlite3.connect(str(tmp))
            try:
                db.backup(copy)
                copy.execute("PRAGMA journal_mode=DELETE")
            finally:
                copy.close()
        if sidecar_path(src).exists() or src.with_suffix(".json").exists():
            write_text(sidecar_path(out), json.dumps(read_sidecar(src), indent=1))
        return out
    finally:
        db.close()


def to_trajectories(path, min_length: int = 2, split_on_faults: bool = True) -> list[Trajectory]:
    """Turn a recording into trajectories for fitting, with ``u`` = the applied input.

    Rows whose measurement was missing, stale or invalid, rows whose command was not acknowledged
    or not written (so the applied input is uncertain), rows after a skipped period (the sampling
    was not uniform) and rows with non-finite values end a segment; segments shorter than
    ``min_length`` are dropped. Times are the nominal tick deadlines relative to the segment start.
    """
    min_length = check_int("min_length", min_length, 2)
    rec = read_recording(path)
    T = rec["seq"].size
    ok = np.isfinite(rec["y"]).all(axis=1) & np.isfinite(rec["u_app"]).all(axis=1)
    if split_on_faults:
        ok &= (rec["fault"].astype(np.int64) & int(_SPLIT)) == 0
    start_new = (rec["skipped"] > 0) if T else np.zeros(0, bool)
    out, seg = [], []

    def flush():
        if len(seg) >= min_length:
            i = np.array(seg)
            t = rec["deadline"][i] - rec["deadline"][i[0]]
            meta = {"source": str(path), "rows": (int(i[0]), int(i[-1]))}
            out.append(Trajectory(t, rec["y"][i], rec["u_app"][i], meta=meta))
        seg.clear()

    for k in range(T):
        if not ok[k] or start_new[k]:
            flush()
        if ok[k]:
            seg.append(k)
    flush()
    return out
