"""``softkoop run CONFIG.toml``: a saved Koopman model + K-MPC/K-BMPC/K-NMPC tracking a reference."""
from __future__ import annotations

from pathlib import Path

from ..hardware.config import ConfigError, check_output, check_section, check_tables, load_reference
from ._drive import build, drive, loop_plan

__all__ = ["run", "EXAMPLE", "HELP"]

HELP = "a saved model and K-MPC / K-BMPC / K-NMPC on a rig"

EXAMPLE = """\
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
"""


def _controller(c: dict, model, cal):
    from ..mpc import KBMPC, KMPC, KNMPC, MPCWeights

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


def run(config: dict, progress: bool = True, folder=None):
    """A saved model and K-MPC (or K-BMPC, K-NMPC) on the rig, tracking ``config["run"]["reference"]``.

    Returns the loop report.

    ``folder`` is the configuration file's folder (``"module:Class"`` plug-ins are imported from it).

    Raises
    ------
    ConfigError
        For any bad value of the configuration, a model that cannot be loaded or a reference of
        the wrong width (before the rig is started).
    """
    from ..koopman import load_model

    check_tables(config, {"rig", "source", "loop", "run"})
    c = check_section("run", dict(config.get("run", {})), required=("model", "reference"))
    plan = loop_plan(config)
    out = check_output("run.output", c.get("output", "run.sqlite"), c.get("overwrite", False))
    if not Path(c["model"]).is_file():
        raise ConfigError(f"run.model: expected a saved model (.npz), received {c['model']!r} (no such file)")
    try:
        model = load_model(c["model"])
    except Exception as exc:
        raise ConfigError(f"run.model: cannot load {c['model']!r}: {exc}") from exc
    with build(config, folder) as rig:
        ctrl = _controller(c, model, rig.calibration)
        reference = load_reference("run.reference", c["reference"], getattr(ctrl, "n_ref", None))
        return drive(config, plan, rig, ctrl, reference, out, "run",
                     {"mode": "run", "model": str(c["model"]), "progress": progress})
