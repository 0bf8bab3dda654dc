"""The ``softkoop`` command: data collection and model-based control on a rig, configured by TOML.

::

    softkoop collect rig.toml                 # randomized ramp-and-hold inputs (3.66, 4.14) into a recording
    softkoop run rig.toml                     # a saved Koopman model + K-MPC/K-BMPC/K-NMPC tracking a reference
    softkoop recording export rec.sqlite      # fold the WAL in: the .sqlite file alone is complete
    softkoop fit rec.sqlite --realization linear --degree 2 --delays 1 -o model.npz
    softkoop info model.npz                   # realization, lift, delays, Ts, rank, validation error
    softkoop evaluate model.npz val.sqlite --train rec.sqlite --figure rollout.png
    softkoop run rig.toml --set run.weights.input=0.01 --figure run.svg   # any key overridden, a figure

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

``fit``, ``evaluate``, ``info`` and ``recording export`` exit 0 on success and 64 on a bad argument
or file (named); ``fit`` exits 2 when the validation rollout diverged (nothing saved unless
``--allow-diverged``). An unexpected exception exits 1 with a traceback.

A ``"module:Class"`` value of ``rig.plant``, ``rig.output`` or ``source.kind`` is a class of the
user's own, imported from the configuration file's folder (:mod:`softkoop.hardware.plugins`).
``--set section.key=value`` overrides any key (the value read as TOML) and ``--seed`` the random
draws; a progress bar is shown only when stderr is a terminal. Every output is checked on its final
path before anything starts: never one of the command's inputs, a folder or a dangling link.
"""
from __future__ import annotations

import argparse
import logging
import sys

from ..hardware.config import ConfigError, load_config
from . import _collect, _evaluate, _fit, _info, _recording, _run
from ._collect import collect
from ._common import (EXIT_COMPLETED_WITH_FAULTS, EXIT_CONFIG, EXIT_FAULT, EXIT_STATUS_HELP, Parser,
                      SignalInterrupt, log, signals_as_interrupts)
from ._drive import command
from ._run import run

__all__ = ["main", "load_config", "collect", "run", "ConfigError", "EXIT_FAULT", "EXIT_COMPLETED_WITH_FAULTS",
           "EXIT_CONFIG", "EXIT_STATUS_HELP", "EXAMPLES", "SignalInterrupt", "signals_as_interrupts"]

#: a minimal configuration per rig command, as ``softkoop --help`` prints them
EXAMPLES = {"collect": _collect.EXAMPLE, "run": _run.EXAMPLE}

#: the subcommands that take arguments rather than a configuration, and their modules
_TOOLS = {"fit": _fit, "evaluate": _evaluate, "info": _info}


#: the one-line description ``softkoop --help`` prints (plain text, no markup)
DESCRIPTION = ("softkoop: collect data on a rig, fit Koopman models, inspect and score them, and run "
               "model-based control (K-MPC, K-BMPC, K-NMPC), configured by TOML")


def _parser() -> argparse.ArgumentParser:
    parser = Parser(prog="softkoop", description=DESCRIPTION,
                    formatter_class=argparse.RawDescriptionHelpFormatter,
                    epilog=EXIT_STATUS_HELP + "\nminimal configurations:\n\n" + "\n".join(
                        f"softkoop {k} CONFIG.toml\n{v}" for k, v in EXAMPLES.items()))
    sub = parser.add_subparsers(dest="command", required=True)
    _collect.add_parser(sub)
    _run.add_parser(sub)
    _recording.add_parser(sub)
    for mod in _TOOLS.values():
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``softkoop`` command; returns the exit status (see the module docstring)."""
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    if args.command == "recording":
        return _recording.main(args)
    if args.command in _TOOLS:
        from .._model import ModelFileError
        from ..data.files import TrajectoryFileError
        from ..data.timing import SampleTimeError

        try:
            return _TOOLS[args.command].main(args)
        except (ConfigError, ModelFileError, TrajectoryFileError, SampleTimeError) as exc:
            log.error("%s", exc)
            return EXIT_CONFIG
    return command(args, collect if args.command == "collect" else run)
