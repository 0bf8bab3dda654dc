"""softkoop.report.tables: the one results-table helper of the notebooks and the book."""
import re

import numpy as np
import pytest

from softkoop.analysis.results import ResultRow
from softkoop.report.tables import (Cell, Column, claims_table, format_value, ratio, results_table,
                                      verdict_cell)


@pytest.mark.parametrize("value, text", [
    (0.012345, "0.0123"), (1234.5, "1234"), (2.57e-9, "2.57·10⁻⁹"), (3.0e7, "3.00·10⁷"), (-0.5, "−0.500"),
    (0, "0"), (12000, "12\u2009000"), (None, "–"), (True, "yes"), (float("nan"), "NaN"), (float("inf"), "∞"),
    (np.float64(2.0), "2.00"), (np.int64(7), "7"), ("text", "text")])
def test_format_value_significant_digits(value, text):
    assert format_value(value) == text


def test_ratio_only_for_finite_numbers():
    assert ratio(14.1, 4.5) == pytest.approx(3.1333, rel=1e-4)
    assert ratio("yes", 1.0) is None and ratio(1.0, 0.0) is None and ratio(None, 2) is None
    assert ratio(True, 1.0) is None


def test_results_table_html_has_header_units_and_right_aligned_numbers():
    rows = [{"model": "linear", "err": 0.01234, "n": 10}, {"model": "bilinear", "err": 0.5, "n": 28}]
    t = results_table(rows, ["model", Column("err", "mean error", "m"), ("n", "dim psi")], caption="Table 3.1")
    h = t._repr_html_()
    assert h.startswith('<table class="sk-table')
    assert "<thead>" in h and "<tbody>" in h and h.count("<tr>") == 3
    assert "mean error [m]</th>" in h and "<caption" in h and "Table 3.1" in h
    assert re.search(r'<td style="text-align:right[^"]*">0\.0123</td>', h)
    assert re.search(r'<td style="text-align:left[^"]*">linear</td>', h)
    assert t.align == ("left", "right", "right")


def test_results_table_escapes_html_and_markdown_pipes():
    t = results_table([{"a": "<b>x|y</b>"}], ["a"])
    assert "&lt;b&gt;" in t._repr_html_() and "<b>" not in t._repr_html_()
    assert "x\\|y" in t.to_markdown()


def test_results_table_reads_attributes_and_cells():
    class Score:
        name, error = "K", 1.5
    t = results_table([Score()], [("name", "model"), Column("error", fmt=".1f")])
    assert t.text(0, "error") == "1.5"
    t = results_table([{"a": Cell(1.0, href="#x", color="red", text="one")}], ["a"])
    assert '<a href="#x">one</a>' in t._repr_html_() and "color:red" in t._repr_html_()
    assert "[one](#x)" in t.to_markdown()


def test_thesis_value_shown_beside_ours():
    t = results_table([{"v": 14.1, "tv": 4.5}], [Column("v", "NRMSE", "%", thesis="tv")])
    assert "thesis 4.50" in t._repr_html_()
    assert t.to_markdown().splitlines()[-1] == "| 14.1 (thesis 4.50) |"


def test_markdown_alignment_row():
    md = results_table([{"a": "x", "b": 1.0}], ["a", "b"]).to_markdown().splitlines()
    assert md[1] == "|:---|---:|"


def test_repr_is_the_table_not_the_dataclass():
    rows = [{"model": f"m{i}", "err": 0.1 * i} for i in range(30)]
    t = results_table(rows, ["model", Column("err", "error", "m")], caption="Table 3.1")
    assert repr(t) == t.to_markdown() and repr(t).startswith("**Table 3.1**")
    assert "Column(" not in repr(t) and "_Out(" not in repr(t)
    assert len(repr(t)) < 1000                                        # the dataclass repr was several kB
    untitled = results_table(rows[:2], ["model"])
    assert repr(untitled).splitlines()[0] == "Table (2 rows)"


def test_bad_input_is_named():
    with pytest.raises(KeyError, match=r"rows\[0\]: expected key 'b'"):
        results_table([{"a": 1}], ["b"])
    with pytest.raises(ValueError, match="columns: expected at least one"):
        results_table([{"a": 1}], [])
    with pytest.raises(TypeError, match=r"columns\[0\]"):
        results_table([{"a": 1}], [3])
    with pytest.raises(ValueError, match="align"):
        Column("a", align="centre")
    with pytest.raises(KeyError, match="column: expected one of"):
        results_table([{"a": 1}], ["a"]).text(0, "z")


def test_claims_table_verdicts_ratio_and_flag():
    rows = [ResultRow("a", "holds claim", 2.0, 2.2, "%", True),
            ResultRow("b", "failed claim", "monotone", "no", "", False),
            ResultRow("c", "Table 3.3 NN", 4.5, 14.1, "%", None),
            {"id": "d", "description": "close, unjudged", "thesis": 10, "ours": 12, "unit": "", "holds": None}]
    t = claims_table(rows, link=lambda r: f"#{r['id']}")
    assert [c.key for c in t.columns] == ["claim", "thesis", "ours", "unit", "ratio", "verdict"]
    assert t.text(0, "verdict") == "✔ holds" and t.text(1, "verdict") == "✘ does not hold"
    assert t.text(2, "verdict") == "⚠ 3.13× the thesis" and t.text(3, "verdict") == "— no claim judged"
    assert t.text(0, "ratio") == "1.10" and t.text(1, "ratio") == "–"
    h = t._repr_html_()
    assert h.count("sk-holds") == 1 and h.count("sk-fails") == 1 and h.count("sk-far") == 1
    assert '<a href="#c">Table 3.3 NN</a>' in h


def test_verdict_flags_far_values_on_judged_claims_too():
    c = verdict_cell(True, 10.0, 1.0)
    assert c.text.startswith("✔ holds ⚠") and "10.0×" in c.title
