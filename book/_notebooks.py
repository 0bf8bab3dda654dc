"""Executing one chapter notebook (``book/build.py``, the tests): papermill without the lost-wake-up hang,
with progress lines and the kernel shut down as soon as the notebook ends.

What hung: papermill/nbclient wait for a cell's ``execute_reply`` with one asynchronous poll of the
shell socket for the whole execution timeout. Traced on ``ch3_2_three_link``'s ``interact`` cell (1 run
in 13 beside CPU load): the kernel had executed the cell and sent both the reply and the idle status
within 0.45 s (their header stamps), the kernel was idle, and the client's ``zmq.asyncio`` poll was
not woken by the arriving reply (the socket's edge-triggered descriptor had already been drained); only
the final readiness check at the poll's timeout found it, so the cell "took" exactly the execution
timeout and then completed normally. Nothing is lost in the kernel or the widgets; the client misses
the wake-up. The channels below poll in short slices, so a missed wake-up costs at most one slice
(:data:`POLL_SLICE` s) instead of the whole timeout; a real hang still ends at the cell timeout with the
cell named (nbclient's ``CellTimeoutError``).

Kernels: the notebook client creates its own kernel manager (:class:`SlicedKernelManager`), so it owns
the kernel and shuts it down when the notebook ends, also when a cell fails (a kernel manager handed in
from outside is never shut down by nbclient: every chapter's kernel used to live until the build ended).

Run as a script (one chapter, as ``book/build.py`` starts it in a worker process)::

    python book/_notebooks.py IN.ipynb OUT.ipynb --parameters '{"FAST": true}' --cwd notebooks \
        --cell-timeout 3600 --label ch2_statics --estimate '[0.1, 12.0, ...]'

prints one line when each code cell starts (with the time it took in the last run and what is left of
the chapter by that estimate) and, during a long cell, a line every :data:`HEARTBEAT` s.
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path
from queue import Empty
from typing import Any, Callable, Sequence

from jupyter_client import AsyncKernelManager
from jupyter_client.asynchronous import AsyncKernelClient
from jupyter_client.channels import AsyncZMQSocketChannel
from papermill.engines import NBClientEngine, papermill_engines
from traitlets import Type, default

__all__ = ["POLL_SLICE", "HEARTBEAT", "SlicedChannel", "SlicedKernelClient", "SlicedKernelManager",
           "ProgressEngine", "Progress", "execute_notebook"]

#: Longest single wait on a kernel socket, s.
POLL_SLICE = 0.5
#: Seconds between two "still on cell i" lines during one long cell.
HEARTBEAT = 60.0
#: papermill engine name of :class:`ProgressEngine`.
ENGINE = "softkoop-book"


class SlicedChannel(AsyncZMQSocketChannel):
    """A kernel channel whose ``get_msg`` waits in slices of at most :data:`POLL_SLICE` s."""

    async def get_msg(self, timeout: float | None = None) -> dict[str, Any]:  # type: ignore[override]
        """The next message; raises :class:`queue.Empty` after ``timeout`` s (``None``: wait forever)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = POLL_SLICE if deadline is None else min(POLL_SLICE, max(0.0, deadline - time.monotonic()))
            try:
                return await super().get_msg(timeout=left)
            except Empty:
                if deadline is not None and time.monotonic() >= deadline:
                    raise


class SlicedKernelClient(AsyncKernelClient):
    """Kernel client with :class:`SlicedChannel` shell and IOPub channels."""

    shell_channel_class = Type(SlicedChannel)  # type: ignore[assignment]
    iopub_channel_class = Type(SlicedChannel)  # type: ignore[assignment]


class SlicedKernelManager(AsyncKernelManager):
    """Kernel manager whose clients are :class:`SlicedKernelClient`; created by the notebook client itself."""

    @default("client_factory")
    def _sliced_client(self) -> type:
        return SlicedKernelClient


class ProgressEngine(NBClientEngine):
    """papermill's nbclient engine, calling ``on_cell(index, cell)`` when each cell starts and
    ``on_cell(None, None)`` when the notebook ends."""

    @classmethod
    def execute_managed_notebook(cls, nb_man, kernel_name, on_cell: Callable | None = None, **kwargs):  # noqa: D102
        if on_cell is not None:
            start = nb_man.cell_start

            def cell_start(cell, cell_index=None, **kw):
                on_cell(cell_index, cell)
                return start(cell, cell_index, **kw)
            nb_man.cell_start = cell_start          # this execution's manager only
        try:
            return super().execute_managed_notebook(nb_man, kernel_name, **kwargs)
        finally:
            if on_cell is not None:
                on_cell(None, None)


papermill_engines.register(ENGINE, ProgressEngine)


