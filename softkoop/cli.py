"""The ``softkoop`` command: data collection and model-based control on a rig, configured by TOML.

::

    softkoop collect rig.toml                 # randomized ramp-and-hold inputs (3.66, 4.14) into a recording
    softkoop run rig.toml                     # a saved Koopman model + K-MPC/K-BMPC/K-NMPC tracking a reference
    softkoop recording export rec.sqlite      # fold the WAL in: the .sqlite file alone is complete
    softkoop fit rec.sqlite --realization linear --degree 2 --delays 1 -o model.npz
    softkoop evaluate model.npz val.sqlite --train rec.sqlite --figure rollout.png

A configuration has a ``[rig]`` table (see :mod:`softkoop.hardware.rigs`), an optional
``[source]`` table (hardware rigs), a ``[loop]`` table (``rate`` in Hz, ``duration`` in s, and any
:class:`~softkoop.hardware.LoopSettings` field), and ``[collect]`` or ``[run]``; ``softkoop
COMMAND --help`` prints a minimal one. Every value is checked before the rig is touched
(:mod:`softkoop.hardware.config`): a wrong one is reported by key with what was expected and
received.

Exit status (``collect`` and ``run``; the rig is in its safe state in every case):

=====  =====================================================================================
0      completed: every tick ran and used the controller's answer (overruns, deadline misses
       and one-off measurement or acknowledgement faults may be counted in the log line)
2      stopped by a fault (a persistent one, a device error, no valid measurement at start)
3      completed with faults: every tick ran, but the controller's answer was invalid (zero
       applied) or the controller raised (previous plan applied) on at least one tick, or the
       device's own watchdog zeroed the outputs mid-run
64     a configuration or usage error (nothing was started: ``EX_USAGE``): a bad configuration
       value, an unknown option or a missing argument on the command line, a bad
       ``fit``/``evaluate``/``recording`` argument
130    SIGINT (128 + 2)
143    SIGTERM (128 + 15)
129    SIGHUP (128 + 1)
=====  =====================================================================================

A signal the process inherited as ignored (``nohup`` ignores SIGHUP; a background job of a shell
script ignores SIGINT) stays ignored and is named in a warning at start; SIGTERM then still stops
the run.

``fit``, ``evaluate`` and ``recording export`` exit 0 on success and 64 on a bad argument. An
unexpected exception exits 1 with a traceback.
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
from pathlib import Path

from .hardware.config import (ConfigError, check_output, check_section, check_tables, load_config,
                              load_reference, loop_settings)

__all__ = ["main", "load_config", "collect", "run", "ConfigError", "EXIT_FAULT", "EXIT_COMPLETED_WITH_FAULTS",
           "EXIT_CONFIG", "EXIT_STATUS_HELP"]

log = logging.getLogger("softkoop.cli")

EXIT_FAULT, EXIT_COMPLETED_WITH_FAULTS, EXIT_CONFIG = 2, 3, 64

#: the exit statuses, as ``softkoop --help`` and ``softkoop collect/run --help`` print them
EXIT_STATUS_HELP = f"""\
exit status (the rig is in its safe state in every case):
  0    completed: every tick ran and used the controller's answer
  {EXIT_FAULT}    stopped by a fault (persistent fault, device error, no valid measurement at start)
  {EXIT_COMPLETED_WITH_FAULTS}    completed with faults: on at least one tick the controller's answer was invalid
       (zero applied) or the controller raised (previous plan applied), or the device's own
       watchdog zeroed the outputs
  {EXIT_CONFIG}   a configuration or command-line usage error (nothing was started)
  130  SIGINT, 143 SIGTERM, 129 SIGHUP (128 + signal number)
  1    an unexpected error (traceback)
"""

EXAMPLES = {
    "collect": """\
[rig]
kind = "sim"                  # or "emulated", "hardware" (with port = "/dev/ttyACM0" and a [source] table)
plant = "SoftArm"
[loop]
rate = 12.0                   # Hz
duration = 60.0               # s
[collect]
output = "collect.sqlite"     # + collect.sqlite.json sidecar
ramp_time = 3.0               # s, T_u of (3.66)
stagger = 1.0                 # s between channels
seed = 0
""",
    "run": """\
