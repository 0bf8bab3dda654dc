"""softkoop.report.interactive and .explorers: kernel-free figures with precomputed frames."""
import json

import numpy as np
import plotly.graph_objects as go
import pytest

from softkoop.report import interactive as ia
from softkoop.report.explorers import lasso_slider, path_picker, rollout_picker, zonotope_explorer


@pytest.fixture(autouse=True)
def _fresh_page(monkeypatch):
    monkeypatch.delenv("SOFTKOOP_PLOTLYJS", raising=False)
    ia.reset_page()
    yield
    ia.reset_page()


def _line(k):
    return [go.Scatter(x=[0, 1], y=[k, 2 * k])]


def test_frame_figure_slider_and_dropdown():
    fig = ia.frame_figure([1, 2, 3], _line, prefix="k = ", active=1)
    assert [f.name for f in fig.frames] == ["1", "2", "3"]
    assert fig.data[0].y == (2, 4)                                  # the active choice is shown
    steps = fig.layout.sliders[0].steps
    assert [list(s.args[0]) for s in steps] == [["1"], ["2"], ["3"]] and steps[0].method == "animate"
    fig = ia.frame_figure(["a", "b"], lambda k: _line(len(k)), control="dropdown")
    assert len(fig.layout.updatemenus[0].buttons) == 2


def test_frame_figure_fixed_traces_are_stored_once():
    fixed = [go.Scatter(x=[0, 1], y=[5, 5], name="measured")]
    fig = ia.frame_figure([1, 2], _line, fixed=fixed)
    assert len(fig.data) == 2 and fig.data[0].name == "measured"
    assert all(list(f.traces) == [1] and len(f.data) == 1 for f in fig.frames)


def test_frame_figure_errors():
    with pytest.raises(ValueError, match="make_traces: expected 1 traces"):
        ia.frame_figure([1, 2], lambda k: _line(k) * k)
    with pytest.raises(ValueError, match="control"):
        ia.frame_figure([1], _line, control="knob")
    with pytest.raises(ValueError, match="labels"):
        ia.frame_figure([1, 2], _line, labels=["x", "x"])
    with pytest.raises(ValueError, match="active"):
        ia.frame_figure([1, 2], _line, active=2)


def test_plotlyjs_embedded_once_per_page(monkeypatch):
    a = ia.static_html(go.Figure(_line(1)))
    b = ia.static_html(go.Figure(_line(2)))
    assert a.size_bytes > 1_000_000 > b.size_bytes                 # plotly.js (~4.8 MB) only in the first
    assert "<div" in b._repr_html_()
    with pytest.raises(TypeError, match="fig"):
        ia.static_html({"data": []})


def test_plotlyjs_from_a_url_is_referenced_once_per_page(monkeypatch):
    monkeypatch.setenv("SOFTKOOP_PLOTLYJS", "_static/vendor/plotly.min.js")
    c = ia.static_html(go.Figure(_line(3)))
    d = ia.static_html(go.Figure(_line(4)))
    assert 'src="_static/vendor/plotly.min.js"' in c.html and c.size_bytes < 100_000
    assert "plotly.min.js" not in d.html                             # one script tag per page
    ia.reset_page()
    monkeypatch.setenv("SOFTKOOP_PLOTLYJS", "https://example.org/plotly")
    with pytest.raises(ValueError, match="SOFTKOOP_PLOTLYJS: expected the URL of a script ending in '.js'"):
        ia.static_html(go.Figure(_line(5)))


def test_figures_follow_the_text_column(monkeypatch):
    monkeypatch.setenv("SOFTKOOP_PLOTLYJS", "plotly.min.js")
    fig = go.Figure(_line(1), layout=dict(width=1000, height=300))
    out = ia.static_html(fig)
    assert fig.layout.width is None and fig.layout.autosize is True
    assert '"responsive": true' in out.html and '"width":1000' not in out.html.replace(" ", "")


def test_explorer_figure_one_frame_per_grid_point():
    out = ia.explorer_figure({"a": [1, 2, 3], "b": [10, 20]}, lambda k: _line(k[0] * k[1]), active={"a": 2, "b": 1})
    assert out.n_frames == 6
    assert "plotly_sliderchange" in out.html and '"2|1"' in out.html
    with pytest.raises(ValueError, match="active"):
        ia.explorer_figure({"a": [1]}, lambda k: _line(k[0]), active={"a": 1})


def test_downsample():
    k = ia.downsample(1001, 11)
    assert k[0] == 0 and k[-1] == 1000 and len(k) == 11
    np.testing.assert_array_equal(ia.downsample(5, 10), np.arange(5))
    with pytest.raises(ValueError, match="max_points"):
        ia.downsample(5, 1)


def test_zonotope_explorer_on_the_thesis_platform():
    import softkoop.fluid as fl
    from softkoop.fluid import designs as ds

    out = zonotope_explorer(ds.thesis_platform, fl.force_zonotope, [[48, 60], [-48], [-85, 0]], [0.0], [0.0],
                            error=fl.FreeGeometryError)
    assert out.n_frames == 4
    assert "outside the model" in out.html                          # Gamma3 = 0 is outside (2.9)'s domain
    assert "authority: yes" in out.html                             # the thesis design (Fig. 2.10)


def test_pickers_and_lasso_slider():
    t = np.linspace(0, 1, 50)
    Y = np.column_stack([np.sin(t), np.cos(t)])
    out = rollout_picker(t, Y, {"m1": Y, "m2": Y + 0.1}, output_names=["a", "b"])
    assert out.n_frames == 2
    path = {"c1": {"K": Y}, "c2": {"K": Y * 2}}
    out = path_picker(path, Y, series={"c1": {"K": (t, t)}, "c2": {"K": (t, 2 * t)}}, true_values={"c1": 1, "c2": 2})
    assert out.n_frames == 2
    with pytest.raises(ValueError, match="curves"):
        path_picker({"c1": {"K": Y}, "c2": {"L": Y}}, Y)
    A = [np.eye(3), np.diag([1.0, 0, 0])]
    out = lasso_slider([0, 50], {False: [1, 2], True: [1, 1.1]}, {False: [1, 0.3], True: [1, 0.8]},
                       {False: A, True: A})
    assert out.n_frames == 2
    with pytest.raises(ValueError, match="output_names"):
        rollout_picker(t, Y, {"m": Y}, output_names=["a"])
