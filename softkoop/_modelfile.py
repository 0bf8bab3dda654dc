"""The model file on disk, read without trusting it (used by :func:`softkoop._model.load_model`).

A model file is a zip archive (``.npz``) of ``.npy`` members: ``meta`` (a JSON header string) and
plain float/int/bool arrays. Before a single array is allocated, :class:`ModelArchive` checks

- the path is a regular file (a FIFO or a device is refused at once, never opened for a blocking read);
- the archive: at most :data:`MAX_MEMBERS` members, each a regular member (no symbolic link, folder
  or encryption) named ``<identifier>.npy``, stored or deflated, no name twice;
- every member's ``.npy`` header: a plain numeric, bool (or, for ``meta``, string) dtype, never an
  object dtype (which would need pickle), and a declared shape whose byte count equals the bytes
  the member holds (a header asking for 298 GiB in a member of a few bytes is refused);
- the total declared bytes against ``max_bytes`` (:data:`MAX_MODEL_BYTES`, 1 GiB by default).

The class is found without import side effects: the header names its module (``"module"``) and
class, and only the modules of :data:`MODEL_MODULES` are imported. :func:`arrays_digest` is the
SHA-256 of the arrays that the header stores (``"arrays_sha256"``) to catch edits and corruption.
"""
from __future__ import annotations

import hashlib
import importlib
import io
import json
import math
import os
import re
import stat
import zipfile
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

__all__ = ["ModelFileError", "ModelArchive", "arrays_digest", "resolve_class", "MODEL_MODULES", "MAX_MODEL_BYTES",
           "MAX_MEMBERS", "MAX_RANGE", "read_header", "file_array", "FILE_FORMAT", "FILE_VERSION"]

FILE_FORMAT = "softkoop-model"
#: 3: the header names the class's module and holds the arrays' SHA-256; version 2 files still load.
FILE_VERSION = 3
_READABLE_VERSIONS = (2, 3)
#: Modules whose public classes may be named by a model file (imported on demand by ``load_model``).
MODEL_MODULES = ("softkoop.koopman.lifted", "softkoop.koopman.nonlinear", "softkoop.loads.models")
#: Default limit of the arrays in one model file (the thesis's largest basis, 1,008 functions, needs 8 MB).
MAX_MODEL_BYTES = 1 << 30
#: Largest magnitude of a saved training range (SI units); beyond it the extrapolation guard means nothing.
MAX_RANGE = 1e12
#: Most members a model file may have (the largest class has 7).
MAX_MEMBERS = 64
_MAX_META_BYTES = 16 << 20
_MAX_NDIM = 8
_NAME = re.compile(r"^([A-Za-z_][A-Za-z0-9_]{0,63})\.npy$")
#: Parsing untrusted bytes can fail in many ways (zipfile, zlib, numpy's header tokenizer raises
#: tokenize.TokenError, ...): at this boundary every failure becomes a ModelFileError.
_READ_ERRORS = (Exception,)


class ModelFileError(ValueError):
    """A model file that cannot be trusted: not a regular file, unreadable, an archive member that is
    a link, too large or inconsistent with its header, bad JSON, a missing key, a non-finite or
    wrongly shaped array, ``Ts <= 0``, ``n_delays < 0``, an unknown class, a failed checksum, a bad
    training range or a lift over the size limit."""


