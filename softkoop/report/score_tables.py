"""Chapter tables built on :func:`softkoop.report.tables.results_table` (the book's one table helper).

* :func:`nrmse_table`: NRMSE (3.67-3.68) per output of several scored models (Table 3.3), the thesis's
  values under ours where it has them; failed fits and diverged predictions are said in words.
* :func:`grid_table`: one row per model or controller and one column per condition (payload, task,
  period, ...), plus optional average and standard-deviation columns, thesis values under ours
  (Tables 4.1, 4.2, 5.1, 5.2).
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from .tables import Cell, Column, Table, results_table

__all__ = ["nrmse_table", "grid_table"]


def _usable(s: Any) -> bool:
    return not s.failure and bool(np.all(np.isfinite(s.nrmse))) and float(np.mean(s.nrmse)) < 1e3


def nrmse_table(scores: Mapping[str, Any], n_outputs: int, *, thesis: Mapping[str, Sequence[float]] | None = None,
                caption: str | None = None) -> Table:
    """NRMSE per output, mean, standard deviation over the outputs (ddof = 1, as Table 3.3) and fit time
    of scored models.

    Parameters
    ----------
    scores : mapping ``name -> Score``
        From :func:`softkoop.analysis.evaluation.compare_models`.
    n_outputs : int
        Outputs shown (``y_1 .. y_n``).
    thesis : mapping ``name -> [y_1 .. y_n, avg, std]``, optional
        The thesis's row of the same model (Table 3.3, percent), shown under ours.
    """
    if n_outputs < 1:
        raise ValueError(f"n_outputs: expected at least 1, received {n_outputs}")
    keys = [f"y{j + 1}" for j in range(n_outputs)] + ["avg", "std"]
    rows = []
    for name, s in scores.items():
        th = (thesis or {}).get(name)
        if th is not None and len(th) != n_outputs + 2:
            raise ValueError(f"thesis[{name!r}]: expected {n_outputs + 2} values (outputs, avg, std), received {len(th)}")
        row: dict = {"model": name, "fit": s.fit_time}
        if _usable(s):
            spread = float(np.std(s.nrmse, ddof=1)) if len(s.nrmse) > 1 else None   # (3.68), ddof = 1
            vals = list(s.nrmse[:n_outputs]) + [float(np.mean(s.nrmse)), spread]
            row.update(dict(zip(keys, vals)))
        else:
            word = "fit failed" if s.failure else "diverged"
            row.update({k: Cell(None, text=word, title=s.failure or None) for k in keys})
        row.update({f"th_{k}": (None if th is None else th[i]) for i, k in enumerate(keys)})
        rows.append(row)
    cols = [Column("model", "model")]
    cols += [Column(k, k, "%", fmt=".2f", thesis=f"th_{k}") for k in keys]
    cols.append(Column("fit", "fit time", "s", fmt=".1f"))
    return results_table(rows, cols, caption=caption)


def grid_table(values: Mapping[str, Sequence[Any]], columns: Sequence[str], *, unit: str = "",
               row_label: str = "model", thesis: Mapping[str, Sequence[Any]] | None = None,
               summary: bool = False, ddof: int = 0, extra: Mapping[str, Mapping[str, Any]] | None = None,
               fmt: str | None = ".2f", caption: str | None = None,
               weights: Sequence[float] | None = None) -> Table:
    """A table of one value per (row, condition), thesis values under ours.

    Parameters
    ----------
    values : mapping ``row name -> one value per column``
        Non-finite floats are shown as "diverged".
    columns : sequence of str
        Condition labels (e.g. ``["Pacman", "Star", "Block M"]``).
    unit : str
        Unit of every value column.
    thesis : mapping ``row name -> values``, optional
        The thesis's values of the same row, one per column (plus avg and std when ``summary``);
        ``None`` entries are left out.
    summary : bool
        Add the mean and standard deviation (``ddof``) over the columns.
    weights : sequence of float, optional
        Weights of the columns in the summary's mean (e.g. the periods of Table 4.1, whose "Avg." is
        time-weighted); default equal.
    extra : mapping ``column label -> {row name -> value}``, optional
        Further columns after the grid (e.g. the online time per step); values may be ``Cell``.
    fmt : str, optional
        Format spec of the values (``None``: three significant digits).
    """
    keys = [f"c{j}" for j in range(len(columns))] + (["avg", "std"] if summary else [])
    labels = list(columns) + ([("time-weighted avg" if weights is not None else "avg"), "std"] if summary else [])
    rows = []
    for name, v in values.items():
        v = list(v)
        if len(v) != len(columns):
            raise ValueError(f"values[{name!r}]: expected {len(columns)} values, received {len(v)}")
        if summary:
            arr = np.asarray(v, dtype=float)
            with np.errstate(invalid="ignore"):
                v += [float(np.average(arr, weights=weights)), float(np.std(arr, ddof=ddof))]
        th = (thesis or {}).get(name)
        if th is not None and len(th) != len(keys):
            raise ValueError(f"thesis[{name!r}]: expected {len(keys)} values, received {len(th)}")
        row: dict = {"name": name}
        for i, k in enumerate(keys):
            x = v[i]
            row[k] = Cell(x, text="diverged") if isinstance(x, float) and not np.isfinite(x) else x
            row[f"th_{k}"] = None if th is None else th[i]
        for label, col in (extra or {}).items():
            row[f"x_{label}"] = col.get(name)
        rows.append(row)
    cols = [Column("name", row_label)]
    cols += [Column(k, lab, unit, fmt=fmt, thesis=f"th_{k}") for k, lab in zip(keys, labels)]
    cols += [Column(f"x_{label}", label) for label in (extra or {})]
    return results_table(rows, cols, caption=caption)
