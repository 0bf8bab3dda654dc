"""Interactive figures that need no kernel: every choice is precomputed into plotly frames.

A static book page has no Python behind it, so an ipywidgets control there does nothing. The
builders here compute the figure for every choice beforehand and let plotly.js switch between them
in the browser:

* :func:`frame_figure`: one slider or dropdown over named frames (plotly's ``animate`` method);
* :func:`explorer_figure`: several sliders over a grid of choices (one frame per grid point; a few
  lines of JavaScript, passed as plotly's ``post_script``, combine the sliders' positions);
* :func:`static_html`: the HTML of a figure for a notebook output. plotly.js (about 4.8 MB) is
  embedded inline in the first figure of a page (a kernel) only; later figures reuse it. Setting
  the environment variable ``SOFTKOOP_PLOTLYJS`` to a script URL (ending in ``.js``) makes that
  first figure load plotly.js from there instead (``book/build.py`` points it at the book's
  ``_static/vendor/plotly.min.js``, one cached copy for every page). Every figure is responsive:
  its width follows the text column (a fixed layout width is dropped), its height is kept.

Curves should be thinned before they become frames (:func:`downsample`): every frame's data is in
the page.
"""
from __future__ import annotations

import itertools
import json
import os
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

__all__ = ["StaticFigure", "static_html", "reset_page", "frame_figure", "explorer_figure", "downsample"]

_page = {"plotlyjs_emitted": False}


@dataclass(frozen=True)
class StaticFigure:
    """HTML of a plotly figure that works without a kernel (shown through ``_repr_html_``).

    Attributes
    ----------
    html : str
        A ``<div>`` with its scripts.
    n_frames : int
        Precomputed choices in the figure.
    """

    html: str
    n_frames: int = 0

    def _repr_html_(self) -> str:
        return self.html

    def __repr__(self) -> str:
        return f"<interactive figure: {self.n_frames} precomputed frames, {self.size_bytes / 1e3:.0f} kB of HTML>"

    @property
    def size_bytes(self) -> int:
        """Bytes of HTML this figure adds to the page."""
        return len(self.html.encode())


def reset_page() -> None:
    """Forget that plotly.js was embedded: the next :func:`static_html` embeds it again."""
    _page["plotlyjs_emitted"] = False


def static_html(fig: Any, post_script: str | None = None, n_frames: int | None = None) -> StaticFigure:
    """The figure as HTML for a notebook output, with plotly.js embedded (or referenced) once per page.

    Parameters
    ----------
    fig : plotly.graph_objects.Figure
        Its layout ``width`` is cleared (``autosize``): the figure fills the text column.
    post_script : str, optional
        JavaScript run after the plot is created; ``{plot_id}`` is the figure's div id.
    n_frames : int, optional
        Recorded in the result (default: the figure's number of frames).
    """
    import plotly.graph_objects as go

    if not isinstance(fig, go.Figure):
        raise TypeError(f"fig: expected a plotly.graph_objects.Figure, received {type(fig).__name__}")
    src = os.environ.get("SOFTKOOP_PLOTLYJS", "").strip()
    if src and not src.lower().endswith(".js"):
        raise ValueError(f"SOFTKOOP_PLOTLYJS: expected the URL of a script ending in '.js', received {src!r}")
    include: Any = False if _page["plotlyjs_emitted"] else (src or True)
    # responsive: the width follows the page's text column (a fixed width overflows it); in place, as
    # copying a figure re-validates every frame
    fig.update_layout(width=None, autosize=True)
    html = fig.to_html(include_plotlyjs=include, full_html=False, auto_play=False, post_script=post_script,
                       config={"displaylogo": False, "responsive": True})
    _page["plotlyjs_emitted"] = True
    return StaticFigure(html, len(fig.frames) if n_frames is None else int(n_frames))


def downsample(n: int, max_points: int = 400) -> np.ndarray:
    """Indices of at most ``max_points`` evenly spaced samples of ``n`` (first and last kept)."""
    if n <= 0:
        raise ValueError(f"n: expected a positive number of samples, received {n}")
    if max_points < 2:
        raise ValueError(f"max_points: expected at least 2, received {max_points}")
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))


_ANIMATE = dict(mode="immediate", frame=dict(duration=0, redraw=True), transition=dict(duration=0))


_DATA_KEYS = ("type", "x", "y", "z", "text")


