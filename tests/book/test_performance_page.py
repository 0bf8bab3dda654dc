"""book/build.py's "Performance" page: the committed results/bench_*.json as one pipe table per benchmark."""
import importlib.util
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("book_build", ROOT / "book" / "build.py")
build = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(build)

HEADER = "| case | ours | baseline | ratio | peak memory | load | notes |"


def _row(**kw):
    row = {"case": "c", "ours_s": 1.0, "baseline_s": None, "baseline_name": None, "ratio": None, "peak_mb": None,
           "cpu_model": "Test CPU 9000", "load_avg": 1.25, "machine": "box (8 cores)"}
    row.update(kw)
    return row


def _write(folder: Path, name: str, rows: list[dict]) -> None:
    (folder / f"bench_{name}.json").write_text(json.dumps({"benchmark": name, "rows": rows}))


def _table_rows(page: str, section: str) -> list[str]:
    """The body rows of the table under ``## section``."""
    body = page.split(f"\n## {section}\n", 1)[1].split("\n## ", 1)[0]
    lines = [ln for ln in body.splitlines() if ln.startswith("|")]
    assert lines[0] == HEADER and re.fullmatch(r"\|(:?-+:?\|)+", lines[1])
    return lines[2:]


def _cells(line: str) -> list[str]:
    return [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]


def test_synthetic_results(tmp_path):
    _write(tmp_path, "zeta", [_row(case="other")])
    _write(tmp_path, "fit", [_row(case="b/pykoop", ours_s=29.4, baseline_s=10.9, baseline_name="bare dsyrk",
                                  ratio=2.697, peak_mb=3422.4, agree=5.1469e-06, note_text="not shown")])
    _write(tmp_path, "mpc", [
        _row(case="K-MPC a|b *x*", ours_s=1.751200034050271e-05, baseline_s=8.496001100866124e-06,
             baseline_name="bare daqp.Model", ratio=2.061205046067785, p95_s=0.004875281098065898,
             statuses={"OPTIMAL": 287, "FALLBACK": 12}),
        _row(case="no baseline", ours_s=0.5, load_avg=None, machine="box (4 cores)"),
        _row(case="named only", baseline_name="bare daqp.Model (H and f updated)")])
    page = build.performance_page(tmp_path)

    assert page.startswith("# Performance\n") and page.count("\n# ") == 0
    assert "make bench" in page and "Test CPU 9000" in page and "4 or 8 cores" in page and "1.2 to 1.2" in page
    # sections in the fixed order, then the others by name
    assert re.findall(r"^## (.*)$", page, re.M) == ["mpc", "fit", "zeta"]

    first, second, third = _table_rows(page, "mpc")
    assert first == ("| K-MPC a\\|b \\*x\\* | 17.5 µs | 8.50 µs, bare daqp.Model | 2.06x |  | 1.2 "
                     "| p95 4.88 ms; statuses OPTIMAL 287, FALLBACK 12 |")
    assert _cells(first)[0] == "K-MPC a\\|b \\*x\\*" and len(_cells(first)) == 7      # the escaped | is no column
    assert _cells(second) == ["no baseline", "500 ms", "", "", "", "", ""]          # missing values: empty cells
    assert _cells(third)[2] == "bare daqp.Model (H and f updated)"                  # no doubled brackets
    (fit,) = _table_rows(page, "fit")
    assert _cells(fit) == ["b/pykoop", "29.4 s", "10.9 s, bare dsyrk", "2.70x", "3422 MB", "1.2", "agree 5.15e-06"]


def test_adaptive_units():
    assert [build._fmt_time(v) for v in (1.75e-5, 0.00488, 0.9996, 134.49, 2.0, 8.5e-8)] == \
        ["17.5 µs", "4.88 ms", "1.00 s", "134 s", "2.00 s", "85.0 ns"]
    assert [build._fmt_ratio(v) for v in (2.0612, 1.27, 0.019113, 181.56)] == ["2.06x", "1.27x", "0.019x", "182x"]
    assert build._note("max_dy_m", 5.457e-06) == "max dy 5.46 µm"
    assert build._note("worker_peak_mb", [171.47, 176.8]) == "worker peak 171 MB, 177 MB"
    assert build._note("latencies_ms", list(range(10))) is None and build._note("what", "text") is None


def test_real_results():
    page = build.performance_page(build.RESULTS)
    files = sorted(build.RESULTS.glob("bench_*.json"))
    headings = re.findall(r"^## (.*)$", page, re.M)
    names = [h.replace("\\", "") for h in headings]                 # headings escape "_" (fit\_loads)
    benchmarks = {json.loads(f.read_text())["benchmark"]: f for f in files}
    assert files and sorted(names) == sorted(benchmarks)
    known = [n for n in build.BENCH_ORDER if n in benchmarks]
    assert names[:len(known)] == known
    for heading, name in zip(headings, names):
        table = _table_rows(page, heading)
        assert len(table) == len(json.loads(benchmarks[name].read_text())["rows"])
        assert all(len(_cells(t)) == 7 for t in table)
    assert page.count(HEADER) == len(files)
    digits = [len(m.replace(".", "").lstrip("0")) for m in re.findall(r"\d+\.\d+", page)]
    assert max(digits) <= 4, "a raw float on the page"
    if "mpc" in benchmarks:
        assert re.search(r"\| \d+(\.\d+)? µs \| \d+(\.\d+)? µs, bare daqp\.Model \| \d+\.\d\dx \|", page)
    assert not re.search(r"\([^()|]*\([^()|]*\)\)", page), "doubled brackets on the page"


def test_no_bench_files(tmp_path):
    (tmp_path / "ch2_statics.json").write_text("{}")                 # a chapter's results, not a benchmark
    page = build.performance_page(tmp_path)
    assert page.startswith("# Performance\n") and "No benchmark results" in page and "make bench" in page
    assert "|" not in page
