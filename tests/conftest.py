"""Test-wide settings, and the thesis's public data found the way a user's code finds it.

``softkoop.data.datasets.locate`` looks in ``$SOFTKOOP_DATA``, then the user cache, then downloads
with a checksum. A checkout that has the read-only copy in ``../shared/data`` beside it uses that as
``$SOFTKOOP_DATA`` (unless set); a newcomer's clone without it gets the cache or the download. Tests
that need the files take the :func:`thesis_data` fixture: where no copy can be had, each of them is
skipped with one line that says what to set (under ``CI=true`` they fail instead: CI must run them).
"""
from __future__ import annotations

import os
import signal
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

_SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
if "SOFTKOOP_DATA" not in os.environ and _SHARED.is_dir():
    os.environ["SOFTKOOP_DATA"] = str(_SHARED)

_DATA_TIMEOUT = 20.0   # s per download attempt
_unavailable: list[str] = []   # the one failure message, once the first attempt failed


@pytest.fixture(autouse=True, scope="session")
def _sigint_raises_keyboardinterrupt():
    """Tests that raise SIGINT in this process expect Python's KeyboardInterrupt; pytest started with
    SIGINT ignored (a shell script's background job) would otherwise swallow it."""
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield


@pytest.fixture(scope="session")
def thesis_data() -> dict[str, Path]:
    """Paths of every public data file of :data:`softkoop.data.datasets.FILES`, keyed by file name.

    Found in ``$SOFTKOOP_DATA``, the cache, or downloaded (checksum verified; one attempt per session).
    When a file can be had from none of them the requesting test is skipped with a one-line reason
    naming what to set, except under ``CI=true``, where the data must be there and the test fails.
    """
    from softkoop.data import datasets

    if not _unavailable:
        try:
            return {name: datasets.locate(name, timeout=_DATA_TIMEOUT) for name in datasets.FILES}
        except FileNotFoundError as exc:
            cause = exc.__cause__ if exc.__cause__ is not None else exc
            _unavailable.append(
                f"thesis data not available (set SOFTKOOP_DATA to a folder with {', '.join(sorted(datasets.FILES))}, "
                f"put them in {datasets.cache_dir()}, or allow the download from {datasets.REPOSITORY}): "
                + " ".join(str(cause).split()))
    if os.environ.get("CI", "").strip().lower() in ("true", "1"):
        pytest.fail(f"CI=true: {_unavailable[0]}", pytrace=False)
    pytest.skip(_unavailable[0])


@pytest.fixture()
def emulated_collect_config(tmp_path):
    """``write(fw, srv) -> Path``: a ``softkoop collect`` TOML for a FakeFirmware + FakeNatNetServer pair,
    with loop limits for a loaded host; the recording goes to ``tmp_path / "hw.sqlite"``.

    For the test, SIGINT, SIGTERM and SIGHUP get their default dispositions in this process, so that a
    ``softkoop`` child inherits none of them as ignored (the CLI leaves an inherited ``SIG_IGN`` alone,
    and pytest may run under ``nohup`` or as a script's background job, which ignore SIGHUP / SIGINT).
    """
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)

    def write(fw, srv) -> Path:
        cfg = tmp_path / "hw.toml"
        cfg.write_text(f"""
[rig]
kind = "hardware"
port = "{fw.port}"
channels = 2
ack_timeout = 0.1
write_timeout = 0.5
[source]
kind = "natnet"
command_port = {srv.command_port}
components = [0, 1]
[loop]
rate = 20.0
duration = 60.0
max_age = 4.0
max_consecutive_misses = 10
max_missing_acks = 10
[collect]
output = "{(tmp_path / 'hw.sqlite').as_posix()}"
ramp_time = 0.5
""")
        return cfg
    yield write
    for s, h in saved.items():
        signal.signal(s, h)
