"""Trajectory files: the one reader (and writer) of CSV, SQLite recordings and NPZ.

Every command and function that takes trajectories from disk (``softkoop fit``/``evaluate``, the
distributed fit, notebooks) reads them here, by suffix:

``.csv`` (and ``.txt``)
    A header row, then one sample per row. The default naming (any column order)::

        t,y_0,y_1,u_0,u_1,u_2[,w_0..][,segment]
        0.000,0.0312,-0.0040,1.20,0.00,0.00,0
        0.083,0.0315,-0.0041,1.31,0.00,0.00,0

    ``t`` is the time (in s, or in ms with ``time_unit="ms"``), ``y_<i>`` the outputs, ``u_<i>`` the
    inputs, ``w_<i>`` the optional load, ordered by their index; ``y1, u1, w1`` (no underscore)
    are read the same way, so both older dialects (``t,u_0..,y_0..,segment`` and
    ``t,y1..,u1..,w1..``) load unchanged. Rows with the same ``segment`` value form one trajectory,
    in the order the values first appear; without a ``segment`` column the file is one trajectory
    and its times must increase (trials joined in one file are refused with the row where the time
    goes back). Other names need a column mapping, e.g. ``columns={"t": "time", "y": ["x", "z"],
    "u": ["p1", "p2", "p3"]}`` (columns it does not name are then ignored); ``delimiter`` sets the
    separator.
``.npz``
    Arrays ``t (T,)``, ``y (T, n)``, ``u (T, m)`` and optionally ``w (T, p)``: one trajectory.
``.sqlite``, ``.sqlite3``, ``.db``
    A hardware recording (:func:`softkoop.hardware.recording.to_trajectories`: ``u`` is the applied
    input, segments split at faults; times in s).

Every problem with a file (missing, not a regular file, unreadable, truncated, a foreign database,
a missing or unknown column, a bad number, time going back) raises :class:`TrajectoryFileError`, a
``ValueError`` naming the file and, where there is one, the row (the line number, header = 1) and
the column.
"""
from __future__ import annotations

import csv
import hashlib
import io
import os
import re
import sqlite3
import stat
import threading
import zipfile
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from .._io import atomic_write
from .trajectory import Trajectory

__all__ = ["TrajectoryFileError", "read_trajectories", "read_trajectory_files", "read_hashed", "save_trajectory",
           "file_digest", "SUFFIXES", "TIME_UNITS"]

SUFFIXES = (".csv", ".txt", ".npz", ".sqlite", ".sqlite3", ".db")
#: Factor from a file's time unit to s.
TIME_UNITS = {"s": 1.0, "ms": 1e-3}
_SQLITE = (".sqlite", ".sqlite3", ".db")
_CHANNEL = re.compile(r"^([yuw])_?(\d+)$")
_ROLES = ("t", "y", "u", "w", "segment")
#: Serializes the parsing of ``.npz`` headers between threads: numpy parses them with
#: ``ast.literal_eval``, and CPython 3.11's AST constructor keeps its recursion depth in state shared
#: by all threads (gh-106905: ``SystemError: AST constructor recursion depth mismatch``).
_NPZ_LOCK = threading.Lock()


class TrajectoryFileError(ValueError):
    """A trajectory file that cannot be read; ``path``, ``row`` (line number) and ``column`` say where."""

    def __init__(self, path: str | os.PathLike, message: str, row: int | None = None,
                 column: str | None = None):
        self.path, self.row, self.column = str(path), row, column
        where = "".join([f", row {row}" if row is not None else "",
                         f", column {column!r}" if column is not None else ""])
        super().__init__(f"{self.path}{where}: {message}")


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _regular_file(path: str | os.PathLike) -> Path:
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise TrajectoryFileError(p, f"expected an existing trajectory file ({', '.join(SUFFIXES)}), "
                                     f"received {exc.strerror or exc}") from exc
    if not stat.S_ISREG(st.st_mode):
        raise TrajectoryFileError(p, "expected a regular file, received a folder, FIFO or device")
    if p.suffix.lower() not in SUFFIXES:
        raise TrajectoryFileError(p, f"expected a file ending in one of {', '.join(SUFFIXES)}, "
                                     f"received the suffix {p.suffix!r}")
    return p


