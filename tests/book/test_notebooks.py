"""Every chapter notebook, executed by papermill in its fast mode; its results JSON is checked.

One test per notebook in ``notebooks/``. The notebook's ``parameters`` cell must define ``FAST`` and
``RESULTS_DIR``; the test injects ``FAST=True`` and a temporary ``RESULTS_DIR``. Execution goes through
``execute_notebook`` of ``book/_notebooks.py`` (build tooling beside the book: kernel sockets polled in
short slices, see that module for the lost-wake-up hang it removes; the kernel ends with the notebook).
A cell running longer than :data:`CELL_TIMEOUT` fails the test naming the cell; a notebook longer than :data:`NOTEBOOK_TIMEOUT` is stopped by pytest-timeout. Notebooks that
read the thesis's public data take the ``thesis_data`` fixture (tests/conftest.py).
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import nbformat
import pytest

from softkoop.analysis.results import read_results

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("book_notebooks", ROOT / "book" / "_notebooks.py")
_notebooks = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_notebooks)
execute_notebook = _notebooks.execute_notebook
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
CELL_TIMEOUT = 180      # s per cell in fast mode (the slowest, ch6 part (b), took over 120 s once at load 13)
NOTEBOOK_TIMEOUT = 300  # s per notebook in fast mode (median 5-40 s)
_DATA_CALLS = ("datasets.", "load_soft_arm", "from_mat(", "load_reference_mat")


def _needs_data(nb) -> bool:
    return any(call in c.source for c in nbformat.read(nb, as_version=4).cells for call in _DATA_CALLS)


def test_notebooks_exist():
    assert NOTEBOOKS, "no chapter notebooks found in notebooks/"


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_committed_clean(nb):
    """Notebooks are committed with outputs cleared and a cell tagged `parameters`."""
    book = nbformat.read(nb, as_version=4)
    tagged = [c for c in book.cells if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(tagged) == 1, f"{nb.name}: expected exactly one cell tagged 'parameters'"
    assert "FAST" in tagged[0].source and "RESULTS_DIR" in tagged[0].source
    for c in book.cells:
        if c.cell_type == "code":
            assert not c.get("outputs"), f"{nb.name}: commit notebooks with outputs cleared"


@pytest.mark.notebook
@pytest.mark.timeout(NOTEBOOK_TIMEOUT)
@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_fast_mode(nb, tmp_path, request):
    if _needs_data(nb):
        request.getfixturevalue("thesis_data")
    results = tmp_path / "results"
    execute_notebook(nb, tmp_path / nb.name, {"FAST": True, "RESULTS_DIR": str(results)}, cwd=nb.parent,
                     cell_timeout=CELL_TIMEOUT)
    files = list(results.glob("*.json"))
    assert files, f"{nb.name} wrote no results JSON into RESULTS_DIR"
    for f in files:
        rows = read_results(f)
        assert rows, f"{f.name} has no rows"
        for r in rows:
            assert r["ours"] is not None, f"{f.name}:{r['id']} has no measured value"


def test_every_notebook_is_a_book_page():
    import yaml

    toc = yaml.safe_load((ROOT / "book" / "_toc.yml").read_text())
    pages = {c["file"] for part in toc["parts"] for c in part["chapters"]}
    missing = [nb.stem for nb in NOTEBOOKS if nb.stem not in pages]
    assert not missing, f"notebooks missing from book/_toc.yml: {missing}"
