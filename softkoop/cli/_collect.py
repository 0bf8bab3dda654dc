"""``softkoop collect CONFIG.toml``: randomized ramp-and-hold inputs (3.66, 4.14) into a recording."""
from __future__ import annotations

from ..hardware.config import check_output, check_section, check_tables, check_ticks
from ._drive import build, drive, loop_plan

__all__ = ["collect", "add_parser", "EXAMPLE", "HELP"]

HELP = "randomized ramp-and-hold data collection"

EXAMPLE = """\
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
"""


def add_parser(sub) -> None:
    from ._drive import add_arguments

    add_arguments(sub, "collect", HELP, EXAMPLE)


def collect(config: dict, progress: bool = True, folder=None, inputs: dict | None = None):
    """Randomized ramp-and-hold data collection into ``config["collect"]["output"]``; returns the loop report.

    ``folder`` is the configuration file's folder (``"module:Class"`` plug-ins are imported from it);
    ``inputs`` (``{"config": path}``) are files the output may not replace.

    Raises
    ------
    ConfigError
        For any bad value of the configuration (before the rig is started).
    """
    from ..data.inputs import RampAndHold
    from ..hardware.playback import Playback

    check_tables(config, {"rig", "source", "loop", "collect"})
    c = check_section("collect", dict(config.get("collect", {})))
    plan = loop_plan(config)
    out = check_output("collect.output", c.get("output", "collect.sqlite"), c.get("overwrite", False), inputs or {})
    with build(config, folder) as rig:
        rate = plan.rate_for(rig)
        n = check_ticks(plan.duration, rate) + 1
        cal = rig.calibration
        gen = RampAndHold(tuple(cal.v_min), tuple(cal.v_max), 1.0 / rate, c.get("ramp_time", 3.0),
                          c.get("hold_time", 0.0), c.get("stagger", 0.0))
        player = Playback(gen(c.get("seed", 0), n))
        return drive(config, plan, rig, player, player.window, out, "collect",
                     {"mode": "collect", "progress": progress})
