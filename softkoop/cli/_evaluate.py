"""``softkoop evaluate model.npz REC.sqlite ...``: score a saved model (fair protocol), draw its rollouts."""
from __future__ import annotations

import sys
from pathlib import Path

from ..hardware.config import ConfigError
from ._options import add_read_options, read_options
from ._report import check_figure

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    ev = sub.add_parser("evaluate", help="score a saved model on recordings (fair protocol), save a rollout figure")
    ev.add_argument("model", help="model file (.npz)")
    ev.add_argument("recordings", nargs="+", help="test recordings (.sqlite, .csv or .npz)")
    ev.add_argument("--train", nargs="+", help="training recordings: also fit and score ARX and state-space baselines")
    ev.add_argument("--figure", help="rollout figure (.png, .svg or .pdf)")
    add_read_options(ev)


def main(args) -> int:
    from ..hardware.workflow import evaluate_model, plot_rollouts
    from ..koopman import load_model
    from ._info import realization_of

    p = Path(args.model)
    if not p.is_file():
        raise ConfigError(f"model: expected a saved model file (.npz), received {str(p)!r} (no such file)")
    figure = check_figure("--figure", args.figure,
                          {"model": p, **{f"recording {q}": q for q in [*args.recordings, *(args.train or ())]}})
    try:
        model = load_model(p)
    except Exception as exc:
        raise ConfigError(f"model: cannot load {str(p)!r}: {exc}") from exc
    name = f"{realization_of(model)} ({p.name})"
    trials, scores = evaluate_model(model, args.recordings, args.train or (), read_options(args), name=name)
    width = max(28, *(len(s.name) for s in scores))
    head = f"{'model':{width}} {'history':>7} {'windows':>7} {'error (m)':>10} {'NRMSE %':>8} {'sd':>6}\n"
    rows = "".join(f"{s.name:{width}} {s.history:7d} {s.n_windows:7d} {s.error:10.4g} {s.nrmse_mean:8.3f} "
                   f"{s.nrmse_std:6.3f}{'  diverged' if s.diverged else ''}\n" for s in scores)
    sys.stdout.write(head + rows)
    if figure is not None:
        plot_rollouts(trials, scores, figure, getattr(model, "Ts_", None))
        sys.stdout.write(f"rollout figure: {figure}\n")
    return 0