class Progress:
    """Progress lines of one chapter: ``[book] LABEL: cell 9/17 at 120 s (last run: 400 s; ~569 s left)``.

    Parameters
    ----------
    label : str
        Chapter name printed on every line.
    n_cells : int
        Cells of the notebook (code and Markdown; the index papermill reports counts both).
    estimate : sequence of float, optional
        Seconds each cell took in the last run (same indexing); without it no estimate is printed.
    stream : file, optional
        Where the lines go (default ``sys.stdout``).
    heartbeat : float
        Seconds between two "still on cell" lines during one cell.
    """

    def __init__(self, label: str, n_cells: int, estimate: Sequence[float] | None = None, stream=None,
                 heartbeat: float = HEARTBEAT):
        self.label, self.n_cells = label, n_cells
        self.estimate = list(estimate) if estimate is not None and len(estimate) == n_cells else None
        self.stream, self.heartbeat = stream, heartbeat
        self.t0 = time.monotonic()
        self._cell: tuple[int, float] | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._beat, daemon=True)
        self._thread.start()

    def _print(self, text: str) -> None:
        print(f"[book] {self.label}: {text}", file=self.stream or sys.stdout, flush=True)

    def _last(self, index: int) -> str:
        if self.estimate is None:
            return ""
        left = sum(self.estimate[index:])
        return f" (last run: this cell {self.estimate[index]:.0f} s, about {left:.0f} s left)"

    def __call__(self, index: int | None, cell: Any) -> None:
        """papermill's cell-start hook (``index`` None: the notebook ended)."""
        with self._lock:
            if index is None:
                self._cell = None
                self._stop.set()
                return
            self._cell = (index, time.monotonic())
            if cell.cell_type == "code" and cell.source.strip():
                self._print(f"cell {index + 1}/{self.n_cells} at {time.monotonic() - self.t0:.0f} s"
                            + self._last(index))

    def _beat(self) -> None:
        while not self._stop.wait(self.heartbeat):
            with self._lock:
                if self._cell is None:
                    continue
                index, since = self._cell
                last = f" (last run {self.estimate[index]:.0f} s)" if self.estimate else ""
                self._print(f"still on cell {index + 1}/{self.n_cells}, {time.monotonic() - since:.0f} s in it{last}")


def execute_notebook(path: str | Path, output: str | Path, parameters: dict[str, Any], *, cwd: str | Path,
                     cell_timeout: float, progress: bool = False, on_cell: Callable | None = None) -> Any:
    """Execute a notebook with papermill through a :class:`SlicedKernelClient`; the kernel ends with it.

    Parameters
    ----------
    path, output : str or Path
        Notebook to run and where the executed copy goes.
    parameters : dict
        Injected after the cell tagged ``parameters``.
    cwd : str or Path
        Working directory of the kernel.
    cell_timeout : float
        Longest a single cell may run, s; a longer one fails naming the cell.
    progress : bool
        papermill's progress bar.
    on_cell : callable, optional
        Called as ``on_cell(index, cell)`` when each cell starts and ``on_cell(None, None)`` at the end
        (e.g. a :class:`Progress`).

    Returns
    -------
    nbformat.NotebookNode
        The executed notebook.
    """
    import papermill as pm

    return pm.execute_notebook(str(path), str(output), parameters=parameters, cwd=str(cwd), engine_name=ENGINE,
                               kernel_name="python3", progress_bar=progress, execution_timeout=int(cell_timeout),
                               kernel_manager_class=SlicedKernelManager, on_cell=on_cell)


def main(argv: list[str] | None = None) -> int:
    """Execute one notebook with progress lines (the worker of ``book/build.py``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--parameters", default="{}", help="JSON object injected after the parameters cell")
    ap.add_argument("--cwd", default=".")
    ap.add_argument("--cell-timeout", type=float, default=3600.0)
    ap.add_argument("--label", default=None)
    ap.add_argument("--estimate", default=None, help="JSON list: seconds per cell in the last run")
    ap.add_argument("--heartbeat", type=float, default=HEARTBEAT)
    args = ap.parse_args(argv)
    import nbformat

    n_cells = len(nbformat.read(args.input, as_version=4).cells)
    estimate = json.loads(args.estimate) if args.estimate else None
    # papermill injects one cell after the parameters cell: the estimate of the last run counts it too
    progress = Progress(args.label or Path(args.input).stem, n_cells + 1, estimate, heartbeat=args.heartbeat)
    execute_notebook(args.input, args.output, json.loads(args.parameters), cwd=args.cwd,
                     cell_timeout=args.cell_timeout, on_cell=progress)
    return 0


if __name__ == "__main__":
    sys.exit(main())
