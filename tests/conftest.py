"""Test-wide settings: the thesis's public data is read from ../shared/data (never downloaded in tests)."""
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

_SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
if "SOFTKOOP_DATA" not in os.environ and _SHARED.is_dir():
    os.environ["SOFTKOOP_DATA"] = str(_SHARED)
