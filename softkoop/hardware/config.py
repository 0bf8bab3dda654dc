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
           "loop_settings", "check_section", "check_output", "load_reference", "check_rig_values", "check_ticks",
           "set_key", "MAX_DURATION", "MAX_HORIZON", "MAX_TICKS", "MAX_CHANNELS", "MAX_OUTPUTS", "MAX_DEPTH", "MAX_CONFIG_BYTES",
           "SECTIONS"]

#: longest run a configuration may ask for, s (about 116 days)
MAX_DURATION = 1e7
#: most loop ticks one run may ask for (``duration x rate``; 10^7 ticks are 9.6 days at 12 Hz)
MAX_TICKS = 10_000_000
#: most pressure channels (the wire protocol's limit) and most measured outputs of a rig
MAX_CHANNELS, MAX_OUTPUTS = 32, 1000
#: longest prediction horizon a configuration may ask for, samples (the condensed QP grows with its square)
MAX_HORIZON = 1000
#: deepest nesting of tables and arrays in a configuration, and its largest size in bytes
MAX_DEPTH, MAX_CONFIG_BYTES = 16, 1_000_000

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


def _depth(value, key: str, level: int = 1) -> None:
    if level > MAX_DEPTH:
        raise ConfigError(f"{key}: expected tables and arrays nested at most {MAX_DEPTH} deep, received deeper")
    if isinstance(value, dict):
        for k, v in value.items():
            _depth(v, f"{key}.{k}" if key != "config" else str(k), level + 1)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _depth(v, f"{key}[{i}]", level + 1)


