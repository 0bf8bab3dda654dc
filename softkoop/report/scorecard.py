"""The book's scorecard page, rendered from every chapter's ``results/<chapter>.json``.

Nothing is judged here: every verdict was set by :func:`softkoop.analysis.results.write_results` from the
row's claim (quote, place, source, rule) and is re-checked by :func:`softkoop.analysis.results.check_rows`
before the page is written.
"""
from __future__ import annotations

import html
import re
import unicodedata
from pathlib import Path
import os
from typing import Any, Callable, Mapping, Sequence

from ..analysis.claims import MIN_SEEDS, RULES, WORDINGS
from ..analysis.results import check_rows, is_by_construction, is_far, read_results
from .tables import Cell, Column, format_value, results_table, verdict_cell

__all__ = ["scorecard_markdown", "count_rows", "COUNT_KEYS"]

#: The counts of :func:`count_rows`, in the order of the summary table.
COUNT_KEYS = ("holds", "fails", "by_construction", "thesis_code", "one_seed", "unjudged", "far")


def count_rows(rows: Sequence[Mapping]) -> dict[str, int]:
    """Counts of one chapter's rows.

    ``holds`` / ``fails``: judged claims (thesis text or code, and project goals) not arranged by
    construction; ``by_construction``: judged rows whose agreement was arranged (calibrated, emulated, a
    definition), counted apart; ``thesis_code``: rows whose thesis value comes from the thesis's code, not
    its text; ``one_seed``: judged randomized claims measured on fewer than 3 seeds; ``unjudged``: values
    without a claim, ``far`` of them more than 2x from the thesis's value.
    """
    judged = [r for r in rows if r.get("holds") is not None]
    real = [r for r in judged if not is_by_construction(r)]
    free = [r for r in rows if r.get("holds") is None]
    return {"holds": sum(r["holds"] is True for r in real), "fails": sum(r["holds"] is False for r in real),
            "by_construction": sum(is_by_construction(r) for r in judged),
            "thesis_code": sum(r.get("source") == "thesis code" for r in rows),
            "one_seed": sum(bool(r.get("randomized")) and len(r.get("seeds") or {0: 0}) < MIN_SEEDS for r in judged),
            "unjudged": len(free), "far": sum(is_far(r) for r in free)}


def _seeds_text(r: Mapping) -> str | None:
    if r.get("seeds"):
        k, n = r.get("agree", [0, len(r["seeds"])])
        vals = ", ".join(f"{s}: {format_value(v)}" for s, v in r["seeds"].items())
        return f"median of {n} seeds, {k} of {n} agree ({vals})"
    if r.get("randomized"):
        return f"1 seed (needs {MIN_SEEDS})"
    return None


def _judged_table(rows: Sequence[Mapping], href: Callable[[Mapping], str]) -> Any:
    body = []
    for r in rows:
        where = f"{r.get('source', '')}, {r.get('place', '')}"
        body.append({"claim": Cell(r.get("description"), href=href(r)),
                     "quote": Cell(r.get("quote"), text=f"“{r.get('quote', '')}” ({where})"),
                     "thesis": r.get("thesis"), "ours": r.get("ours"), "unit": r.get("unit") or "",
                     "test": f"{r.get('rule')}: {r.get('test')}", "seeds": _seeds_text(r),
                     "why": r.get("by_construction"),
                     "verdict": verdict_cell(r.get("holds"), r.get("ours"), r.get("thesis"))})
    cols = [Column("claim", "claim", align="left"), Column("quote", "the thesis's words (source, place)", align="left"),
            Column("thesis", "thesis"), Column("ours", "ours"), Column("unit", "unit", align="left"),
            Column("test", "rule: test", align="left"), Column("seeds", "seeds", align="left")]
    if any(r.get("by_construction") for r in rows):
        cols.append(Column("why", "arranged by", align="left"))
    cols.append(Column("verdict", "verdict", align="left"))
    return results_table(body, cols, caption=None)


def _values_table(rows: Sequence[Mapping], href: Callable[[Mapping], str]) -> Any:
    body = [{"claim": Cell(r.get("description"), href=href(r)), "thesis": r.get("thesis"), "ours": r.get("ours"),
             "unit": r.get("unit") or "", "source": f"{r['source']}, {r['place']}" if r.get("source") else None,
             "verdict": verdict_cell(None, r.get("ours"), r.get("thesis"))} for r in rows]
    return results_table(body, [Column("claim", "value", align="left"), Column("thesis", "thesis"),
                                Column("ours", "ours"), Column("unit", "unit", align="left"),
                                Column("source", "source of the thesis value", align="left"),
                                Column("verdict", "", align="left")], caption=None)