def read_trajectories(path: str | os.PathLike, *, delimiter: str = ",",
                      columns: Mapping[str, str | Sequence[str]] | None = None,
                      time_unit: str = "s") -> list[Trajectory]:
    """The trajectories in one file (see the module docstring for the formats).

    Parameters
    ----------
    path : str or path
        A ``.csv``/``.txt``, ``.npz`` or ``.sqlite``/``.sqlite3``/``.db`` file.
    delimiter : str
        CSV field separator (one character).
    columns : mapping, optional
        CSV column mapping: roles ``"t"``, ``"segment"`` (one name each) and ``"y"``, ``"u"``,
        ``"w"`` (a name or a list of names) to header names; roles left out use the default naming.
    time_unit : {"s", "ms"}
        Unit of ``t`` in CSV and NPZ files (converted to s).

    Returns
    -------
    list of Trajectory
        With ``meta["source"]`` the file (and ``meta["segment"]`` for CSV segments).

    Raises
    ------
    TrajectoryFileError
        Naming the file, and the row and column where there is one.
    """
    return read_hashed(path, delimiter, columns, time_unit)[0]


def read_trajectory_files(paths: Iterable[str | os.PathLike], **options) -> list[Trajectory]:
    """Every trajectory of ``paths`` in order; a file with none (e.g. a recording of faults only)
    is refused. ``options`` as for :func:`read_trajectories`."""
    out: list[Trajectory] = []
    for p in paths:
        trajs = read_trajectories(p, **options)
        if not trajs:
            raise TrajectoryFileError(p, "expected at least one usable trajectory, received none "
                                         "(all rows faulty or segments too short)")
        out += trajs
    return out


def read_hashed(path: str | os.PathLike, delimiter: str = ",", columns: Mapping | None = None,
                time_unit: str = "s") -> tuple[list[Trajectory], str]:
    """``(trajectories, SHA-256 (hex) of the bytes they were parsed from)``: :func:`read_trajectories`
    for callers that must notice a file changing between two reads (the distributed fit)."""
    if time_unit not in TIME_UNITS:
        raise ValueError(f"time_unit: expected one of {sorted(TIME_UNITS)}, received {time_unit!r}")
    if not isinstance(delimiter, str) or len(delimiter) != 1 or delimiter in "\r\n\"":
        raise ValueError(f"delimiter: expected one character (not a quote or line break), received {delimiter!r}")
    p = _regular_file(path)
    suffix = p.suffix.lower()
    if suffix in _SQLITE:
        if time_unit != "s":
            raise TrajectoryFileError(p, f"time_unit={time_unit!r} applies to CSV and NPZ files; a recording "
                                         "stores its times in s (leave time_unit='s')")
        return _read_sqlite(p)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise TrajectoryFileError(p, f"cannot read the file ({exc.strerror or exc})") from exc
    digest = hashlib.sha256(raw).hexdigest()
    scale = TIME_UNITS[time_unit]
    if suffix == ".npz":
        return [_read_npz(p, raw, scale)], digest
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise TrajectoryFileError(p, f"expected UTF-8 text, received a byte 0x{raw[exc.start]:02x} at "
                                     f"offset {exc.start} (a binary file?)") from exc
    return _read_csv(p, text, delimiter, columns, scale), digest


def _read_sqlite(p: Path) -> tuple[list[Trajectory], str]:
    from ..hardware.recording import to_trajectories

    before = file_digest(p)
    try:
        trajs = to_trajectories(p)
    except sqlite3.Error as exc:
        raise TrajectoryFileError(p, f"expected a softkoop hardware recording (SQLite), received "
                                     f"{type(exc).__name__}: {exc}") from exc
    except (KeyError, IndexError) as exc:
        raise TrajectoryFileError(p, f"expected a softkoop hardware recording, received a database "
                                     f"without the column {exc}") from exc
    except (TypeError, ValueError) as exc:
        raise TrajectoryFileError(p, f"bad recording ({exc})") from exc
    if file_digest(p) != before:
        raise TrajectoryFileError(p, "the recording changed while it was read; stop its writer (or "
                                     "`softkoop export` a copy) and read again")
    return trajs, before