def load_config(path) -> dict:
    """Parse a TOML configuration file (a missing, oversized or deeply nested file or bad TOML is a
    :class:`ConfigError` naming the file)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config: expected a TOML file, received {str(p)!r} (no such file)")
    try:
        size = p.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(f"config: expected a TOML file of at most {MAX_CONFIG_BYTES} bytes, received "
                              f"{str(p)!r} of {size} bytes")
        text = p.read_bytes().decode("utf-8")
        config = tomllib.loads(text)
    except ConfigError:
        raise
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config: {str(p)!r} is not valid TOML: {exc}") from exc
    except RecursionError:
        raise ConfigError(f"config: {str(p)!r} nests tables or arrays deeper than {MAX_DEPTH} levels") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config: cannot read {str(p)!r}: {exc}") from exc
    _depth(config, "config")
    return config


def set_key(config: dict, assignment: str) -> None:
    """Apply one ``--set section.key=value`` to ``config``: the value is parsed as a TOML value
    (``10``, ``1e-3``, ``true``, ``[1, 2]``, ``{ running = 10 }``, ``"text"``), or taken as text
    when it is not one (``run.controller=K-BMPC``)."""
    key, eq, raw = str(assignment).partition("=")
    parts = key.strip().split(".")
    if not eq or len(parts) < 2 or not all(p.strip() for p in parts):
        raise ConfigError(f"--set: expected section.key=value (e.g. run.horizon=12), received {assignment!r}")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        value = raw.strip()
    _depth(value, f"--set {key}", len(parts))
    table = config
    for i, part in enumerate(parts[:-1]):
        table = table.setdefault(part.strip(), {})
        if not isinstance(table, dict):
            raise ConfigError(f"--set: {'.'.join(parts[:i + 1])} is not a table in the configuration, "
                              f"received {table!r}")
    table[parts[-1].strip()] = value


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
        elif name == "horizon":
            kwargs[name] = _value(key, "horizon", value)
        elif isinstance(default, int):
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
        v = integer(key, value, 1)
        if v > MAX_HORIZON:
            raise ConfigError(f"{key}: expected an integer in [1, {MAX_HORIZON}] (samples), received {value!r}")
        return v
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


def check_ticks(duration: float, rate: float) -> int:
    """Ticks of a run of ``duration`` s at ``rate`` Hz, refused above :data:`MAX_TICKS` (before any allocation)."""
    n = duration * rate
    if n > MAX_TICKS:
        raise ConfigError(f"loop.duration: expected at most {MAX_TICKS} ticks (duration x rate), received "
                          f"{duration:g} s x {rate:g} Hz = {n:.3g}")
    return max(1, int(round(n)))


#: the checks of the [rig] and [source] values the rigs pass to device classes
_RIG_VALUES = {"channels": ("int", 1, MAX_CHANNELS), "baudrate": ("int", 50, 4_000_000), "seed": ("int", 0, 2**63 - 1),
               "port": ("str",), "clock": ("choice", ("real", "fake")), "frame_rate": ("float", 0.0, 1e4),
               "full_scale_kpa": ("float", 0.0, 1e5), "v_max": ("float", 0.0, 1e3), "ack_timeout": ("float", 0.0, 60.0),
               "write_timeout": ("float", 0.0, 60.0), "plant_kwargs": ("table",), "output_kwargs": ("table",),
               "reset_kwargs": ("table",), "faults": ("table",), "kind": ("str",), "plant": ("str",),
               "output": ("str",), "natnet_version": ("version",)}
_SOURCE_VALUES = {"port": ("int", 0, 65535), "command_port": ("int", 0, 65535), "data_port": ("int", 0, 65535),
                  "n_outputs": ("int", 1, MAX_OUTPUTS), "rigid_body_id": ("int", 0, 2**31 - 1), "server": ("str",),
                  "host": ("str",), "local": ("str",), "sender": ("str",), "endpoint": ("str",),
                  "scale": ("float", 0.0, 1e6), "connect_timeout": ("float", 0.0, 600.0),
                  "keepalive": ("float", 0.0, 600.0), "max_frame_jump": ("int", 1, 2**31 - 1), "kind": ("str",)}
_FAULTS = {"delay": ("int", 0, 10_000), "dropout": ("prob",), "nan": ("prob",), "noise": ("float0", 0.0, 1e6),
           "stalled": ("bool",)}


def _checked(key: str, spec: tuple, value):
    kind = spec[0]
    if kind == "int":
        v = integer(key, value, spec[1])
        if v > spec[2]:
            raise ConfigError(f"{key}: expected an integer in [{spec[1]}, {spec[2]}], received {value!r}")
        return v
    if kind in ("float", "float0", "prob"):
        lo, hi = (0.0, 1.0) if kind == "prob" else spec[1:]
        return number(key, value, lo=lo, strict=kind == "float", hi=hi)
    if kind == "str":
        return string(key, value)
    if kind == "bool":
        return boolean(key, value)
    if kind == "table":
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, received {value!r}")
        return value
    if kind == "choice":
        if value not in spec[1]:
            raise ConfigError(f"{key}: expected one of {list(spec[1])}, received {value!r}")
        return value
    if kind == "version":
        if not isinstance(value, list) or len(value) != 2:
            raise ConfigError(f"{key}: expected [major, minor], received {value!r}")
        return [_checked(f"{key}[{i}]", ("int", 0, 99), v) for i, v in enumerate(value)]
    raise AssertionError(kind)  # pragma: no cover


def check_rig_values(config: dict) -> None:
    """Type and range of every known ``[rig]``, ``[rig.faults]`` and ``[source]`` value (ports in
    0..65535, at most :data:`MAX_CHANNELS` channels and :data:`MAX_OUTPUTS` outputs), before a
    device class sees them; unknown keys are left to :func:`softkoop.hardware.build_rig`."""
    for table, spec in (("rig", _RIG_VALUES), ("source", _SOURCE_VALUES)):
        cfg = config.get(table, {})
        if not isinstance(cfg, dict):
            raise ConfigError(f"{table}: expected a table, received {cfg!r}")
        for k, v in cfg.items():
            if k in spec:
                _checked(f"{table}.{k}", spec[k], v)
    faults = config.get("rig", {}).get("faults", {})
    unknown = sorted(set(faults) - set(_FAULTS))
    if unknown:
        raise ConfigError(f"rig.faults: unknown keys {unknown}; expected some of {sorted(_FAULTS)}")
    for k, v in faults.items():
        _checked(f"rig.faults.{k}", _FAULTS[k], v)
    src = config.get("source", {})
    if src.get("kind") in ("udp", "zmq") and "n_outputs" not in src:
        raise ConfigError(f"source.n_outputs: a {src['kind']!r} source needs the number of outputs, received none")


def check_output(key: str, path, overwrite: bool, inputs=(), suffix: str | None = None) -> Path:
    """The final path of an output, refused when it would be a mistake (before anything is written).

    Parameters
    ----------
    key : str
        The key or option named in a message (``run.output``, ``-o``).
    path : str or path
    overwrite : bool
        An existing file is replaced only with ``overwrite`` (the CLI's ``--overwrite``).
    inputs : dict, optional
        ``{key: path}`` of the command's inputs: the output may not resolve to any of them.
    suffix : str, optional
        Appended when ``path`` lacks it (``.npz`` for a model), so the check is made on the file
        that will be written.

    Raises
    ------
    ConfigError
        A ``.json`` name (a recording's sidecar), a folder, a dangling link, a missing folder, one of
        the inputs, or an existing file without ``overwrite``.
    """
    from .._io import OutputPathError, check_output_path

    if Path(path).suffix.lower() == ".json":
        raise ConfigError(f"{key}: expected a path not ending in .json (a recording's sidecar), received {str(path)!r}")
    if Path(path).is_dir():
        raise ConfigError(f"{key}: expected a file name, received the folder {str(path)!r}")
    inputs = dict(inputs)
    try:
        return check_output_path(path, overwrite=overwrite, inputs=list(inputs.values()), suffix=suffix, name=key)
    except OutputPathError as exc:
        same = [k for k, q in inputs.items() if f"which is the input {str(Path(q))!r}" in str(exc)]
        raise ConfigError(str(exc) + (f" ({same[0]})" if same else "")) from exc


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
