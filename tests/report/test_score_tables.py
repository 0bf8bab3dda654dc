"""softkoop.report.score_tables: chapter tables on the one results-table helper."""
from types import SimpleNamespace

import numpy as np
import pytest

from softkoop.report.score_tables import grid_table, nrmse_table


def _score(nrmse, failure="", fit_time=1.0):
    return SimpleNamespace(nrmse=np.asarray(nrmse, float), failure=failure, fit_time=fit_time)


def test_nrmse_table_thesis_under_ours_and_failures_in_words():
    scores = {"NLARX": _score([1.0, 3.0]), "Neural Net": _score([np.inf, 1.0]), "bad": _score([0, 0], "singular")}
    t = nrmse_table(scores, 2, thesis={"NLARX": [5.0, 3.0, 4.0, 1.0]})
    assert t.text(0, "avg") == "2.00" and t.cells[0][3].thesis == "4.00"       # Table 3.3 NLARX avg 4.8 style
    assert t.text(0, "std") == "1.41"                                            # ddof = 1 (3.68): std(1, 3)
    assert t.text(1, "y1") == "diverged" and t.text(2, "y1") == "fit failed"
    assert "<table" in t._repr_html_() and "[%]" in t.to_markdown()
    with pytest.raises(ValueError, match="thesis"):
        nrmse_table(scores, 2, thesis={"NLARX": [1.0]})


def test_grid_table_summary_and_extra_column():
    t = grid_table({"K-MPC": [0.4, 0.5, 0.6]}, ["Pacman", "Star", "Block M"], unit="cm", summary=True,
                   thesis={"K-MPC": [0.44, 0.52, 0.43, 0.46, 0.05]}, extra={"time per step": {"K-MPC": "1 ms"}})
    assert t.text(0, "avg") == "0.50" and t.text(0, "std") == "0.08"
    assert t.cells[0][4].thesis == "0.46"                                       # Table 4.2 K-MPC avg
    assert t.text(0, "x_time per step") == "1 ms"
    assert "Block M [cm]" in t.to_markdown()
    t = grid_table({"m": [np.inf]}, ["T=6 s"])
    assert t.text(0, "c0") == "diverged"
    with pytest.raises(ValueError, match="expected 3 values"):
        grid_table({"m": [1.0]}, ["a", "b", "c"])
