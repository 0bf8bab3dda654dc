"""The scorecard: each chapter notebook writes its measured numbers beside the thesis's.

A results file ``results/<chapter>.json`` is a list of rows
``{"id", "description", "thesis", "ours", "unit", "holds"}`` with two optional keys, ``section``
(the anchor of the chapter section that measured the row) and ``kind`` (``"identity"`` for a
structural identity such as a basis count, ``"claim"`` or ``"measurement"``). ``thesis`` may be text
for a qualitative claim; ``holds`` is the honest verdict on the thesis's claim as measured here
(``True``, ``False``, or ``None`` where the comparison is not meaningful).

:func:`scorecard_markdown` turns every chapter's file into the book's scorecard page.
"""
from __future__ import annotations

import html
import json
import math
import os
import re
import unicodedata
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from .._io import write_text

__all__ = ["ResultRow", "write_results", "read_results", "scorecard_markdown", "results_dir",
           "is_identity", "is_far", "KINDS"]

_KEYS = ("id", "description", "thesis", "ours", "unit", "holds")
_OPTIONAL = ("section", "kind")
#: Values of the optional ``kind`` of a row.
KINDS = ("claim", "measurement", "identity")
# ids of rows written before ``kind`` existed that are structural identities (Table 3.1 basis counts)
_IDENTITY_ID = re.compile(r"^table3\.1-|basis[-_]count|dim-psi")