def _read_npz(p: Path, raw: bytes, scale: float) -> Trajectory:
    try:
        with _NPZ_LOCK, np.load(io.BytesIO(raw), allow_pickle=False) as f:
            missing = [k for k in ("t", "y", "u") if k not in f.files]
            if missing:
                raise TrajectoryFileError(p, f"expected arrays t, y, u (and optionally w), received "
                                             f"{sorted(f.files)} (missing {missing})")
            arrays = {k: f[k] for k in ("t", "y", "u", "w") if k in f.files}
    except TrajectoryFileError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise TrajectoryFileError(p, f"expected a readable .npz archive, received {type(exc).__name__}: "
                                     f"{exc} (truncated or not an .npz?)") from exc
    for k, a in arrays.items():
        if a.dtype.kind not in "fiu":
            raise TrajectoryFileError(p, f"expected real numbers, received dtype {a.dtype}", column=k)
    return _trajectory(p, arrays["t"] * scale, arrays["y"], arrays["u"], arrays.get("w"), {"source": str(p)})


def _trajectory(p: Path, t, y, u, w, meta: dict, row0: int | None = None) -> Trajectory:
    try:
        return Trajectory(t, y, u, w, meta=meta)
    except (TypeError, ValueError) as exc:
        name = str(exc).split(":", 1)[0]
        raise TrajectoryFileError(p, str(exc), row=row0, column=name if name in ("t", "y", "u", "w") else None) from exc


# -- CSV ------------------------------------------------------------------------------------------
def _roles(p: Path, header: list[str], columns: Mapping | None) -> dict[str, list[int]]:
    """Column indices of each role."""
    index = {h: i for i, h in enumerate(header)}
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise TrajectoryFileError(p, f"expected unique column names in the header, received {dup} twice",
                                  row=1, column=dup[0])
    columns = dict(columns or {})
    unknown_roles = sorted(set(columns) - set(_ROLES))
    if unknown_roles:
        raise ValueError(f"columns: expected roles among {list(_ROLES)}, received {unknown_roles}")
    roles: dict[str, list[int]] = {}
    for role, names in columns.items():
        names = [names] if isinstance(names, str) else list(names)
        if role in ("t", "segment") and len(names) != 1:
            raise ValueError(f"columns[{role!r}]: expected one column name, received {names}")
        for nm in names:
            if nm not in index:
                raise TrajectoryFileError(p, f"expected the column {nm!r} (columns[{role!r}]) in the header, "
                                             f"received {header}", row=1, column=nm)
        roles[role] = [index[nm] for nm in names]
    found: dict[str, list[tuple[int, int]]] = {"y": [], "u": [], "w": []}
    for i, h in enumerate(header):
        if any(i in v for v in roles.values()):
            continue
        m = _CHANNEL.match(h)
        if h in ("t", "segment") and h not in roles:
            roles[h] = [i]
        elif m and m.group(1) not in columns:
            found[m.group(1)].append((int(m.group(2)), i))
        elif not columns:
            raise TrajectoryFileError(
                p, "expected columns named t, y_<i>, u_<i>, w_<i> (or y<i>, u<i>, w<i>) and segment, received "
                   f"an unknown column name; pass a column mapping (columns=...) for other names", row=1, column=h)
    for role, cols in found.items():
        idx = [k for k, _ in cols]
        if len(set(idx)) != len(idx):
            raise TrajectoryFileError(p, f"expected each {role} index once, received {[header[i] for _, i in cols]}",
                                      row=1, column=role)
        if role not in roles and cols:
            roles[role] = [i for _, i in sorted(cols)]
    for role in ("t", "y", "u"):
        if not roles.get(role):
            raise TrajectoryFileError(p, f"expected a column for {role!r} ({'t' if role == 't' else role + '_0, ...'} "
                                         f"or columns={{{role!r}: ...}}), received the header {header}", row=1)
    return roles