[rig]
kind = "sim"
plant = "SoftArm"
[loop]
rate = 12.0
duration = 20.0
[run]
controller = "K-MPC"          # or "K-BMPC", "K-NMPC" (the model's realization must match)
model = "model.npz"
reference = "ref.npy"         # (K, n_ref) rows at the loop rate, .npy or .csv
output = "run.sqlite"
horizon = 24
weights = { running = 100.0, input = 0.01, rate = 0.1 }
""",
}


class SignalInterrupt(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP turned into the loop's interrupt path (safe state, then exit 128 + n)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum
        self.signal_name = signal.Signals(signum).name


def _raise_interrupt(signum, frame):
    raise SignalInterrupt(signum)


@contextlib.contextmanager
def signals_as_interrupts(signums=(signal.SIGINT, signal.SIGTERM, signal.SIGHUP)):
    """While active, ``signums`` raise :class:`SignalInterrupt` in the main thread.

    A signal that is ignored when this is entered (``SIG_IGN``, inherited from the parent: ``nohup``
    ignores SIGHUP, a shell script's background job ignores SIGINT) stays ignored, as Python itself
    does for SIGINT; each such signal is logged as a warning, since it will not stop the rig.
    """
    previous = {}
    try:
        for s in signums:
            if signal.getsignal(s) == signal.SIG_IGN:
                others = [signal.Signals(o).name for o in signums if signal.getsignal(o) != signal.SIG_IGN]
                log.warning("%s is ignored in this process (inherited from its parent: nohup, a background job) "
                            "and will not stop the rig; %s", signal.Signals(s).name,
                            f"stop it with {' or '.join(others)}" if others else
                            "no handled signal is left (SIGKILL leaves the outputs to the firmware watchdog)")
                continue
            previous[s] = signal.signal(s, _raise_interrupt)
    except ValueError:                       # not the main thread: leave the handlers alone
        pass
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _rig(config):
    from .hardware.rigs import build_rig

    try:
        return build_rig(config)
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from exc


def _rate(rate, rig) -> float:
    if rate is None:
        if rig.plant is None:
            raise ConfigError("loop.rate: expected a rate in Hz for a hardware rig, received none")
        rate = 1.0 / rig.plant.Ts
    return float(rate)


def _drive(config, rig, controller, reference, out_path, section, extra):
    from .hardware import ControlLoop, Recorder

    settings, rate, duration = loop_settings({**rig.loop_defaults, **config.get("loop", {})})
    rate = _rate(rate, rig)
    progress = extra.pop("progress", False)
    meta = {"config": config, "calibration": rig.calibration.as_dict(), "rate": rate, **extra}
    try:
        loop = ControlLoop(rate, rig.output, rig.source, controller, None, rig.clock, reference=reference,
                           settings=settings)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{section}: {exc}") from exc
    rec = Recorder(out_path, rig.calibration.n_channels, rig.source.n_outputs, meta, overwrite=True)
    loop.recorder = rec
    try:
        with loop:
            report = loop.run(n_ticks=max(1, int(round(duration * rate))), progress=progress)
    finally:
        rec.close()
    log.info("%s: %d ticks, %d deadline misses, faults %s -> %s", report.status.value, report.ticks,
             report.deadline_misses, dict(report.faults), out_path)
    return report


def collect(config: dict, progress: bool = True):
    """Randomized ramp-and-hold data collection into ``config["collect"]["output"]``; returns the loop report.

    Raises
    ------
    ConfigError
        For any bad value of the configuration (before the rig is started).
    """
    from .data.inputs import RampAndHold
    from .hardware.playback import Playback

    check_tables(config, {"rig", "source", "loop", "collect"})
    c = check_section("collect", dict(config.get("collect", {})))
    _, rate_cfg, duration = loop_settings(config.get("loop", {}))
    out = check_output("collect.output", c.get("output", "collect.sqlite"), c.get("overwrite", False))
    with _rig(config) as rig:
        rate = _rate(rate_cfg, rig)
        n = int(round(duration * rate)) + 1
        cal = rig.calibration
        gen = RampAndHold(tuple(cal.v_min), tuple(cal.v_max), 1.0 / rate, c.get("ramp_time", 3.0),
                          c.get("hold_time", 0.0), c.get("stagger", 0.0))
        player = Playback(gen(c.get("seed", 0), n))
        return _drive(config, rig, player, player.window, out, "collect", {"mode": "collect", "progress": progress})


def _controller(c: dict, model, cal):
    from .mpc import KBMPC, KMPC, KNMPC, MPCWeights

    cls = {"K-MPC": KMPC, "K-BMPC": KBMPC, "K-NMPC": KNMPC}[c.get("controller", "K-MPC")]
    try:
        ctrl = cls(model, c.get("horizon", 24), MPCWeights(**c.get("weights", {})),
                   output_selection=c.get("output_selection"), u_bounds=(cal.v_min, cal.v_max))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"run.controller: {c.get('controller', 'K-MPC')} refused the model or its settings: "
                          f"{exc}") from exc
    if ctrl.n_inputs != cal.n_channels:
        raise ConfigError(f"run.model: expected a model with {cal.n_channels} inputs (the rig's channels), "
                          f"received {ctrl.n_inputs}")
    return ctrl


def run(config: dict, progress: bool = True):
    """A saved model and K-MPC (or K-BMPC, K-NMPC) on the rig, tracking ``config["run"]["reference"]``.

    Returns the loop report.

    Raises
    ------
    ConfigError
        For any bad value of the configuration, a model that cannot be loaded or a reference of
        the wrong width (before the rig is started).
    """
    from .koopman import load_model

    check_tables(config, {"rig", "source", "loop", "run"})
    c = check_section("run", dict(config.get("run", {})), required=("model", "reference"))
    loop_settings(config.get("loop", {}))
    out = check_output("run.output", c.get("output", "run.sqlite"), c.get("overwrite", False))
    if not Path(c["model"]).is_file():
        raise ConfigError(f"run.model: expected a saved model (.npz), received {c['model']!r} (no such file)")
    try:
        model = load_model(c["model"])
    except Exception as exc:
        raise ConfigError(f"run.model: cannot load {c['model']!r}: {exc}") from exc
    with _rig(config) as rig:
        ctrl = _controller(c, model, rig.calibration)
        reference = load_reference("run.reference", c["reference"], getattr(ctrl, "n_ref", None))
        return _drive(config, rig, ctrl, reference, out, "run",
                      {"mode": "run", "model": str(c["model"]), "progress": progress})


def _export(args) -> int:
    from .hardware.recording import export_recording

    for path in args.recordings:
        try:
            out = export_recording(path, args.dest)
        except (FileNotFoundError, FileExistsError, ValueError, RuntimeError) as exc:
            log.error("%s", exc)
            return EXIT_CONFIG
        log.info("%s: complete on its own (WAL checkpointed)", out)
    return 0


def _fit(args) -> int:
    from .hardware.workflow import fit_recordings

    out = Path(args.output)
    if out.exists() and not args.overwrite:
        raise ConfigError(f"-o: {str(out)!r} exists; use --overwrite to replace it")
    reduce = None if args.reduce is None else (int(args.reduce) if args.reduce >= 1 else args.reduce)
    model, _, summary = fit_recordings(args.recordings, args.realization, args.degree, args.delays,
                                       lam=args.lam, reduce=reduce, validation=args.validation)
    model.save(out)
    width = max(len(k) for k in summary)
    sys.stdout.write("".join(f"{k:{width}}  {v}\n" for k, v in summary.items()) + f"{'saved':{width}}  {out}\n")
    return 0


def _evaluate(args) -> int:
    from .hardware.workflow import evaluate_model, plot_rollouts
    from .koopman import load_model

    try:
        model = load_model(args.model)
    except Exception as exc:
        raise ConfigError(f"model: cannot load {args.model!r}: {exc}") from exc
    trials, scores = evaluate_model(model, args.recordings, args.train or ())
    head = f"{'model':28} {'history':>7} {'windows':>7} {'error (m)':>10} {'NRMSE %':>8} {'sd':>6}\n"
    rows = "".join(f"{s.name:28} {s.history:7d} {s.n_windows:7d} {s.error:10.4g} {s.nrmse_mean:8.3f} "
                   f"{s.nrmse_std:6.3f}{'  diverged' if s.diverged else ''}\n" for s in scores)
    sys.stdout.write(head + rows)
    if args.figure:
        plot_rollouts(trials, scores, args.figure, getattr(model, "Ts_", None))
        sys.stdout.write(f"rollout figure: {args.figure}\n")
    return 0


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` (and, through ``add_subparsers``, its subcommands' parsers) whose usage
    errors exit with :data:`EXIT_CONFIG` (64, ``EX_USAGE``) rather than argparse's 2, which is the
    status of a run stopped by a fault."""

    def error(self, message: str):
        self.print_usage(sys.stderr)
        self.exit(EXIT_CONFIG, f"{self.prog}: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="softkoop", description=__doc__.split("\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog=EXIT_STATUS_HELP + "\nminimal configurations:\n\n" + "\n".join(
                                         f"softkoop {k} CONFIG.toml\n{v}" for k, v in EXAMPLES.items()))
    sub = parser.add_subparsers(dest="command", required=True)
    for name, helptext in (("collect", "randomized ramp-and-hold data collection"),
                           ("run", "a saved model and K-MPC / K-BMPC / K-NMPC on a rig")):
        p = sub.add_parser(name, help=helptext, description=helptext, epilog=EXIT_STATUS_HELP + "\nminimal CONFIG:\n" + EXAMPLES[name],
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.add_argument("config", help="TOML configuration file")
        p.add_argument("--duration", type=float, help="override loop.duration (s)")
        p.add_argument("--output", help="override the recording path")
        p.add_argument("--overwrite", action="store_true", help="replace an existing recording")
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
    rec = sub.add_parser("recording", help="recording utilities")
    rsub = rec.add_subparsers(dest="action", required=True)
    ex = rsub.add_parser("export", help="checkpoint the WAL so that the .sqlite file alone is complete")
    ex.add_argument("recordings", nargs="+", help="recordings (.sqlite)")
    ex.add_argument("-o", "--dest", help="write a complete copy here instead (one recording only)")
    fit = sub.add_parser("fit", help="fit a Koopman model on recordings (.sqlite, or .csv: t,u_0..,y_0..[,segment])",
                         description="Fit on the recordings' first part, validate on the last --validation "
                                     "fraction, print a summary, save the model.")
    fit.add_argument("recordings", nargs="+", help="recordings (.sqlite or .csv)")
    fit.add_argument("--realization", choices=["linear", "bilinear", "nonlinear"], default="linear")
    fit.add_argument("--degree", type=int, default=2, help="monomial basis degree")
    fit.add_argument("--delays", type=int, default=1, help="delays in the snapshot state")
    fit.add_argument("--reduce", type=float, help="PCA reduction of the snapshot state: variance fraction (<1) or rank")
    fit.add_argument("--lam", type=float, default=0.0, help="L1 regularization (lambda)")
    fit.add_argument("--validation", type=float, default=0.2, help="validation fraction (default 0.2)")
    fit.add_argument("-o", "--output", required=True, help="model file (.npz)")
    fit.add_argument("--overwrite", action="store_true", help="replace an existing model file")
    ev = sub.add_parser("evaluate", help="score a saved model on recordings (fair protocol), save a rollout figure")
    ev.add_argument("model", help="model file (.npz)")
    ev.add_argument("recordings", nargs="+", help="test recordings (.sqlite or .csv)")
    ev.add_argument("--train", nargs="+", help="training recordings: also fit and score ARX and state-space baselines")
    ev.add_argument("--figure", help="rollout figure (.png or .svg)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``softkoop`` command; returns the exit status (see the module docstring)."""
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    if args.command == "recording":
        return _export(args)
    if args.command in ("fit", "evaluate"):
        try:
            return (_fit if args.command == "fit" else _evaluate)(args)
        except ConfigError as exc:
            log.error("%s", exc)
            return EXIT_CONFIG
    from .hardware import HardwareFault, LoopStatus

    try:
        config = load_config(args.config)
        if args.duration is not None:
            config.setdefault("loop", {})["duration"] = args.duration
        section = config.setdefault(args.command, {})
        if not isinstance(section, dict):
            raise ConfigError(f"{args.command}: expected a table, received {section!r}")
        if args.output is not None:
            section["output"] = args.output
        if args.overwrite:
            section["overwrite"] = True
        with signals_as_interrupts():
            report = (collect if args.command == "collect" else run)(config, progress=not args.no_progress)
    except ConfigError as exc:
        log.error("configuration: %s", exc)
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
