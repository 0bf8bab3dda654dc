"""Results tables for notebooks and the book: one helper, real HTML, numbers formatted once.

:func:`results_table` turns rows (mappings or objects with attributes) into a frozen :class:`Table`
that Jupyter and the book render as an HTML ``<table>`` (header with units, numbers right-aligned in
a fixed number of significant digits) and that :meth:`Table.to_markdown` writes as a GFM table.
:func:`claims_table` is the "which claims hold" table of a chapter, built from
:class:`~softkoop.analysis.results.ResultRow` rows: the thesis's value beside ours, their ratio and a
verdict that stands out (✔ holds, ✘ does not hold, — no claim judged; ⚠ flags a value more than
2x away from the thesis's even where no claim is judged).

Every table carries the CSS class ``sk-table`` (the book's browser check counts them).
"""
from __future__ import annotations

import html
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

from ..analysis.results import ratio
from .formatting import _is_number, format_value

__all__ = ["Column", "Cell", "Table", "results_table", "claims_table", "format_value", "ratio",
           "verdict_cell", "VERDICTS", "FLAG_FACTOR"]

#: Factor beyond which ours/thesis is flagged (``ratio > FLAG_FACTOR`` or ``< 1 / FLAG_FACTOR``).
FLAG_FACTOR = 2.0

#: ``holds`` -> (symbol, words, colour) of a verdict cell.
VERDICTS = {True: ("✔", "holds", "#1a7f37"), False: ("✘", "does not hold", "#cf222e"),
            None: ("—", "no claim judged", "#6e7781")}

@dataclass(frozen=True)
class Cell:
    """A table value with presentation: a link, a CSS class, a tooltip, a colour.

    Parameters
    ----------
    value : Any
        What the column formats (number, text, ``None``).
    href : str, optional
        Link target of the cell text.
    css : str, optional
        Extra CSS class of the ``<td>``.
    title : str, optional
        Tooltip (HTML ``title``).
    color : str, optional
        CSS colour of the text.
    text : str, optional
        Shown instead of the formatted ``value`` (the value still decides alignment).
    """

    value: Any
    href: str | None = None
    css: str | None = None
    title: str | None = None
    color: str | None = None
    text: str | None = None


@dataclass(frozen=True)
class Column:
    """One column of a :class:`Table`.

    Parameters
    ----------
    key : str
        Key (mapping rows) or attribute name (object rows) of the value.
    label : str, optional
        Header text; defaults to ``key``.
    unit : str, default ""
        Unit shown in the header, e.g. ``"m"`` or ``"%"``.
    digits : int, default 3
        Significant digits of floats.
    fmt : str or callable, optional
        A format spec (``".2f"``) or a function ``value -> str`` replacing :func:`format_value`.
    thesis : str, optional
        Key of the thesis's value of the same quantity; shown under ours in the cell.
    align : {"left", "right"}, optional
        Default: right when every value of the column is a number, else left.
    """

    key: str
    label: str | None = None
    unit: str = ""
    digits: int = 3
    fmt: str | Callable[[Any], str] | None = None
    thesis: str | None = None
    align: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.key, str) or not self.key:
            raise ValueError(f"key: expected a non-empty string, received {self.key!r}")
        if self.align not in (None, "left", "right"):
            raise ValueError(f"align: expected 'left', 'right' or None, received {self.align!r}")
        if not isinstance(self.digits, int) or self.digits < 1:
            raise ValueError(f"digits: expected a positive int, received {self.digits!r}")

    def format(self, v: Any) -> str:
        """The text of value ``v`` in this column."""
        if v is None:
            return "–"
        if callable(self.fmt):
            return str(self.fmt(v))
        if isinstance(self.fmt, str) and _is_number(v):
            return format(v, self.fmt).replace("-", "−")
        return format_value(v, self.digits)

    @property
    def header(self) -> str:
        """Label with the unit in brackets."""
        label = self.label if self.label is not None else self.key
        return f"{label} [{self.unit}]" if self.unit else label


@dataclass(frozen=True)
class _Out:
    # one rendered cell: text, alignment value, presentation
    text: str
    number: bool
    thesis: str | None = None
    href: str | None = None
    css: str | None = None
    title: str | None = None
    color: str | None = None


