"""Reference trajectories for trajectory-following tasks (thesis Ch. 4.2, 4.3.5 and 5.3).

A :class:`Reference` is a path sampled at a fixed period ``Ts``: times ``t (T,)`` in s and points
``y (T, d)`` in m, ``t[k] = k Ts``. The shape generators (:func:`block_m`, :func:`circle`,
:func:`pacman`, :func:`star`, :func:`polygon`, or any polyline with :func:`from_points`) move along
their path at constant speed (uniform in arc length) so that the whole path takes ``duration`` s;
``y[0]`` is the path start and ``y[-1]`` its end (sampled exactly when ``duration`` is a multiple of
``Ts``). :func:`from_mat` reads the thesis's own reference files (inch way points, interpolated
linearly in time like the thesis code, converted to m) and other files in a stated ``unit``.

Thesis tasks: Ch. 4.2 -- a block letter M over 15 s, 3-link arm, Ts = 0.05 s (:func:`three_link_m`);
Ch. 4.3.5 -- Pacman 90 s, star 120 s, block M 180 s on the laser board, Ts = 0.083 s
(``from_mat("pacman", 0.083)`` etc.); Ch. 5.3 -- a 3-D circle of 200 mm diameter (:func:`circle_3d`).

MPC controllers take :func:`window` each step: the next ``horizon`` rows, padded with the last one
(re-exported from its owner, :mod:`softkoop.data.tracking`).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import scipy.io

from .._validation import as_array, as_matrix, as_vector, check_int, check_positive
from .datasets import INCH, REFERENCE_FILES, load_reference_mat
from .timing import sample_time
from .tracking import window

__all__ = [
    "Reference", "from_points", "circle", "polygon", "star", "pacman", "block_m", "three_link_m",
    "from_mat", "UNITS", "embed", "circle_3d", "window",
]

log = logging.getLogger(__name__)

# Outline of a block (serif) letter M in a unit box [-0.5, 0.5]^2, traced from the top notch
# clockwise; the proportions are those of the thesis's ``blockM_c11_6x6_180sec.mat`` way points.
_M_OUTLINE_HALF = np.array([
    [0.0, 0.136], [1 / 6, 0.5], [0.5, 0.5], [0.5, 0.227], [4 / 9, 0.227], [4 / 9, -0.227],
    [0.5, -0.227], [0.5, -0.5], [1 / 6, -0.5], [1 / 6, -0.227], [2 / 9, -0.227], [2 / 9, 0.136],
    [0.0, -0.227],
])
_M_OUTLINE = np.vstack([_M_OUTLINE_HALF, _M_OUTLINE_HALF[-2:0:-1] * [-1.0, 1.0]])
# A single-stroke M: bottom-left, top-left, middle notch, top-right, bottom-right.
_M_STROKE = np.array([[-0.5, -0.5], [-0.5, 0.5], [0.0, -0.1], [0.5, 0.5], [0.5, -0.5]])


@dataclass(frozen=True)
class Reference:
    """A reference trajectory sampled at a fixed period.

    Parameters
    ----------
    t : ndarray, shape (T,)
        Times in s, ``t[k] = t[0] + k Ts``.
    y : ndarray, shape (T, d)
        Desired outputs, m.
    name : str
        Short label used in plots and results.
    """

    t: np.ndarray
    y: np.ndarray
    name: str = "reference"

    def __post_init__(self) -> None:
        t = as_vector("t", self.t)
        y = as_matrix("y", self.y, rows=t.shape[0])
        if t.shape[0] < 1:
            raise ValueError("t: expected at least 1 sample, received 0")
        if t.shape[0] >= 2 and not np.all(np.diff(t) > 0):
            raise ValueError("t: expected strictly increasing times, received a non-increasing sequence")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "y", y)

    def __len__(self) -> int:
        return self.t.shape[0]

    @property
    def Ts(self) -> float:
        """Sampling period in s."""
        if len(self) < 2:
            raise ValueError("Ts: a reference needs at least 2 samples to have a sampling period")
        return sample_time(self.t)

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` in s."""
        return float(self.t[-1] - self.t[0])

    @property
    def dim(self) -> int:
        """Dimension ``d`` of the reference points."""
        return self.y.shape[1]

    def window(self, k: int, horizon: int) -> np.ndarray:
        """Rows ``k+1 .. k+horizon`` padded with the last row; see :func:`window`."""
        return window(self, k, horizon)


def _grid(Ts: float, duration: float) -> np.ndarray:
    Ts = check_positive("Ts", Ts)
    duration = check_positive("duration", duration)
    return Ts * np.arange(int(np.floor(duration / Ts + 1e-9)) + 1)


