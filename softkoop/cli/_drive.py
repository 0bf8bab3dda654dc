"""The part of ``collect`` and ``run`` that drives a rig: the ``[loop]`` table (parsed once, before
the rig is touched), the rig, the control loop and its recording."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from ..hardware.config import ConfigError, check_rig_values, check_ticks, loop_settings
from ..hardware.settings import LoopSettings
from ._common import log

__all__ = ["LoopPlan", "loop_plan", "build", "drive", "MAX_COLUMNS"]

#: most columns of a recording's table (SQLite's default SQLITE_MAX_COLUMN)
MAX_COLUMNS = 2000


@dataclass(frozen=True)
class LoopPlan:
    """The checked ``[loop]`` table: settings, ``rate`` (Hz, or None: the plant's), ``duration`` (s)
    and the keys the table gave (they win over a rig's defaults)."""

    settings: LoopSettings
    rate: float | None
    duration: float
    given: frozenset

    def settings_for(self, rig) -> LoopSettings:
        """The settings with the rig's ``loop_defaults`` for every key the table did not give."""
        defaults = {k: v for k, v in rig.loop_defaults.items() if k not in self.given}
        return dataclasses.replace(self.settings, **defaults) if defaults else self.settings

    def rate_for(self, rig) -> float:
        """The loop rate in Hz: ``loop.rate``, or the simulated plant's ``1 / Ts`` (which a given rate must
        match within 1 %)."""
        from ..data.timing import SampleTimeError, common_sample_time

        if self.rate is None:
            if rig.plant is None:
                raise ConfigError("loop.rate: expected a rate in Hz for a hardware rig, received none")
            return 1.0 / rig.plant.Ts
        if rig.plant is not None and rig.emulator is None:     # a SimRig steps its plant once per tick
            try:
                common_sample_time((f"loop.rate = {self.rate:g} Hz", 1.0 / self.rate),
                                   (f"the plant's Ts ({type(rig.plant).__name__})", rig.plant.Ts))
            except SampleTimeError as exc:
                raise ConfigError(f"loop.rate: {exc}; leave loop.rate out on a simulated rig") from exc
        return float(self.rate)


def loop_plan(config: dict) -> LoopPlan:
    """Check ``config["loop"]`` once (a :class:`ConfigError` names the key)."""
    loop = config.get("loop", {})
    settings, rate, duration = loop_settings(loop)
    return LoopPlan(settings, rate, duration, frozenset(loop))


def build(config: dict, folder=None):
    """The rig of ``config["rig"]`` (a bad value is a :class:`ConfigError`); plug-ins from ``folder`` first."""
    from ..hardware.rigs import build_rig

    check_rig_values(config)
    try:
        return build_rig(config, folder=folder)
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from exc


def drive(config, plan: LoopPlan, rig, controller, reference, out_path, section, extra):
    """Run ``controller`` on ``rig`` for ``plan.duration`` s, recording into ``out_path``; the loop report."""
    from ..hardware import ControlLoop, Recorder

    from ..data.timing import SampleTimeError

    rate = plan.rate_for(rig)
    n_ticks = check_ticks(plan.duration, rate)
    m, n = rig.calibration.n_channels, rig.source.n_outputs
    if 12 + 2 * m + n > MAX_COLUMNS:
        raise ConfigError(f"rig: {m} channels and {n} outputs need {12 + 2 * m + n} recording columns (12 + 2 x "
                          f"channels + outputs); a recording holds at most {MAX_COLUMNS} (SQLite's limit)")
    progress = extra.pop("progress", False)
    meta = {"config": config, "calibration": rig.calibration.as_dict(), "rate": rate, **extra}
    try:
        loop = ControlLoop(rate, rig.output, rig.source, controller, None, rig.clock, reference=reference,
                           settings=plan.settings_for(rig))
    except SampleTimeError as exc:
        given = "loop.rate" if plan.rate is not None else "rig.plant's Ts (loop.rate not given)"
        raise ConfigError(f"{given}: the loop would run at {rate:g} Hz (period {1.0 / rate:.6g} s), which "
                          f"disagrees with the model by more than 1 %: {exc}") from exc
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{section}: {exc}") from exc
    with loop:                           # the devices answer first: a port that cannot be opened costs no file
        rec = Recorder(out_path, rig.calibration.n_channels, rig.source.n_outputs, meta, overwrite=True)
        loop.recorder = rec
        try:
            report = loop.run(n_ticks=n_ticks, progress=progress)
        finally:
            rec.close()
    log.info("%s: %d ticks, %d deadline misses, faults %s -> %s", report.status.value, report.ticks,
             report.deadline_misses, dict(report.faults), out_path)
    return report


def add_arguments(sub, name: str, helptext: str, example: str):
    """The subparser of ``collect`` or ``run`` with the options they share; returns it."""
    import argparse

    from ._common import EXIT_STATUS_HELP

    p = sub.add_parser(name, help=helptext, description=helptext,
                       epilog=EXIT_STATUS_HELP + "\nminimal CONFIG:\n" + example,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config", help="TOML configuration file")
    p.add_argument("--duration", type=float, help="override loop.duration (s)")
    p.add_argument("--output", help="override the recording path")
    p.add_argument("--overwrite", action="store_true", help="replace an existing recording")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (there is none unless stderr "
                                                                "is a terminal)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override any configuration key, the value read as TOML (e.g. --set run.horizon=12 "
                        "--set 'run.weights.running=50' --set run.controller=K-BMPC); repeatable")
    p.add_argument("--seed", type=int, help="seed of the random draws (collect.seed and rig.seed)")
    return p


def command(args, fn) -> int:
    """``collect`` or ``run`` (``fn``) from the command line; the exit status."""
    import signal

    import sys

    from ..hardware import HardwareFault, LoopStatus
    from ..hardware.config import load_config, set_key
    from ._common import EXIT_COMPLETED_WITH_FAULTS, EXIT_CONFIG, EXIT_FAULT, section_of, signals_as_interrupts

    try:
        from serial import SerialException
    except ImportError:                   # pragma: no cover  (pyserial is a dependency)
        SerialException = OSError
    config: dict = {}
    try:
        config = load_config(args.config)
        for assignment in args.set:          # --set first: the explicit options below win over it
            set_key(config, assignment)
        if args.seed is not None:
            if args.seed < 0:
                raise ConfigError(f"--seed: expected an integer >= 0, received {args.seed}")
            if args.command == "collect":
                section_of(config, "collect")["seed"] = args.seed
            section_of(config, "rig")["seed"] = args.seed
        if args.duration is not None:
            section_of(config, "loop")["duration"] = args.duration
        section = section_of(config, args.command)
        if args.output is not None:
            section["output"] = args.output
        if args.overwrite:
            section["overwrite"] = True
        if getattr(args, "figure", None) is not None:
            section["figure"] = args.figure
        with signals_as_interrupts():
            report = fn(config, progress=not args.no_progress and sys.stderr.isatty(),
                        folder=Path(args.config).resolve().parent, inputs={"config": args.config})
    except ConfigError as exc:
        log.error("configuration: %s", exc)
        return EXIT_CONFIG
    except SerialException as exc:
        port = config.get("rig", {}).get("port") if isinstance(config.get("rig"), dict) else None
        log.error("configuration: rig.port: cannot open the serial port %r: %s", port, exc)
        return EXIT_CONFIG
    except OverflowError as exc:
        log.error("configuration: a value is out of range for the device or the operating system: %s", exc)
        return EXIT_CONFIG
    except HardwareFault as exc:
        log.error("%s", exc)
        return EXIT_FAULT
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        log.error("interrupted (%s): the rig was put in its safe state", signal.Signals(signum).name)
        return 128 + int(signum)
    if report.status is LoopStatus.COMPLETED:
        return 0
    if report.status is LoopStatus.COMPLETED_WITH_FAULTS:
        log.warning("%s (exit status %d)", report.message, EXIT_COMPLETED_WITH_FAULTS)
        return EXIT_COMPLETED_WITH_FAULTS
    log.error("%s", report.message)
    return EXIT_FAULT
