"""Build a rig (pressure output + pose source + clock) from a configuration dictionary (a TOML table).

Three kinds of rig::

    [rig]
    kind = "sim"         # a softkoop.systems plant behind SimRig; clock = "fake" runs as fast as it can
    kind = "emulated"    # the same plant behind the real transports: FakeFirmware on a pty + a fake
                         # NatNet server fed by a PlantEmulator thread (a dress rehearsal, real time)
    kind = "hardware"    # SerialRegulator on `port` + a NatNet or UDP pose source

Keys (all optional except where a kind needs them): ``plant`` (a class name of
:mod:`softkoop.systems`, an installed ``softkoop.plants`` plug-in, or ``"module:Class"`` of your own,
importable from the configuration file's folder: :mod:`softkoop.hardware.plugins`), ``plant_kwargs`` (table),
``output`` and ``output_kwargs`` (hardware: a custom :class:`PressureOutput` as ``"module:Class"``, called
with ``calibration=`` and the table), ``channels``, ``full_scale_kpa`` (140 kPa at the device's
full-scale command; at ``v_max`` on a sim rig or a custom output), ``v_max`` (10: the host's limit, V),
``full_scale`` (hardware only: the device's volts at 65535 counts, 10 unless its firmware documents
another; ``v_max`` above it is refused), ``port`` (a device path; pyserial URLs only with
``allow_url = true``), ``baudrate``, ``ack_timeout`` (s; 0.02
on hardware, 0.05 emulated), ``write_timeout`` (s; 0.05 on hardware, 0.5 emulated), ``clock``
("real" or "fake", sim only), ``frame_rate`` (emulated, default 120), ``natnet_version`` (emulated,
e.g. [4, 1]), ``faults`` (table of :class:`FaultSpec` fields, sim only), ``seed`` (sim),
``reset_kwargs`` (table), and a ``[source]`` table for hardware: ``kind = "natnet"`` (``server``,
``command_port``, ``data_port``,
``rigid_body_id``, ``components``, ``scale``, ``workspace``, ``max_frame_jump``) or ``kind = "udp"``
(``port``, ``n_outputs``, ``sender``, ``workspace``) or ``kind = "zmq"`` (``endpoint``,
``n_outputs``) or ``kind = "module:Class"`` (a custom :class:`PoseSource`, called with ``clock=`` and
the table's other keys). Unknown keys are refused by name; a plant is checked against
:class:`softkoop.systems.Plant` and a calibration against the protocol (at most 32 channels, limits
within the DAC range) before anything is started.
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass, field

import numpy as np

from .._validation import check_int, check_positive
from ..systems.base import check_plant
from .clock import FakeClock, MonotonicClock
from .config import ConfigError, boolean, number, string
from .fake_firmware import FakeFirmware
from .fake_natnet import FakeNatNetServer
from .interfaces import PressureCalibration
from .locks import acquire_port_lock, release
from .natnet_source import NatNetSource
from .plugins import OUTPUT_MEMBERS, SOURCE_MEMBERS, builtin_plants, instantiate, resolve_class
from .serial_regulator import SerialRegulator, check_encodable
from .simrig import FaultSpec, PlantEmulator, SimRig
from .udp_source import UdpPoseSource, ZmqPoseSource
from .wire import FULL_SCALE

__all__ = ["Rig", "build_plant", "build_rig", "RIG_KEYS", "SOURCE_KEYS", "EMULATED_FRAME_RATE",
           "EMULATED_LOOP_DEFAULTS"]

RIG_KEYS = {"kind", "plant", "plant_kwargs", "output", "output_kwargs", "channels", "full_scale_kpa", "v_max",
            "port", "baudrate", "clock", "frame_rate", "natnet_version", "faults", "seed", "reset_kwargs",
            "ack_timeout", "write_timeout", "full_scale", "allow_url"}
SOURCE_KEYS = {"natnet": {"kind", "server", "command_port", "data_port", "rigid_body_id", "components", "scale",
                          "local", "connect_timeout", "keepalive", "workspace", "max_frame_jump"},
               "udp": {"kind", "port", "host", "n_outputs", "sender", "workspace", "max_frame_jump"},
               "zmq": {"kind", "endpoint", "n_outputs", "workspace", "max_frame_jump"}}


def _check_keys(table: str, cfg: dict, known: set) -> None:
    unknown = sorted(set(cfg) - known)
    if unknown:
        raise ValueError(f"{table}: unknown keys {unknown}; expected some of {sorted(known)}")


#: frames per second of the emulated tracker unless ``rig.frame_rate`` is given (a Motive-like rate,
#: several frames per loop period, so that one late frame does not make the measurement stale)
EMULATED_FRAME_RATE = 120.0
#: ``[loop]`` defaults of an emulated rig: the emulator, the fake firmware, the fake NatNet server and
#: the loop share the host's cores in real time, so on a loaded 2-core machine their wake-ups are late
#: by tens of ms; these limits ride that out (a table's own values win)
EMULATED_LOOP_DEFAULTS = {"max_age": 4.0, "max_consecutive_misses": 10, "heartbeat_timeout": 10.0,
                          "max_consecutive_errors": 5, "max_missing_acks": 10}


@dataclass
class Rig:
    """What :func:`build_rig` returns; use it as a context manager to stop emulators afterwards.

    ``loop_defaults`` are :class:`~softkoop.hardware.LoopSettings` values this kind of rig needs
    (the CLI puts the ``[loop]`` table over them).
    """

    output: object
    source: object
    clock: object
    calibration: PressureCalibration
    plant: object | None = None
    emulator: PlantEmulator | None = None
    firmware: FakeFirmware | None = None
    server: FakeNatNetServer | None = None
    loop_defaults: dict = field(default_factory=dict)
    _stack: contextlib.ExitStack = field(default_factory=contextlib.ExitStack, repr=False)

    def close(self) -> None:
        """Stop what :func:`build_rig` started (emulator, fake server, fake firmware), in reverse order.

        Does not close ``output`` or ``source`` (call their ``close()`` yourself). Idempotent.
        """
        self._stack.close()

    def __enter__(self) -> "Rig":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def build_plant(name: str, kwargs: dict | None = None, folder=None):
    """An instance of the plant class ``name`` (see :func:`~softkoop.hardware.plugins.resolve_class`)
    built with ``kwargs``, checked against :class:`softkoop.systems.Plant`."""
    from .config import MAX_OUTPUTS

    cls = resolve_class("rig.plant", name, builtins=builtin_plants(), folder=folder)
    if kwargs is not None and not isinstance(kwargs, dict):
        raise ValueError(f"rig.plant_kwargs: expected a table, received {kwargs!r}")
    if cls is builtin_plants().get("FirstOrderLag") and "n_channels" in (kwargs or {}):
        check_int("rig.plant_kwargs.n_channels", kwargs["n_channels"], 1)        # sized before it allocates
        if kwargs["n_channels"] > MAX_OUTPUTS:
            raise ValueError(f"rig.plant_kwargs.n_channels: expected at most {MAX_OUTPUTS}, received {kwargs['n_channels']!r}")
    try:
        plant = cls(**(kwargs or {}))
    except Exception as exc:              # a built-in's TypeError or a user class's own error
        raise ValueError(f"rig.plant_kwargs: {name} refused {kwargs or {}!r}: {type(exc).__name__}: {exc}") from exc
    try:
        plant = check_plant(plant, f"rig.plant ({name})")
    except TypeError as exc:
        raise ValueError(str(exc)) from exc
    check_positive(f"rig.plant ({name}).Ts", plant.Ts)
    for attr in ("n_inputs", "n_outputs"):
        if check_int(f"rig.plant ({name}).{attr}", getattr(plant, attr), 1) > MAX_OUTPUTS:
            raise ValueError(f"rig.plant ({name}).{attr}: expected at most {MAX_OUTPUTS}, received {getattr(plant, attr)}")
    return plant


def _custom_source(src_cfg: dict, clock, folder):
    """A ``[source]`` of ``kind = "module:Class"`` (or an installed ``softkoop.sources`` plug-in)."""
    cls = resolve_class("source.kind", src_cfg.pop("kind"), builtins=dict.fromkeys(SOURCE_KEYS), folder=folder)
    return instantiate("source.kind", cls, src_cfg, SOURCE_MEMBERS, "softkoop.hardware.PoseSource", clock=clock)


def _custom(config: dict, cfg: dict, clock, folder) -> Rig:
    """A hardware rig whose output is ``rig.output = "module:Class"`` (called with ``calibration=``)."""
    for key in ("port", "baudrate", "ack_timeout", "write_timeout"):
        if key in cfg:
            raise ValueError(f"rig.{key}: belongs to the built-in serial regulator, not to rig.output = "
                             f"{cfg['output']!r} (give it in rig.output_kwargs)")
    cal = _calibration(cfg, cfg.get("channels", 3))
    cls = resolve_class("rig.output", cfg["output"], folder=folder)
    out = instantiate("rig.output", cls, cfg.get("output_kwargs"), OUTPUT_MEMBERS,
                      "softkoop.hardware.PressureOutput", calibration=cal)
    return Rig(out, _source(config, clock, folder), clock, cal)


def _source(config: dict, clock, folder):
    """The pose source of ``config["source"]`` (NatNet unless ``kind`` says otherwise)."""
    src_cfg = dict(config.get("source", {}))
    skind = src_cfg.get("kind", "natnet")
    if skind not in SOURCE_KEYS:
        return _custom_source(src_cfg, clock, folder)
    _check_keys("source", src_cfg, SOURCE_KEYS[skind])
    src_cfg.pop("kind", None)
    if skind == "natnet":
        return NatNetSource(clock=clock, **src_cfg)
    if skind == "udp":
        return UdpPoseSource(int(src_cfg.pop("n_outputs")), clock=clock, **src_cfg)
    return ZmqPoseSource(int(src_cfg.pop("n_outputs")), clock=clock, **src_cfg)


def _calibration(cfg: dict, m: int, plant=None, span: float | None = None) -> PressureCalibration:
    """Enfield channels from the config; a simulated plant's ``u_bounds`` unless ``v_max`` is given.

    ``full_scale_kpa`` is the regulators' pressure at a command of ``span`` V (the device's full
    scale on emulated and hardware rigs), so that a lower host limit ``v_max`` lowers the limit, not
    the kPa per volt; a sim rig has no device and maps ``v_max`` to ``full_scale_kpa``.
    """
    m = check_int("rig.channels", cfg.get("channels", m), 1)
    full = check_positive("rig.full_scale_kpa", cfg.get("full_scale_kpa", 140.0))
    v_max = check_positive("rig.v_max", cfg.get("v_max", 10.0))
    per_volt = full / (v_max if span is None else span)
    if plant is not None and "v_max" not in cfg:
        lo, hi = (np.asarray(b, float) for b in plant.u_bounds)
        return PressureCalibration(lo, hi, np.full(lo.size, per_volt))
    return PressureCalibration(np.zeros(m), np.full(m, v_max), np.full(m, per_volt))


def _device_scale(cfg: dict, kind: str) -> float:
    """The device's full scale (V at 65535 counts), with the host's ``v_max`` checked to stay within it."""
    full = FULL_SCALE
    if "full_scale" in cfg:
        if kind != "hardware":
            raise ConfigError(f"rig.full_scale: only a 'hardware' rig's firmware may have another scale (the "
                              f"fake firmware uses the protocol's {FULL_SCALE:g} V), received {cfg['full_scale']!r}")
        full = number("rig.full_scale", cfg["full_scale"], unit="V")
    if "v_max" in cfg and number("rig.v_max", cfg["v_max"], unit="V") > full:
        raise ConfigError(f"rig.v_max: expected at most the device's full scale {full:g} V (rig.full_scale), "
                          f"received {cfg['v_max']!r}")
    return full


def build_rig(config: dict, plant=None, folder=None) -> Rig:
    """Build the rig described by ``config["rig"]`` (and ``config["source"]``); see the module docstring.

    Parameters
    ----------
    config : dict
        The parsed TOML configuration.
    plant : Plant, optional
        Use this plant instead of ``rig.plant`` (sim and emulated kinds).
    folder : path, optional
        The configuration file's folder: ``"module:Class"`` values are imported from it first.
    """
    cfg = dict(config.get("rig", {}))
    _check_keys("rig", cfg, RIG_KEYS)
    kind = cfg.get("kind", "sim")
    if kind in ("sim", "emulated") and plant is None:
        if "plant" not in cfg:
            raise ValueError(f"rig.plant: a {kind!r} rig needs a plant class name, received none")
        plant = build_plant(cfg["plant"], cfg.get("plant_kwargs"), folder)
    elif plant is not None:
        check_plant(plant)
    if kind == "sim":
        clock = FakeClock() if cfg.get("clock", "real") == "fake" else MonotonicClock()
        cal = _calibration(cfg, plant.n_inputs, plant)
        sim = SimRig(plant, clock, cal, FaultSpec(**cfg.get("faults", {})), seed=int(cfg.get("seed", 0)))
        # under a fake clock a controller thread's real-time budget measures the host's load, not the loop
        defaults = {"threaded_controller": False} if isinstance(clock, FakeClock) else {}
        return Rig(sim.output, sim.source, clock, cal, plant, loop_defaults=defaults)
    clock = MonotonicClock()
    if kind == "emulated":
        full = _device_scale(cfg, kind)
        cal = check_encodable(_calibration(cfg, plant.n_inputs, plant, full), full)
        rig = Rig(None, None, clock, cal, plant, loop_defaults=dict(EMULATED_LOOP_DEFAULTS))
        rig.firmware = rig._stack.enter_context(FakeFirmware(cal.n_channels))
        rig.server = rig._stack.enter_context(FakeNatNetServer(tuple(cfg.get("natnet_version", (4, 1)))))
        frame_rate = check_positive("rig.frame_rate", cfg.get("frame_rate", EMULATED_FRAME_RATE))
        rig.emulator = PlantEmulator(plant, rig.firmware, rig.server, frame_rate=frame_rate)
        rig._stack.enter_context(rig.emulator.start(**cfg.get("reset_kwargs", {})))
        rig.output = SerialRegulator(rig.firmware.port, cal, full_scale=rig.firmware.full_scale,
                                     ack_timeout=check_positive("rig.ack_timeout", cfg.get("ack_timeout", 0.05)),
                                     write_timeout=check_positive("rig.write_timeout",
                                                                  cfg.get("write_timeout", 0.5)))
        n = min(3, plant.n_outputs)
        rig.source = NatNetSource(command_port=rig.server.command_port, components=tuple(range(n)), clock=clock)
        return rig
    if kind == "hardware":
        if "output" in cfg:                  # a custom output driver: no serial port, its own DAC range
            return _custom(config, cfg, clock, folder)
        if "port" not in cfg:
            raise ValueError("rig.port: a 'hardware' rig needs the regulator's serial port, received none")
        full = _device_scale(cfg, kind)
        cal = check_encodable(_calibration(cfg, cfg.get("channels", 3), span=full), full)
        port, allow_url = string("rig.port", cfg["port"]), boolean("rig.allow_url", cfg.get("allow_url", False))
        if "://" in port and not allow_url:
            raise ConfigError(f"rig.port: expected a serial device path (e.g. /dev/ttyACM0), received the URL "
                              f"{port!r}; set rig.allow_url = true to use pyserial URLs")
        out = SerialRegulator(port, cal, baudrate=int(cfg.get("baudrate", 115200)),
                              ack_timeout=check_positive("rig.ack_timeout", cfg.get("ack_timeout", 0.02)),
                              write_timeout=check_positive("rig.write_timeout", cfg.get("write_timeout", 0.05)),
                              full_scale=full, allow_url=allow_url)
        if "://" not in port:           # a port another owner holds is refused now, before any output is touched
            release(acquire_port_lock(port))
        return Rig(out, _source(config, clock, folder), clock, cal)
    raise ValueError(f"rig.kind: expected 'sim', 'emulated' or 'hardware', received {kind!r}")