def _slim(trace: Any) -> dict:
    # a frame only needs the data: plotly.js merges it into the trace, whose style stays
    d = trace.to_plotly_json() if hasattr(trace, "to_plotly_json") else dict(trace)
    out = {}
    for k in _DATA_KEYS:
        if k in d:
            v = d[k]
            if isinstance(v, np.ndarray) and v.dtype.kind == "f":
                v = v.astype(np.float32)
            out[k] = v
    return out


def _frames(keys: Sequence[Any], names: Sequence[str], make_traces: Callable[[Any], Sequence[Any]],
            frame_layout: Callable[[Any], Mapping] | None, n_fixed: int = 0) -> tuple[list, list]:
    import plotly.graph_objects as go

    frames, first = [], None
    for key, name in zip(keys, names):
        data = list(make_traces(key))
        if first is None:
            first = data
        elif len(data) != len(first):
            raise ValueError(f"make_traces: expected {len(first)} traces for every choice, received {len(data)} "
                             f"for {name!r}")
        frames.append(go.Frame(data=[_slim(t) for t in data], name=name, traces=list(range(n_fixed, n_fixed + len(data))),
                               layout=dict(frame_layout(key)) if frame_layout else None))
    return frames, first


def frame_figure(keys: Sequence[Any], make_traces: Callable[[Any], Sequence[Any]], *, labels: Sequence[str] | None = None,
                 control: str = "slider", prefix: str = "", active: int = 0, fig: Any = None,
                 frame_layout: Callable[[Any], Mapping] | None = None, fixed: Sequence[Any] = ()) -> Any:
    """A figure with one precomputed frame per key and a slider or dropdown to switch frames.

    Parameters
    ----------
    keys : sequence
        The choices; each is passed to ``make_traces``.
    make_traces : callable ``key -> list of plotly traces``
        The same number and kinds of traces for every key (axis assignments included).
    labels : sequence of str, optional
        Control labels (default ``str(key)``); also the frame names, so they must be unique.
    control : {"slider", "dropdown"}
    prefix : str
        Text before the current value (slider) or above the menu (dropdown).
    active : int
        Index of the choice shown first.
    fig : plotly Figure, optional
        A figure to fill (e.g. from ``make_subplots``); its layout is kept.
    frame_layout : callable ``key -> dict``, optional
        Layout changes of each frame (e.g. a title with the choice's numbers).
    fixed : sequence of plotly traces
        Traces shown under every choice (e.g. the measurement); stored once, not per frame.

    Returns
    -------
    plotly.graph_objects.Figure
    """
    import plotly.graph_objects as go

    keys = list(keys)
    if not keys:
        raise ValueError("keys: expected at least one choice, received none")
    labels = [str(k) for k in keys] if labels is None else [str(s) for s in labels]
    if len(labels) != len(keys) or len(set(labels)) != len(labels):
        raise ValueError(f"labels: expected {len(keys)} unique labels, received {labels}")
    if control not in ("slider", "dropdown"):
        raise ValueError(f"control: expected 'slider' or 'dropdown', received {control!r}")
    if not 0 <= active < len(keys):
        raise ValueError(f"active: expected an index in 0..{len(keys) - 1}, received {active}")
    fixed = list(fixed)
    frames, _ = _frames(keys, labels, make_traces, frame_layout, len(fixed))
    fig = go.Figure() if fig is None else fig
    fig.add_traces(fixed + list(frames[active].data))
    if frame_layout is not None:
        fig.update_layout(frame_layout(keys[active]))
    fig.frames = frames
    if control == "slider":
        steps = [dict(label=lab, method="animate", args=[[lab], _ANIMATE]) for lab in labels]
        fig.update_layout(sliders=[dict(active=active, steps=steps, currentvalue=dict(prefix=prefix),
                                        pad=dict(t=40))])
    else:
        buttons = [dict(label=lab, method="animate", args=[[lab], _ANIMATE]) for lab in labels]
        fig.update_layout(updatemenus=[dict(type="dropdown", active=active, buttons=buttons, x=0.0, xanchor="left",
                                            y=1.02, yanchor="bottom", showactive=True)])
        if prefix:
            fig.add_annotation(text=prefix, x=0.0, xref="paper", xanchor="right", y=1.02, yref="paper",
                               yanchor="bottom", showarrow=False)
    return fig


