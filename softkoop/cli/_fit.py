"""``softkoop fit REC.sqlite ... -o model.npz``: fit, validate, summarize and save a Koopman model."""
from __future__ import annotations

import hashlib
import sys

import numpy as np

from ..hardware.config import check_output
from ._common import EXIT_FAULT, log
from ._options import add_read_options, bounded_float, bounded_int, read_options

__all__ = ["add_parser", "main", "MAX_DEGREE", "MAX_DELAYS"]

#: the largest monomial degree and delay count ``fit`` accepts (the lift's size limit applies too)
MAX_DEGREE, MAX_DELAYS = 10, 1000


def add_parser(sub) -> None:
    fit = sub.add_parser("fit", help="fit a Koopman model on recordings (.sqlite, .csv, .npz)",
                         description="Fit on the recordings' first part, validate on the last --validation "
                                     "fraction, print a summary, save the model. A fit whose validation "
                                     "rollout diverged exits 2 and saves nothing unless --allow-diverged.",
                         epilog="exit status: 0 saved; 2 the validation rollout diverged (nothing saved); 64 a bad "
                                "argument or file (named)")
    fit.add_argument("recordings", nargs="+", help="recordings (.sqlite, .csv or .npz)")
    fit.add_argument("--realization", choices=["linear", "bilinear", "nonlinear"], default="linear")
    fit.add_argument("--degree", type=bounded_int("--degree", 1, MAX_DEGREE), default=2,
                     help=f"monomial basis degree (1 to {MAX_DEGREE}, default 2)")
    fit.add_argument("--delays", type=bounded_int("--delays", 0, MAX_DELAYS), default=1,
                     help=f"delays in the snapshot state (0 to {MAX_DELAYS}, default 1)")
    fit.add_argument("--reduce", type=bounded_float("--reduce", 0.0, 1e6),
                     help="PCA reduction of the snapshot state: variance fraction (< 1) or rank (>= 1)")
    fit.add_argument("--lam", type=bounded_float("--lam", 0.0, 1e12, strict=False), default=0.0,
                     help="L1 regularization weight lambda (default 0: least squares)")
    fit.add_argument("--tol", type=bounded_float("--tol", 0.0, 1.0), default=1e-10,
                     help="L1 fits: relative duality gap to reach (default 1e-10)")
    fit.add_argument("--max-iter", type=bounded_int("--max-iter", 1, 10**9), default=1_000_000,
                     help="L1 fits: coordinate-descent sweeps per output at most (default 1000000)")
    fit.add_argument("--validation", type=bounded_float("--validation", 0.0, 1.0), default=0.2,
                     help="validation fraction (default 0.2)")
    fit.add_argument("-o", "--output", required=True, help="model file (.npz is appended when missing)")
    fit.add_argument("--overwrite", action="store_true", help="replace an existing model file")
    fit.add_argument("--allow-diverged", action="store_true", help="save the model even if its validation diverged")
    fit.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_read_options(fit)


def data_digest(paths) -> str:
    """SHA-256 (hex) over the training files' own SHA-256, in the order given."""
    from ..data.files import file_digest

    h = hashlib.sha256()
    for p in paths:
        h.update(file_digest(p).encode())
    return h.hexdigest()


def _g(x, unit: str = "") -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.4g}{unit}"


def summary_rows(model, summary: dict) -> dict[str, str]:
    """The fit summary as label -> text, with units."""
    from ._info import describe

    d = describe(model)
    s = summary
    return {"realization": s["realization"], "lift": d["lift"], "delays": str(s["delays"]), "Ts": d["Ts"],
            "inputs, outputs": f"{d['inputs']}, {d['outputs']}", "L1 weight (lam)": f"{s['lam']:g}",
            "reduce": "none" if s["reduce"] is None else f"{s['reduce']:g}",
            "training": f"{s['train_trajectories']} trajectories, {s['train_samples']} samples",
            "validation": f"{s['val_trajectories']} trajectories, {s['val_samples']} samples",
            "rank": f"{d['rank']} (null-space dimension {d['null-space dimension']})",
            "validation error": f"{_g(s['val_error'], ' m')} mean Euclidean (eq. 4.18), "
                                f"{_g(s['val_normalized_error'])} of the zero response, "
                                f"NRMSE {_g(s['val_nrmse_mean'], ' %')}",
            "diverged": "yes" if s["diverged"] else "no",
            "spectral radius of A": d["spectral radius of A"]}


def main(args) -> int:
    from ..hardware.workflow import fit_recordings
    from ..koopman.solvers import lasso_options

    out = check_output("-o", args.output, args.overwrite, {f"recording {p}": p for p in args.recordings}, ".npz")
    reduce = None if args.reduce is None else (int(args.reduce) if args.reduce >= 1 else args.reduce)
    progress = not args.no_progress and sys.stderr.isatty()
    with lasso_options(tol=args.tol, max_iter=args.max_iter, progress=progress and args.lam > 0):
        model, _, summary = fit_recordings(args.recordings, args.realization, args.degree, args.delays,
                                           lam=args.lam, reduce=reduce, validation=args.validation,
                                           read_options=read_options(args))
    rows = summary_rows(model, summary)
    diverged = bool(summary["diverged"]) or not np.isfinite(summary["val_error"])
    model.notes_ = {"realization": args.realization, "val_error": float(summary["val_error"]),
                    "data_sha256": data_digest(args.recordings)}
    if diverged and not args.allow_diverged:
        rows["saved"] = "no: the validation rollout diverged (use --allow-diverged to save it anyway)"
    else:
        model.save(out)
        rows["saved"] = str(out)
    width = max(len(k) for k in rows)
    sys.stdout.write("".join(f"{k:{width}}  {v}\n" for k, v in rows.items()))
    if diverged and not args.allow_diverged:
        log.error("fit: the validation rollout of the %s model diverged; nothing saved (exit %d)",
                  args.realization, EXIT_FAULT)
        return EXIT_FAULT
    return 0