def _open_regular(path: Any) -> io.BufferedReader:
    """Open ``path`` for reading without blocking, and only if it is a regular file."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except (OSError, TypeError, ValueError) as exc:
        raise ModelFileError(f"path: expected a readable softkoop model .npz, received {str(path)!r} "
                             f"({getattr(exc, 'strerror', None) or exc})") from exc
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = "a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "a device or socket"
        raise ModelFileError(f"path: expected a regular file (a softkoop model .npz), received {kind}: {str(path)!r}")
    return os.fdopen(fd, "rb")


class ModelArchive(Mapping):
    """The members of a model file, checked up front (see the module docstring), read on demand.

    ``archive[key]`` reads one array (``allow_pickle=False``); :meth:`declared` gives its dtype and
    shape from the header without reading it. Use as a context manager.
    """

    def __init__(self, path: Any):
        self.path = str(path)
        self._fh = _open_regular(path)
        try:
            self._zip = zipfile.ZipFile(self._fh)
            self._infos, self._headers = {}, {}
            infos = self._zip.infolist()
            if len(infos) > MAX_MEMBERS:
                raise ModelFileError(f"path: expected at most {MAX_MEMBERS} members in a model file, received {len(infos)}")
            for info in infos:
                self._check_member(info)
        except ModelFileError:
            self.close()
            raise
        except _READ_ERRORS as exc:
            self.close()
            raise ModelFileError(f"path: expected a readable softkoop model .npz, received {self.path!r} "
                                 f"({type(exc).__name__}: {exc})") from exc
        self._cache: dict[str, np.ndarray] = {}

    def _check_member(self, info: zipfile.ZipInfo) -> None:
        name = info.filename
        if stat.S_ISLNK(info.external_attr >> 16):
            raise ModelFileError(f"{name}: expected regular zip members, received a symbolic link")
        m = _NAME.match(name)
        if m is None or info.is_dir():
            raise ModelFileError(f"{name[:80]!r}: expected members named <identifier>.npy, received this member name")
        key = m.group(1)
        if key in self._infos:
            raise ModelFileError(f"{name}: expected each member once, received it twice")
        if info.flag_bits & 0x1:
            raise ModelFileError(f"{name}: expected an unencrypted member, received an encrypted one")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise ModelFileError(f"{name}: expected a stored or deflated member, received compression "
                                 f"type {info.compress_type}")
        with self._zip.open(info) as fp:
            version = np.lib.format.read_magic(fp)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
            else:
                raise ModelFileError(f"{name}: expected an .npy header of version 1.0 or 2.0, received {version}")
            offset = fp.tell()
        allowed = "U" if key == "meta" else "fiub"
        if dtype.hasobject or dtype.kind not in allowed or dtype.fields is not None or dtype.subdtype is not None:
            raise ModelFileError(f"{key}: expected a plain {'string' if key == 'meta' else 'numeric or bool'} array, "
                                 f"received dtype {dtype} (nothing is unpickled)")
        if len(shape) > _MAX_NDIM or any(not isinstance(s, int) or s < 0 for s in shape):
            raise ModelFileError(f"{key}: expected a shape of at most {_MAX_NDIM} non-negative sizes, received {shape}")
        nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if nbytes != info.file_size - offset:
            raise ModelFileError(f"{key}: expected an .npy member whose data matches its header, received shape "
                                 f"{shape} {dtype} ({nbytes:,} bytes) in a member holding {info.file_size - offset:,}")
        if key == "meta" and (shape != () or nbytes > _MAX_META_BYTES):
            raise ModelFileError(f"meta: expected a JSON header string of at most {_MAX_META_BYTES:,} bytes, received "
                                 f"shape {shape}, {nbytes:,} bytes")
        self._infos[key], self._headers[key] = info, (dtype, shape, nbytes)

    # -- Mapping ----------------------------------------------------------------------------------
    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._infos:
            raise KeyError(key)
        if key not in self._cache:
            try:
                with self._zip.open(self._infos[key]) as fp:
                    a = np.lib.format.read_array(fp, allow_pickle=False)
            except _READ_ERRORS as exc:
                raise ModelFileError(f"{key}: expected a readable array, received {type(exc).__name__}: {exc} "
                                     "(a truncated or corrupted file?)") from exc
            self._cache[key] = a
        return self._cache[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._infos)

    def __len__(self) -> int:
        return len(self._infos)

    def declared(self, key: str) -> tuple[np.dtype, tuple]:
        """``(dtype, shape)`` of a member from its ``.npy`` header (nothing is allocated)."""
        dtype, shape, _ = self._headers[key]
        return dtype, shape

    def check_members(self, allowed: tuple[str, ...], class_name: str, max_bytes: int) -> None:
        """Refuse members outside ``allowed`` and declared arrays beyond ``max_bytes`` in total."""
        for key in self._infos:
            if key not in allowed:
                raise ModelFileError(f"{key}: expected only the members of a {class_name} file ({', '.join(allowed)}), "
                                     "received an extra member")
        sizes = {k: h[2] for k, h in self._headers.items() if k != "meta"}
        total = sum(sizes.values())
        if total > max_bytes:
            big = max(sizes, key=sizes.get)
            dtype, shape, _ = self._headers[big]
            raise ModelFileError(f"arrays: expected at most max_bytes={max_bytes:,} bytes of arrays in a model file, "
                                 f"received {total:,} (the largest, {big}, has shape {shape} {dtype}); pass "
                                 "load_model(path, max_bytes=...) to load a larger model you trust")

    def close(self) -> None:
        if getattr(self, "_zip", None) is not None:
            self._zip.close()
        self._fh.close()

    def __enter__(self) -> "ModelArchive":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def read_header(archive: "ModelArchive") -> dict:
    """The JSON header (member ``meta``) checked for format, version and the keys of that version."""
    if "meta" not in archive:
        raise ModelFileError("meta: expected a JSON header string in the model file, received none")
    try:
        meta = json.loads(str(archive["meta"]))
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"meta: expected valid JSON, received an error at character {exc.pos}: {exc.msg}") from exc
    except RecursionError as exc:
        raise ModelFileError("meta: expected a JSON header, received one nested too deeply") from exc
    if not isinstance(meta, dict):
        raise ModelFileError(f"meta: expected a JSON object, received {type(meta).__name__}")
    if meta.get("format") != FILE_FORMAT or meta.get("version") not in _READABLE_VERSIONS:
        raise ModelFileError(f"meta: expected format {FILE_FORMAT!r} version {FILE_VERSION} (or 2), received "
                             f"format {meta.get('format')!r} version {meta.get('version')!r}")
    for key in ("class", "config", "fitted") + (("module", "arrays_sha256") if meta["version"] >= 3 else ()):
        if key not in meta:
            raise ModelFileError(f"meta: expected the key {key!r}, received keys {sorted(meta)}")
    return meta


def arrays_digest(arrays: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of the arrays of a model file (every key but ``meta``, sorted): name, dtype,
    shape and the bytes in C order."""
    h = hashlib.sha256()
    for key in sorted(k for k in arrays if k != "meta"):
        a = np.ascontiguousarray(arrays[key])
        h.update(f"{key}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def resolve_class(module: Any, name: Any, base: type) -> type:
    """The model class ``name`` of ``module`` (one of :data:`MODEL_MODULES`; ``module=None``, as in
    files written before the header named it, searches them in order). Only those modules are
    imported; the class must be a public subclass of ``base`` defined there that can be loaded."""
    if not isinstance(name, str) or not name.isidentifier() or name.startswith("_"):
        raise ModelFileError(f"class: expected a saved softkoop model class, received {name!r}")
    if module is not None and module not in MODEL_MODULES:
        raise ModelFileError(f"module: expected one of {list(MODEL_MODULES)}, received {module!r}")
    for mod_name in (module,) if module is not None else MODEL_MODULES:
        try:
            mod = importlib.import_module(mod_name)
        except ImportError as exc:
            raise ModelFileError(f"module: cannot import {mod_name} for the class {name} ({exc})") from exc
        cls = mod.__dict__.get(name)
        if (isinstance(cls, type) and issubclass(cls, base) and cls.__module__ == mod_name
                and cls._from_file.__func__ is not base._from_file.__func__):
            return cls
    where = module or ", ".join(MODEL_MODULES)
    raise ModelFileError(f"class: expected a saved softkoop model class, received {name!r} (not a model class of {where})")


# -- checks of the header's values and of single arrays (used by load_model and _from_file) -----------
def file_array(arrays: Mapping, key: str, shape: Sequence[int | None], *, dtype: str = "float",
               optional: bool = False) -> np.ndarray | None:
    """``arrays[key]`` checked for a model file: real float (or bool) dtype, the given shape
    (``None`` entries free), finite. Raises :class:`ModelFileError` naming the key otherwise. With a
    :class:`~softkoop._modelfile.ModelArchive` the dtype and shape are checked on the member's header,
    before the array is read."""
    if key not in arrays:
        if optional:
            return None
        raise ModelFileError(f"{key}: expected this array in the model file, received a file without it")
    declared = arrays.declared(key) if isinstance(arrays, ModelArchive) else None
    got_dtype, got_shape = declared or (np.asarray(arrays[key]).dtype, np.shape(arrays[key]))
    kind = "b" if dtype == "bool" else "fiu"
    if got_dtype.kind not in kind:
        raise ModelFileError(f"{key}: expected a {dtype} array, received dtype {got_dtype}")
    shape = tuple(shape)
    if len(got_shape) != len(shape) or any(s is not None and s != t for s, t in zip(shape, got_shape)):
        want = "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"
        raise ModelFileError(f"{key}: expected shape {want}, received {tuple(got_shape)}")
    a = np.ascontiguousarray(arrays[key])
    if dtype != "bool":
        a = a.astype(float)
        if not np.all(np.isfinite(a)):
            raise ModelFileError(f"{key}: expected finite values, received "
                                 f"{int(a.size - np.count_nonzero(np.isfinite(a)))} NaN or infinite entries")
    return a


def _notes(notes, error) -> dict:
    """``notes_``: at most 16 text keys with text, finite-number or bool values (what ``softkoop fit``
    stores: realization, validation error, training-data hash; ``softkoop info`` prints them)."""
    ok = isinstance(notes, dict) and len(notes) <= 16 and all(
        isinstance(k, str) and len(k) <= 64 and (isinstance(v, (str, bool)) and len(str(v)) <= 256 or
                                                 isinstance(v, (int, float)) and math.isfinite(v))
        for k, v in notes.items())
    if not ok:
        raise error(f"notes: expected at most 16 short text keys with text or finite-number values, received {notes!r}"[:300])
    return dict(notes)


def _meta_number(meta: dict, key: str, kind: type, minimum: float, strict: bool) -> Any:
    v = meta.get(key)
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if kind is int:
        ok = ok and float(v).is_integer()
    if not ok or (v <= minimum if strict else v < minimum):
        rel = ">" if strict else ">="
        raise ModelFileError(f"{key}: expected a finite {kind.__name__} {rel} {minimum}, received {v!r}")
    return kind(v)


def _training_range(arrays: Mapping, key: str, width: int) -> np.ndarray | None:
    """A saved ``(2, width)`` min/max table: finite, at most :data:`MAX_RANGE` in magnitude, min <= max."""
    rng = file_array(arrays, key, (2, width), optional=True)
    if rng is None:
        return None
    if np.abs(rng).max(initial=0.0) > MAX_RANGE:
        raise ModelFileError(f"{key}: expected finite values of magnitude at most {MAX_RANGE:g}, received "
                             f"{np.abs(rng).max():.4g} (an edited range switches the extrapolation guard off)")
    bad = np.flatnonzero(rng[0] > rng[1])
    if bad.size:
        j = int(bad[0])
        raise ModelFileError(f"{key}: expected min <= max in every column, received min {rng[0, j]:g} > "
                             f"max {rng[1, j]:g} in column {j}")
    return rng