_EXPLORER_JS = """
(function() {
  var gd = document.getElementById('{plot_id}');
  if (!gd) { return; }
  var dims = %(dims)s, names = %(names)s, current = %(start)d;
  function show() {
    var sl = gd.layout.sliders || [], flat = 0;
    for (var j = 0; j < dims.length; j++) { flat = flat * dims[j] + ((sl[j] && sl[j].active) || 0); }
    if (flat === current) { return; }
    current = flat;
    Plotly.animate(gd, [names[flat]], {mode: 'immediate', frame: {duration: 0, redraw: true},
                                       transition: {duration: 0}});
  }
  gd.on('plotly_sliderchange', show);
  gd.on('plotly_relayout', show);
})();
"""


def explorer_figure(axes: Mapping[str, Sequence[Any]], make_traces: Callable[[tuple], Sequence[Any]], *,
                    labels: Mapping[str, Sequence[str]] | None = None, active: Mapping[str, int] | None = None,
                    fig: Any = None, frame_layout: Callable[[tuple], Mapping] | None = None,
                    fixed: Sequence[Any] = ()) -> StaticFigure:
    """Several sliders over a grid of precomputed choices (one frame per grid point).

    Parameters
    ----------
    axes : mapping ``slider name -> values``
        The grid; a frame is computed for every combination (keep the product small: every frame
        is in the page).
    make_traces : callable ``tuple of values -> list of plotly traces``
        Called with one value per axis, in the order of ``axes``.
    labels : mapping ``slider name -> labels``, optional
        Step labels (default ``str(value)``).
    active : mapping ``slider name -> index``, optional
        Starting position of each slider (default 0).
    fig : plotly Figure, optional
        A figure to fill; its layout is kept.
    frame_layout : callable ``tuple -> dict``, optional
        Layout changes of each frame.
    fixed : sequence of plotly traces
        Traces shown under every choice.

    Returns
    -------
    StaticFigure
        The HTML (the sliders are combined by a short script, so a plain ``Figure`` would not work).
    """
    import plotly.graph_objects as go

    names = list(axes)
    values = [list(axes[n]) for n in names]
    if not names or any(len(v) == 0 for v in values):
        raise ValueError(f"axes: expected at least one slider with at least one value, received "
                         f"{ {n: len(v) for n, v in zip(names, values)} }")
    labels = {n: [str(v) for v in axes[n]] for n in names} if labels is None else \
        {n: [str(s) for s in labels.get(n, [str(v) for v in axes[n]])] for n in names}
    for n, v in zip(names, values):
        if len(labels[n]) != len(v):
            raise ValueError(f"labels[{n!r}]: expected {len(v)} labels, received {len(labels[n])}")
    start = [int((active or {}).get(n, 0)) for n in names]
    for n, s, v in zip(names, start, values):
        if not 0 <= s < len(v):
            raise ValueError(f"active[{n!r}]: expected an index in 0..{len(v) - 1}, received {s}")
    grid = list(itertools.product(*values))
    idx = list(itertools.product(*[range(len(v)) for v in values]))
    frame_names = ["|".join(str(i) for i in ix) for ix in idx]
    fixed = list(fixed)
    frames, _ = _frames(grid, frame_names, make_traces, frame_layout, len(fixed))
    flat = int(np.ravel_multi_index(start, [len(v) for v in values]))
    fig = go.Figure() if fig is None else fig
    fig.add_traces(fixed + list(frames[flat].data))
    if frame_layout is not None:
        fig.update_layout(frame_layout(grid[flat]))
    fig.frames = frames
    # two columns of sliders under the plot, 90 px per row
    n = len(names)
    cols = 1 if n == 1 else 2
    rows = -(-n // cols)
    height = fig.layout.height or 500
    top = fig.layout.margin.t if fig.layout.margin.t is not None else 80
    bottom = 60 + 90 * rows
    fig.update_layout(height=height + 90 * rows, margin=dict(b=bottom))
    plot_px = height + 90 * rows - top - bottom
    sliders = [dict(name=name, active=s, currentvalue=dict(prefix=f"{name}: "), len=1.0 / cols - 0.04,
                    x=(k % cols) / cols, y=-(70 + 90 * (k // cols)) / plot_px, yanchor="top", pad=dict(t=10, r=10),
                    steps=[dict(label=lab, method="skip", args=[None], value=str(i))
                           for i, lab in enumerate(labels[name])])
               for k, (name, s) in enumerate(zip(names, start))]
    fig.update_layout(sliders=sliders)
    script = _EXPLORER_JS % dict(dims=json.dumps([len(v) for v in values]), names=json.dumps(frame_names),
                                 start=flat)
    return static_html(fig, post_script=script, n_frames=len(frames))
