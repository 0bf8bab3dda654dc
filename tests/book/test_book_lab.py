"""book/lab.py without a browser: JupyterLab bound to loopback with a token, every chapter open, and the
fast-mode copies the live-widget test runs (the browser part runs in ``make book`` / ``make lab-check``)."""
import importlib.util
import sys
from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("book_lab", ROOT / "book" / "lab.py")
lab = sys.modules.setdefault("book_lab", importlib.util.module_from_spec(_spec))
_spec.loader.exec_module(lab)


def test_lab_listens_on_loopback_only_with_a_token(tmp_path):
    cmd = lab.lab_command(tmp_path, 8899, token="abc123", workspaces=tmp_path / "ws")
    assert cmd[:3] == [sys.executable, "-m", "jupyterlab"]
    assert "--ip=127.0.0.1" in cmd and "--port=8899" in cmd and "--no-browser" in cmd
    assert "--IdentityProvider.token=abc123" in cmd and f"--ServerApp.root_dir={tmp_path}" in cmd
    assert not [c for c in cmd if "0.0.0.0" in c or c.startswith("--ip=") and c != "--ip=127.0.0.1"]


def test_the_workspace_opens_every_chapter_as_a_tab():
    names = sorted(p.stem for p in (ROOT / "notebooks").glob("*.ipynb"))
    ws = lab.workspace(names)
    dock = ws["data"]["layout-restorer:data"]["main"]["dock"]
    assert dock["widgets"] == [f"notebook:{n}.ipynb" for n in names] and len(names) >= 10
    assert all(ws["data"][f"notebook:{n}.ipynb"]["data"] == {"path": f"{n}.ipynb", "factory": "Notebook"}
               for n in names)


def test_the_kernel_imports_this_tree_on_one_blas_thread():
    env = lab.kernel_env()
    assert env["PYTHONPATH"].split(":")[0] == str(ROOT) and env["OMP_NUM_THREADS"] == "1"


def test_the_live_pages_run_in_fast_mode(tmp_path):
    paths = lab.fast_copies(tmp_path)
    assert [p.stem for p in paths] == ["ch2_statics", "ch3_2_three_link", "ch4_3_soft_arm_mpc"]
    for p in paths:
        cells = nbformat.read(p, as_version=4).cells
        injected = [c for c in cells if "injected-parameters" in c.metadata.get("tags", [])]
        assert len(injected) == 1 and "FAST = True" in injected[0].source
        params = [i for i, c in enumerate(cells) if "parameters" in c.metadata.get("tags", [])]
        assert cells.index(injected[0]) == params[0] + 1              # after the parameters cell


def test_a_pass_is_reused_only_while_nothing_it_depends_on_changed(tmp_path, monkeypatch, capsys):
    import json

    sys.path.insert(0, str(ROOT / "book"))
    try:
        import chapters
        import check
    finally:
        sys.path.remove(str(ROOT / "book"))
    monkeypatch.setattr(lab, "BOOK", tmp_path)
    monkeypatch.setattr(check, "find_chromium", lambda: None)               # a real run stops here
    stamp = tmp_path / "_build" / "lab-check" / "passed.json"
    stamp.parent.mkdir(parents=True)
    stamp.write_text(json.dumps({"digest": chapters.digest(lab.check_inputs())}))
    assert lab.check(if_available=False) == 0
    assert "unchanged since the widget test passed" in capsys.readouterr().out
    assert lab.check(if_available=False, force=True) == 2                  # forced: no browser here
    assert not stamp.exists()                                               # and the stamp is gone
    stamp.write_text(json.dumps({"digest": "another tree"}))
    assert lab.check(if_available=False) == 2
    assert ROOT / "softkoop" in lab.check_inputs() and ROOT / "environment.txt" in lab.check_inputs()
