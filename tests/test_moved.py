"""What moved (softkoop._moved): old module paths resolve with a DeprecationWarning naming the new place
(through the meta-path finder, for ``import`` statements too), removed ones and moved names fail with
it, renamed baseline arguments and attributes say what replaced them, and the book's table is the same."""
import importlib
import subprocess
import sys

import pytest

import softkoop as sk
from softkoop._moved import MOVED, MovedError, _is_module, as_markdown_table, kind

MODULES = sorted(k for k in MOVED if kind(k) == "module")


def _forget(monkeypatch, old):
    """As in a fresh process: the old path neither in sys.modules nor an attribute of its parent."""
    monkeypatch.delitem(sys.modules, old, raising=False)
    parent, _, child = old.rpartition(".")
    if child in vars(sys.modules[parent]):       # (hasattr would import it through softkoop.__getattr__)
        monkeypatch.delattr(sys.modules[parent], child)


def test_the_table_covers_every_module_git_renamed_and_the_issue_names():
    assert {"softkoop.metrics", "softkoop.lmpc", "softkoop.closed_loop", "softkoop.lifting",
            "softkoop.systems.soft_arm.repeatability"} <= set(MODULES)
    assert len(MODULES) >= 15


@pytest.mark.parametrize("old", MODULES)
def test_an_old_module_path_imports_the_new_module_with_a_warning(old, monkeypatch):
    new = MOVED[old][0]
    _forget(monkeypatch, old)
    with pytest.warns(DeprecationWarning, match=f"{old} moved to {new} in 0.2; import {new}"):
        mod = importlib.import_module(old)
    assert mod is importlib.import_module(new)


def test_import_statements_resolve_and_the_warning_points_at_them(monkeypatch):
    for old in ("softkoop.metrics", "softkoop.lmpc", "softkoop.closed_loop"):
        _forget(monkeypatch, old)
    with pytest.warns(DeprecationWarning) as rec:
        from softkoop.metrics import rmse  # noqa: F401
        import softkoop.lmpc
        lm = softkoop.lmpc
        cl = sk.closed_loop                       # attribute access goes through the same finder
    assert lm is sk.mpc.lmpc and cl is sk.mpc.closed_loop
    assert [r.filename for r in rec] == [__file__] * 3
    assert "softkoop.analysis.metrics" in str(rec[0].message)


def test_a_fresh_process_shows_the_warning_by_default():
    run = subprocess.run([sys.executable, "-c", "import softkoop.lmpc as m; print(m.__name__)"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "softkoop.mpc.lmpc"
    assert "DeprecationWarning: softkoop.lmpc moved to softkoop.mpc.lmpc" in run.stderr


def test_a_removed_module_fails_with_its_replacement():
    with pytest.raises(MovedError, match=r"softkoop.loads.baseline was removed: .*softkoop.mpc.lmpc.subspace_mpc"):
        import softkoop.loads.baseline  # noqa: F401
    assert issubclass(MovedError, ModuleNotFoundError)


def test_a_name_that_left_a_module_fails_with_its_new_place():
    with pytest.raises(MovedError, match="softkoop.koopman.lifting.svd_reduce moved to "
                                         "softkoop.koopman.reduction.svd_reduce"):
        from softkoop.koopman.lifting import svd_reduce  # noqa: F401
    with pytest.raises(AttributeError, match="has no attribute 'nope'"):
        sk.koopman.lifting.nope  # noqa: B018


def test_renamed_baseline_arguments_and_attributes_name_the_new_ones():
    with pytest.raises(TypeError, match=r"NLARX\(degree=...\) was removed: .*NonlinearKoopman\(.*hidden="):
        sk.baselines.NLARX(degree=3)
    assert sk.baselines.NLARX(hidden=3).hidden == 3
    import inspect
    assert "degree" not in inspect.signature(sk.baselines.NLARX).parameters
    model = sk.baselines.SubspaceModel()
    with pytest.raises(AttributeError, match="SubspaceModel.n_history moved to softkoop.baselines.SubspaceModel.n_delays"):
        model.n_history  # noqa: B018
    with pytest.raises(AttributeError, match="'SubspaceModel' object has no attribute 'A_'"):
        model.A_  # noqa: B018
    assert model.n_delays == 0 and getattr(model, "A_", None) is None


def _resolve(path):
    """The object at a dotted path: its longest importable module, then attributes (an instance of a
    class for an instance attribute such as ``SubspaceModel.n_delays``)."""
    parts = path.split(".")
    i = max(j for j in range(1, len(parts) + 1) if _is_module(".".join(parts[:j])))
    obj = importlib.import_module(".".join(parts[:i]))
    for p in parts[i:]:
        if isinstance(obj, type) and p not in dir(obj):
            obj = obj()
        obj = getattr(obj, p)
    return obj


def test_every_new_place_exists():
    """Each moved name's new place exists (module entries are checked by importing them above)."""
    assert {kind(k) for k in MOVED} == {"module", "removed", "argument", "name"}
    for old in (k for k in MOVED if kind(k) == "name"):
        _resolve(MOVED[old][0].split(" (")[0])


def test_the_book_table_is_the_finders_table():
    table = as_markdown_table()
    assert table.count("\n") == len(MOVED) + 2
    for old in MOVED:
        assert f"| `{old}` |" in table



def test_the_api_reference_page_is_written_from_the_table(monkeypatch):
    from pathlib import Path
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "book"))
    import apidoc
    assert apidoc.moved_page().startswith("# What moved") and as_markdown_table() in apidoc.moved_page()


def test_moved_names_can_resolve_with_a_warning(monkeypatch):
    """moved_names(..., resolve=True): a module whose names moved out hands them over with a warning
    pointing at the caller (what a package __init__ uses for names that left it)."""
    import softkoop._moved as moved
    monkeypatch.setitem(moved.MOVED, "softkoop.koopman.lifting.svd_reduce", ("softkoop.koopman.reduction.svd_reduce", "0.2"))
    monkeypatch.setitem(moved.MOVED, "softkoop.koopman.lifting.reduction", ("softkoop.koopman.reduction", "0.2"))
    getattr_ = moved.moved_names("softkoop.koopman.lifting", resolve=True)
    with pytest.warns(DeprecationWarning, match="lifting.svd_reduce moved to softkoop.koopman.reduction.svd_reduce") as rec:
        assert getattr_("svd_reduce") is sk.svd_reduce
    assert rec[0].filename == __file__
    with pytest.warns(DeprecationWarning, match="lifting.reduction moved to softkoop.koopman.reduction"):
        assert getattr_("reduction") is sk.koopman.reduction
    with pytest.raises(AttributeError, match="has no attribute 'nope'"):
        getattr_("nope")
