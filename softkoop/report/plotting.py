"""One figure style for the whole book: SVG, readable fonts, curves that stay apart.

Call :func:`use_book_style` once at the top of a notebook (it also prints warnings as one line,
``Category: message``, without the machine's file paths: :func:`short_warning`). Figures are then SVG
(sharp at any zoom), sized for the book's text column (about 780 px): the default figure is 7 in wide, which the
browser shows at its natural size (1 pt = 1.33 px), so 10 pt tick labels are 10 pt on screen. Wider
figures are shrunk to the column; keep them at most :data:`MAX_WIDTH_IN` inches so that text stays at
least 9 pt on screen.

Colours cycle together with line styles, so two curves that lie on top of each other stay
distinguishable (solid under dashed under dotted); :func:`mark_lines` adds sparse, staggered markers
for curves that coincide exactly. :func:`plot_channels` plots the columns of an ``(T, n)`` array with
one labelled line per channel.
"""
from __future__ import annotations

import contextlib
import logging
import warnings
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

__all__ = ["BOOK_STYLE", "MAX_WIDTH_IN", "use_book_style", "short_warning", "book_style", "mark_lines", "save_figure",
           "plot_channels"]

_log = logging.getLogger(__name__)

#: Widest figure (inches) whose 10 pt text is still >= 9 pt on screen in the book's text column.
MAX_WIDTH_IN = 8.0

_COLORS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#7f7f7f"]
_LINESTYLES = ["-", "--", ":", "-.", (0, (5, 1.5, 1, 1.5, 1, 1.5)), (0, (1, 1)), "--", "-"]
_MARKERS = ["o", "s", "^", "D", "v", "P", "X", "*"]


def _style() -> dict[str, Any]:
    from cycler import cycler

    return {
        "figure.figsize": (7.0, 4.0),
        "figure.dpi": 100,
        "savefig.dpi": 200,                      # for PNG (2x) when SVG is not used
        "svg.fonttype": "none",                  # text stays text: small files, browser font
        "svg.hashsalt": "softkoop",              # reproducible SVG ids
        "font.size": 10.5,
        "axes.titlesize": 11,
        "axes.labelsize": 10.5,
        "xtick.labelsize": 10,
        "ytick.labelsize": 10,
        "legend.fontsize": 9.5,
        "legend.title_fontsize": 10,
        "legend.loc": "best",
        "legend.framealpha": 0.85,
        "legend.frameon": True,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "axes.spines.top": False,
        "axes.spines.right": False,
        "lines.linewidth": 1.6,
        "lines.markersize": 5,
        "axes.prop_cycle": cycler(color=_COLORS) + cycler(linestyle=_LINESTYLES),
        "image.cmap": "viridis",
    }


#: The rcParams :func:`use_book_style` applies (a plain dict; ``matplotlib.style.use(BOOK_STYLE)``).
BOOK_STYLE: dict[str, Any] = _style()


def short_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  line: str | None = None) -> str:
    """A warning as the book prints it: ``"UserWarning: message\\n"`` (no file path, line or source).

    The signature of :func:`warnings.formatwarning`, which :func:`use_book_style` replaces with it.
    """
    return f"{category.__name__}: {message}\n"


def use_book_style(formats: Sequence[str] = ("svg",)) -> None:
    """Apply the book's matplotlib style, the short warning format and, inside IPython, the figure format.

    Warnings are then formatted by :func:`short_warning` (a book page shows no machine paths).

    Parameters
    ----------
    formats : sequence of str, default ("svg",)
        Inline-backend formats (``"svg"``, ``"png"``, ``"retina"``). Ignored outside IPython.

    Examples
    --------
    >>> from softkoop.report.plotting import use_book_style
    >>> use_book_style()
    >>> import matplotlib as mpl
    >>> mpl.rcParams["svg.fonttype"]
    'none'
    """
    import matplotlib as mpl

    mpl.rcParams.update(BOOK_STYLE)
    warnings.formatwarning = short_warning
    try:
        from IPython import get_ipython
    except ImportError:          # pragma: no cover - IPython is a dependency of the notebooks only
        return
    if get_ipython() is None:
        return
    from matplotlib_inline.backend_inline import set_matplotlib_formats

    set_matplotlib_formats(*formats)
    _log.debug("inline figure formats set to %s", formats)


@contextlib.contextmanager
def book_style() -> Iterator[None]:
    """Context manager: the book style for the figures made inside the ``with`` block."""
    import matplotlib as mpl

    with mpl.rc_context(BOOK_STYLE):
        yield


def mark_lines(ax: Any, every: float = 0.12) -> None:
    """Add sparse markers to every line of ``ax``, staggered so that coinciding curves stay visible.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    every : float, default 0.12
        Marker spacing as a fraction of the axes diagonal; line ``i`` starts ``i * every / n``
        later than line 0.
    """
    lines = [ln for ln in ax.get_lines() if not ln.get_label().startswith("_child")]
    n = max(len(lines), 1)
    for i, ln in enumerate(lines):
        ln.set_marker(_MARKERS[i % len(_MARKERS)])
        ln.set_markevery((i * every / n, every))
        ln.set_markerfacecolor("none")
    if ax.get_legend() is not None:
        ax.legend()


def plot_channels(ax: Any, x: Any, y: Any, labels: Sequence[str], *, ylabel: str | None = None,
                  legend: bool = True, **kwargs: Any) -> list:
    """Plot each column of ``y`` against ``x`` as one labelled line.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    x : array_like, shape (T,)
        Time [s] or another abscissa.
    y : array_like, shape (T, n)
        One channel per column.
    labels : sequence of str, length n
        Channel names, e.g. ``["u1 (chamber 1) [kPa]", ...]``.
    ylabel : str, optional
    legend : bool, default True
    **kwargs
        Passed to ``ax.plot``.

    Returns
    -------
    list of matplotlib.lines.Line2D

    Raises
    ------
    ValueError
        ``y`` is not ``(T, n)`` with ``T = len(x)`` and ``n = len(labels)``.
    """
    x = np.asarray(x)
    y = np.asarray(y)
    if y.ndim == 1:
        y = y[:, None]
    if y.ndim != 2 or y.shape[0] != x.shape[0]:
        raise ValueError(f"y: expected shape ({x.shape[0]}, n) matching x, received {y.shape}")
    if len(labels) != y.shape[1]:
        raise ValueError(f"labels: expected {y.shape[1]} channel names, received {len(labels)}")
    lines = [ax.plot(x, y[:, j], label=str(lab), **kwargs)[0] for j, lab in enumerate(labels)]
    if ylabel is not None:
        ax.set_ylabel(ylabel)
    if legend:
        ax.legend()
    return lines


def save_figure(fig: Any, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` atomically (:func:`softkoop._io.atomic_path`; the format from the suffix)
    and close it, also when writing fails.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path
        ``.svg``, ``.png``, ``.pdf``, ... (whatever matplotlib writes).

    Returns
    -------
    Path
        ``path``.
    """
    import matplotlib.pyplot as plt

    from .._io import atomic_path

    out = Path(path)
    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, format=out.suffix[1:].lower() or None)
    finally:
        plt.close(fig)
    return out
