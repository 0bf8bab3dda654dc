"""Checks of a rig configuration (the TOML of ``softkoop collect`` / ``softkoop run``) before anything starts.

Every value is checked for its type and range with a :class:`ConfigError` that names the key, what
was expected and what was received (``loop.rate: expected a finite number > 0 (Hz), received 0``),
so that a typo never becomes a ``ZeroDivisionError``, a NaN tick count, a ``'no'`` read as true or a
run in which every tick fails. Tables and keys that are not known are refused by name.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import tomllib
from pathlib import Path

import numpy as np

from .settings import LoopSettings

__all__ = ["ConfigError", "load_config", "check_tables", "number", "integer", "boolean", "string",
           "loop_settings", "check_section", "check_output", "load_reference", "MAX_DURATION", "SECTIONS"]

#: longest run a configuration may ask for, s (about 116 days)
MAX_DURATION = 1e7

#: the keys of each command's section and the check of each value
SECTIONS = {
    "collect": {"output": "path", "ramp_time": "positive", "hold_time": "hold", "stagger": "nonnegative",
                "seed": "seed", "overwrite": "bool"},
    "run": {"model": "path", "reference": "path", "output": "path", "horizon": "horizon",
            "output_selection": "selection", "weights": "weights", "controller": "controller",
            "overwrite": "bool", "settle_time": "nonnegative", "figure": "path"},
}
CONTROLLERS = ("K-MPC", "K-BMPC", "K-NMPC")
_WEIGHTS = ("running", "terminal", "input", "rate")


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the key."""


def load_config(path) -> dict:
    """Parse a TOML configuration file (a missing file or bad TOML is a :class:`ConfigError`)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config: expected a TOML file, received {str(p)!r} (no such file)")
    try:
        with open(p, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config: {str(p)!r} is not valid TOML: {exc}") from exc


def check_tables(config: dict, allowed) -> None:
    """Refuse top-level tables (or plain keys) other than ``allowed``."""
    for name, value in config.items():
        if name not in allowed:
            raise ConfigError(f"config: unknown table [{name}]; expected some of {sorted(allowed)}")
        if not isinstance(value, dict):
            raise ConfigError(f"{name}: expected a table, received {value!r}")


def number(key: str, value, *, lo: float = 0.0, strict: bool = True, hi: float = math.inf, unit: str = "") -> float:
    """A finite real number in ``(lo, hi]`` (``[lo, hi]`` when not strict); bools and text are refused."""
    rng = f"{'>' if strict else '>='} {lo:g}" + ("" if hi == math.inf else f" and <= {hi:g}")
    what = f"a finite number {rng}" + (f" ({unit})" if unit else "")
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{key}: expected {what}, received {value!r}")
    v = float(value)
    if not math.isfinite(v) or (v <= lo if strict else v < lo) or v > hi:
        raise ConfigError(f"{key}: expected {what}, received {value!r}")
    return v


def integer(key: str, value, minimum: int = 0) -> int:
    """An integer >= ``minimum`` (bools and floats are refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{key}: expected an integer >= {minimum}, received {value!r}")
    if value < minimum:
        raise ConfigError(f"{key}: expected an integer >= {minimum}, received {value!r}")
    return int(value)


def boolean(key: str, value) -> bool:
    """``true`` or ``false`` (a string such as ``'no'`` is refused, never read as true)."""
    if not isinstance(value, bool):
        raise ConfigError(f"{key}: expected true or false, received {value!r}")
    return value


def string(key: str, value) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{key}: expected a non-empty string, received {value!r}")
    return value


def loop_settings(loop: dict) -> tuple[LoopSettings, float | None, float]:
    """``(LoopSettings, rate or None, duration)`` from a ``[loop]`` table.

    ``rate`` in Hz (at most 10 kHz), ``duration`` in s (at most :data:`MAX_DURATION`, default 60),
    every other key a :class:`LoopSettings` field of the right type.
    """
    fields = {f.name: f for f in dataclasses.fields(LoopSettings)}
    unknown = sorted(set(loop) - set(fields) - {"rate", "duration"})
    if unknown:
        raise ConfigError(f"loop: unknown keys {unknown}; expected rate, duration or some of {sorted(fields)}")
    rate = None if "rate" not in loop else number("loop.rate", loop["rate"], hi=1e4, unit="Hz")
    duration = number("loop.duration", loop.get("duration", 60.0), hi=MAX_DURATION, unit="s")
    kwargs = {}
    for name, value in loop.items():
        if name in ("rate", "duration"):
            continue
        default = fields[name].default
        key = f"loop.{name}"
        if isinstance(default, bool):
            kwargs[name] = boolean(key, value)
        elif isinstance(default, int) or name == "horizon":
            kwargs[name] = integer(key, value, 1)
        else:
            kwargs[name] = number(key, value, unit="V" if name in ("max_slew", "ack_tolerance") else "periods")
    try:
        return LoopSettings(**kwargs), rate, duration
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc).replace("settings.", "loop.")) from exc


