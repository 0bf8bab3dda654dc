"""The live path for the widgets: JupyterLab on the project's kernel, and a browser test of it.

Usage:

* ``python book/lab.py`` (``make lab``): JupyterLab on ``127.0.0.1`` (port ``$LAB_PORT`` or 8888), rooted at
  ``notebooks/``, every chapter notebook open as a tab (a workspace written to ``book/_build/lab``), the
  kernel importing this tree's ``softkoop`` with the thesis data found as in the build.
* ``python book/lab.py --check [--if-available]`` (``make lab-check``, part of ``make book``): starts
  JupyterLab on a free loopback port with a random token on fast-mode copies of Ch. 2, Ch. 3.2 and
  Ch. 4.3 (``FAST = True`` injected by papermill's parameterizer, in ``book/_build/lab-check``), opens each
  in headless Chromium (``book/check/lab.mjs``, the puppeteer-core of the book check), runs all cells,
  moves a control and checks that the figure changes: an ipywidget where the page has one (Ch. 2's
  zonotope sliders, Ch. 3.2's rollout dropdown), else its plotly slider (Ch. 4.3 has no ipywidget).
  Writes ``book/_build/lab-check/report.json`` and exits non-zero when a page fails. A pass is stamped
  with the digest of what it depends on (the three notebooks, the package, ``environment.txt``, the test):
  with none of them changed the test is not run again (``--force`` runs it).
"""
from __future__ import annotations

import argparse
import json
import os
import secrets
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

BOOK = Path(__file__).resolve().parent
ROOT = BOOK.parent
NOTEBOOKS = ROOT / "notebooks"
#: The pages the browser test runs live, in this order.
LIVE_PAGES = ("ch2_statics", "ch3_2_three_link", "ch4_3_soft_arm_mpc")
_BLAS = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def workspace(names: list[str]) -> dict:
    """A JupyterLab workspace with the notebooks ``names`` (stems, at the server root) open as tabs."""
    ids = [f"notebook:{n}.ipynb" for n in names]
    data = {"layout-restorer:data": {"main": {"dock": {"type": "tab-area", "currentIndex": 0, "widgets": ids},
                                              "current": ids[0] if ids else None},
                                     "left": {"collapsed": False, "visible": True, "current": "filebrowser",
                                              "widgets": ["filebrowser"]}}}
    data.update({i: {"data": {"path": f"{n}.ipynb", "factory": "Notebook"}} for i, n in zip(ids, names)})
    return {"data": data, "metadata": {"id": "default"}}


#: JupyterLab settings of the project's lab (``<settings dir>/<plugin>.jupyterlab-settings``): every cell of a
#: notebook stays in the page (a windowed notebook detaches the cells outside the view, widgets included),
#: and no news prompt.
SETTINGS = {"@jupyterlab/notebook-extension/tracker": {"windowingMode": "none"},
            "@jupyterlab/apputils-extension/notification": {"fetchNews": "false"}}


def write_settings(folder: Path) -> Path:
    """Write :data:`SETTINGS` into the user-settings folder ``folder``; returns it."""
    for plugin, values in SETTINGS.items():
        path = folder / f"{plugin}.jupyterlab-settings"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(values))
    return folder


def lab_command(root_dir: Path, port: int, *, token: str, workspaces: Path) -> list[str]:
    """The ``jupyter lab`` command: loopback only, no browser, the app exposed for the browser test; its
    workspaces and settings (:data:`SETTINGS`) in ``workspaces`` and the ``settings`` folder beside it."""
    settings = write_settings(workspaces.parent / "settings")
    return [sys.executable, "-m", "jupyterlab", "--no-browser", "--ip=127.0.0.1", f"--port={port}",
            f"--LabApp.user_settings_dir={settings}",
            "--ServerApp.port_retries=0", f"--ServerApp.root_dir={root_dir}", f"--IdentityProvider.token={token}",
            f"--LabApp.workspaces_dir={workspaces}", "--LabApp.expose_app_in_browser=True",
            "--ServerApp.open_browser=False", "--KernelManager.shutdown_wait_time=2",
            "--LabApp.extension_manager=readonly", "--LabApp.news_url=None",   # nothing fetched from outside
            *(["--allow-root"] if hasattr(os, "geteuid") and os.geteuid() == 0 else [])]


def kernel_env() -> dict[str, str]:
    """The environment of the server and so of its kernels: this tree's package, the data, one BLAS thread."""
    env = {**os.environ, **_BLAS}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    shared = ROOT.parent / "shared" / "data"
    if "SOFTKOOP_DATA" not in env and shared.is_dir():
        env["SOFTKOOP_DATA"] = str(shared)
    return env


def _write_workspace(folder: Path, names: list[str]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "default-37a8.jupyterlab-workspace").write_text(json.dumps(workspace(names)))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(url: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=5) as r:
                if r.status == 200:
                    return
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise TimeoutError(f"JupyterLab did not answer at {url.split('?')[0]} within {timeout:.0f} s")
        time.sleep(0.5)