def from_points(points: Sequence, Ts: float, duration: float, *, closed: bool = False,
                start: Sequence | None = None, name: str = "path") -> Reference:
    """Traverse a polyline at constant speed.

    Parameters
    ----------
    points : array_like, shape (K, d)
        Way points, m (K >= 2, d >= 1).
    Ts, duration : float
        Sampling period and total time of the traversal, s.
    closed : bool, default False
        Return to the first way point at the end.
    start : array_like, shape (d,), optional
        A lead-in point (e.g. the robot's rest position) the path starts from before the first way
        point; the lead-in segment is part of the constant-speed path.
    name : str
        Label of the result.

    Returns
    -------
    Reference
        ``y[k]`` is the point at arc length ``L t[k] / duration`` (L the total length).
    """
    P = as_matrix("points", points)
    if P.shape[0] < 2:
        raise ValueError(f"points: expected at least 2 way points, received {P.shape[0]}")
    if start is not None:
        P = np.vstack([as_vector("start", start, P.shape[1]), P])
    if closed:
        P = np.vstack([P, P[:1]])
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    if s[-1] <= 0:
        raise ValueError("points: expected a path of positive length, received coincident way points")
    keep = np.r_[True, np.diff(s) > 0]  # drop repeated way points so the arc length is increasing
    t = _grid(Ts, duration)
    sq = np.clip(t / duration, 0.0, 1.0) * s[-1]
    y = np.column_stack([np.interp(sq, s[keep], col) for col in P[keep].T])
    return Reference(t, y, name)


def _centre(value: Sequence) -> np.ndarray:
    return as_vector("centre", value, 2)


def circle(Ts: float, duration: float, *, centre: Sequence = (0.0, 0.0), radius: float = 0.05,
           start_angle: float = 0.0, turns: float = 1.0, clockwise: bool = False,
           name: str = "circle") -> Reference:
    """A circle at constant angular speed (exact, not a polygon).

    Parameters
    ----------
    Ts, duration : float
        Sampling period and total time, s.
    centre : array_like, shape (2,)
        Centre, m.
    radius : float
        Radius, m.
    start_angle : float
        Angle of ``y[0]`` from the first axis, rad.
    turns : float
        Number of revolutions in ``duration``.
    clockwise : bool
        Direction of travel.
    """
    c, r = _centre(centre), check_positive("radius", radius)
    turns = check_positive("turns", turns)
    t = _grid(Ts, duration)
    phi = start_angle + (-1.0 if clockwise else 1.0) * 2 * np.pi * turns * t / duration
    return Reference(t, c + r * np.column_stack([np.cos(phi), np.sin(phi)]), name)


def polygon(n_sides: int, Ts: float, duration: float, *, centre: Sequence = (0.0, 0.0),
            radius: float = 0.05, start_angle: float = np.pi / 2, name: str | None = None) -> Reference:
    """A regular polygon with ``n_sides`` vertices on a circle of ``radius`` m, closed, counter-clockwise."""
    n = check_int("n_sides", n_sides, 3)
    c, r = _centre(centre), check_positive("radius", radius)
    phi = start_angle + 2 * np.pi * np.arange(n) / n
    pts = c + r * np.column_stack([np.cos(phi), np.sin(phi)])
    return from_points(pts, Ts, duration, closed=True, name=name or f"polygon{n}")


def star(Ts: float, duration: float, *, centre: Sequence = (0.0, 0.0), radius: float = 0.1,
         n_points: int = 5, inner_ratio: float = 0.382, start_angle: float = np.pi / 2,
         name: str = "star") -> Reference:
    """A star outline: ``n_points`` tips at ``radius`` m alternating with inner vertices.

    The default ``inner_ratio`` 0.382 (= 1/phi^2) gives the regular pentagram's outline. The thesis
    star (``star_c11_8x8_120sec.mat``) is 8 in (0.2 m) across.
    """
    n = check_int("n_points", n_points, 3)
    c, r = _centre(centre), check_positive("radius", radius)
    ratio = check_positive("inner_ratio", inner_ratio)
    phi = start_angle + np.pi * np.arange(2 * n) / n
    rho = np.where(np.arange(2 * n) % 2 == 0, r, r * ratio)
    pts = c + rho[:, None] * np.column_stack([np.cos(phi), np.sin(phi)])
    return from_points(pts, Ts, duration, closed=True, name=name)


