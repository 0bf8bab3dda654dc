"""Presentation of results: the book's tables, plots, interactive figures and scorecard page.

=========================  ======================================================================
:mod:`.tables`             the one results-table helper (:func:`results_table`, :func:`claims_table`)
:mod:`.score_tables`       NRMSE and model x condition tables on the one table helper
:mod:`.scorecard`          the book's scorecard page from every chapter's results file
:mod:`.plotting`           the book's matplotlib style (:func:`use_book_style`), channel plots
:mod:`.interactive`        kernel-free plotly figures (precomputed frames, plotly.js once a page)
:mod:`.explorers`          the book's interactive figures (zonotope, rollouts, paths, LASSO)
=========================  ======================================================================

The science these render (metrics, the scoring protocol, claims and verdicts) is :mod:`softkoop.analysis`.
"""
from . import explorers, interactive, plotting, score_tables, scorecard, tables
from .plotting import use_book_style
from .scorecard import scorecard_markdown
from .tables import Cell, Column, claims_table, results_table

__all__ = ["tables", "score_tables", "scorecard", "plotting", "interactive", "explorers", "use_book_style",
           "scorecard_markdown", "Cell", "Column", "claims_table", "results_table"]
