"""What moved out of :mod:`softkoop.analysis` when presentation became :mod:`softkoop.report`.

The old module paths and package attributes keep working for one release and warn with
:class:`DeprecationWarning` naming the new place.
"""
from __future__ import annotations

__all__ = ["MOVED_MODULES", "MOVED_NAMES", "moved_module"]

#: old module -> new module
MOVED_MODULES = {f"softkoop.analysis.{m}": f"softkoop.report.{m}"
                 for m in ("tables", "score_tables", "plotting", "interactive", "explorers")}
#: old attribute of ``softkoop.analysis`` -> its new module
MOVED_NAMES = {"tables": "softkoop.report", "score_tables": "softkoop.report", "plotting": "softkoop.report",
               "interactive": "softkoop.report", "explorers": "softkoop.report",
               "Cell": "softkoop.report.tables", "Column": "softkoop.report.tables",
               "claims_table": "softkoop.report.tables", "results_table": "softkoop.report.tables",
               "use_book_style": "softkoop.report.plotting", "scorecard_markdown": "softkoop.report.scorecard"}


def moved_module(old: str) -> str:
    """The warning text for the old module path ``old``."""
    return f"{old} moved to {MOVED_MODULES[old]}; import it from there"
