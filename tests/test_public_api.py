"""The public surface: every subpackage is an attribute of softkoop, every name in every ``__all__``
imports, and the 0.1 module paths still resolve (with a DeprecationWarning)."""
import importlib
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import softkoop as sk

PKG = Path(sk.__file__).parent
MODULES = sorted(m.name for m in pkgutil.walk_packages([str(PKG)], "softkoop.")
                 if not m.name.rpartition(".")[2].startswith("_") and m.name != "softkoop.__main__")


def test_top_level_holds_only_the_entry_points_and_private_helpers():
    public = sorted(p.name for p in PKG.glob("*.py") if not p.name.startswith("_"))
    assert public == ["cli.py"], f"modules loose at the top of softkoop/: {public}"
    assert sorted(p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()) == sorted(
        ["analysis", "baselines", "data", "fluid", "hardware", "koopman", "loads", "mpc", "report", "systems"])


@pytest.mark.parametrize("name", sk._SUBPACKAGES)
def test_every_subpackage_is_an_attribute(name):
    assert getattr(sk, name) is importlib.import_module(f"softkoop.{name}")


@pytest.mark.parametrize("module", MODULES)
def test_every_name_in_all_imports(module):
    mod = importlib.import_module(module)
    names = getattr(mod, "__all__", None)
    assert names is not None, f"{module} has no __all__"
    missing = [n for n in names if not hasattr(mod, n)]
    assert not missing, f"{module}.__all__ lists names it does not define: {missing}"


def test_estimators_and_data_type_at_the_top():
    for name in ("Trajectory", "Monomials", "svd_reduce", "LinearKoopman", "BilinearKoopman",
                 "NonlinearKoopman", "ContinuousKoopman", "load_model"):
        assert name in sk.__all__ and hasattr(sk, name)


@pytest.mark.parametrize("old,new", sorted(sk._MOVED.items()))
def test_old_module_paths_warn_and_resolve(old, new):
    with pytest.warns(DeprecationWarning, match=f"softkoop.{old} moved to softkoop.{new}"):
        assert getattr(sk, old) is importlib.import_module(f"softkoop.{new}")


def test_unknown_attribute_is_named():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        sk.nope  # noqa: B018


def test_python_m_softkoop_runs():
    run = subprocess.run([sys.executable, "-m", "softkoop", "--help"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "usage: softkoop" in run.stdout
