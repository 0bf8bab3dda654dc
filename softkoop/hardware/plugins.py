"""Classes a rig configuration names: a built-in, an installed plug-in or ``"module:Class"`` of the user's own.

A value of ``rig.plant``, ``rig.output`` or ``source.kind`` is resolved in this order:

1. ``"module:Class"``: ``Class`` of the module ``module``, imported from the configuration file's
   folder (a ``my_plant.py`` beside ``rig.toml``) or from the Python path;
2. a built-in name (``rig.plant``: a plant class of :mod:`softkoop.systems`, e.g. ``"SoftArm"``);
3. an entry point of an installed package in the group of :data:`GROUPS` (``softkoop.plants``,
   ``softkoop.outputs``, ``softkoop.sources``), declared in its ``pyproject.toml``::

       [project.entry-points."softkoop.plants"]
       my_arm = "my_package.arm:MyArm"

An unknown name is a ``ValueError`` that lists the built-ins and the installed plug-ins and shows
the ``module:Class`` form. The instance is then checked against its contract
(:class:`softkoop.systems.Plant`, :class:`~softkoop.hardware.PressureOutput`,
:class:`~softkoop.hardware.PoseSource`) before anything is started.
"""
from __future__ import annotations

import contextlib
import importlib
import importlib.metadata
import inspect
import sys
from pathlib import Path

from .._validation import check_members

__all__ = ["GROUPS", "builtin_plants", "entry_point_names", "resolve_class", "instantiate", "OUTPUT_MEMBERS",
           "SOURCE_MEMBERS"]

#: the entry-point group of each configuration key
GROUPS = {"rig.plant": "softkoop.plants", "rig.output": "softkoop.outputs", "source.kind": "softkoop.sources"}
#: the members a custom output driver and a custom pose source must have
OUTPUT_MEMBERS = ("calibration", "open", "write", "safe_state", "close")
SOURCE_MEMBERS = ("n_outputs", "open", "latest", "close")


def builtin_plants() -> dict[str, type]:
    """The plant classes of :mod:`softkoop.systems`, by name."""
    import softkoop.systems as systems

    return {n: getattr(systems, n) for n in systems.__all__
            if isinstance(getattr(systems, n), type) and n != "Plant" and hasattr(getattr(systems, n), "step")}


def _entry_points(group: str) -> dict:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=group)}


def entry_point_names(group: str) -> list[str]:
    """Names of the installed plug-ins of ``group``."""
    return sorted(_entry_points(group))


@contextlib.contextmanager
def _on_path(folder: Path | None):
    """``folder`` first on ``sys.path`` while importing (removed afterwards)."""
    entry = None if folder is None else str(Path(folder).resolve())
    added = entry is not None and entry not in sys.path
    if added:
        sys.path.insert(0, entry)
    try:
        yield
    finally:
        if added:
            with contextlib.suppress(ValueError):
                sys.path.remove(entry)


def _import(key: str, spec: str, folder: Path | None) -> type:
    module, _, name = spec.partition(":")
    where = ("the configuration's folder " + repr(str(folder)) + " or " if folder is not None else "") + "the Python path"
    if not module or not name or not all(p.isidentifier() for p in module.split(".")) or not name.isidentifier():
        raise ValueError(f"{key}: expected \"module:Class\" (e.g. \"my_plant:MyArm\" for class MyArm in my_plant.py), "
                         f"received {spec!r}")
    with _on_path(folder):
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            raise ValueError(f"{key}: no module {exc.name!r} importable from {where} (for {spec!r})") from exc
        except Exception as exc:          # the user's module raised while being imported
            raise ValueError(f"{key}: importing {module!r} failed: {type(exc).__name__}: {exc}") from exc
    cls = getattr(mod, name, None)
    if not isinstance(cls, type):
        raise ValueError(f"{key}: module {module!r} ({getattr(mod, '__file__', '?')}) has no class {name!r}")
    return cls


def resolve_class(key: str, spec, *, builtins: dict | None = None, folder: Path | None = None) -> type:
    """The class ``spec`` names for the configuration key ``key`` (see the module docstring).

    Parameters
    ----------
    key : str
        ``"rig.plant"``, ``"rig.output"`` or ``"source.kind"`` (names the entry-point group and the error).
    spec : str
        ``"module:Class"``, a built-in name or an entry-point name.
    builtins : dict, optional
        Built-in names and their classes.
    folder : Path, optional
        The configuration file's folder, searched first for ``module``.

    Raises
    ------
    ValueError
        Naming ``key``, with the built-ins, the installed plug-ins and the ``module:Class`` form.
    """
    builtins = builtins or {}
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"{key}: expected a name or \"module:Class\", received {spec!r}")
    if ":" in spec:
        return _import(key, spec, folder)
    if spec in builtins:
        return builtins[spec]
    group = GROUPS.get(key)
    eps = _entry_points(group) if group else {}
    if spec in eps:
        try:
            cls = eps[spec].load()
        except Exception as exc:
            raise ValueError(f"{key}: the plug-in {spec!r} ({eps[spec].value}) cannot be loaded: {exc}") from exc
        if not isinstance(cls, type):
            raise ValueError(f"{key}: the plug-in {spec!r} ({eps[spec].value}) is not a class")
        return cls
    known = [*builtins, *eps]
    raise ValueError(f"{key}: unknown name {spec!r}; expected one of {known} (built-ins"
                     f"{', installed ' + group + ' plug-ins' if group else ''}) or a class of your own as "
                     f"\"module:Class\" (e.g. \"my_plant:MyArm\" for class MyArm in my_plant.py beside the "
                     f"configuration file)")


def instantiate(key: str, cls: type, kwargs: dict | None, members: tuple[str, ...], kind: str, **given):
    """``cls(**given, **kwargs)`` checked to have ``members``; a ``ValueError`` naming ``key`` otherwise.

    ``given`` (e.g. ``clock=``) are passed only when ``cls`` accepts them.
    """
    kwargs = dict(kwargs or {})
    try:
        params = inspect.signature(cls).parameters
        open_ = any(p.kind is p.VAR_KEYWORD for p in params.values())
        extra = {k: v for k, v in given.items() if open_ or k in params}
    except (TypeError, ValueError):
        extra = dict(given)
    try:
        obj = cls(**extra, **kwargs)
    except Exception as exc:              # the user's class refused its arguments
        raise ValueError(f"{key}: {cls.__name__} refused {kwargs!r}: {type(exc).__name__}: {exc}") from exc
    try:
        return check_members(key, obj, kind, members)
    except TypeError as exc:
        raise ValueError(str(exc)) from exc
