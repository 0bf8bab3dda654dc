"""Browser check of the built book: every page of ``book/_build/html`` in headless Chromium.

Usage: ``python book/check.py [--if-available] [--pages NAME ...]``

For every page it records console errors, uncaught exceptions and failed (or HTTP >= 400) requests;
counts ``<table>`` elements against the tables the page prints (code-cell outputs of the executed
notebook; GFM and raw-HTML tables of a Markdown page) and any ``| a |---|`` text left unrendered;
checks that every link to ``page.html#section`` finds its section and that no machine path
(``/work/...``, ``/tmp/...``, a home directory) shows in the page; applies every step of every plotly slider and dropdown with the figure's own arguments and checks
that the figure's data changed; counts ipywidget controls (they need a kernel); on the scorecard, applies every verdict filter (exactly the rows
of that verdict stay visible) and a fold button; and saves a
full-page screenshot to ``book/_build/check/``. It prints a summary table, writes
``book/_build/check/report.json`` and exits non-zero when any page fails. A page whose HTML, the book's
static files and this check are byte for byte those of its last passing check is not opened again
(``--all`` opens every page); its tables and links are still recounted against the current sources.

Chromium is Debian's ``chromium`` (or ``$CHROMIUM``); it is driven by Node with ``puppeteer-core``,
pinned in ``book/check/package-lock.json`` and installed by ``npm ci`` into ``book/_build/node``.
With ``--if-available`` a machine without Chromium or Node gets a loud notice and exit status 0.
"""
from __future__ import annotations

import argparse
import fcntl
import functools
import hashlib
import http.server
import json
import os
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

BOOK = Path(__file__).resolve().parent
HTML = BOOK / "_build" / "html"
OUT = BOOK / "_build" / "check"
NODE_DIR = BOOK / "_build" / "node"
SKIP_DIRS = {"_static", "_sources", "_images", "_downloads"}
_GFM_SEP = re.compile(r"^\s*\|?\s*:?-+:?\s*(\|\s*:?-+:?\s*)*\|?\s*$")


def banner(text: str) -> None:
    """Print ``text`` so that it cannot be missed in a long build log."""
    line = "!" * 78
    print(f"\n{line}\n!! {text}\n{line}\n", flush=True)


def find_chromium() -> str | None:
    """``$CHROMIUM``, else the first of chromium / chromium-browser / google-chrome on ``PATH``."""
    env = os.environ.get("CHROMIUM")
    if env:
        return env if Path(env).exists() else None
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        found = shutil.which(name)
        if found:
            return found
    return None


def ensure_node_modules() -> Path:
    """``npm ci`` the pinned puppeteer-core into ``book/_build/node`` (once).

    Under an exclusive lock on ``book/_build/node/.install.lock``: the page check and the JupyterLab
    check start side by side (``make book-check``), and two ``npm ci`` at once delete each other's
    ``node_modules`` (seen on a fresh clone: "Cannot find module 'puppeteer-core'")."""
    marker = NODE_DIR / "node_modules" / "puppeteer-core" / "package.json"
    lock = BOOK / "check" / "package-lock.json"
    NODE_DIR.mkdir(parents=True, exist_ok=True)
    stamp = NODE_DIR / ".lock-copy"
    with open(NODE_DIR / ".install.lock", "w") as guard:
        fcntl.flock(guard, fcntl.LOCK_EX)          # the second caller waits, then finds the install done
        if not marker.exists() or not stamp.exists() or stamp.read_text() != lock.read_text():
            for f in ("package.json", "package-lock.json"):
                shutil.copy(BOOK / "check" / f, NODE_DIR / f)
            print("[check] npm ci (puppeteer-core, pinned in book/check/package-lock.json)", flush=True)
            subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--loglevel=error"], cwd=NODE_DIR, check=True,
                           env={**os.environ, "PUPPETEER_SKIP_DOWNLOAD": "1"})
            stamp.write_text(lock.read_text())
    return NODE_DIR / "node_modules"


def gfm_tables(text: str) -> int:
    """Number of GFM tables (a header line followed by a ``|---|`` separator line) in ``text``."""
    lines = text.splitlines()
    return sum(1 for a, b in zip(lines, lines[1:]) if "|" in a and _GFM_SEP.match(b) and "|" in b)


def expected_tables(rel: str) -> tuple[int | None, int | None]:
    """(tables in code-cell outputs, tables in the page's own text) that a page prints.

    ``None`` where the page has no source to count from (generated pages: index, search, API).
    """
    stem = rel[:-5] if rel.endswith(".html") else rel
    nb, md = BOOK / f"{stem}.ipynb", BOOK / f"{stem}.md"
    if nb.exists():
        cells = json.loads(nb.read_text())["cells"]
        outputs = prose = 0
        for c in cells:
            src = "".join(c.get("source", ""))
            tags = c.get("metadata", {}).get("tags", [])
            if c["cell_type"] == "markdown":
                prose += gfm_tables(src) + src.count("<table")
                continue
            if "remove-output" in tags or "remove-cell" in tags:
                continue
            for o in c.get("outputs", []):
                data = o.get("data", {})
                if "text/html" in data:
                    outputs += "".join(data["text/html"]).count("<table")
                elif "text/markdown" in data:
                    outputs += gfm_tables("".join(data["text/markdown"]))
        return outputs, prose
    if md.exists():
        src = md.read_text()
        return None, gfm_tables(src) + src.count("<table") + src.count("{list-table}")
    return None, None