def pacman(Ts: float, duration: float, *, centre: Sequence = (0.0, 0.0), radius: float = 3 * INCH,
           mouth: float = np.pi / 3, facing: float = 0.0, n_arc: int = 180,
           name: str = "pacman") -> Reference:
    """Pacman: from the centre out along the upper jaw, round the arc, back along the lower jaw.

    Parameters
    ----------
    centre : array_like, shape (2,)
        Centre (the corner of the mouth), m.
    radius : float
        Radius, m (default 3 in, the thesis's ``pacman_c11_r3``).
    mouth : float
        Opening angle of the mouth, rad (the thesis's is 60 deg).
    facing : float
        Direction the mouth opens to, rad.
    n_arc : int
        Way points on the arc (the arc is a fine polyline).
    """
    c, r = _centre(centre), check_positive("radius", radius)
    mouth = check_positive("mouth", mouth)
    if mouth >= 2 * np.pi:
        raise ValueError(f"mouth: expected an angle in (0, 2 pi) rad, received {mouth}")
    phi = facing + np.linspace(mouth / 2, 2 * np.pi - mouth / 2, check_int("n_arc", n_arc, 2))
    arc = c + r * np.column_stack([np.cos(phi), np.sin(phi)])
    return from_points(np.vstack([c, arc, c]), Ts, duration, name=name)


def block_m(Ts: float, duration: float, *, centre: Sequence = (0.0, 0.0), width: float = 6 * INCH,
            height: float = 6 * INCH, style: str = "outline", up: float = 1.0,
            start: Sequence | None = None, name: str = "block M") -> Reference:
    """A block letter M.

    Parameters
    ----------
    centre : array_like, shape (2,)
        Centre of the letter's bounding box, m.
    width, height : float
        Size of the bounding box, m (default 6 in x 6 in, the thesis's ``blockM_c11_6x6``).
    style : {"outline", "stroke"}
        ``"outline"``: the closed outline of a serif block M, starting and ending at the top notch
        (the thesis's shape); ``"stroke"``: one stroke bottom-left, top-left, notch, top-right,
        bottom-right.
    up : {1.0, -1.0}
        Sign of the second coordinate that points to the top of the letter; use -1 in frames whose
        second axis points down (the 3-link arm's beta axis).
    start : array_like, shape (2,), optional
        Lead-in point, see :func:`from_points`.
    """
    c = _centre(centre)
    w, h = check_positive("width", width), check_positive("height", height)
    if style not in ("outline", "stroke"):
        raise ValueError(f"style: expected 'outline' or 'stroke', received {style!r}")
    if up not in (1.0, -1.0):
        raise ValueError(f"up: expected 1.0 or -1.0, received {up!r}")
    unit = _M_OUTLINE if style == "outline" else _M_STROKE
    pts = c + unit * np.array([w, up * h])
    return from_points(pts, Ts, duration, closed=style == "outline", start=start, name=name)


def three_link_m(Ts: float = 0.05, duration: float = 15.0, *, centre: Sequence = (0.0, 0.7),
                 size: float = 0.4, start: Sequence | None = (0.0, 1.0)) -> Reference:
    """The Ch. 4.2 task for the simulated 3-link arm: a block M in 15 s from the hanging pose.

    The arm's tip hangs at (0, 1) m (3 links of 1/3 m, 0.33 m in the thesis; the beta axis points
    down) and reaches a disc of radius 1 m. The thesis does not give the letter's size, so we choose
    a ``size`` x ``size`` single-stroke M (0.4 m) centred at (0, 0.7) m: its lowest corners
    (+-0.2, 0.9) m stay well inside the reach (0.92 m from the shoulder), and the path starts with a
    lead-in from the hanging tip ``start`` (pass the plant's own rest output).
    """
    s = check_positive("size", size)
    return block_m(Ts, duration, centre=centre, width=s, height=s, style="stroke", up=-1.0,
                   start=start, name="block M (3-link)")


UNITS = {"inch": INCH, "m": 1.0, "cm": 0.01, "mm": 0.001}
"""Metres per length unit accepted by :func:`from_mat`'s ``unit``."""


def _file_scale(name_or_path: str | Path, unit: str | float) -> float:
    """Metres per unit of a reference file; ``"auto"`` only for the thesis's own files (inches)."""
    if isinstance(unit, str):
        if unit == "auto":
            stem = Path(str(name_or_path)).name
            thesis = any(stem in (f, f[:-4]) or f.startswith(stem + "_") for f in REFERENCE_FILES)
            if not thesis:
                raise ValueError(f"unit: cannot tell the length unit of {str(name_or_path)!r} (not one of the "
                                 f"thesis files {list(REFERENCE_FILES)}); pass unit= one of {sorted(UNITS)} or the "
                                 "metres per unit")
            log.info("from_mat: unit='auto' chose inch for %s (a thesis reference file)", stem)
            return INCH
        if unit not in UNITS:
            raise ValueError(f"unit: expected 'auto', one of {sorted(UNITS)} or metres per unit, received {unit!r}")
        return UNITS[unit]
    return check_positive("unit", unit)


