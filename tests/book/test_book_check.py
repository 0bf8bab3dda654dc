"""book/check.py without a browser: table counting, anchor checking and the pass/fail rules.

The browser run itself (headless Chromium) is part of ``make book``; these tests cover the Python
logic that decides what a page prints and when a page fails.
"""
import importlib.util
import json
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("book_check", Path(__file__).resolve().parents[2] / "book" / "check.py")
check = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check)


def test_gfm_tables_counts_header_plus_separator():
    text = "| a | b |\n|---|---:|\n| 1 | 2 |\n\nno table | here\n\n|x|\n|:--|\n"
    assert check.gfm_tables(text) == 2
    assert check.gfm_tables("a | b\n---\n") == 0           # a setext heading, not a table


def test_expected_tables_of_a_notebook(tmp_path, monkeypatch):
    nb = {"cells": [
        {"cell_type": "markdown", "metadata": {}, "source": ["| a |\n", "|---|\n", "| 1 |\n"]},
        {"cell_type": "code", "metadata": {}, "outputs": [
            {"output_type": "display_data", "data": {"text/html": ['<table class="sk-table"></table>'],
                                                     "text/markdown": ["| x |\n|---|\n"]}},
            {"output_type": "display_data", "data": {"text/markdown": ["| x |\n|---|\n| 2 |\n"]}}]},
        {"cell_type": "code", "metadata": {"tags": ["remove-output"]}, "outputs": [
            {"output_type": "display_data", "data": {"text/html": ["<table></table>"]}}]}]}
    (tmp_path / "ch.ipynb").write_text(json.dumps(nb))
    (tmp_path / "page.md").write_text("| a |\n|---|\n\n<table></table>\n")
    monkeypatch.setattr(check, "BOOK", tmp_path)
    assert check.expected_tables("ch.html") == (2, 1)      # html wins over markdown in one output
    assert check.expected_tables("page.html") == (None, 2)
    assert check.expected_tables("genindex.html") == (None, None)


def test_broken_anchors(tmp_path, monkeypatch):
    (tmp_path / "a.html").write_text('<section id="s1"></section><a href="b.html#t">x</a><a href="#s1">y</a>'
                                     '<a href="#nope">z</a><a href="https://e.org/#q">e</a><a href="c.html#k">c</a>')
    (tmp_path / "b.html").write_text('<div id="t"></div>')
    monkeypatch.setattr(check, "HTML", tmp_path)
    assert check.broken_anchors("a.html", {}) == ["a.html#nope", "c.html#k"]


def _rec(**kw):
    base = {"page": "p.html", "console_errors": [], "failed_requests": [], "text_tables": 0, "tables": 2,
            "output_tables": 2, "expected_output_tables": 2, "expected_prose_tables": 0, "controls": [],
            "images": [], "broken_anchors": []}
    return base | kw


@pytest.mark.parametrize("change, reason", [
    ({"console_errors": ["TypeError: x"]}, "1 console errors"),
    ({"failed_requests": ["/f.woff2 (HTTP 404)"]}, "1 failed requests"),
    ({"text_tables": 1}, "tables left as text"),
    ({"output_tables": 1}, "output tables 1 != printed 2"),
    ({"controls": [{"figure": 0, "kind": "slider", "index": 0, "steps": 3, "changed": 1, "unchanged": ["b"],
                    "errors": []}]}, "1 steps change nothing"),
    ({"broken_anchors": ["x.html#y"]}, "links to a missing section"),
    ({"machine_paths": ["/work/main/results/ch2.json"]}, "machine paths in the page"),
    ({"scorecard": {"sections": 9, "filters": {k: {"expected": 3, "shown": 3, "wrong": 0} for k in
                                                ("all", "holds", "fails", "none", "far")} | {"fails": {
                                                    "expected": 2, "shown": 3, "wrong": 1}},
                    "fold_hides": True, "unfold_shows": True}}, "scorecard controls"),
    ({"scorecard": {"sections": 9, "filters": {k: {"expected": 3, "shown": 3, "wrong": 0} for k in
                                                ("all", "holds", "fails", "none", "far")},
                    "fold_hides": False, "unfold_shows": True}}, "scorecard controls")])
def test_judge_fails_a_page_for_each_problem(change, reason):
    assert check.judge(_rec()) == []
    problems = check.judge(_rec(**change))
    assert len(problems) == 1 and reason in problems[0]


def test_a_working_scorecard_passes():
    sc = {"sections": 9, "filters": {k: {"expected": 3, "shown": 3, "wrong": 0} for k in
                                     ("all", "holds", "fails", "none", "far")}, "fold_hides": True, "unfold_shows": True}
    assert check.judge(_rec(scorecard=sc)) == []


def test_without_chromium_the_check_says_so(monkeypatch, capsys):
    monkeypatch.setattr(check, "find_chromium", lambda: None)
    assert check.main(["--if-available"]) == 0
    assert check.main([]) == 2
    out = capsys.readouterr().out
    assert "BROWSER CHECK NOT RUN: no Chromium" in out


def test_a_passed_page_is_reused_only_while_its_html_static_files_and_check_are_unchanged(tmp_path, monkeypatch):
    html, out = tmp_path / "html", tmp_path / "check"
    (html / "_static").mkdir(parents=True)
    out.mkdir()
    (html / "a.html").write_text("<p>a</p>")
    (html / "b.html").write_text("<p>b</p>")
    (html / "_static" / "s.css").write_text("p {}")
    monkeypatch.setattr(check, "HTML", html)
    monkeypatch.setattr(check, "OUT", out)
    check._static_digest.cache_clear()
    d = {p: check.page_digest(p) for p in ("a.html", "b.html")}
    (out / "report.json").write_text(json.dumps([
        {"page": "a.html", "problems": [], "digest": d["a.html"]},
        {"page": "b.html", "problems": ["1 console errors"], "digest": d["b.html"]}]))
    assert [r["page"] for r in check.unchanged_passes(d)] == ["a.html"]          # b failed: opened again
    (html / "a.html").write_text("<p>a, edited</p>")
    assert check.unchanged_passes({p: check.page_digest(p) for p in d}) == []
    (html / "a.html").write_text("<p>a</p>")
    (html / "_static" / "s.css").write_text("p { color: red }")                   # a static file changed
    check._static_digest.cache_clear()
    assert check.unchanged_passes({p: check.page_digest(p) for p in d}) == []
    check._static_digest.cache_clear()


def test_two_checks_started_side_by_side_install_puppeteer_once(tmp_path, monkeypatch):
    """The page check and the JupyterLab check run ensure_node_modules at the same time on a fresh
    clone; two ``npm ci`` at once deleted each other's node_modules ("Cannot find module")."""
    import subprocess
    import threading
    import time

    node = tmp_path / "node"
    monkeypatch.setattr(check, "NODE_DIR", node)
    runs = []

    def fake_npm(cmd, cwd, check, env):          # an install that takes a while, like npm ci
        runs.append(cmd)
        time.sleep(0.3)
        pkg = Path(cwd) / "node_modules" / "puppeteer-core"
        pkg.mkdir(parents=True, exist_ok=True)
        (pkg / "package.json").write_text("{}")

    monkeypatch.setattr(subprocess, "run", fake_npm)
    found = []
    threads = [threading.Thread(target=lambda: found.append(check.ensure_node_modules())) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(runs) == 1, f"npm ci ran {len(runs)} times"
    assert found == [node / "node_modules"] * 2
    assert (node / "node_modules" / "puppeteer-core" / "package.json").exists()