@dataclass(frozen=True)
class Table:
    """A formatted results table; build it with :func:`results_table` or :func:`claims_table`.

    Attributes
    ----------
    columns : tuple of Column
    cells : tuple of tuple
        Rendered cells, one tuple per row.
    caption : str or None
    align : tuple of str
        ``"left"`` or ``"right"`` per column.
    """

    columns: tuple
    cells: tuple
    caption: str | None = None
    align: tuple = field(default=())

    @property
    def n_rows(self) -> int:
        """Number of body rows."""
        return len(self.cells)

    def text(self, row: int, column: str) -> str:
        """The formatted text of one cell (by row index and column key)."""
        keys = [c.key for c in self.columns]
        if column not in keys:
            raise KeyError(f"column: expected one of {keys}, received {column!r}")
        return self.cells[row][keys.index(column)].text

    def _repr_html_(self) -> str:
        esc = html.escape
        out = ['<table class="sk-table docutils align-default" style="border-collapse:collapse">']
        if self.caption:
            out.append(f'<caption style="caption-side:top;text-align:left">{esc(self.caption)}</caption>')
        out.append("<thead><tr>")
        for c, a in zip(self.columns, self.align):
            out.append(f'<th class="head" style="text-align:{a}">{esc(c.header)}</th>')
        out.append("</tr></thead><tbody>")
        for row in self.cells:
            out.append("<tr>")
            for cell, a in zip(row, self.align):
                style = f"text-align:{a}" + (";font-variant-numeric:tabular-nums" if a == "right" else "")
                if cell.color:
                    style += f";color:{cell.color}"
                attrs = f' style="{style}"'
                if cell.css:
                    attrs += f' class="{esc(cell.css)}"'
                if cell.title:
                    attrs += f' title="{esc(cell.title)}"'
                body = esc(cell.text)
                if cell.href:
                    body = f'<a href="{esc(cell.href)}">{body}</a>'
                if cell.thesis is not None:
                    body += f'<br><span class="sk-thesis" style="opacity:0.7;font-size:85%">thesis {esc(cell.thesis)}</span>'
                out.append(f"<td{attrs}>{body}</td>")
            out.append("</tr>")
        out.append("</tbody></table>")
        return "".join(out)

    def to_markdown(self) -> str:
        """The table as GitHub-flavoured Markdown (alignment row, pipes escaped)."""
        def md(cell: _Out) -> str:
            t = cell.text + (f" (thesis {cell.thesis})" if cell.thesis is not None else "")
            t = t.replace("|", "\\|").replace("\n", " ")
            return f"[{t}]({cell.href})" if cell.href else t
        lines = [f"**{self.caption}**", ""] if self.caption else []
        lines.append("| " + " | ".join(c.header.replace("|", "\\|") for c in self.columns) + " |")
        lines.append("|" + "|".join("---:" if a == "right" else ":---" for a in self.align) + "|")
        lines += ["| " + " | ".join(md(c) for c in row) + " |" for row in self.cells]
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.to_markdown()

    def __repr__(self) -> str:
        # a notebook's text/plain output: the table itself, not kilobytes of dataclass fields
        return self.to_markdown() if self.caption else f"Table ({self.n_rows} rows)\n{self.to_markdown()}"


def _get(row: Any, key: str, i: int) -> Any:
    if isinstance(row, Mapping):
        if key not in row:
            raise KeyError(f"rows[{i}]: expected key {key!r}, received keys {sorted(map(str, row))}")
        return row[key]
    if not hasattr(row, key):
        raise KeyError(f"rows[{i}]: expected attribute {key!r} on {type(row).__name__}")
    return getattr(row, key)


def _column(c: Column | tuple | str, i: int) -> Column:
    if isinstance(c, Column):
        return c
    if isinstance(c, str):
        return Column(c)
    if isinstance(c, tuple) and 1 <= len(c) <= 3:
        return Column(*c)
    raise TypeError(f"columns[{i}]: expected a Column, a key or a (key, label[, unit]) tuple, received {c!r}")