def fast_copies(folder: Path, names: tuple[str, ...] = LIVE_PAGES) -> list[Path]:
    """Copies of the notebooks ``names`` with ``FAST = True`` (and a results folder of their own) injected."""
    import nbformat
    from papermill.iorw import load_notebook_node
    from papermill.parameterize import parameterize_notebook

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name in names:
        nb = load_notebook_node(str(NOTEBOOKS / f"{name}.ipynb"))      # papermill's reader: every cell has tags
        nb = parameterize_notebook(nb, {"FAST": True, "RESULTS_DIR": str(folder / "results")})
        path = folder / f"{name}.ipynb"
        nbformat.write(nb, path)
        out.append(path)
    return out


def check_inputs() -> list[Path]:
    """What the live-widget test's verdict depends on: the live pages, the package, the environment, the test."""
    return [*(NOTEBOOKS / f"{n}.ipynb" for n in LIVE_PAGES), ROOT / "softkoop", ROOT / "environment.txt",
            Path(__file__), BOOK / "check" / "lab.mjs"]


def check(if_available: bool, force: bool = False) -> int:
    """The browser test of the live widgets (see the module docstring); skipped when nothing it depends on
    (:func:`check_inputs`) changed since it last passed, unless ``force``."""
    here = str(Path(__file__).resolve().parent)
    sys.path.insert(0, here)                  # the book's own tooling, beside this file
    try:
        from chapters import digest
        from check import banner, ensure_node_modules, find_chromium
    finally:
        sys.path.remove(here)

    work = BOOK / "_build" / "lab-check"
    stamp, key = work / "passed.json", digest(check_inputs())
    if not force and stamp.is_file() and json.loads(stamp.read_text()).get("digest") == key:
        print("[lab-check] the live pages, the package and the test are unchanged since the widget test passed: "
              "not run again (--force runs it)", flush=True)
        return 0
    stamp.unlink(missing_ok=True)

    chromium, node = find_chromium(), __import__("shutil").which("node")
    if chromium is None or node is None:
        banner(f"JUPYTERLAB WIDGET CHECK NOT RUN: no {'Chromium' if chromium is None else 'Node'} on this machine")
        return 0 if if_available else 2
    fast_copies(work)
    _write_workspace(work / "workspaces", [])
    port, token = _free_port(), secrets.token_hex(16)
    base = f"http://127.0.0.1:{port}/"
    log = (work / "server.log").open("w")
    server = subprocess.Popen(lab_command(work, port, token=token, workspaces=work / "workspaces"), cwd=work,
                              env=kernel_env(), stdout=log, stderr=subprocess.STDOUT)
    try:
        _wait_for(f"{base}api/status?token={token}", 120)
        cfg = work / "config.json"
        cfg.write_text(json.dumps({"chromium": chromium, "base": base, "token": token, "pages": list(LIVE_PAGES),
                                   "out": str(work / "report.json"), "shots": str(work),
                                   "node_modules": str(ensure_node_modules())}))
        print(f"[lab-check] JupyterLab on {base} (loopback); {', '.join(LIVE_PAGES)} in fast mode ...", flush=True)
        subprocess.run([node, str(BOOK / "check" / "lab.mjs"), str(cfg)], check=True, timeout=1800)
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
        log.close()
    report = json.loads((work / "report.json").read_text())
    for r in report:
        print(f"[lab-check] {r['page']}: {r['control'] or 'no control'} moved, figure "
              f"{'changed' if r['changed'] else 'UNCHANGED'}; run {r['run_s']:.0f} s"
              + (f"; errors: {'; '.join(r['errors'][:3])}" if r["errors"] else ""), flush=True)
    failed = [r["page"] for r in report if not r["changed"] or r["errors"]]
    print(f"[lab-check] {len(report) - len(failed)} of {len(report)} live pages pass", flush=True)
    if failed or len(report) != len(LIVE_PAGES):
        return 1
    stamp.write_text(json.dumps({"digest": key, "pages": report}))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="run the browser test of the live widgets")
    ap.add_argument("--if-available", action="store_true", help="with --check: without Chromium or Node, exit 0")
    ap.add_argument("--force", action="store_true", help="with --check: run even when nothing changed since it passed")
    args = ap.parse_args(argv)
    if args.check:
        return check(args.if_available, args.force)
    names = sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb"))
    workspaces = BOOK / "_build" / "lab" / "workspaces"
    _write_workspace(workspaces, names)
    port = int(os.environ.get("LAB_PORT", "8888"))
    token = os.environ.get("LAB_TOKEN") or secrets.token_hex(16)
    print(f"[lab] JupyterLab on http://127.0.0.1:{port}/lab?token={token} (loopback only; Ctrl-C stops it)",
          flush=True)
    cmd = lab_command(NOTEBOOKS, port, token=token, workspaces=workspaces)
    os.execve(cmd[0], cmd, kernel_env())      # this process becomes the server: Ctrl-C or a kill stops it


if __name__ == "__main__":
    sys.exit(main())
