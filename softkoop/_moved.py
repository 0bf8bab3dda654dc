"""What moved: the old import paths and names of softkoop and where they live now, in one table.

:data:`MOVED` maps an old dotted path to its new place. Four kinds of entry (:func:`kind` tells them apart):

* a **module** (``"softkoop.lmpc"``): ``import softkoop.lmpc`` and ``from softkoop.lmpc import ...``
  resolve to the new module with a ``DeprecationWarning`` naming it (:class:`MovedModuleFinder`, installed
  on ``sys.meta_path`` by ``import softkoop``; it is consulted only for modules no file provides, and
  covers the submodules of a moved package too). A value starting with ``"-"`` marks a module that was
  removed: importing it raises :class:`MovedError` with the text after the dash;
* a **name** (``"softkoop.koopman.lifting.svd_reduce"``): the module that lost it installs
  ``__getattr__ = moved_names(__name__)``, and ``from softkoop.koopman.lifting import svd_reduce`` raises
  :class:`MovedError` naming the new place (no import of the new place: no circle); with
  ``moved_names(__name__, resolve=True)`` the name is imported from its new place with a
  ``DeprecationWarning`` instead;
* a **removed** module: a value starting with ``"-"`` (see above);
* a renamed **argument** or **attribute** (``"softkoop.baselines.NLARX(degree=...)"``,
  ``"softkoop.baselines.SubspaceModel.n_history"``): ``@renamed_arguments("softkoop.baselines.NLARX")`` on
  the class refuses the old keyword with a ``TypeError``; a class ``__getattr__`` raising
  :func:`renamed_attribute` refuses the old attribute with an ``AttributeError``; both with the entry's
  text.

To record a move, add one line to :data:`MOVED` (and, for a name, the one-line ``__getattr__`` in the old
module). The book's "What moved" page (``book/api/moved.md``) is written from :func:`as_markdown_table`;
``tests/test_moved.py`` checks that every module entry resolves with its warning and that every new place
named exists.
"""
from __future__ import annotations

import functools
import importlib
import importlib.abc
import importlib.util
import sys
import warnings
from typing import Any, Callable

__all__ = ["MOVED", "MovedError", "MovedModuleFinder", "kind", "moved_names", "renamed_arguments", "renamed_attribute",
           "as_markdown_table", "install"]