_HREF = re.compile(r"""<a\s[^>]*?href=["']([^"'#?]*)(?:\?[^"'#]*)?#([^"']+)["']""")
_ID = re.compile(r"""\sid=["']([^"']+)["']""")


def broken_anchors(rel: str, cache: dict[str, set[str]]) -> list[str]:
    """Links of page ``rel`` to ``page.html#id`` (or ``#id``) whose target file or id does not exist."""
    src = HTML / rel
    bad = []
    for target, frag in _HREF.findall(src.read_text(errors="replace")):
        if re.match(r"^[a-z]+:", target):
            continue                                    # external link
        path = (src.parent / target).resolve() if target else src.resolve()
        key = str(path)
        if key not in cache:
            cache[key] = set(_ID.findall(path.read_text(errors="replace"))) if path.exists() else set()
        if frag not in cache[key]:
            bad.append(f"{target or rel}#{frag}")
    return sorted(set(bad))


def serve(directory: Path) -> tuple[http.server.ThreadingHTTPServer, str]:
    """Serve ``directory`` on a free local port (as a web host would); returns (server, base URL)."""
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):  # noqa: D401 - silence the access log
            pass
    handler = functools.partial(Quiet, directory=str(directory))
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv, f"http://127.0.0.1:{srv.server_address[1]}/"


