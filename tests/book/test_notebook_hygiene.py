"""Notebooks show, the package computes (issue 10, section 4).

Every code cell of every notebook in ``notebooks/`` is parsed with :mod:`ast` (IPython magics and
shell lines, which start with ``%`` or ``!``, are dropped first). The rule for a function defined in a
cell (``def`` at any nesting depth; lambdas are single expressions and always allowed):

* its body, not counting a leading docstring, spans at most ``MAX_BODY_LINES`` (5) source lines; or
* it is a **plotting** function: its name starts with ``plot_``, ``show_`` or ``draw_`` *and* its body
  draws, i.e. refers to matplotlib or plotly (one of the names ``plt``, ``go``, ``px``,
  ``make_subplots``, ``ax``, ``axs``, ``axes``, ``fig``).

Anything longer that computes (a table builder, a filter, a feature map, an error measure, an
experiment procedure) belongs in ``softkoop`` with tests; the notebook keeps parameters, calls,
figures and prose. A second check keeps the tables in the one helper: no code cell may build a
Markdown table by hand (a string literal containing ``|---``).
"""
from __future__ import annotations

import ast
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
MAX_BODY_LINES = 5
PLOT_PREFIXES = ("plot_", "show_", "draw_")
PLOT_NAMES = {"plt", "go", "px", "make_subplots", "ax", "axs", "axes", "fig"}


def _code_cells(nb_path: Path):
    book = nbformat.read(nb_path, as_version=4)
    for i, cell in enumerate(book.cells):
        if cell.cell_type != "code":
            continue
        src = "\n".join("" if line.lstrip().startswith(("%", "!")) else line for line in cell.source.splitlines())
        yield i, src, ast.parse(src, filename=f"{nb_path.name}[{i}]")


def _body_lines(fn: ast.FunctionDef) -> int:
    body = fn.body
    if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
            and isinstance(body[0].value.value, str):
        body = body[1:]
    if not body:
        return 0
    return body[-1].end_lineno - body[0].lineno + 1


def _draws(fn: ast.FunctionDef) -> bool:
    names = {n.id for n in ast.walk(fn) if isinstance(n, ast.Name)}
    names |= {a.arg for a in fn.args.args + fn.args.kwonlyargs}
    return bool(names & PLOT_NAMES)


def offending_functions(nb_path: Path) -> list[str]:
    """Functions of a notebook that break the rule above, as ``"cell i: name (n lines)"``."""
    bad = []
    for i, _, tree in _code_cells(nb_path):
        for node in ast.walk(tree):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            n = _body_lines(node)
            plotting = node.name.startswith(PLOT_PREFIXES) and _draws(node)
            if n > MAX_BODY_LINES and not plotting:
                bad.append(f"cell {i}: {node.name} ({n} lines)")
    return bad


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_defines_no_long_computing_function(nb):
    bad = offending_functions(nb)
    assert not bad, (f"{nb.name}: functions longer than {MAX_BODY_LINES} lines that do not plot; move them into "
                     f"softkoop (with tests): {bad}")


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_builds_no_markdown_table(nb):
    bad = []
    for i, _, tree in _code_cells(nb):
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and "|---" in node.value:
                bad.append(i)
    assert not bad, f"{nb.name}: cells {sorted(set(bad))} build a Markdown table by hand; use softkoop.report.tables"


def test_rule_catches_a_long_helper_and_spares_plotting(tmp_path):
    book = nbformat.v4.new_notebook()
    long_body = "\n".join(f"    x{k} = {k}" for k in range(6))
    book.cells = [nbformat.v4.new_code_cell(f"def helper():\n{long_body}\n    return x0"),
                  nbformat.v4.new_code_cell(f"def plot_it(ax):\n{long_body}\n    ax.plot([0, 1])"),
                  nbformat.v4.new_code_cell(f"def show_it():\n{long_body}\n    return 1"),
                  nbformat.v4.new_code_cell('def short():\n    """Doc."""\n    return 1\n%matplotlib inline')]
    path = tmp_path / "x.ipynb"
    nbformat.write(book, path)
    assert offending_functions(path) == ["cell 0: helper (7 lines)", "cell 2: show_it (7 lines)"]
