"""How the book writes one number (or text, mapping, ``None``) in a table cell: :func:`format_value`."""
from __future__ import annotations

import math
import numbers
from typing import Any, Mapping

__all__ = ["format_value"]

_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def format_value(v: Any, digits: int = 3) -> str:
    """Format one table value.

    Parameters
    ----------
    v : float, int, bool, str, mapping or None
        The value (a mapping, e.g. a ranking's name -> value, is shown smallest first). Floats get ``digits`` significant digits (never fewer than the integer part
        needs); very small or large magnitudes use ``a·10ⁿ``; ``None`` is ``–``.
    digits : int, default 3
        Significant digits of a float.

    Returns
    -------
    str

    Examples
    --------
    >>> format_value(0.012345), format_value(1234.5), format_value(2.57e-9), format_value(None)
    ('0.0123', '1234', '2.57·10⁻⁹', '–')
    """
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, Mapping):
        order = sorted(v.items(), key=lambda kv: float(kv[1]) if _is_number(kv[1]) else math.inf)
        return "; ".join(f"{k} {format_value(x, digits)}" for k, x in order)
    if hasattr(v, "item") and callable(v.item) and not isinstance(v, str):
        try:
            v = v.item()                       # numpy scalar
        except (TypeError, ValueError):
            pass
    if isinstance(v, numbers.Integral):
        return f"{int(v):,}".replace(",", "\u2009")      # thin space between thousands
    if _is_number(v):
        v = float(v)
        if math.isnan(v):
            return "NaN"
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"
        if v == 0:
            return "0"
        mag = math.floor(math.log10(abs(v)))
        if -3 <= mag < 6:
            decimals = max(0, digits - 1 - mag)
            text = f"{v:.{decimals}f}"
        else:
            mant, exp = f"{v:.{max(digits - 1, 0)}e}".split("e")
            text = f"{mant}·10{str(int(exp)).translate(_SUPERSCRIPT)}"
        return text.replace("-", "−")
    return str(v)
