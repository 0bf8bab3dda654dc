"""Argument types and the trajectory-file options shared by ``fit`` and ``evaluate``."""
from __future__ import annotations

import argparse
import math

__all__ = ["bounded_int", "bounded_float", "add_read_options", "read_options"]


def bounded_int(option: str, lo: int, hi: int):
    """An argparse type: an integer in ``[lo, hi]`` (a usage error, exit 64, names ``option``)."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], received {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], received {v}")
        return v
    parse.__name__ = option
    return parse


def bounded_float(option: str, lo: float, hi: float, strict: bool = True):
    """An argparse type: a finite number in ``(lo, hi)`` (``[lo, hi]`` when not ``strict``)."""
    rng = f"({lo:g}, {hi:g})" if strict else f"[{lo:g}, {hi:g}]"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number in {rng}, received {text!r}") from None
        ok = math.isfinite(v) and ((lo < v < hi) if strict else (lo <= v <= hi))
        if not ok:
            raise argparse.ArgumentTypeError(f"expected a number in {rng}, received {text!r}")
        return v
    parse.__name__ = option
    return parse


def _delimiter(text: str) -> str:
    d = {"\\t": "\t", "tab": "\t", "space": " "}.get(text, text)
    if len(d) != 1 or d in "\r\n\"":
        raise argparse.ArgumentTypeError(f"expected one character (or tab, space), received {text!r}")
    return d


def _column(text: str) -> tuple[str, list[str]]:
    role, eq, names = text.partition("=")
    cols = [c.strip() for c in names.split(",") if c.strip()]
    if not eq or role not in ("t", "y", "u", "w", "segment") or not cols:
        raise argparse.ArgumentTypeError(f"expected ROLE=NAME[,NAME...] with ROLE one of t, y, u, w, segment "
                                         f"(e.g. y=x,z), received {text!r}")
    return role, cols


def add_read_options(p) -> None:
    """``--time-unit``, ``--delimiter`` and ``--columns`` (see :mod:`softkoop.data.files`)."""
    p.add_argument("--time-unit", choices=["s", "ms"], default="s", help="unit of the t column of CSV/NPZ files")
    p.add_argument("--delimiter", type=_delimiter, default=",", help="CSV field separator (default ',', or tab)")
    p.add_argument("--columns", nargs="+", type=_column, metavar="ROLE=NAMES",
                   help="CSV column mapping, e.g. --columns t=time y=x,z u=p1,p2,p3")


def read_options(args) -> dict:
    """The options of :func:`softkoop.data.files.read_trajectories` from the command line."""
    cols = None
    if args.columns:
        cols = {}
        for role, names in args.columns:
            cols[role] = names[0] if role in ("t", "segment") and len(names) == 1 else names
    return {"time_unit": args.time_unit, "delimiter": args.delimiter, "columns": cols}