#: Old dotted path -> new place (or, starting with "-", why it is gone and what replaces it), with the
#: release the move shipped in.
MOVED: dict[str, tuple[str, str]] = {
    # 0.2: the flat 0.1 layout became the pipeline's subpackages
    "softkoop.trajectory": ("softkoop.data.trajectory", "0.2"),
    "softkoop.snapshots": ("softkoop.data.snapshots", "0.2"),
    "softkoop.inputs": ("softkoop.data.inputs", "0.2"),
    "softkoop.collect": ("softkoop.data.collect", "0.2"),
    "softkoop.datasets": ("softkoop.data.datasets", "0.2"),
    "softkoop.references": ("softkoop.data.references", "0.2"),
    "softkoop.lifting": ("softkoop.koopman.lifting", "0.2"),
    "softkoop.regression": ("softkoop.koopman.regression", "0.2"),
    "softkoop.lmpc": ("softkoop.mpc.lmpc", "0.2"),
    "softkoop.closed_loop": ("softkoop.mpc.closed_loop", "0.2"),
    "softkoop.evaluation": ("softkoop.analysis.evaluation", "0.2"),
    "softkoop.characterization": ("softkoop.analysis.characterization", "0.2"),
    "softkoop.metrics": ("softkoop.analysis.metrics", "0.2"),
    "softkoop.results": ("softkoop.analysis.results", "0.2"),
    "softkoop.systems.soft_arm.repeatability": ("softkoop.analysis.repeatability", "0.2"),
    "softkoop.loads.baseline": ("-removed: its subspace_mpc is softkoop.mpc.lmpc.subspace_mpc (the old fixed "
                                "10-sample window is n_past=10)", "0.2"),
    # renamed arguments and attributes of the baselines
    "softkoop.baselines.NLARX(degree=...)": (
        "-removed: the polynomial NLARX is the nonlinear Koopman model, softkoop.NonlinearKoopman("
        "softkoop.Monomials(degree), n_delays=delays); NLARX is now ARX plus a sigmoid network (hidden=...)", "0.2"),
    "softkoop.baselines.SubspaceModel.n_history": (
        "softkoop.baselines.SubspaceModel.n_delays (past samples simulate needs; history_needed() gives the "
        "window its state estimate uses)", "0.2"),
    # names that left a module which still exists
    "softkoop.koopman.lifting.svd_reduce": ("softkoop.koopman.reduction.svd_reduce", "0.2"),
    "softkoop.koopman.lifting.ReducedLift": ("softkoop.koopman.reduction.ReducedLift", "0.2"),
    "softkoop.koopman.lifting.ProjectedLift": ("softkoop.koopman.reduction.ProjectedLift", "0.2"),
    "softkoop.koopman.lifting.pca_projection": ("softkoop.koopman.reduction.pca_projection", "0.2"),
    # the adaptive controller is a controller wrapper (the recursive fit stays in softkoop.koopman.recursive)
    "softkoop.koopman.adaptive": ("softkoop.mpc.adaptive", "0.2"),
    "softkoop.koopman.AdaptiveKoopman": ("softkoop.mpc.AdaptiveKoopman", "0.2"),
    "softkoop.koopman.UpdateDecision": ("softkoop.mpc.UpdateDecision", "0.2"),
    # the hardware wire format got its own name (softkoop.mpc.protocol is the controller contract)
    "softkoop.hardware.protocol": ("softkoop.hardware.wire", "0.2"),
    # presentation left the science of softkoop.analysis for softkoop.report
    **{f"softkoop.analysis.{m}": (f"softkoop.report.{m}", "0.2")
       for m in ("tables", "score_tables", "plotting", "interactive", "explorers")},
    **{f"softkoop.analysis.{name}": (f"softkoop.report.{mod}.{name}", "0.2")
       for name, mod in (("Cell", "tables"), ("Column", "tables"), ("claims_table", "tables"),
                         ("results_table", "tables"), ("use_book_style", "plotting"),
                         ("scorecard_markdown", "scorecard"))},
    "softkoop.analysis.results.scorecard_markdown": ("softkoop.report.scorecard.scorecard_markdown", "0.2"),
    # build tooling left the package
    "softkoop._notebooks": ("-moved out of the package: it is the book's build tooling, book/_notebooks.py", "0.2"),
    # the comparison of iterated K-BMPC with the bilinear NLP got its own module
    **{f"softkoop.mpc.iterated.{name}": (f"softkoop.mpc.nlp_gap.{name}", "0.2")
       for name in ("bilinear_cost", "bilinear_nlp", "PlanRecorder", "nlp_cost_gaps", "run_with_nlp_gaps")},
    # one score type
    "softkoop.analysis.evaluation.ModelScore": ("softkoop.analysis.score.Score", "0.2"),
    "softkoop.analysis.ModelScore": ("softkoop.analysis.score.Score", "0.2"),
    # Playback answers with the controllers' own result type
    "softkoop.hardware.playback.PlaybackResult": ("softkoop.mpc.MPCResult", "0.2"),
    "softkoop.hardware.playback.PlaybackStatus": ("softkoop.mpc.SolveStatus", "0.2"),
}


class MovedError(ModuleNotFoundError):
    """An import path or name that moved or was removed; the message names what to use instead."""


def _text(old: str) -> str:
    new, release = MOVED[old]
    if new.startswith("-"):
        return f"{old} was {new[1:]} (since {release})"
    return f"{old} moved to {new} in {release}"


def _caller_level() -> int:
    """``stacklevel`` of the first frame outside this module, the import machinery and softkoop's
    ``__getattr__`` (the user's import statement), so the warning is attributed to it (and shown by
    default when it is ``__main__``). ``warnings`` itself does not count importlib's bootstrap frames."""
    f, level = sys._getframe(1), 1
    while f is not None:
        name = f.f_code.co_filename
        if "importlib" in name and "_bootstrap" in name:
            f = f.f_back                       # skipped by warnings.warn too: not counted
            continue
        if name != __file__ and "importlib" not in name and f.f_globals.get("__name__") != "softkoop":
            return level
        f, level = f.f_back, level + 1
    return level


def _is_module(path: str) -> bool:
    try:
        return importlib.util.find_spec(path) is not None
    except (ImportError, ValueError):          # a parent is not a package: path names an object
        return False


