"""Results rows: each chapter notebook writes its measured numbers beside the thesis's, and every verdict
follows from a claim's test.

A results file ``results/<chapter>.json`` is a list of rows ``{"id", "description", "thesis", "ours",
"unit", "holds"}`` plus optional keys. A *judged* row is one whose id names a
:class:`~softkoop.analysis.claims.Claim` of the catalogue: :func:`write_results` stores the claim beside
the value (``quote``, ``place``, ``source``, ``rule``, ``test``, ``x``, ``by_construction``,
``randomized``) and sets ``holds`` from the test, never by hand. A row measured over several seeds keeps
every seed's value in ``seeds`` (seed -> value); ``ours`` is then their median and ``agree`` says how
many seeds pass the test on their own (``[k, n]``). Rows without a claim carry no verdict; a numeric
thesis value still carries its ``source`` and ``place`` (:data:`~softkoop.analysis._claims_catalog.VALUE_SOURCES`).

:func:`check_rows` is the checker: a verdict that does not follow from the row's value and its stored
test is an error. The book's scorecard page is rendered from these files by
:func:`softkoop.report.scorecard.scorecard_markdown`.
"""
from __future__ import annotations

import json
import math
import numbers
import os
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

from .._io import write_text
from .._moved import moved_names
from ._claims_catalog import VALUE_SOURCES
from .claims import CLAIMS, Claim, judge, median_of, seed_agreement, describe_test

__all__ = ["ResultRow", "write_results", "read_results", "results_dir", "judge_row", "check_rows",
           "is_identity", "is_far", "is_by_construction", "KINDS"]

_KEYS = ("id", "description", "thesis", "ours", "unit", "holds")
_OPTIONAL = ("section", "kind", "seeds")
_CLAIM_KEYS = ("quote", "place", "source", "rule", "test", "x", "by_construction", "randomized", "agree")
#: Values of the optional ``kind`` of a row.
KINDS = ("claim", "measurement", "identity")
# ids of rows written before ``kind`` existed that are structural identities (Table 3.1 basis counts)
_IDENTITY_ID = re.compile(r"^table3\.1-|basis[-_]count|dim-psi")