def results_table(rows: Iterable[Mapping | Any], columns: Sequence[Column | tuple | str], *,
                  caption: str | None = None) -> Table:
    """A results table from rows and column specifications.

    Parameters
    ----------
    rows : iterable of mapping or object
        One entry per table row; values are looked up by each column's ``key`` (item or attribute).
        A value may be a :class:`Cell` to add a link, colour or tooltip.
    columns : sequence of Column, str or tuple
        ``Column(key, label, unit, ...)``, a bare key, or a ``(key, label[, unit])`` tuple.
    caption : str, optional
        Shown above the table.

    Returns
    -------
    Table
        Renders as HTML in Jupyter and in the book; ``to_markdown()`` gives GFM text.

    Raises
    ------
    KeyError
        A row lacks a column's key.
    ValueError
        No columns.

    Examples
    --------
    >>> t = results_table([{"model": "linear", "err": 0.01234, "thesis_err": 0.011}],
    ...                   [("model", "model"), Column("err", "mean error", "m", thesis="thesis_err")])
    >>> print(t.to_markdown())
    | model | mean error [m] |
    |:---|---:|
    | linear | 0.0123 (thesis 0.0110) |
    """
    cols = tuple(_column(c, i) for i, c in enumerate(columns))
    if not cols:
        raise ValueError("columns: expected at least one column, received none")
    body = []
    for i, row in enumerate(rows):
        out = []
        for c in cols:
            v = _get(row, c.key, i)
            cell = v if isinstance(v, Cell) else Cell(v)
            th = None
            if c.thesis is not None:
                tv = _get(row, c.thesis, i)
                th = None if tv is None else c.format(tv.value if isinstance(tv, Cell) else tv)
            out.append(_Out(cell.text if cell.text is not None else c.format(cell.value),
                            _is_number(cell.value) or cell.value is None, th, cell.href, cell.css,
                            cell.title, cell.color))
        body.append(tuple(out))
    align = []
    for j, c in enumerate(cols):
        if c.align:
            align.append(c.align)
        else:
            numeric = any(r[j].text != "–" for r in body) and all(r[j].number for r in body)
            align.append("right" if numeric else "left")
    return Table(cols, tuple(body), caption, tuple(align))


def _row_dict(r: Any) -> dict:
    if isinstance(r, Mapping):
        return dict(r)
    return {k: getattr(r, k) for k in ("id", "description", "thesis", "ours", "unit", "holds")
            if hasattr(r, k)} | {k: getattr(r, k) for k in ("section", "kind") if hasattr(r, k)}


def verdict_cell(holds: bool | None, ours: Any = None, thesis: Any = None) -> Cell:
    """The verdict of one claim: symbol and words in the verdict's colour; ⚠ when > 2x off."""
    sym, words, color = VERDICTS[holds]
    q = ratio(ours, thesis)
    far = q is not None and (abs(q) > FLAG_FACTOR or abs(q) < 1 / FLAG_FACTOR)
    text, title = f"{sym} {words}", words
    if far:
        title += f"; ours is {format_value(q)}× the thesis's value"
        if holds is None:
            text, color = f"⚠ {format_value(q)}× the thesis", "#9a6700"
        else:
            text += f" ⚠ {format_value(q)}×"
    css = {True: "sk-holds", False: "sk-fails", None: "sk-noclaim"}[holds] + (" sk-far" if far else "")
    return Cell(holds, css=css, color=color, text=text, title=title)


def claims_table(rows: Iterable[Any], *, caption: str | None = "Which claims hold",
                 link: Callable[[dict], str | None] | None = None, show_id: bool = False) -> Table:
    """The "which claims hold" table of a chapter.

    Parameters
    ----------
    rows : iterable of ResultRow or mapping
        Rows with ``description``, ``thesis``, ``ours``, ``unit`` and ``holds`` (as written by
        :func:`~softkoop.analysis.results.write_results`).
    caption : str, optional
    link : callable, optional
        ``row -> href`` of the claim text (the scorecard links each row to its section).
    show_id : bool, default False
        Add a column with each row's ``id``.

    Returns
    -------
    Table
        Columns: claim, thesis, ours, unit, ours/thesis, verdict.

    Examples
    --------
    >>> from softkoop.analysis.results import ResultRow
    >>> t = claims_table([ResultRow("a", "Table 3.3 mean NRMSE", 4.5, 14.1, "%", None)])
    >>> t.text(0, "ratio"), t.text(0, "verdict")
    ('3.13', '⚠ 3.13× the thesis')
    """
    table_rows = []
    for r in map(_row_dict, rows):
        href = link(r) if link is not None else None
        q = ratio(r.get("ours"), r.get("thesis"))
        table_rows.append({
            "id": r.get("id"), "claim": Cell(r.get("description"), href=href),
            "thesis": r.get("thesis"), "ours": r.get("ours"), "unit": r.get("unit") or "",
            "ratio": q, "verdict": verdict_cell(r.get("holds"), r.get("ours"), r.get("thesis")),
        })
    cols = [Column("claim", "claim", align="left"), Column("thesis", "thesis"), Column("ours", "ours"),
            Column("unit", "unit", align="left"), Column("ratio", "ours / thesis", digits=3),
            Column("verdict", "verdict", align="left")]
    if show_id:
        cols.insert(1, Column("id", "id", align="left"))
    return results_table(table_rows, cols, caption=caption)
