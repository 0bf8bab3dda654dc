"""``softkoop fit REC.sqlite ... -o model.npz``: fit, validate, summarize and save a Koopman model."""
from __future__ import annotations

import sys
from pathlib import Path

from ..hardware.config import ConfigError

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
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


def main(args) -> int:
    from ..hardware.workflow import fit_recordings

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
