"""The book's kernel-free interactive figures, built on :mod:`softkoop.report.interactive`.

=============================  ===========================================================
:func:`zonotope_explorer`      Ch. 2: force zonotope (2.23) against fiber angles and state
:func:`rollout_picker`         Ch. 3.2: validation rollout of any realization x rho
:func:`path_picker`            Ch. 4.2 / 5.2: tracked paths and a time series per choice
:func:`lasso_slider`           Ch. 4.3: Fig. 4.5 sweep with the sparsity of A-hat per lambda
=============================  ===========================================================

Every builder returns a :class:`~softkoop.report.interactive.StaticFigure` (display it as a cell
output); its width follows the text column (no figure is wider than the page), its height is fixed. Units: the zonotope in N and mN m, positions as given by the caller.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .interactive import StaticFigure, downsample, explorer_figure, frame_figure, static_html

__all__ = ["zonotope_explorer", "rollout_picker", "path_picker", "lasso_slider"]

_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]
_DASHES = ["solid", "dash", "dot", "dashdot", "longdash", "longdashdot"]


def zonotope_explorer(build: Callable[[tuple], Any], zonotope: Callable[[Any, Sequence[float]], Any],
                      gammas: Sequence[Sequence[float]], dz_mm: Sequence[float], twist_deg: Sequence[float], *,
                      active: Mapping[str, int] | None = None, xrange=(-35, 15), yrange=(-260, 260),
                      error: type[Exception] = ValueError) -> StaticFigure:
    """Sliders over three fiber angles, the extension and the twist; the zonotope of each choice.

    Parameters
    ----------
    build : callable ``(g1, g2, g3) in deg -> arrangement``
        E.g. :func:`softkoop.fluid.designs.thesis_platform`.
    zonotope : callable ``(arrangement, x) -> ForceZonotope``
        E.g. :func:`softkoop.fluid.force_zonotope`; ``x = [dz (m), twist (rad)]``.
    gammas : three sequences of float
        Fiber angles in deg offered by each of the three sliders.
    dz_mm, twist_deg : sequences of float
        Extensions (mm) and twists (deg) offered.
    error : exception type
        Raised by ``build``/``zonotope`` outside the model's domain; such a choice shows an empty plot.
    """
    import plotly.graph_objects as go

    if len(gammas) != 3:
        raise ValueError(f"gammas: expected three sequences of fiber angles, received {len(gammas)}")

    def compute(key):
        g1, g2, g3, dz, tw = key
        try:
            z = zonotope(build((g1, g2, g3)), [dz * 1e-3, np.radians(tw)])
            return z, z.vertices, z.generators
        except error:
            return None, np.zeros((0, 2)), np.zeros((3, 2))

    cache: dict = {}

    def traces(key):
        z, v, g = cache.setdefault(key, compute(key))
        v = np.vstack([v, v[:1]]) if len(v) else v
        out = [go.Scatter(x=v[:, 0], y=v[:, 1] * 1e3, fill="toself", mode="lines", line=dict(color="#7f7f7f"),
                          opacity=0.5, name="zonotope", hoverinfo="skip")]
        for i in range(3):
            out.append(go.Scatter(x=np.array([0.0, g[i, 0]]), y=np.array([0.0, g[i, 1] * 1e3]), mode="lines+markers",
                                  line=dict(color=_COLORS[i], width=3), marker=dict(symbol=["circle", "arrow"],
                                  angleref="previous", size=[4, 12]), name=f"FREE {i + 1} at p max"))
        return out

    def title(key):
        z = cache.setdefault(key, compute(key))[0]
        if z is None:
            text = "outside the model's domain"
        else:
            text = f"area {z.measure * 1e3:.1f} N mN m, authority: {'yes' if z.has_authority() else 'no'}"
        return dict(title=dict(text=text))

    axes = {"Gamma1 (deg)": list(gammas[0]), "Gamma2 (deg)": list(gammas[1]), "Gamma3 (deg)": list(gammas[2]),
            "dz (mm)": list(dz_mm), "twist (deg)": list(twist_deg)}
    fig = go.Figure(layout=dict(height=620, xaxis=dict(title="F_z (N)", range=list(xrange)),
                                yaxis=dict(title="M_z (mN m)", range=list(yrange)),
                                legend=dict(orientation="h", y=1.0, yanchor="bottom", x=1, xanchor="right"),
                                margin=dict(t=90)))
    return explorer_figure(axes, traces, active=active, fig=fig, frame_layout=title)


def rollout_picker(t: Any, measured: Any, predictions: Mapping[str, Any], *, output_names: Sequence[str],
                   unit: str = "m", active: str | None = None, max_points: int = 200,
                   clip: float = 5.0, title: str = "") -> StaticFigure:
    """A dropdown over models; each shows its free-run prediction of every output beside the measurement.

    Parameters
    ----------
    t : array_like, shape (T,)
        Time in s.
    measured : array_like, shape (T, n)
    predictions : mapping ``model name -> (T, n) array``
        Values beyond ``clip`` in magnitude (diverged predictions) are not drawn.
    output_names : sequence of str, length n
        Subplot titles (e.g. ``a1 .. b3``).
    """
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    t = np.asarray(t, dtype=float)
    Y = np.asarray(measured, dtype=float)
    n = Y.shape[1]
    if len(output_names) != n:
        raise ValueError(f"output_names: expected {n} names, received {len(output_names)}")
    names = list(predictions)
    if not names:
        raise ValueError("predictions: expected at least one model, received none")
    k = downsample(len(t), max_points)
    cols = 3 if n % 3 == 0 else 2
    rows = int(np.ceil(n / cols))
    fig = make_subplots(rows=rows, cols=cols, subplot_titles=[f"{s} ({unit})" for s in output_names],
                        shared_xaxes=True, vertical_spacing=0.12)
    fig.update_layout(height=260 * rows + 120, legend=dict(orientation="h", y=-0.12), title=title,
                      margin=dict(t=110))
    fig.update_xaxes(title_text="t (s)", row=rows)

    def ax(i):
        return dict(xaxis=f"x{i + 1 if i else ''}", yaxis=f"y{i + 1 if i else ''}")

    fixed = [go.Scatter(x=t[k], y=Y[k, i], mode="lines", line=dict(color="black", width=1.5), name="measured",
                        legendgroup="m", showlegend=i == 0, **ax(i)) for i in range(n)]

    def traces(name):
        P = np.asarray(predictions[name], dtype=float)[k]
        P = np.where(np.abs(P) < clip, P, np.nan)
        return [go.Scatter(x=t[k], y=P[:, i], mode="lines", line=dict(color=_COLORS[1], width=1.5, dash="dash"),
                           name="predicted", legendgroup="p", showlegend=i == 0, **ax(i)) for i in range(n)]

    start = names.index(active) if active in names else 0
    fig = frame_figure(names, traces, control="dropdown", prefix="model ", active=start, fig=fig, fixed=fixed)
    return static_html(fig)


def path_picker(choices: Mapping[str, Mapping[str, Any]], reference: Any, *,
                series: Mapping[str, Mapping[str, tuple[Any, Any]]] | None = None, control: str = "dropdown",
                prefix: str = "", xy_titles=("x (m)", "y (m)"), series_titles=("t (s)", ""), invert_y: bool = False,
                true_values: Mapping[str, float] | None = None, max_points: int = 400,
                title: str = "") -> StaticFigure:
    """Tracked paths over a reference (left) and a time series per curve (right), one frame per choice.

    Parameters
    ----------
    choices : mapping ``choice -> {curve name -> (T, 2) path}``
        Every choice has the same curve names (e.g. one controller, or all controllers under a load).
    reference : array_like (T, 2), or mapping ``choice -> (T, 2)``
    series : mapping ``choice -> {curve name -> (t, values)}``, optional
        E.g. the tracking error or the load estimate over time.
    true_values : mapping ``choice -> float``, optional
        A dotted horizontal line on the right panel (e.g. the true load).
    invert_y : bool
        Draw the second coordinate downward (the arms' ``b`` points down).
    """
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    keys = list(choices)
    if not keys:
        raise ValueError("choices: expected at least one choice, received none")
    curves = list(choices[keys[0]])
    for key in keys:
        if list(choices[key]) != curves:
            raise ValueError(f"choices[{key!r}]: expected the curves {curves}, received {list(choices[key])}")
    two = series is not None
    fig = make_subplots(rows=1, cols=2 if two else 1, column_widths=[0.5, 0.5] if two else None,
                        horizontal_spacing=0.12)
    fig.update_layout(height=520, title=title, margin=dict(t=100, b=110),
                      legend=dict(orientation="h", y=-0.2))
    fig.update_xaxes(title_text=xy_titles[0], row=1, col=1)
    fig.update_yaxes(title_text=xy_titles[1], row=1, col=1, scaleanchor="x", scaleratio=1,
                     autorange="reversed" if invert_y else True)
    if two:
        fig.update_xaxes(title_text=series_titles[0], row=1, col=2)
        fig.update_yaxes(title_text=series_titles[1], row=1, col=2)
    style = {c: dict(color=_COLORS[i % len(_COLORS)], dash=_DASHES[i % len(_DASHES)]) for i, c in enumerate(curves)}
    per_choice_ref = isinstance(reference, Mapping)

    def ref_of(key):
        return np.asarray(reference[key] if per_choice_ref else reference, dtype=float)

    def thin(a):
        a = np.asarray(a, dtype=float)
        return a[downsample(len(a), max_points)]

    fixed = [] if per_choice_ref else [go.Scatter(x=thin(ref_of(keys[0]))[:, 0], y=thin(ref_of(keys[0]))[:, 1],
                                                  mode="lines", line=dict(color="#bbbbbb", width=6), name="reference")]

    def traces(key):
        out = [] if not per_choice_ref else [go.Scatter(x=thin(ref_of(key))[:, 0], y=thin(ref_of(key))[:, 1],
                                                        mode="lines", line=dict(color="#bbbbbb", width=6),
                                                        name="reference")]
        for c in curves:
            p = thin(choices[key][c])
            out.append(go.Scatter(x=p[:, 0], y=p[:, 1], mode="lines", line=dict(width=1.6, **style[c]), name=c,
                                  legendgroup=c))
        if two:
            for c in curves:
                tt, v = series[key][c]
                k = downsample(len(tt), max_points)
                out.append(go.Scatter(x=np.asarray(tt)[k], y=np.asarray(v)[k], mode="lines", line=dict(width=1.4,
                                      **style[c]), name=c, legendgroup=c, showlegend=False, xaxis="x2",
                                      yaxis="y2"))
            if true_values is not None:
                tt = np.asarray(series[key][curves[0]][0])
                out.append(go.Scatter(x=[tt[0], tt[-1]], y=[true_values[key]] * 2, mode="lines",
                                      line=dict(color="black", dash="dot", width=1), name="true value",
                                      xaxis="x2", yaxis="y2"))
        return out

    fig = frame_figure(keys, traces, control=control, prefix=prefix, fig=fig, fixed=fixed)
    return static_html(fig)


def lasso_slider(lambdas: Sequence[float], error: Mapping[bool, Sequence[float]], density: Mapping[bool, Sequence[float]],
                 patterns: Mapping[bool, Sequence[Any]], *, active: int = 0, cap: float = 2.0) -> StaticFigure:
    """Fig. 4.5 with a lambda slider: the error/density curves (a marker at lambda) and A-hat's non-zeros.

    Parameters
    ----------
    lambdas : sequence of float
    error, density : mapping ``with projection (bool) -> one value per lambda``
        Normalized prediction error (drawn capped at ``cap``) and fraction of non-zero entries.
    patterns : mapping ``with projection (bool) -> one (N, N) array per lambda``
        The fitted ``A-hat`` matrices (only their non-zero pattern is drawn).
    """
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    lam = [float(v) for v in lambdas]
    fig = make_subplots(rows=1, cols=3, column_widths=[0.4, 0.3, 0.3], horizontal_spacing=0.08,
                        subplot_titles=["error and density against lambda", "non-zeros of A-hat, without P",
                                        "non-zeros of A-hat, with P"])
    fig.update_layout(height=470, margin=dict(t=80, b=90), legend=dict(orientation="h", y=-0.25))
    fig.update_xaxes(title_text="lambda", row=1, col=1)
    fig.update_yaxes(title_text="normalized error (-) / density (-)", row=1, col=1)
    fixed = []
    for proj, dash in ((False, "solid"), (True, "dash")):
        tag = "with P" if proj else "without P"
        fixed.append(go.Scatter(x=lam, y=np.minimum(np.asarray(error[proj], float), cap), mode="lines",
                                line=dict(color=_COLORS[0], dash=dash), name=f"error, {tag}"))
        fixed.append(go.Scatter(x=lam, y=density[proj], mode="lines", line=dict(color=_COLORS[1], dash=dash),
                                name=f"density, {tag}"))
    for col in (2, 3):
        fig.update_yaxes(autorange="reversed", showticklabels=False, row=1, col=col)
        fig.update_xaxes(showticklabels=False, row=1, col=col)

    def traces(i):
        out = [go.Scatter(x=[lam[i]] * 4, y=[min(error[False][i], cap), density[False][i], min(error[True][i], cap),
                                             density[True][i]], mode="markers", marker=dict(color="black", size=9,
                                             symbol=["circle", "square", "circle-open", "square-open"]),
                          name="at this lambda")]
        for proj, ax in ((False, "2"), (True, "3")):
            nz = (np.abs(np.asarray(patterns[proj][i], float)) > 1e-12).astype(int)
            out.append(go.Heatmap(z=nz, colorscale=[[0, "white"], [1, "#1f77b4"]], showscale=False, zmin=0, zmax=1,
                                  xaxis=f"x{ax}", yaxis=f"y{ax}", hovertemplate="row %{y}, col %{x}<extra></extra>"))
        return out

    fig = frame_figure(list(range(len(lam))), traces, labels=[f"{v:g}" for v in lam], control="slider",
                       prefix="lambda = ", active=active, fig=fig, fixed=fixed)
    return static_html(fig)
