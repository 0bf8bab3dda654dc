"""Shared pieces of the benchmark scripts: peak memory and running one measurement per subprocess."""
from __future__ import annotations

import json
import resource
import subprocess
import sys


def rss_mb() -> float:
    """Peak resident set size of this process so far, in MB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_worker(script: str, args: list[str]) -> dict:
    """Run ``python script --worker *args`` in a fresh process; its last stdout line is a JSON row.

    A failed worker gives ``{"error": <last stderr line>}`` instead of stopping the table.
    """
    out = subprocess.run([sys.executable, script, "--worker", *args], capture_output=True, text=True)
    if out.returncode != 0:
        lines = out.stderr.strip().splitlines() or [f"exit code {out.returncode}"]
        return {"error": lines[-1]}
    return json.loads(out.stdout.strip().splitlines()[-1])
