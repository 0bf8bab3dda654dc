"""``softkoop run CONFIG.toml``: a saved Koopman model + K-MPC/K-BMPC/K-NMPC tracking a reference."""
from __future__ import annotations

import sys
from pathlib import Path

from ..hardware.config import ConfigError, check_output, check_section, check_tables, load_reference
from ._drive import build, drive, loop_plan
from ._report import TimedController, check_figure, format_summary, plot_tracking, summarize

__all__ = ["run", "add_parser", "EXAMPLE", "HELP"]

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
settle_time = 2.0             # s not scored in the tracking error printed at the end
figure = "run.svg"            # optional: reference against measurement (.png, .svg, .pdf)
"""


def add_parser(sub) -> None:
    from ._drive import add_arguments

    p = add_arguments(sub, "run", HELP, EXAMPLE)
    p.add_argument("--figure", help="draw reference against measurement here (.png, .svg or .pdf); sets run.figure")


#: the realization each controller needs (``fit --realization``) and the controller of each realization
NEEDS = {"K-MPC": "linear", "K-BMPC": "bilinear", "K-NMPC": "nonlinear"}
CONTROLLER_OF = {v: k for k, v in NEEDS.items()}


def _kind(model) -> str | None:
    from ..koopman import BilinearKoopman, ContinuousKoopman, LinearKoopman, NonlinearKoopman

    for cls, kind in ((BilinearKoopman, "bilinear"), (LinearKoopman, "linear"),
                      ((NonlinearKoopman, ContinuousKoopman), "nonlinear")):
        if isinstance(model, cls):
            return kind
    return None


def _controller(c: dict, model, cal):
    from ..mpc import KBMPC, KMPC, KNMPC, MPCWeights

    name = c.get("controller", "K-MPC")
    cls = {"K-MPC": KMPC, "K-BMPC": KBMPC, "K-NMPC": KNMPC}[name]
    kind = _kind(model)
    if kind is not None and kind != NEEDS[name]:
        raise ConfigError(f'run.controller: controller = "{name}" needs a {NEEDS[name]} model; run.model = '
                          f'{str(c.get("model"))!r} is a {kind} model: set controller = "{CONTROLLER_OF[kind]}", '
                          f'or fit a {NEEDS[name]} model (softkoop fit --realization {NEEDS[name]})')
    try:
        ctrl = cls(model, c.get("horizon", 24), MPCWeights(**c.get("weights", {})),
                   output_selection=c.get("output_selection"), u_bounds=(cal.v_min, cal.v_max))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'run.controller: controller = "{name}" refused the model or its settings: '
                          f"{exc}") from exc
    if ctrl.n_inputs != cal.n_channels:
        raise ConfigError(f"run.model: expected a model with {cal.n_channels} inputs (the rig's channels), "
                          f"received {ctrl.n_inputs}")
    return ctrl


def _check_rate(plan, rig, model, path) -> None:
    """The loop's period must match the model's ``Ts_`` within 1 % (a :class:`ConfigError` naming ``loop.rate``)."""
    from ..data.timing import SampleTimeError, common_sample_time

    rate = plan.rate_for(rig)
    given = f"loop.rate = {rate:g} Hz" if plan.rate is not None else f"the plant's rate {rate:g} Hz (loop.rate not set)"
    try:
        common_sample_time((given, 1.0 / rate), (f"the model run.model = {str(path)!r} (its Ts_)", model.Ts_))
    except SampleTimeError as exc:
        raise ConfigError(f"loop.rate: {exc}; set loop.rate = {1.0 / model.Ts_:.6g} or fit a model at this rate") from exc


def run(config: dict, progress: bool = True, folder=None, inputs: dict | None = None):
    """A saved model and K-MPC (or K-BMPC, K-NMPC) on the rig, tracking ``config["run"]["reference"]``.

    Returns the loop report; prints the tracking error after ``run.settle_time`` s (default 1 s),
    the solve times and the faults, and draws ``run.figure`` if given.

    ``folder`` is the configuration file's folder (``"module:Class"`` plug-ins are imported from it);
    ``inputs`` (``{"config": path}``) are files the outputs may not replace (nor the model or reference).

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
    sources = {**(inputs or {}), "run.model": c["model"], "run.reference": c["reference"]}
    out = check_output("run.output", c.get("output", "run.sqlite"), c.get("overwrite", False), sources)
    figure = check_figure("run.figure", c.get("figure"), {**sources, "run.output": out})
    if not Path(c["model"]).is_file():
        raise ConfigError(f"run.model: expected a saved model (.npz), received {c['model']!r} (no such file)")
    try:
        model = load_model(c["model"])
    except Exception as exc:     # ModelFileError, or an OS error reading it
        raise ConfigError(f"run.model: cannot load {c['model']!r}: {exc}") from exc
    with build(config, folder) as rig:
        ctrl = _controller(c, model, rig.calibration)
        reference = load_reference("run.reference", c["reference"], getattr(ctrl, "n_ref", None))
        _check_rate(plan, rig, model, c["model"])
        timed = TimedController(ctrl)
        report = drive(config, plan, rig, timed, reference, out, "run",
                       {"mode": "run", "model": str(c["model"]), "progress": progress})
        rate = plan.rate_for(rig)
    from ..hardware import read_recording

    rec = read_recording(out)
    sys.stdout.write(format_summary(summarize(rec, reference, ctrl, rate, c.get("settle_time", 1.0), timed,
                                              report.faults)))
    if figure is not None:
        plot_tracking(figure, rec, reference, ctrl, rate, f"{c.get('controller', 'K-MPC')}, {Path(c['model']).name}")
        sys.stdout.write(f"tracking figure: {figure}\n")
    return report
