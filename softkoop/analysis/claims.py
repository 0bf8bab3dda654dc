"""The thesis's claims as data, and the one written rule that turns each into a machine-checkable test.

A judged row of the scorecard is a :class:`Claim` (the thesis's words quoted exactly, where they stand,
where the value comes from, and the rule its wording falls under) applied to what we measured. The
verdict is never written by hand: :func:`judge` derives it from the measured value and the claim's test.

The rule (:data:`RULES`), one line per kind of wording:

==================  ============================================================================
``more than``       "more than X", "exceeds X", "becomes more accurate" (X = 1 for a ratio): value > X
``less than``       "less than X", "within X" (an error bound): value < X
``about``           "about X", "approximately X", "roughly X": within ±25 % of X
``between``         "X to Y times", "X–Y×": X <= value <= Y
``nearly equal``    "nearly identical", "nearly equivalent", "changes very little" (a ratio): within ±10 % of 1
``ranking``         an order of models: the measured values (smaller is better) keep the stated order
``is``              a stated outcome ("becomes unstable", "does not fit"): the same outcome
``at most``         a goal of this project, not a thesis claim: value <= X
``at least``        a goal of this project, not a thesis claim: value >= X
==================  ============================================================================

``source`` says where the thesis's value comes from: ``"thesis text"`` (the claim's ``place`` is a
section, table or figure of Bruder (2020); the thesis has no page numbers in its public text),
``"thesis code"`` (``place`` names the repository and file of the thesis's own code whose saved runs give
the number) or ``"project goal"`` (a target of this project, judged the same way but not a thesis claim).

``by_construction`` names why a row agrees by arrangement (noise calibrated to the thesis's value, a rate
set by an emulator, a definition or identity): such rows are shown apart and not counted as reproduced.
``randomized`` marks claims measured on random draws (data, noise, network initialisation): they are
judged on the median over the seeds of the row (at least :data:`MIN_SEEDS` for a full verdict).
"""
from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from ._claims_catalog import ENTRIES

__all__ = ["Claim", "RULES", "WORDINGS", "SOURCES", "MIN_SEEDS", "CLAIMS", "claim_for", "judge", "describe_test", "median_of",
           "seed_agreement"]

#: The one written rule: kind of wording -> the test it becomes.
RULES: dict[str, str] = {
    "more than": "value > X",
    "less than": "value < X",
    "about": "|value - X| <= 0.25 |X|",
    "between": "X <= value <= Y",
    "nearly equal": "|value - 1| <= 0.10 (value: a ratio)",
    "ranking": "measured order (smaller first) keeps the stated order",
    "is": "value == stated outcome",
    "at most": "value <= X (project goal)",
    "at least": "value >= X (project goal)",
}
#: The wordings each rule covers (shown beside the rule on the scorecard).
WORDINGS: dict[str, str] = {
    "more than": "more than X; exceeds X; becomes more accurate, increases (X = 1 for a ratio)",
    "less than": "less than X; within X (an error bound)",
    "about": "about X; approximately X; roughly X",
    "between": "X to Y times; X-Y x",
    "nearly equal": "nearly identical; nearly equivalent; changes very little; negligible (a ratio)",
    "ranking": "a stated order of models (best first)",
    "is": "a stated outcome: becomes unstable, does not fit, 5 out of 5",
    "at most": "a goal of this project (not the thesis): at most X",
    "at least": "a goal of this project (not the thesis): at least X",
}
#: Where a thesis value comes from.
SOURCES = ("thesis text", "thesis code", "project goal")
#: Seeds a randomized claim needs for a full verdict.
MIN_SEEDS = 3
_ABOUT, _NEAR = 0.25, 0.10


@dataclass(frozen=True)
class Claim:
    """One claim of the thesis (or a goal of this project) and the test its wording becomes.

    Parameters
    ----------
    quote : str
        The thesis's words, exactly as in its text (a table's title for a claim read off a table).
    place : str
        Where they stand: ``"Sec. 4.2.2"``, ``"Table 4.1"``, ``"Fig. 3.4 caption"``; for thesis code the
        repository and file.
    source : {"thesis text", "thesis code", "project goal"}
    rule : str
        A key of :data:`RULES`.
    x : float, str, tuple or sequence of sequences
        The thesis's number (``(X, Y)`` for ``between``, the stated outcome for ``is``, groups of names
        best first for ``ranking``).
    by_construction : str, optional
        Why the agreement was arranged (the row is then shown apart, not counted as reproduced).
    randomized : bool
        The measurement depends on random draws: judged over seeds.
    """

    quote: str
    place: str
    source: str
    rule: str
    x: Any
    by_construction: str | None = None
    randomized: bool = False

    def __post_init__(self) -> None:
        if self.rule not in RULES:
            raise ValueError(f"rule: expected one of {sorted(RULES)}, received {self.rule!r}")
        if self.source not in SOURCES:
            raise ValueError(f"source: expected one of {SOURCES}, received {self.source!r}")
        if not self.quote.strip() or not self.place.strip():
            raise ValueError(f"quote, place: expected non-empty text, received {self.quote!r}, {self.place!r}")
        if self.rule == "between" and not (isinstance(self.x, (tuple, list)) and len(self.x) == 2):
            raise ValueError(f"x: expected (X, Y) for rule 'between', received {self.x!r}")
        if self.rule == "ranking" and not (isinstance(self.x, (tuple, list))
                                           and all(isinstance(g, (tuple, list)) for g in self.x)):
            raise ValueError(f"x: expected groups of names for rule 'ranking', received {self.x!r}")

    def as_fields(self) -> dict[str, Any]:
        """The keys a judged row stores (JSON-ready)."""
        x = [list(g) for g in self.x] if self.rule == "ranking" else (list(self.x) if isinstance(self.x, tuple)
                                                                       else self.x)
        return {"quote": self.quote, "place": self.place, "source": self.source, "rule": self.rule,
                "test": describe_test(self.rule, self.x), "x": x, "by_construction": self.by_construction,
                "randomized": self.randomized}


