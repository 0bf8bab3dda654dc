"""``softkoop evaluate model.npz REC.sqlite ...``: score a saved model (fair protocol), draw its rollouts."""
from __future__ import annotations

import sys

from ..hardware.config import ConfigError

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    ev = sub.add_parser("evaluate", help="score a saved model on recordings (fair protocol), save a rollout figure")
    ev.add_argument("model", help="model file (.npz)")
    ev.add_argument("recordings", nargs="+", help="test recordings (.sqlite or .csv)")
    ev.add_argument("--train", nargs="+", help="training recordings: also fit and score ARX and state-space baselines")
    ev.add_argument("--figure", help="rollout figure (.png or .svg)")


def main(args) -> int:
    from ..hardware.workflow import evaluate_model, plot_rollouts
    from ..koopman import load_model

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
