"""What every ``softkoop`` subcommand shares: exit statuses, the usage-error parser, signals as
interrupts and the command-line overrides of a configuration."""
from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys

from ..hardware.config import ConfigError

__all__ = ["EXIT_FAULT", "EXIT_COMPLETED_WITH_FAULTS", "EXIT_CONFIG", "EXIT_STATUS_HELP", "Parser",
           "SignalInterrupt", "signals_as_interrupts", "log"]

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


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` (and, through ``add_subparsers``, its subcommands' parsers) whose usage
    errors exit with :data:`EXIT_CONFIG` (64, ``EX_USAGE``) rather than argparse's 2, which is the
    status of a run stopped by a fault."""

    def error(self, message: str):
        self.print_usage(sys.stderr)
        self.exit(EXIT_CONFIG, f"{self.prog}: error: {message}\n")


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


def section_of(config: dict, name: str) -> dict:
    """``config[name]`` (created empty if missing), refused unless it is a table."""
    section = config.setdefault(name, {})
    if not isinstance(section, dict):
        raise ConfigError(f"{name}: expected a table, received {section!r}")
    return section