def page_digest(rel: str) -> str:
    """SHA-256 of what the browser sees of page ``rel`` and how it is checked: the page's HTML, every
    static file of the built book, and the check itself (this file and ``check/check.mjs``)."""
    h = hashlib.sha256((HTML / rel).read_bytes())
    h.update(_static_digest())
    for f in (Path(__file__), BOOK / "check" / "check.mjs"):
        h.update(f.read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def _static_digest() -> bytes:
    h = hashlib.sha256()
    for f in sorted((HTML / "_static").rglob("*")):
        if f.is_file():
            h.update(f.relative_to(HTML).as_posix().encode())
            h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.digest()


def unchanged_passes(digests: dict[str, str]) -> list[dict]:
    """The records of the last report whose page passed and has the same :func:`page_digest` now."""
    try:
        last = json.loads((OUT / "report.json").read_text())
    except (OSError, ValueError):
        return []
    return [r for r in last if not r.get("problems") and r.get("digest") and digests.get(r["page"]) == r["digest"]]


def judge(rec: dict) -> list[str]:
    """The reasons a page fails (empty: it passes)."""
    bad = []
    if rec["console_errors"]:
        bad.append(f"{len(rec['console_errors'])} console errors")
    if rec["failed_requests"]:
        bad.append(f"{len(rec['failed_requests'])} failed requests")
    if rec["text_tables"]:
        bad.append(f"{rec['text_tables']} tables left as text")
    if rec["expected_output_tables"] is not None and rec["output_tables"] != rec["expected_output_tables"]:
        bad.append(f"output tables {rec['output_tables']} != printed {rec['expected_output_tables']}")
    exp_total = (rec["expected_output_tables"] or 0) + (rec["expected_prose_tables"] or 0)
    if rec["expected_prose_tables"] is not None and rec["tables"] < exp_total:
        bad.append(f"tables {rec['tables']} < {exp_total} in the source")
    for c in rec["controls"]:
        if c["errors"] or c["unchanged"]:
            bad.append(f"figure {c['figure']} {c['kind']} {c['index']}: {len(c['unchanged'])} steps change "
                       f"nothing, {len(c['errors'])} errors" + (f" ({c['errors'][0]})" if c["errors"] else ""))
    if rec["images"]:
        bad.append(f"{len(rec['images'])} broken images")
    if rec.get("machine_paths"):
        bad.append(f"machine paths in the page: {', '.join(rec['machine_paths'][:3])}")
    sc = rec.get("scorecard")
    if sc is not None:
        wrong = {k: f for k, f in sc["filters"].items() if f["wrong"] or f["shown"] != f["expected"]}
        if not sc["sections"] or len(sc["filters"]) < 5 or wrong or not sc["fold_hides"] or not sc.get("unfold_shows"):
            bad.append(f"scorecard controls: {sc['sections']} fold buttons, filters {sc['filters']}, "
                       f"fold hides {sc['fold_hides']}, unfold shows {sc.get('unfold_shows')}")
    if rec["broken_anchors"]:
        bad.append(f"{len(rec['broken_anchors'])} links to a missing section: {', '.join(rec['broken_anchors'][:5])}")
    return bad


def summary(report: list[dict]) -> str:
    """A plain-text table, one line per page."""
    head = ("page", "KiB", "console", "failed req", "tables", "printed", "as text", "plotly steps", "widgets", "verdict")
    rows = []
    for r in report:
        steps = sum(c["steps"] for c in r["controls"])
        changed = sum(c["changed"] for c in r["controls"])
        printed = "-" if r["expected_output_tables"] is None and r["expected_prose_tables"] is None else \
            str((r["expected_output_tables"] or 0) + (r["expected_prose_tables"] or 0))
        rows.append((r["page"], f"{r['html_kib']:.0f}", str(len(r["console_errors"])), str(len(r["failed_requests"])),
                     str(r["tables"]), printed, str(r["text_tables"]),
                     f"{changed}/{steps - len(r['controls'])}" if steps else "-", str(r["widget_controls"]),
                     "ok" if not r["problems"] else "FAIL"))
    w = [max(len(h), *(len(x[i]) for x in rows)) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{n}}}" if i == 0 else f"{{:>{n}}}" for i, n in enumerate(w))
    lines = [fmt.format(*head), fmt.format(*("-" * n for n in w))] + [fmt.format(*x) for x in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--if-available", action="store_true",
                    help="without Chromium or Node, print a notice and exit 0 instead of failing")
    ap.add_argument("--pages", nargs="*", default=None, help="only these pages (e.g. ch2_statics)")
    ap.add_argument("--all", action="store_true", help="open every page, also those unchanged since they passed")
    args = ap.parse_args(argv)

    chromium, node = find_chromium(), shutil.which("node")
    if chromium is None or node is None:
        what = "Chromium" if chromium is None else "Node"
        banner(f"BROWSER CHECK NOT RUN: no {what} on this machine. Install Debian's chromium "
               "(apt-get install -y chromium) and Node 20, then run: python book/check.py")
        return 0 if args.if_available else 2
    if not (HTML / "index.html").exists():
        print(f"check: no built book at {HTML.relative_to(BOOK.parent)}; run book/build.py first", file=sys.stderr)
        return 2
    pages = sorted(p.relative_to(HTML).as_posix() for p in HTML.rglob("*.html")
                   if not SKIP_DIRS.intersection(p.relative_to(HTML).parts))
    if args.pages:
        pages = [p for p in pages if p[:-5] in args.pages]
    OUT.mkdir(parents=True, exist_ok=True)
    digests = {rel: page_digest(rel) for rel in pages}
    reused = [] if args.all else unchanged_passes(digests)
    todo = [p for p in pages if p not in {r["page"] for r in reused}]
    if reused:
        print(f"[check] {len(reused)} pages unchanged since they passed (same HTML, static files and check): "
              "not opened again (--all opens them)", flush=True)
    report = []
    if todo:
        modules = ensure_node_modules()
        srv, base = serve(HTML)
        cfg = OUT / "config.json"
        raw = OUT / "raw.json"
        cfg.write_text(json.dumps({"chromium": chromium, "base": base, "pages": todo, "shots": str(OUT),
                                   "out": str(raw), "node_modules": str(modules)}))
        print(f"[check] {len(todo)} pages in {Path(chromium).name} (headless) ...", flush=True)
        try:
            subprocess.run([node, str(BOOK / "check" / "check.mjs"), str(cfg)], check=True, timeout=1800)
        finally:
            srv.shutdown()
        report = json.loads(raw.read_text())
        for r in report:
            r["digest"] = digests[r["page"]]
    report = sorted(report + reused, key=lambda r: r["page"])
    ids: dict[str, set[str]] = {}
    for r in report:
        r["broken_anchors"] = broken_anchors(r["page"], ids)
        r["html_kib"] = (HTML / r["page"]).stat().st_size / 1024
        r["expected_output_tables"], r["expected_prose_tables"] = expected_tables(r["page"])
        r["problems"] = judge(r)
        if r.get("screenshot") and Path(r["screenshot"]).is_absolute():
            r["screenshot"] = str(Path(r["screenshot"]).relative_to(BOOK.parent))
    (OUT / "report.json").write_text(json.dumps(report, indent=1))
    print(summary(report))
    failed = [r for r in report if r["problems"]]
    for r in failed:
        print(f"\n[check] {r['page']}: " + "; ".join(r["problems"]))
        for e in (r["console_errors"] + r["failed_requests"])[:8]:
            print(f"    {e}")
    largest = max(report, key=lambda r: r["html_kib"])
    print(f"\n[check] largest page: {largest['page']} ({largest['html_kib']:.0f} KiB of HTML); "
          f"screenshots in {OUT.relative_to(BOOK.parent)}/")
    print(f"[check] {len(report) - len(failed)} of {len(report)} pages pass", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