def _read_csv(p: Path, text: str, delimiter: str, columns: Mapping | None, scale: float) -> list[Trajectory]:
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
    try:
        header = next(reader, None)
        if header is None:
            raise TrajectoryFileError(p, "expected a header row, received an empty file", row=1)
        header = [h.strip() for h in header]
        roles = _roles(p, header, columns)
        rows, lines = [], []
        for r in reader:
            if not r or all(not c.strip() for c in r):
                continue                           # blank lines (e.g. a trailing one) carry no sample
            if len(r) != len(header):
                raise TrajectoryFileError(p, f"expected {len(header)} fields like the header (delimiter "
                                             f"{delimiter!r}), received {len(r)}", row=reader.line_num)
            rows.append(r)
            lines.append(reader.line_num)
    except csv.Error as exc:
        raise TrajectoryFileError(p, f"malformed CSV ({exc})", row=reader.line_num) from exc
    if not rows:
        raise TrajectoryFileError(p, "expected at least one data row after the header, received none", row=2)
    used = sorted({i for v in roles.values() for i in v} - set(roles.get("segment", [])))
    data = np.empty((len(rows), len(header)))
    for i in used:
        col = [r[i] for r in rows]
        try:
            data[:, i] = np.array(col, dtype=float)
        except ValueError:
            k = next(k for k, c in enumerate(col) if not _is_float(c))
            raise TrajectoryFileError(p, f"expected a number, received {col[k]!r}", row=lines[k],
                                      column=header[i]) from None
        bad = np.flatnonzero(~np.isfinite(data[:, i]))
        if bad.size:
            raise TrajectoryFileError(p, f"expected a finite number, received {rows[bad[0]][i]!r}",
                                      row=lines[bad[0]], column=header[i])
    lines = np.asarray(lines)
    seg_col = roles.get("segment")
    seg = [r[seg_col[0]].strip() for r in rows] if seg_col else ["0"] * len(rows)
    groups: dict[str, list[int]] = {}
    for k, s in enumerate(seg):
        groups.setdefault(s, []).append(k)
    out = []
    t_all = data[:, roles["t"][0]] * scale
    for s, idx in groups.items():
        idx = np.asarray(idx)
        t = t_all[idx]
        back = np.flatnonzero(np.diff(t) <= 0)
        if back.size:
            k = back[0]
            hint = ("trials joined in one file? add a 'segment' column with one value per trial, or split "
                    "the file" if not seg_col else f"within segment {s!r}: sort its rows by time")
            raise TrajectoryFileError(p, f"expected increasing times, received t = {t[k]:g} s at row "
                                         f"{lines[idx[k]]} and then {t[k + 1]:g} s; {hint}",
                                      row=int(lines[idx[k + 1]]), column=header[roles["t"][0]])
        pick = lambda role: data[np.ix_(idx, roles[role])] if roles.get(role) else None  # noqa: E731
        meta = {"source": str(p), "segment": _segment_value(s)} if seg_col else {"source": str(p)}
        out.append(_trajectory(p, t, pick("y"), pick("u"), pick("w"), meta, int(lines[idx[0]])))
    return out


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _segment_value(s: str) -> float | str:
    try:
        return float(s)
    except ValueError:
        return s


# -- writing ----------------------------------------------------------------------------------------
def save_trajectory(path: str | os.PathLike, traj: Trajectory | Sequence[Trajectory]) -> Path:
    """Write trajectories to ``path``, atomically: ``.npz`` (one trajectory: arrays ``t``, ``y``,
    ``u`` and ``w`` if present) or ``.csv`` (the default naming, with a ``segment`` column numbering
    the trajectories). :func:`read_trajectories` reads either back."""
    path = Path(path)
    trajs = [traj] if isinstance(traj, Trajectory) else list(traj)
    if not trajs or not all(isinstance(t, Trajectory) for t in trajs):
        raise TypeError(f"traj: expected a Trajectory or a list of them, received {type(traj).__name__}")
    if path.suffix == ".npz":
        if len(trajs) != 1:
            raise ValueError(f"traj: an .npz file holds one trajectory, received {len(trajs)}")
        tr = trajs[0]
        arrays = {"t": tr.t, "y": tr.y, "u": tr.u, **({"w": tr.w} if tr.w is not None else {})}
        with atomic_write(path) as fh:
            np.savez(fh, **arrays)
        return path
    if path.suffix != ".csv":
        raise ValueError(f"path: expected a .npz or .csv file name, received {str(path)!r}")
    t0 = trajs[0]
    shapes = {(t.n_outputs, t.n_inputs, None if t.w is None else t.w.shape[1]) for t in trajs}
    if len(shapes) != 1:
        raise ValueError(f"traj: expected the same n, m and load width in every trajectory, received {sorted(shapes, key=str)}")
    names = (["t"] + [f"y_{j}" for j in range(t0.n_outputs)] + [f"u_{i}" for i in range(t0.n_inputs)]
             + ([f"w_{i}" for i in range(t0.w.shape[1])] if t0.w is not None else []) + ["segment"])
    with atomic_write(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(names)
        for s, tr in enumerate(trajs):
            block = np.column_stack([tr.t, tr.y, tr.u] + ([tr.w] if tr.w is not None else []))
            w.writerows([*map(repr, map(float, row)), s] for row in block)
    return path