def claim_for(row_id: str) -> Claim | None:
    """The claim judged by the row ``row_id`` (``None``: a measured value without a claim)."""
    return CLAIMS.get(row_id)


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def describe_test(rule: str, x: Any) -> str:
    """The test in words, e.g. ``"> 15"``, ``"within ±25 % of 0.33"``, ``"in [2, 5]"``."""
    if x is None:
        return "X = the row's thesis value"
    if rule == "more than":
        return f"> {x:g}"
    if rule == "less than":
        return f"< {x:g}"
    if rule == "at most":
        return f"<= {x:g}"
    if rule == "at least":
        return f">= {x:g}"
    if rule == "about":
        return f"within ±25 % of {x:g} ([{x - _ABOUT * abs(x):.4g}, {x + _ABOUT * abs(x):.4g}])"
    if rule == "between":
        return f"in [{x[0]:g}, {x[1]:g}]"
    if rule == "nearly equal":
        return "ratio within ±10 % of 1 ([0.9, 1.1])"
    if rule == "ranking":
        return " < ".join("{" + ", ".join(g) + "}" if len(g) > 1 else g[0] for g in x)
    return f"= {x}"


def _passes(rule: str, x: Any, value: Any) -> bool | None:
    if value is None:
        return None
    if rule == "is":
        if _num(value) is not None and _num(x) is not None:
            return _num(value) == _num(x)
        return str(value).strip().lower() == str(x).strip().lower()
    if rule == "ranking":
        if not isinstance(value, Mapping):
            raise TypeError(f"value: expected a mapping name -> number for rule 'ranking', received {value!r}")
        rank = {}
        for i, group in enumerate(x):
            for name in group:
                if name not in value:
                    raise ValueError(f"value: expected a number for {name!r} (rule 'ranking'), received keys "
                                     f"{sorted(value)}")
                v = _num(value[name])
                rank[name] = (i, math.inf if v is None else v)     # a failed model ranks last
        return all(a[1] < b[1] for a in rank.values() for b in rank.values() if a[0] < b[0])
    v = _num(value)
    if v is None:               # our measurement failed (text such as "fit failed"): the claim does not hold
        return False
    if rule == "more than":
        return v > x
    if rule == "less than":
        return v < x
    if rule == "at most":
        return v <= x
    if rule == "at least":
        return v >= x
    if rule == "about":
        return abs(v - x) <= _ABOUT * abs(x)
    if rule == "between":
        return x[0] <= v <= x[1]
    if rule == "nearly equal":
        return abs(v - 1.0) <= _NEAR
    raise ValueError(f"rule: expected one of {sorted(RULES)}, received {rule!r}")


def median_of(seeds: Mapping[str, Any] | Sequence[Any]) -> Any:
    """The median of the seeds' values (numbers; a failure such as ``"never"`` ranks above every number),
    the most common outcome (text only), or for a ranking (each seed a mapping name -> number) the
    mapping of each name's median over the seeds."""
    vals = list(seeds.values()) if isinstance(seeds, Mapping) else list(seeds)
    if not vals:
        raise ValueError("seeds: expected at least one value, received none")
    if any(isinstance(v, Mapping) for v in vals):
        if not all(isinstance(v, Mapping) and set(v) == set(vals[0]) for v in vals):
            raise ValueError(f"seeds: expected every seed's value to be a mapping with the same names, received {vals!r}")
        return {name: median_of([v[name] for v in vals]) for name in vals[0]}
    nums = [_num(v) for v in vals]
    if all(n is not None for n in nums):
        return statistics.median(nums)
    if any(n is not None for n in nums):       # numbers and failures ("never", "diverged"): a failure ranks last
        return sorted(vals, key=lambda v: math.inf if _num(v) is None else _num(v))[len(vals) // 2]
    return max(set(map(str, vals)), key=[str(v) for v in vals].count)


def seed_agreement(claim: Claim | Mapping, seeds: Mapping[str, Any] | Sequence[Any]) -> tuple[int, int]:
    """``(k, n)``: how many of the ``n`` seeds' values pass the claim's test on their own."""
    rule, x = (claim.rule, claim.x) if isinstance(claim, Claim) else (claim["rule"], claim["x"])
    vals = list(seeds.values()) if isinstance(seeds, Mapping) else list(seeds)
    return sum(bool(_passes(rule, x, v)) for v in vals), len(vals)


def judge(claim: Claim | Mapping, value: Any) -> bool | None:
    """The verdict the claim's test gives ``value`` (``None`` when nothing was measured).

    ``claim`` is a :class:`Claim` or a row's stored fields (``rule`` and ``x``), so that a results file
    can be re-checked without the package's catalogue.
    """
    rule, x = (claim.rule, claim.x) if isinstance(claim, Claim) else (claim["rule"], claim["x"])
    return _passes(rule, x, value)



#: row id -> :class:`Claim`, built from the catalogue's entries (pure data: it imports nothing of this module).
CLAIMS: dict[str, Claim] = {k: Claim(*v) for k, v in ENTRIES.items()}