def from_mat(name_or_path: str | Path, Ts: float, *, unit: str | float = "auto",
             download: bool = True) -> Reference:
    """A thesis reference file (struct ``ref`` with ``name``, ``T``, ``t``, ``y``) sampled at ``Ts``.

    Parameters
    ----------
    name_or_path : str or Path
        ``"blockM"``, ``"pacman"``, ``"star"`` or a file name of
        :data:`softkoop.data.datasets.REFERENCE_FILES` (found via :func:`softkoop.data.datasets.locate`), or
        the path of any ``.mat`` file with the same struct.
    Ts : float
        Sampling period, s; the way points are interpolated linearly in time onto ``k Ts`` up to
        ``T``.
    unit : {"auto", "inch", "m", "cm", "mm"} or float, default "auto"
        Length unit of the file's way points (a float: metres per unit). ``"auto"`` is accepted only
        for the thesis's own files, which are in inches (the choice is logged at INFO); any other
        file needs its unit stated, as a file in metres read as inches would be 39x too large.
    """
    scale = _file_scale(name_or_path, unit)
    path = Path(name_or_path)
    if path.suffix == ".mat" and path.is_file():
        ref = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)["ref"]
        raw = {"name": str(ref.name), "T": float(ref.T), "t": np.asarray(ref.t, float).ravel(),
               "y": np.atleast_2d(np.asarray(ref.y, float)) * scale}
    else:
        raw = load_reference_mat(str(name_or_path), scale=scale, download=download)
    t = _grid(Ts, raw["T"])
    y = np.column_stack([np.interp(t, raw["t"], col) for col in raw["y"].T])
    return Reference(t, y, raw["name"])


def _unit(name: str, v: Sequence) -> np.ndarray:
    v = as_vector(name, v, 3)
    n = np.linalg.norm(v)
    if n == 0:
        raise ValueError(f"{name}: expected a non-zero 3-vector, received {v.tolist()}")
    return v / n


def embed(ref: Reference, origin: Sequence = (0.0, 0.0, 0.0), e1: Sequence = (1.0, 0.0, 0.0),
          e2: Sequence = (0.0, 1.0, 0.0), *, name: str | None = None) -> Reference:
    """Place a 2-D reference in a plane of 3-D space: ``origin + y1 e1 + y2 e2``.

    ``e1`` and ``e2`` are normalized and ``e2`` is made orthogonal to ``e1`` (Gram-Schmidt), so the
    path keeps its size and shape.
    """
    if ref.dim != 2:
        raise ValueError(f"ref: expected a 2-D reference, received dimension {ref.dim}")
    o = as_vector("origin", origin, 3)
    a = _unit("e1", e1)
    b = np.asarray(e2, float) - a * np.dot(a, as_vector("e2", e2, 3))
    if np.linalg.norm(b) < 1e-9 * max(1.0, np.linalg.norm(e2)):
        raise ValueError("e2: expected a direction not parallel to e1, received a parallel one")
    b = b / np.linalg.norm(b)
    return Reference(ref.t, o + ref.y[:, :1] * a + ref.y[:, 1:] * b, name or ref.name)


def circle_3d(Ts: float, duration: float, *, centre: Sequence = (0.0, 0.0, 0.0), radius: float = 0.1,
              normal: Sequence = (0.0, 0.0, 1.0), turns: float = 1.0, name: str = "circle 3-D") -> Reference:
    """A circle in the plane through ``centre`` (m) orthogonal to ``normal`` (Ch. 5.3: 200 mm diameter).

    The in-plane axes are ``e1`` = the unit vector closest to the first coordinate axis (second if
    ``normal`` is along the first) projected onto the plane, and ``e2 = normal x e1``.
    """
    nrm = _unit("normal", normal)
    guess = np.eye(3)[0] if abs(nrm[0]) < 0.9 else np.eye(3)[1]
    e1 = guess - nrm * np.dot(nrm, guess)
    e1 /= np.linalg.norm(e1)
    flat = circle(Ts, duration, radius=radius, turns=turns, name=name)
    return embed(flat, as_vector("centre", centre, 3), e1, np.cross(nrm, e1), name=name)