def _hold(key, value):
    if isinstance(value, (list, tuple)):
        if len(value) != 2:
            raise ConfigError(f"{key}: expected a number or [min, max] in s, received {value!r}")
        lo, hi = (number(f"{key}[{i}]", v, strict=False, hi=MAX_DURATION, unit="s") for i, v in enumerate(value))
        if hi < lo:
            raise ConfigError(f"{key}: expected min <= max, received {value!r}")
        return [lo, hi]
    return number(key, value, strict=False, hi=MAX_DURATION, unit="s")


def _value(key: str, kind: str, value):
    if kind == "path":
        return string(key, value)
    if kind == "positive":
        return number(key, value, hi=MAX_DURATION, unit="s")
    if kind == "nonnegative":
        return number(key, value, strict=False, hi=MAX_DURATION, unit="s")
    if kind == "hold":
        return _hold(key, value)
    if kind == "seed":
        return integer(key, value, 0)
    if kind == "horizon":
        return integer(key, value, 1)
    if kind == "bool":
        return boolean(key, value)
    if kind == "selection":
        if not isinstance(value, list) or not value:
            raise ConfigError(f"{key}: expected a non-empty list of output indices, received {value!r}")
        return [integer(f"{key}[{i}]", v, 0) for i, v in enumerate(value)]
    if kind == "controller":
        if value not in CONTROLLERS:
            raise ConfigError(f"{key}: expected one of {list(CONTROLLERS)}, received {value!r}")
        return value
    if kind == "weights":
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table with keys {list(_WEIGHTS)}, received {value!r}")
        bad = sorted(set(value) - set(_WEIGHTS))
        if bad:
            raise ConfigError(f"{key}: unknown keys {bad}; expected some of {list(_WEIGHTS)}")
        out = {}
        for w, v in value.items():
            arr = np.atleast_1d(np.asarray(v))
            if arr.dtype.kind not in "iuf" or not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ConfigError(f"{key}.{w}: expected finite numbers >= 0, received {v!r}")
            out[w] = v
        return out
    raise AssertionError(kind)  # pragma: no cover  (SECTIONS names only the kinds above)


def check_section(name: str, section: dict, required=()) -> dict:
    """Check the ``[collect]`` or ``[run]`` table against :data:`SECTIONS`; returns the checked copy."""
    spec = SECTIONS[name]
    unknown = sorted(set(section) - set(spec))
    if unknown:
        raise ConfigError(f"{name}: unknown keys {unknown}; expected some of {sorted(spec)}")
    for key in required:
        if key not in section:
            raise ConfigError(f"{name}.{key}: required, received none")
    return {k: _value(f"{name}.{k}", spec[k], v) for k, v in section.items()}


def check_output(key: str, path, overwrite: bool) -> Path:
    """Refuse an existing recording unless ``overwrite`` (the CLI's ``--overwrite``) is set."""
    p = Path(path)
    if p.suffix.lower() == ".json":
        raise ConfigError(f"{key}: expected a database path not ending in .json (the sidecar's name), "
                          f"received {str(p)!r}")
    if p.exists() and not overwrite:
        raise ConfigError(f"{key}: {str(p)!r} exists; use --overwrite to replace it")
    return p


def load_reference(key: str, path, width: int | None = None) -> np.ndarray:
    """A reference ``(K, width)`` from ``.npy`` or ``.csv``: non-empty, finite, of the tracked width."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{key}: expected a .npy or .csv file, received {str(p)!r} (no such file)")
    try:
        ref = np.load(p, allow_pickle=False) if p.suffix == ".npy" else np.loadtxt(p, delimiter=",", ndmin=2)
    except Exception as exc:
        raise ConfigError(f"{key}: cannot read {str(p)!r}: {exc}") from exc
    ref = np.asarray(ref)
    if ref.dtype.kind not in "iuf":
        raise ConfigError(f"{key}: expected real numbers, received dtype {ref.dtype}")
    if ref.size == 0:
        raise ConfigError(f"{key}: expected at least one row, received an empty array of shape {ref.shape}")
    ref = ref.astype(float).reshape(ref.shape[0], -1)
    bad = int(np.size(ref) - np.count_nonzero(np.isfinite(ref)))
    if bad:
        raise ConfigError(f"{key}: expected finite values, received {bad} NaN or infinite entries of {ref.size}")
    if width is not None and ref.shape[1] != width:
        raise ConfigError(f"{key}: expected {width} columns (the tracked outputs), received {ref.shape[1]}")
    return ref
