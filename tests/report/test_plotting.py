"""softkoop.report.plotting: the book's one matplotlib style."""
import matplotlib

matplotlib.use("Agg")
import io  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from softkoop.report.plotting import BOOK_STYLE, MAX_WIDTH_IN, book_style, mark_lines, plot_channels  # noqa: E402


def test_text_is_readable_at_the_book_width():
    # the book column is ~780 px; a figure MAX_WIDTH_IN wide is shown at 780 px, i.e. 780/(72 * MAX_WIDTH_IN)
    # px per pt; a CSS pt is 4/3 px. The smallest text must still be >= 9 pt on screen.
    smallest = min(BOOK_STYLE[k] for k in ("font.size", "xtick.labelsize", "ytick.labelsize", "legend.fontsize"))
    on_screen_pt = smallest * min(780 / (72 * MAX_WIDTH_IN), 4 / 3) / (4 / 3)
    assert on_screen_pt >= 9.0 * 0.95


def test_cycle_combines_colours_and_line_styles():
    cyc = list(BOOK_STYLE["axes.prop_cycle"])
    assert len({c["color"] for c in cyc}) == len(cyc)
    assert cyc[0]["linestyle"] != cyc[1]["linestyle"] != cyc[2]["linestyle"]


def test_svg_keeps_text_and_is_reproducible():
    def svg():
        with book_style():
            fig, ax = plt.subplots()
            ax.plot([0, 1], [0, 1], label="a")
            ax.set_xlabel("t [s]")
            buf = io.StringIO()
            fig.savefig(buf, format="svg", metadata={"Date": None})
            plt.close(fig)
        return buf.getvalue()
    a, b = svg(), svg()
    assert "t [s]" in a                       # svg.fonttype none: text, not paths
    assert a == b


def test_plot_channels_labels_every_column_and_checks_shapes():
    fig, ax = plt.subplots()
    lines = plot_channels(ax, np.arange(5), np.zeros((5, 3)), ["u1", "u2", "u3"], ylabel="p [kPa]")
    assert [ln.get_label() for ln in lines] == ["u1", "u2", "u3"]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["u1", "u2", "u3"]
    mark_lines(ax)
    assert len({ln.get_marker() for ln in lines}) == 3
    with pytest.raises(ValueError, match="labels: expected 3 channel names, received 2"):
        plot_channels(ax, np.arange(5), np.zeros((5, 3)), ["u1", "u2"])
    with pytest.raises(ValueError, match=r"y: expected shape \(5, n\)"):
        plot_channels(ax, np.arange(5), np.zeros((4, 3)), ["u1", "u2", "u3"])
    plt.close(fig)


def test_use_book_style_prints_warnings_without_file_paths(monkeypatch):
    import warnings

    from softkoop.report.plotting import short_warning, use_book_style

    monkeypatch.setattr(warnings, "formatwarning", warnings.formatwarning)    # restored after the test
    assert "/work/x.py:3" in warnings.formatwarning("radius 1.02", RuntimeWarning, "/work/x.py", 3)
    use_book_style()
    assert warnings.formatwarning is short_warning         # what warnings.showwarning prints through
    assert warnings.formatwarning("radius 1.02", RuntimeWarning, "/work/x.py", 3, "y = f()") == \
        "RuntimeWarning: radius 1.02\n"
