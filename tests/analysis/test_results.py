"""softkoop.analysis.results: result rows beside the thesis's values, and the scorecard page."""
import json
import re

import numpy as np
import pytest

from softkoop.analysis.claims import Claim
from softkoop.analysis.results import ResultRow, is_far, is_identity, read_results, write_results
from softkoop.report.scorecard import scorecard_markdown

CLAIMS = {"a": Claim("q", "Table 1", "thesis text", "about", 1.0),
          "table3.1-x": Claim("q", "Table 3.1", "thesis text", "is", 10, by_construction="a count"),
          "sec3.3-claim": Claim("halves the error", "Sec. 3.3.4", "thesis text", "more than", 2.0),
          "ok": Claim("about 2 m", "Sec. x", "thesis code", "about", 2.0),
          "table3.1-linear-rho1": Claim("Table 3.1", "Table 3.1", "thesis text", "is", 10, by_construction="a count"),
          "fig3.4-gain": Claim("improves", "Fig. 3.4", "thesis text", "more than", 1.0, randomized=True)}


def test_write_read_roundtrip(tmp_path):
    p = write_results("chx", [ResultRow("a", "claim (3.1)", 1.0, np.float64(2.0), "m", False),
                              {"id": "b", "description": "d", "thesis": "text", "ours": 3, "unit": "",
                               "holds": None}], tmp_path, claims=CLAIMS)
    rows = read_results(p)
    assert [r["id"] for r in rows] == ["a", "b"]
    assert rows[0]["ours"] == 2.0 and isinstance(rows[0]["ours"], float)
    assert "section" not in rows[0] and "kind" not in rows[0] and "quote" not in rows[1]
    assert rows[0]["holds"] is False and rows[0]["test"].startswith("within ±25 % of 1")


def test_optional_section_and_kind_roundtrip(tmp_path):
    p = write_results("chx", [ResultRow("table3.1-x", "basis count", 10, 10, "", True, section="table-3-1",
                                        kind="identity")], tmp_path, claims=CLAIMS)
    row = read_results(p)[0]
    assert row["section"] == "table-3-1" and row["kind"] == "identity"


def test_old_files_without_optional_keys_read(tmp_path):
    path = tmp_path / "old.json"
    path.write_text(json.dumps([{"id": "a", "description": "d", "thesis": 1, "ours": 1, "unit": "", "holds": True}]))
    assert read_results(path)[0]["id"] == "a"


def test_bad_rows(tmp_path):
    with pytest.raises(ValueError, match="duplicates"):
        write_results("c", [ResultRow("a", "", 1, 1, "", True)] * 2, tmp_path, claims=CLAIMS)
    with pytest.raises(ValueError, match="missing"):
        write_results("c", [{"id": "a"}], tmp_path)
    with pytest.raises(TypeError, match="holds"):
        ResultRow("a", "", 1, 1, "", "yes")
    with pytest.raises(ValueError, match="ours: expected a finite"):
        ResultRow("a", "", 1, float("nan"), "", True)
    with pytest.raises(ValueError, match="kind: expected one of"):
        ResultRow("a", "", 1, 1, "", True, kind="basis")
    with pytest.raises(ValueError, match="section: expected a non-empty"):
        ResultRow("a", "", 1, 1, "", True, section=" ")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"id": "a"}]))
    with pytest.raises(ValueError, match=r"lacks keys \['description'"):
        read_results(bad)


def test_identity_and_far_rules():
    assert is_identity({"id": "table3.1-linear-rho1"}) and is_identity({"id": "x", "kind": "identity"})
    assert not is_identity({"id": "table3.1-x", "kind": "claim"}) and not is_identity({"id": "table3.3-nn"})
    assert is_far({"ours": 14.1, "thesis": 4.5}) and is_far({"ours": 1.0, "thesis": 2.5})
    assert not is_far({"ours": 8.0, "thesis": 4.5}) and not is_far({"ours": "yes", "thesis": 1.0})


@pytest.fixture
def two_chapters(tmp_path):
    a = write_results("ch3_3_soft_arm", [
        ResultRow("table3.3-sim-nn", "Table 3.3: mean NRMSE of the neural net", 4.5, 14.1, "%", None),
        ResultRow("sec3.3-claim", "Koopman beats the baselines", "halves the error", "ties NLARX", "", False),
        ResultRow("ok", "a claim that holds", 2.0, 2.1, "m", True, section="sec-x")], tmp_path, claims=CLAIMS)
    b = write_results("ch3_2_three_link", [
        ResultRow("table3.1-linear-rho1", "Table 3.1 basis count", 10, 10, "", True),
        ResultRow("fig3.4-gain", "gain", "improves", 7.0, "ratio", True)], tmp_path, claims=CLAIMS)
    return [a, b]


def test_scorecard_groups_by_chapter_title_and_counts_identities_apart(two_chapters):
    md = scorecard_markdown(two_chapters, titles={"ch3_3_soft_arm": "3.3 Soft arm", "ch3_2_three_link": "3.2 Arm"})
    assert "## 3.3 Soft arm" in md and "## 3.2 Arm" in md and "## ch3_3" not in md
    assert "**2 of 3 judged claims hold, 1 do not; 1 rows agree by construction (not counted).**" in md
    assert "1 judged randomized claims still rest on one seed. 1 thesis values come from the thesis's code" in md
    assert "1 further values were measured without a claim to judge; 1 of them differ" in md
    # rule, summary; 3.3: judged + values; 3.2: judged + by construction
    assert md.count('<table class="sk-table') == 2 + 2 + 2
    assert "“halves the error” (thesis text, Sec. 3.3.4)" in md and "more than: &gt; 2" in md
    assert "1 seed (needs 3)" in md and "⚠ 3.13× the thesis" in md and "✘ does not hold" in md


def test_scorecard_links_each_row_to_its_section(two_chapters):
    md = scorecard_markdown(two_chapters, link=lambda ch, r: f"{ch}.html#t33" if r["id"].startswith("table3.3") else None)
    assert '<a href="ch3_3_soft_arm.html#t33">Table 3.3: mean NRMSE of the neural net</a>' in md
    assert '<a href="ch3_3_soft_arm.html#sec-x">a claim that holds</a>' in md
    assert '<a href="ch3_3_soft_arm.html">Koopman beats the baselines</a>' in md


def test_scorecard_keeps_every_word(tmp_path):
    long = "a description with many words " * 12 + "end-of-text"
    p = write_results("c", [ResultRow("x", long, "thesis claim " * 10, "ours " * 30, "", None)], tmp_path)
    md = scorecard_markdown([p])
    assert "end-of-text" in md and ("ours " * 30).strip() in md
    assert not re.search(r"…|\.\.\.", md)
