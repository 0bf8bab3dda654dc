"""One style on every chapter page (issue 25, item 5): an "In short" box first, code folded, the set-up
cells hidden, and no notebook patching ``warnings.formatwarning`` (``use_book_style`` does it once)."""
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
FOLDED = {"hide-input", "remove-input", "hide-cell", "remove-cell"}
#: Pages that are a recipe rather than a measured claim (their box says what the page does).
RECIPES = {"own_robot"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_the_page_opens_with_its_in_short_box(path):
    first = nbformat.read(path, as_version=4).cells[0]
    assert first.cell_type == "markdown" and first.source.startswith("# ")
    box = first.source.split(":::{admonition} In short", 1)
    assert len(box) == 2, f"{path.name}: the first cell has no In-short box"
    assert box[0].count("\n") <= 2, f"{path.name}: the In-short box must follow the title"
    if path.stem not in RECIPES:
        body = box[1].split("\n:::", 1)[0]
        for part in ("**The thesis ", "**We measured**", "**Verdict"):
            assert part in body, f"{path.name}: the In-short box lacks {part!r} (claim, measurement, verdict)"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_code_is_folded_and_the_set_up_hidden(path):
    cells = nbformat.read(path, as_version=4).cells
    code = [(i, c) for i, c in enumerate(cells) if c.cell_type == "code"]
    unfolded = [i for i, c in code if not FOLDED & set(c.metadata.get("tags", []))]
    assert not unfolded, f"{path.name}: code cells {unfolded} are shown unfolded (tag them hide-input)"
    (p, params), (s, setup) = code[0], code[1]
    assert "parameters" in params.metadata.get("tags", []), f"{path.name}: the first code cell is the parameters"
    assert {"remove-input", "remove-cell"} & set(setup.metadata.get("tags", [])), \
        f"{path.name}: the set-up cell after the parameters (imports) must be hidden (remove-input)"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_no_notebook_patches_the_warning_format(path):
    src = "\n".join(c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code")
    assert "formatwarning" not in src, f"{path.name}: use_book_style() sets the warning format"