@dataclass(frozen=True)
class ResultRow:
    """One measured claim.

    Parameters
    ----------
    id : str
        Short unique key, e.g. ``"table3.1-linear-rho3"``.
    description : str
        What was measured, with the thesis's equation/table/figure number.
    thesis : float, str or None
        The thesis's value or claim.
    ours : float, str or None
        What this project measured.
    unit : str
        Unit of ``thesis`` and ``ours`` ("" for dimensionless).
    holds : bool or None
        Whether the thesis's claim holds in our measurement.
    section : str, optional
        Anchor (HTML id) of the chapter section that measured the row; the scorecard links to it.
    kind : {"claim", "measurement", "identity"}, optional
        ``"identity"`` marks a structural identity (e.g. a basis count) that the scorecard counts
        apart from measured claims.
    """

    id: str
    description: str
    thesis: Any
    ours: Any
    unit: str
    holds: bool | None
    section: str | None = None
    kind: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ValueError(f"id: expected a non-empty string, received {self.id!r}")
        if self.holds is not None and not isinstance(self.holds, bool):
            raise TypeError(f"holds: expected True, False or None, received {self.holds!r}")
        for name in ("thesis", "ours"):
            v = getattr(self, name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{name}: expected a finite number or text, received {v!r} (row {self.id})")
        if self.kind is not None and self.kind not in KINDS:
            raise ValueError(f"kind: expected one of {KINDS} or None, received {self.kind!r} (row {self.id})")
        if self.section is not None and (not isinstance(self.section, str) or not self.section.strip()):
            raise ValueError(f"section: expected a non-empty anchor string, received {self.section!r} (row {self.id})")


def results_dir(directory: str | os.PathLike | None = None) -> Path:
    """Where results go: ``directory``, else ``$SOFTKOOP_RESULTS_DIR``, else ``./results``."""
    if directory is None:
        directory = os.environ.get("SOFTKOOP_RESULTS_DIR", "results")
    return Path(directory)


def _plain(v: Any) -> Any:
    # numpy scalars -> python numbers so that json can write them
    if hasattr(v, "item") and callable(v.item):
        try:
            return v.item()
        except (ValueError, TypeError):
            return v
    return v


def write_results(chapter: str, rows: Iterable[ResultRow | dict], directory: str | os.PathLike | None = None) -> Path:
    """Write ``rows`` to ``<directory>/<chapter>.json`` and return the path.

    Raises
    ------
    ValueError
        On duplicate ids or rows missing a key.
    """
    out = []
    for r in rows:
        if isinstance(r, dict):
            missing = [k for k in _KEYS if k not in r]
            if missing:
                raise ValueError(f"rows: expected keys {_KEYS}, received a row missing {missing}")
            r = ResultRow(**{k: _plain(r[k]) for k in _KEYS + _OPTIONAL if k in r})
        else:
            r = ResultRow(**{k: _plain(getattr(r, k)) for k in _KEYS + _OPTIONAL if hasattr(r, k)})
        out.append({k: v for k, v in asdict(r).items() if k in _KEYS or v is not None})
    ids = [r["id"] for r in out]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise ValueError(f"rows: expected unique ids, received duplicates {dup}")
    d = results_dir(directory)
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{chapter}.json"
    write_text(path, json.dumps(out, indent=1) + "\n")
    return path


def read_results(path: str | os.PathLike) -> list[dict]:
    """Read and validate one results file."""
    rows = json.loads(Path(path).read_text())
    if not isinstance(rows, list):
        raise ValueError(f"path: expected a JSON list of rows in {path}, received {type(rows).__name__}")
    for r in rows:
        missing = [k for k in _KEYS if k not in r]
        if missing:
            raise ValueError(f"path: row {r.get('id', '?')!r} in {path} lacks keys {missing}")
        ResultRow(**{k: r[k] for k in _KEYS + _OPTIONAL if k in r})
    return rows



def is_identity(row: Mapping) -> bool:
    """Whether ``row`` is a structural identity (``kind == "identity"``; older files: basis-count ids)."""
    kind = row.get("kind")
    if kind is not None:
        return kind == "identity"
    return bool(_IDENTITY_ID.search(str(row.get("id", ""))))


def is_far(row: Mapping, factor: float | None = None) -> bool:
    """Whether ours and the thesis's value are numbers that differ by more than ``factor`` (default 2x)."""
    from .tables import FLAG_FACTOR, ratio

    q = ratio(row.get("ours"), row.get("thesis"))
    f = FLAG_FACTOR if factor is None else factor
    return q is not None and (abs(q) > f or abs(q) < 1 / f)


def _counts(rows: Sequence[Mapping]) -> dict[str, int]:
    measured = [r for r in rows if not is_identity(r)]
    ident = [r for r in rows if is_identity(r)]
    return {"holds": sum(r["holds"] is True for r in measured),
            "fails": sum(r["holds"] is False for r in measured),
            "unjudged": sum(r["holds"] is None for r in measured),
            "far": sum(r["holds"] is None and is_far(r) for r in measured),
            "identities": len(ident),
            "identities_ok": sum(r["holds"] is not False and (r["thesis"] == r["ours"] or r["holds"] is True)
                                 for r in ident)}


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

    Returns
    -------
    str
        A summary table per chapter (claims that hold / do not / values without a claim, of which
        how many differ from the thesis by more than 2x / structural identities), then one table
        per chapter with the thesis's value, ours, ours/thesis and the verdict of every row.
    """
    from .tables import Cell, Column, claims_table, results_table

    titles = dict(titles or {})

    def href(chapter: str, row: Mapping) -> str:
        if link is not None:
            h = link(chapter, row)
            if h:
                return h
        return f"{chapter}.html" + (f"#{row['section']}" if row.get("section") else "")

    chapters = [(Path(p).stem, read_results(p)) for p in sorted(paths, key=str)]
    total = {k: 0 for k in ("holds", "fails", "unjudged", "far", "identities", "identities_ok")}
    summary = []
    for name, rows in chapters:
        c = _counts(rows)
        for k in total:
            total[k] += c[k]
        summary.append({"chapter": Cell(titles.get(name, name), href=f"#{_anchor(titles.get(name, name))}"),
                        **c, "ident": f"{c['identities_ok']}/{c['identities']}" if c["identities"] else None})
    summary.append({"chapter": Cell("all chapters", text="all chapters"), **total,
                    "ident": f"{total['identities_ok']}/{total['identities']}"})
    measured = total["holds"] + total["fails"]
    lines = [
        "# Scorecard", "",
        "Every number below was measured by executing the chapter notebooks (`make book`). *Thesis* is the "
        "value or claim of Bruder (2020); *ours* is what this package measured; *ours / thesis* is their ratio "
        "where both are numbers. The verdict says whether the thesis's claim holds in our measurement: "
        "✔ holds, ✘ does not hold, — no claim judged (a measured value, e.g. one cell of a table); "
        "⚠ marks a value more than 2× away from the thesis's. Structural identities (basis counts) are "
        "counted apart: they follow from the definitions and say nothing about the method's accuracy. "
        "Each claim links to the section that measured it.", "",
        f"**{total['holds']} of {measured} judged claims hold, {total['fails']} do not.** "
        f"{total['unjudged']} further values were measured without a claim to judge; {total['far']} of them "
        f"differ from the thesis's value by more than 2×. {total['identities_ok']} of {total['identities']} "
        "structural identities match.", "",
        _html(results_table(summary, [
            Column("chapter", "chapter", align="left"), Column("holds", "✔ holds"),
            Column("fails", "✘ does not hold"), Column("unjudged", "— no claim"),
            Column("far", "⚠ > 2× off (no claim)"), Column("ident", "identities match", align="right")])),
        ""]
    for name, rows in chapters:
        title = titles.get(name, name)
        measured_rows = [r for r in rows if not is_identity(r)]
        ident_rows = [r for r in rows if is_identity(r)]
        lines += [f"## {title}", "", f'<p>Measured on the page <a href="{name}.html">{html.escape(title)}</a>.</p>', ""]
        if measured_rows:
            lines += [_html(claims_table(measured_rows, caption=None, link=lambda r, n=name: href(n, r))), ""]
        if ident_rows:
            lines += ["**Structural identities**", "",
                      _html(claims_table(ident_rows, caption=None, link=lambda r, n=name: href(n, r))), ""]
    return "\n".join(lines)


def _anchor(title: str) -> str:
    # the HTML id docutils gives a section heading (docutils.nodes.make_id, without importing docutils)
    text = unicodedata.normalize("NFKD", title).encode("ascii", "ignore").decode().lower()
    text = re.sub(r"[^a-z0-9]+", "-", text).strip("-")
    return re.sub(r"^[^a-z]+", "", text)


def _html(table: Any) -> str:
    # one line of raw HTML is one MyST HTML block
    return table._repr_html_().replace("\n", " ")