def kind(old: str) -> str:
    """What the entry ``old`` of :data:`MOVED` is: ``"module"`` (resolves to a new module),
    ``"removed"`` (a module that fails with its replacement), ``"argument"`` or ``"name"`` (an object
    or attribute that fails with its new place)."""
    new = MOVED[old][0]
    if "(" in old:
        return "argument"
    if new.startswith("-"):
        return "removed"
    return "module" if _is_module(new) else "name"


def _module_entry(fullname: str) -> tuple[str, str] | None:
    """``(old, new)`` of the longest module entry equal to ``fullname`` or one of its parent packages."""
    parts = fullname.split(".")
    for i in range(len(parts), 1, -1):
        old = ".".join(parts[:i])
        if old in MOVED and "(" not in old:
            new = MOVED[old][0]
            return old, new if new.startswith("-") else ".".join([new, *parts[i:]])
    return None


class MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Resolve the old module paths of :data:`MOVED` (after every other finder has found no file)."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None):
        if not fullname.startswith("softkoop."):
            return None
        entry = _module_entry(fullname)
        if entry is None:
            return None
        old, new = entry
        if new.startswith("-"):
            raise MovedError(_text(old), name=fullname)
        if not _is_module(new):                # a name entry, not a module: nothing to import
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        return None

    def exec_module(self, module) -> None:
        old, new = _module_entry(module.__name__)
        warnings.warn(f"{module.__name__} moved to {new} in {MOVED[old][1]}; import {new}", DeprecationWarning,
                      stacklevel=_caller_level())
        # the import statement returns what sys.modules holds under the old name: the new module itself
        sys.modules[module.__name__] = importlib.import_module(new)


def install() -> None:
    """Put one :class:`MovedModuleFinder` at the end of ``sys.meta_path`` (idempotent)."""
    if not any(isinstance(f, MovedModuleFinder) for f in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder())


def moved_names(module: str, *, resolve: bool = False) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``module``: a name :data:`MOVED` lists raises :class:`MovedError`
    naming its new place (so ``from module import name`` says where it went), or, with ``resolve``,
    is imported from there with a ``DeprecationWarning`` naming it; other names get the usual
    ``AttributeError``. (``resolve=False`` keeps the old module free of any import of the new one.)"""

    def __getattr__(name: str) -> Any:
        old = f"{module}.{name}"
        if old not in MOVED:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        new = MOVED[old][0]
        if not resolve or new.startswith("-"):
            raise MovedError(_text(old), name=module)
        warnings.warn(f"{_text(old)}; import it from there", DeprecationWarning, stacklevel=_caller_level())
        if _is_module(new):
            return importlib.import_module(new)
        owner, _, attr = new.rpartition(".")
        return getattr(importlib.import_module(owner), attr)

    return __getattr__


def renamed_arguments(path: str) -> Callable[[type], type]:
    """Class decorator for the class importable as ``path`` (``"softkoop.baselines.NLARX"``): an old
    keyword argument listed as ``"<path>(<arg>=...)"`` in :data:`MOVED` raises a ``TypeError`` with the
    entry's text (the signature ``inspect`` sees is unchanged)."""
    olds = {k[len(path) + 1:-len("=...)")]: k for k in MOVED if k.startswith(path + "(")}
    if not olds:
        raise ValueError(f"path: expected a class with renamed arguments in MOVED, received {path!r}")

    def decorate(cls: type) -> type:
        init = cls.__init__

        @functools.wraps(init)
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            for arg in sorted(kwargs.keys() & olds.keys()):
                raise TypeError(_text(olds[arg]))
            init(self, *args, **kwargs)

        cls.__init__ = __init__
        return cls

    return decorate


def renamed_attribute(owner: str, name: str) -> AttributeError:
    """The ``AttributeError`` for a missing attribute ``name`` of the class importable as ``owner``
    (``"softkoop.baselines.SubspaceModel"``): with the entry's text when :data:`MOVED` lists it."""
    old = f"{owner}.{name}"
    if old in MOVED:
        return AttributeError(_text(old))
    return AttributeError(f"{owner.rsplit('.', 1)[1]!r} object has no attribute {name!r}")


def as_markdown_table() -> str:
    """:data:`MOVED` as the Markdown table of the book's "What moved" page."""
    rows = ["| old | now | since |", "|---|---|---|"]
    for old, (new, release) in MOVED.items():
        now = new[1:] if new.startswith("-") else f"`{new.split(' (')[0]}`" + (
            f" ({new.split(' (', 1)[1]}" if " (" in new else "")
        rows.append(f"| `{old}` | {now} | {release} |")
    return "\n".join(rows) + "\n"
