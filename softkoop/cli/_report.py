"""How well a ``softkoop run`` tracked: tracking error after a settle time (eq. 4.18), solve times
(wall and CPU) and the faults of the loop, printed at the end of the run; the tracking figure."""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..hardware.config import ConfigError

__all__ = ["TimedController", "RunSummary", "summarize", "format_summary", "check_figure", "plot_tracking",
           "FIGURE_SUFFIXES"]

#: the figure formats ``--figure`` accepts
FIGURE_SUFFIXES = (".png", ".svg", ".pdf")


class TimedController:
    """A controller with every ``step`` timed on the wall clock and on its thread's CPU clock (s).

    Every other member is the wrapped controller's own.
    """

    def __init__(self, inner):
        object.__setattr__(self, "_inner", inner)
        object.__setattr__(self, "wall", [])
        object.__setattr__(self, "cpu", [])
        object.__setattr__(self, "_lock", threading.Lock())

    def step(self, y, reference_window):
        t, c = time.perf_counter(), time.thread_time()
        try:
            return self._inner.step(y, reference_window)
        finally:
            with self._lock:
                self.cpu.append(time.thread_time() - c)
                self.wall.append(time.perf_counter() - t)

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def __setattr__(self, name, value):
        setattr(self._inner, name, value)


@dataclass(frozen=True)
class RunSummary:
    """What ``softkoop run`` prints at its end.

    Attributes
    ----------
    mean_error, rms_error : float
        Mean and root-mean-square Euclidean tracking error (4.18) over the scored ticks, output units (m).
    scored, ticks : int
        Ticks scored (after ``settle_time`` s, with a valid measurement) and ticks recorded.
    settle_time : float
        s from the start that are not scored.
    solve_wall, solve_cpu : tuple of float
        (median, p95) of the controller's solve time, s.
    faults : dict
        Fault name -> ticks on which it was seen.
    """

    mean_error: float
    rms_error: float
    scored: int
    ticks: int
    settle_time: float
    solve_wall: tuple[float, float]
    solve_cpu: tuple[float, float]
    faults: dict


def _selection(ctrl, n: int) -> np.ndarray:
    sel = getattr(ctrl, "output_selection", None)
    if sel is None:
        return np.eye(n)
    sel = np.asarray(sel)
    if sel.ndim == 2:
        return sel.astype(float)
    return np.eye(n)[sel.astype(int)]


def _quantiles(x) -> tuple[float, float]:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return (float("nan"), float("nan")) if x.size == 0 else tuple(float(v) for v in np.percentile(x, [50, 95]))


def tracked(recording: dict, reference: np.ndarray, C: np.ndarray, rate: float):
    """``(t (T,), y_tracked (T, n_ref), ref (T, n_ref))`` of a run's recording, rows at the ticks the loop
    ran (``skipped`` periods counted), the reference row of each tick (the last row past its end)."""
    k = np.arange(recording["y"].shape[0]) + np.cumsum(np.nan_to_num(recording["skipped"]).astype(int))
    ref = reference[np.minimum(k, reference.shape[0] - 1)]
    return k / rate, recording["y"] @ C.T, ref


def summarize(recording: dict, reference, ctrl, rate: float, settle_time: float, timed: TimedController,
              faults) -> RunSummary:
    """The :class:`RunSummary` of a run from its recording (:func:`softkoop.hardware.read_recording`)."""
    from ..mpc import tracking_error

    C = _selection(ctrl, recording["y"].shape[1])
    t, y, ref = tracked(recording, np.asarray(reference, float), C, rate)
    ok = (t >= settle_time) & np.all(np.isfinite(y), axis=1)
    e = tracking_error(y[ok], ref[ok]) if ok.any() else np.empty(0)
    mean = float(np.mean(e)) if e.size else float("nan")
    rms = float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")
    return RunSummary(mean, rms, int(e.size), int(t.size), float(settle_time), _quantiles(timed.wall),
                      _quantiles(timed.cpu), {k: int(v) for k, v in faults.items() if v})


def _ms(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{1e3 * x:.2f} ms"


def format_summary(s: RunSummary) -> str:
    """The summary as aligned lines, with units."""
    err = ("no tick after the settle time" if not s.scored else
           f"mean {s.mean_error:.4g} m, RMS {s.rms_error:.4g} m")
    faults = ", ".join(f"{k} x{v}" for k, v in s.faults.items()) or "none"
    rows = [("tracking error", f"{err} ({s.scored} of {s.ticks} ticks, after {s.settle_time:g} s settle time)"),
            ("solve time (wall)", f"median {_ms(s.solve_wall[0])}, p95 {_ms(s.solve_wall[1])}"),
            ("solve time (CPU)", f"median {_ms(s.solve_cpu[0])}, p95 {_ms(s.solve_cpu[1])}"),
            ("faults", faults)]
    width = max(len(k) for k, _ in rows)
    return "".join(f"{k:{width}}  {v}\n" for k, v in rows)


def check_figure(key: str, path, inputs=None) -> Path | None:
    """``path`` as a figure to write: a known suffix, an existing folder, not a folder itself, none of ``inputs``."""
    from ..hardware.config import check_output

    if path is None:
        return None
    p = Path(path)
    if p.suffix.lower() not in FIGURE_SUFFIXES:
        raise ConfigError(f"{key}: expected a figure path ending in {', '.join(FIGURE_SUFFIXES)}, "
                          f"received {str(p)!r}")
    return check_output(key, p, True, inputs or {})


def plot_tracking(path: Path, recording: dict, reference, ctrl, rate: float, title: str = "") -> Path:
    """Reference against measurement per tracked output over time (s), saved to ``path``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    C = _selection(ctrl, recording["y"].shape[1])
    t, y, ref = tracked(recording, np.asarray(reference, float), C, rate)
    n = y.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.8 * n + 0.8), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(t, ref[:, j], "k--", lw=1.2, label="reference")
        ax.plot(t, y[:, j], lw=1.2, label="measured")
        ax.set_ylabel(f"output {j} (m)")
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=8, loc="best")
    if title:
        axes[0, 0].set_title(title, fontsize=9)
    fig.tight_layout()
    from ..report.plotting import save_figure

    save_figure(fig, path)
    return path