@dataclass(frozen=True)
class ResultRow:
    """One measured value, or one claim judged on it.

    Parameters
    ----------
    id : str
        Short unique key, e.g. ``"table3.1-linear-rho3"``; a key of the claims catalogue makes the row judged.
    description : str
        What was measured, with the thesis's equation/table/figure number.
    thesis : float, str or None
        The thesis's value or claim, as shown.
    ours : float, str, mapping or None
        What this project measured (for a ranking claim: model name -> value, smaller is better).
    unit : str
        Unit of ``thesis`` and ``ours`` ("" for dimensionless).
    holds : bool or None
        Leave ``None``: the verdict of a judged row is set from its claim's test. A value given must agree
        with the test.
    section : str, optional
        Anchor (HTML id) of the chapter section that measured the row; the scorecard links to it.
    kind : {"claim", "measurement", "identity"}, optional
        ``"identity"`` marks a structural identity (e.g. a basis count).
    seeds : mapping, optional
        Seed -> value of a randomized measurement; ``ours`` is replaced by their median.
    """

    id: str
    description: str
    thesis: Any
    ours: Any
    unit: str
    holds: bool | None = None
    section: str | None = None
    kind: str | None = None
    seeds: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ValueError(f"id: expected a non-empty string, received {self.id!r}")
        if self.holds is not None and not isinstance(self.holds, bool):
            raise TypeError(f"holds: expected True, False or None, received {self.holds!r}")
        for name in ("thesis", "ours"):
            v = getattr(self, name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{name}: expected a finite number or text, received {v!r} (row {self.id})")
        if self.kind is not None and self.kind not in KINDS:
            raise ValueError(f"kind: expected one of {KINDS} or None, received {self.kind!r} (row {self.id})")
        if self.section is not None and (not isinstance(self.section, str) or not self.section.strip()):
            raise ValueError(f"section: expected a non-empty anchor string, received {self.section!r} (row {self.id})")
        if self.seeds is not None and (not isinstance(self.seeds, Mapping) or not self.seeds):
            raise ValueError(f"seeds: expected a non-empty mapping seed -> value, received {self.seeds!r} "
                             f"(row {self.id})")


def results_dir(directory: str | os.PathLike | None = None) -> Path:
    """Where results go: ``directory``, else ``$SOFTKOOP_RESULTS_DIR``, else ``./results``."""
    if directory is None:
        directory = os.environ.get("SOFTKOOP_RESULTS_DIR", "results")
    return Path(directory)


def _plain(v: Any) -> Any:
    # numpy scalars -> python numbers (and mappings of them) so that json can write them
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if hasattr(v, "item") and callable(v.item):
        try:
            return v.item()
        except (ValueError, TypeError):
            return v
    return v


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(float(v))


def judge_row(row: Mapping, claims: Mapping[str, Claim] | None = None) -> dict:
    """``row`` (a mapping) with its claim's fields, its seeds' median and its verdict filled in.

    Raises
    ------
    ValueError
        When a verdict given disagrees with the claim's test, or a row without a claim carries a verdict.
    """
    claims = CLAIMS if claims is None else claims
    out = {k: _plain(v) for k, v in row.items() if v is not None or k in _KEYS}
    claim = claims.get(out["id"])
    if claim is None:
        if out.get("holds") is not None:
            raise ValueError(f"holds: row {out['id']!r} has a verdict ({out['holds']}) but no claim in the "
                             "catalogue (softkoop.analysis._claims_catalog): add its quote, place and rule")
        for prefix, source, place in VALUE_SOURCES:
            if _is_number(out.get("thesis")) and out["id"].startswith(prefix):
                out.setdefault("source", source)
                out.setdefault("place", place)
                break
        return out
    fields = claim.as_fields()
    if claim.x is None:                           # the threshold is the row's own thesis value
        fields["x"], fields["test"] = out["thesis"], describe_test(claim.rule, out["thesis"])
    seeds = out.get("seeds")
    if seeds:
        out["ours"] = _plain(median_of(seeds))
        fields["agree"] = list(seed_agreement(fields, seeds))
    verdict = judge(fields, out["ours"])
    given = out.get("holds")
    if given is not None and given != verdict:
        raise ValueError(f"holds: row {out['id']!r} says {given} but its test ({fields['test']}) gives {verdict} "
                         f"for ours = {out['ours']!r}; leave holds None")
    out.update({k: v for k, v in fields.items() if v is not None})
    out["holds"] = verdict
    return out


def write_results(chapter: str, rows: Iterable[ResultRow | dict], directory: str | os.PathLike | None = None, *,
                  claims: Mapping[str, Claim] | None = None) -> Path:
    """Judge ``rows`` (:func:`judge_row`), write them to ``<directory>/<chapter>.json`` and return the path.

    Raises
    ------
    ValueError
        On duplicate ids, rows missing a key, or a verdict that does not follow from its claim's test.
    """
    out = []
    for r in rows:
        if isinstance(r, dict):
            missing = [k for k in _KEYS[:5] if k not in r]
            if missing:
                raise ValueError(f"rows: expected keys {_KEYS}, received a row missing {missing}")
            r = ResultRow(**{k: _plain(r[k]) for k in _KEYS + _OPTIONAL if k in r})
        out.append(judge_row(asdict(r), claims))
    ids = [r["id"] for r in out]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise ValueError(f"rows: expected unique ids, received duplicates {dup}")
    d = results_dir(directory)
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{chapter}.json"
    write_text(path, json.dumps(out, indent=1, ensure_ascii=False) + "\n")
    return path


def check_rows(rows: Iterable[Mapping]) -> list[str]:
    """Every way in which the verdicts of ``rows`` do not follow from their values and stored tests.

    Returns
    -------
    list of str
        One message per fault (empty: every verdict follows). Checked: a verdict without a stored test;
        a stored test whose verdict on ``ours`` (or on the seeds' median) differs from ``holds``; a test
        text that differs from the one the rule writes; a seed count ``agree`` that the seeds do not give.
    """
    faults = []
    for r in rows:
        rid = r.get("id", "?")
        if "rule" not in r:
            if r.get("holds") is not None:
                faults.append(f"{rid}: verdict {r['holds']} without a stored test")
            continue
        ours = median_of(r["seeds"]) if r.get("seeds") else r.get("ours")
        if r.get("seeds") and ours != r.get("ours"):
            faults.append(f"{rid}: ours {r.get('ours')!r} is not the median {ours!r} of its seeds")
        verdict = judge(r, ours)
        if verdict != r.get("holds"):
            faults.append(f"{rid}: holds {r.get('holds')} but its test ({r.get('test')}) gives {verdict} on {ours!r}")
        x = [tuple(g) for g in r["x"]] if r["rule"] == "ranking" else r["x"]
        if r.get("test") != describe_test(r["rule"], x):
            faults.append(f"{rid}: test text {r.get('test')!r} is not the rule's {describe_test(r['rule'], x)!r}")
        if r.get("seeds") and list(r.get("agree", [])) != list(seed_agreement(r, r["seeds"])):
            faults.append(f"{rid}: agree {r.get('agree')} but the seeds give {list(seed_agreement(r, r['seeds']))}")
    return faults


def read_results(path: str | os.PathLike) -> list[dict]:
    """Read and validate one results file."""
    rows = json.loads(Path(path).read_text())
    if not isinstance(rows, list):
        raise ValueError(f"path: expected a JSON list of rows in {path}, received {type(rows).__name__}")
    for r in rows:
        missing = [k for k in _KEYS if k not in r]
        if missing:
            raise ValueError(f"path: row {r.get('id', '?')!r} in {path} lacks keys {missing}")
        ResultRow(**{k: r[k] for k in _KEYS + _OPTIONAL if k in r})
    return rows


def is_identity(row: Mapping) -> bool:
    """Whether ``row`` is a structural identity (``kind == "identity"``; older files: basis-count ids)."""
    kind = row.get("kind")
    if kind is not None:
        return kind == "identity"
    return bool(_IDENTITY_ID.search(str(row.get("id", ""))))


def is_by_construction(row: Mapping) -> bool:
    """Whether the row's agreement was arranged (calibrated, emulated, a definition): not counted as reproduced."""
    return bool(row.get("by_construction")) or (is_identity(row) and row.get("holds") is not None)


def ratio(ours: Any, thesis: Any) -> float | None:
    """``ours / thesis`` when both are finite numbers and ``thesis`` is not zero."""
    if _is_number(ours) and _is_number(thesis) and thesis != 0:
        return float(ours) / float(thesis)
    return None


def is_far(row: Mapping, factor: float = 2.0) -> bool:
    """Whether ours and the thesis's value are numbers that differ by more than ``factor`` (default 2x)."""
    q = ratio(row.get("ours"), row.get("thesis"))
    return q is not None and (abs(q) > factor or abs(q) < 1 / factor)

__getattr__ = moved_names(__name__, resolve=True)   # scorecard_markdown moved to softkoop.report.scorecard
