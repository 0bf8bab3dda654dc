"""book/_notebooks.py: kernel channels wait in short slices (a missed wake-up cannot hang a cell), the
client owns and ends its kernel, and the progress lines name the cell with the last run's estimate."""
import asyncio
import importlib.util
import io
import time
from pathlib import Path
from queue import Empty
from types import SimpleNamespace

import pytest
from jupyter_client.channels import AsyncZMQSocketChannel

_spec = importlib.util.spec_from_file_location("book_notebooks",
                                               Path(__file__).resolve().parents[2] / "book" / "_notebooks.py")
_notebooks = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_notebooks)
POLL_SLICE, SlicedChannel, SlicedKernelClient = _notebooks.POLL_SLICE, _notebooks.SlicedChannel, _notebooks.SlicedKernelClient


def _channel(monkeypatch, replies):
    """A SlicedChannel whose underlying poll answers from ``replies`` (None = nothing within the slice)."""
    waits = []

    async def fake_get_msg(self, timeout=None):
        waits.append(timeout)
        reply = replies.pop(0) if replies else None
        if reply is None:
            await asyncio.sleep(timeout)
            raise Empty
        return reply

    monkeypatch.setattr(AsyncZMQSocketChannel, "get_msg", fake_get_msg)
    return SlicedChannel.__new__(SlicedChannel), waits


def test_a_message_after_missed_wakeups_is_returned_within_slices(monkeypatch):
    ch, waits = _channel(monkeypatch, [None, None, {"msg_type": "execute_reply"}])
    msg = asyncio.run(ch.get_msg(timeout=100.0))
    assert msg["msg_type"] == "execute_reply"
    assert len(waits) == 3 and all(w <= POLL_SLICE for w in waits)


def test_timeout_still_raises_empty(monkeypatch):
    monkeypatch.setattr(_notebooks, "POLL_SLICE", 0.05)
    ch, waits = _channel(monkeypatch, [])
    with pytest.raises(Empty):
        asyncio.run(ch.get_msg(timeout=0.2))
    assert 3 <= len(waits) <= 6 and all(w <= 0.05 for w in waits)


def test_client_uses_sliced_shell_and_iopub_channels():
    assert SlicedKernelClient.shell_channel_class.default_value is SlicedChannel
    assert SlicedKernelClient.iopub_channel_class.default_value is SlicedChannel
    assert isinstance(_notebooks.SlicedKernelManager().client(), SlicedKernelClient)


def test_execution_hands_the_kernel_manager_class_not_an_instance(monkeypatch):
    """nbclient shuts a kernel down only when it created the manager itself (``owns_km``)."""
    seen = {}
    import papermill

    monkeypatch.setattr(papermill, "execute_notebook", lambda *a, **kw: seen.update(kw))
    _notebooks.execute_notebook("in.ipynb", "out.ipynb", {"FAST": True}, cwd=".", cell_timeout=5)
    assert "km" not in seen and seen["kernel_manager_class"] is _notebooks.SlicedKernelManager
    assert seen["engine_name"] == _notebooks.ENGINE and seen["parameters"] == {"FAST": True}


def test_progress_names_the_cell_and_the_estimate_of_the_last_run():
    out = io.StringIO()
    code, md = SimpleNamespace(cell_type="code", source="x = 1"), SimpleNamespace(cell_type="markdown", source="# t")
    p = _notebooks.Progress("ch9", 3, [1.0, 30.0, 12.0], stream=out, heartbeat=0.05)
    p(0, md)
    p(1, code)
    time.sleep(0.2)
    p(None, None)
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("[book] ch9: cell 2/3 at ") and "this cell 30 s, about 42 s left" in lines[0]
    assert any(line.startswith("[book] ch9: still on cell 2/3") and "(last run 30 s)" in line for line in lines[1:])
    n = len(out.getvalue())
    time.sleep(0.15)
    assert len(out.getvalue()) == n                     # no heartbeat after the end


def test_progress_without_a_matching_estimate_prints_none():
    out = io.StringIO()
    p = _notebooks.Progress("ch9", 2, [1.0, 2.0, 3.0], stream=out, heartbeat=10)   # another notebook's shape
    p(1, SimpleNamespace(cell_type="code", source="y = 2"))
    p(None, None)
    assert out.getvalue().strip().endswith("cell 2/2 at 0 s")