def scorecard_markdown(paths: Sequence[str | os.PathLike], *, titles: Mapping[str, str] | None = None,
                       link: Callable[[str, Mapping], str | None] | None = None) -> str:
    """The book's scorecard page (MyST Markdown with HTML tables) from every chapter's results file.

    Parameters
    ----------
    paths : sequence of path-like
        ``results/<chapter>.json`` files; the file stem is the chapter's page name.
    titles : mapping, optional
        Chapter page name -> chapter title (default: the page name).
    link : callable, optional
        ``(chapter, row) -> href`` of the section that measured a row (default: the row's ``section``
        anchor on the chapter page, else the chapter page).

    Raises
    ------
    ValueError
        When a verdict of a file does not follow from its value and its test (:func:`check_rows`).
    """
    titles = dict(titles or {})

    def href(chapter: str, row: Mapping) -> str:
        if link is not None:
            h = link(chapter, row)
            if h:
                return h
        return f"{chapter}.html" + (f"#{row['section']}" if row.get("section") else "")

    chapters = [(Path(p).stem, read_results(p)) for p in sorted(paths, key=str)]
    faults = [f"{name}: {f}" for name, rows in chapters for f in check_rows(rows)]
    if faults:
        raise ValueError("paths: verdicts that do not follow from their tests:\n" + "\n".join(faults))
    total = dict.fromkeys(COUNT_KEYS, 0)
    summary = []
    for name, rows in chapters:
        c = count_rows(rows)
        for k in total:
            total[k] += c[k]
        summary.append({"chapter": Cell(titles.get(name, name), href=f"#{_anchor(titles.get(name, name))}"), **c})
    summary.append({"chapter": Cell("all chapters", text="all chapters"), **total})
    rule_rows = [{"rule": k, "words": WORDINGS[k], "test": v} for k, v in RULES.items()]
    lines = [
        "# Scorecard", "",
        "Every number below was measured by executing the chapter notebooks (`make book`). Each judged row "
        "quotes the thesis's words and where they stand, says where its value comes from (*thesis text*, "
        "*thesis code* — the saved runs of the thesis's own code — or a *project goal*), and turns the words "
        "into a test by one written rule (below). The verdict is the test applied to our value; the page is "
        "not written if any verdict does not follow from its value and test. A claim measured on random "
        f"draws is judged on the median over its seeds (at least {MIN_SEEDS} for a full verdict; rows with "
        "one seed say so). Rows whose agreement was arranged (noise calibrated to the thesis's value, a rate "
        "set by an emulator, a definition or identity) are shown apart and not counted as reproduced.", "",
        f"**{total['holds']} of {total['holds'] + total['fails']} judged claims hold, {total['fails']} do not; "
        f"{total['by_construction']} rows agree by construction (not counted).** {total['one_seed']} judged "
        f"randomized claims still rest on one seed. {total['thesis_code']} thesis values come from the "
        f"thesis's code, not its text. {total['unjudged']} further values were measured without a claim to "
        f"judge; {total['far']} of them differ from the thesis's value by more than 2×.", "",
        "**The rule** (the thesis's wording → the test):", "",
        _html(results_table(rule_rows, [Column("rule", "rule", align="left"),
                                        Column("words", "the thesis's wording", align="left"),
                                        Column("test", "test", align="left")])), "",
        _html(results_table(summary, [
            Column("chapter", "chapter", align="left"), Column("holds", "✔ holds"),
            Column("fails", "✘ does not hold"), Column("by_construction", "by construction"),
            Column("thesis_code", "thesis-code values"), Column("one_seed", "one seed only"),
            Column("unjudged", "— no claim"), Column("far", "⚠ > 2× off (no claim)")])), ""]
    for name, rows in chapters:
        title = titles.get(name, name)
        judged = [r for r in rows if r.get("holds") is not None and not is_by_construction(r)]
        arranged = [r for r in rows if r.get("holds") is not None and is_by_construction(r)]
        free = [r for r in rows if r.get("holds") is None]
        lines += [f"## {title}", "", f'<p>Measured on the page <a href="{name}.html">{html.escape(title)}</a>.</p>', ""]
        for label, subset, table in (("Judged claims", judged, _judged_table),
                                     ("By construction (not counted as reproduced)", arranged, _judged_table),
                                     ("Measured values without a claim", free, _values_table)):
            if subset:
                lines += [f"**{label}**", "", _html(table(subset, lambda r, n=name: href(n, r))), ""]
    return "\n".join(lines)


def _anchor(title: str) -> str:
    # the HTML id docutils gives a section heading (docutils.nodes.make_id, without importing docutils)
    text = unicodedata.normalize("NFKD", title).encode("ascii", "ignore").decode().lower()
    text = re.sub(r"[^a-z0-9]+", "-", text).strip("-")
    return re.sub(r"^[^a-z]+", "", text)


def _html(table: Any) -> str:
    # one line of raw HTML is one MyST HTML block
    return table._repr_html_().replace("\n", " ")
