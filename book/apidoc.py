"""Write the API reference: one page per subpackage, ``book/api/<name>.md``, from its ``__all__``.

Each page shows the subpackage's docstring, a summary table of its public names (autosummary), then
every public class (with its methods) and function once, under the name users import it by
(``softkoop.koopman.LinearKoopman``); plus the "What moved" page (:func:`moved_page`). Modules listed in ``__all__`` (``softkoop.fluid.designs``,
``softkoop.analysis.characterization`` ...) and other public modules that add objects (e.g.
``softkoop.report.tables``) get a section with the objects they add. The pages are
build outputs (``make clean`` removes them); ``book/api/index.md`` is written by hand.
"""
from __future__ import annotations

import enum
import importlib
import inspect
import pkgutil
from pathlib import Path

BOOK = Path(__file__).resolve().parent
API = BOOK / "api"


def _directive(obj: object) -> str | None:
    if inspect.isclass(obj):
        return "autoexception" if issubclass(obj, BaseException) else "autoclass"
    if inspect.isfunction(obj):
        return "autofunction"
    return None


def _own(obj: object) -> bool:
    mod = getattr(obj, "__module__", "") or ""
    return mod == "softkoop" or mod.startswith("softkoop.")


def _entries(mod, prefix: str, documented: set[int]) -> list[str]:
    lines = []
    for name in getattr(mod, "__all__", []):
        obj = getattr(mod, name)
        kind = _directive(obj)
        if kind is None or not _own(obj) or id(obj) in documented:
            continue
        documented.add(id(obj))
        lines.append(f".. {kind}:: {prefix}.{name}")
        if kind != "autofunction":
            lines.append("   :members:")
            if inspect.isclass(obj) and issubclass(obj, enum.Enum):
                lines.append("   :undoc-members:")
        lines.append("")
    return lines


def page(sub: str) -> str:
    """The MyST source of the page of ``softkoop.<sub>``."""
    mod = importlib.import_module(f"softkoop.{sub}")
    full = f"softkoop.{sub}"
    names = [n for n in mod.__all__ if not inspect.ismodule(getattr(mod, n))]
    submods = [getattr(mod, n) for n in mod.__all__ if inspect.ismodule(getattr(mod, n))]
    # public modules not listed in __all__ (e.g. helpers imported by their module path) that add objects
    for info in pkgutil.iter_modules(mod.__path__):
        if not info.name.startswith("_") and all(m.__name__ != f"{full}.{info.name}" for m in submods):
            try:
                submods.append(importlib.import_module(f"{full}.{info.name}"))
            except ImportError as exc:    # an optional dependency is missing: say so, document the rest
                print(f"[apidoc] {full}.{info.name} not documented: {exc}")
    out = [f"# `{full}`", "", "```{eval-rst}", f".. automodule:: {full}", "   :no-members:", ""]
    documented: set[int] = set()
    if names:
        out += [".. rubric:: Public names", "", ".. autosummary::", ""]
        out += [f"   {n}" for n in names if _directive(getattr(mod, n)) and _own(getattr(mod, n))]
        out += ["", *_entries(mod, full, documented)]
    out.append("```")
    for sm in submods:
        body = _entries(sm, sm.__name__, documented)
        if not body and sm.__name__.split(".")[-1] not in mod.__all__:
            continue                      # a module whose objects are all documented above
        out += ["", f"## `{sm.__name__}`", "", "```{eval-rst}", f".. automodule:: {sm.__name__}",
                "   :no-members:", "", *body, "```"]
    return "\n".join(out) + "\n"


def write_if_changed(path: Path, text: str) -> None:
    """Write ``text`` unless ``path`` holds it already (Sphinx then does not re-read the page)."""
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def moved_page() -> str:
    """The MyST source of the "What moved" page, from the table the old import paths resolve through."""
    from softkoop._moved import as_markdown_table

    return ("# What moved\n\nOld import paths and names, and where they live now. An old module path still "
            "imports (the new module, with a `DeprecationWarning` naming it); a removed module, a name that "
            "left its module and a renamed argument fail with an error naming the replacement. The table "
            "is `softkoop._moved.MOVED`, the same one the import hook reads.\n\n" + as_markdown_table())


def write_pages(subpackages: tuple[str, ...]) -> list[Path]:
    """Write one page per subpackage into ``book/api/`` and the "What moved" page ``moved.md`` (each
    only when its text changed)."""
    API.mkdir(exist_ok=True)
    paths = []
    for name, text in [*((sub, page(sub)) for sub in subpackages), ("moved", moved_page())]:
        path = API / f"{name}.md"
        write_if_changed(path, text)
        paths.append(path)
    return paths
