"""Tests of softkoop.data.datasets: the thesis's public files, found as a user finds them (tests/conftest.py)."""
import hashlib
import io
import os
import subprocess
import sys
from pathlib import Path
from urllib.error import URLError

import numpy as np
import pytest

from softkoop.data import datasets
from softkoop.data.trajectory import Trajectory


@pytest.fixture()
def isolated(tmp_path, monkeypatch, thesis_data):
    """No $SOFTKOOP_DATA and an empty cache under tmp_path; returns the real files' paths by name."""
    monkeypatch.delenv("SOFTKOOP_DATA", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return thesis_data


def _serve(monkeypatch, payload: bytes, calls: list):
    def fake_urlopen(url, timeout=None):
        calls.append(url)
        return io.BytesIO(payload)
    monkeypatch.setattr(datasets, "urlopen", fake_urlopen)


def test_pinned_checksums_match_shared_files(thesis_data):
    for name, spec in datasets.FILES.items():
        digest = hashlib.sha256(thesis_data[name].read_bytes()).hexdigest()
        assert digest == spec.sha256
        assert spec.url.endswith(spec.path) and datasets.COMMIT in spec.url


def test_load_soft_arm_shapes_and_units(thesis_data):
    train, val = datasets.load_soft_arm(download=False)
    assert len(train) == 13 and len(val) == 4
    assert all(isinstance(tr, Trajectory) for tr in train + val)
    assert [tr.n_outputs for tr in train + val] == [2] * 17
    assert [tr.n_inputs for tr in train + val] == [3] * 17
    np.testing.assert_allclose([tr.t[-1] for tr in train], 288.0, atol=0.05)   # 288 s trials
    np.testing.assert_allclose([tr.t[-1] for tr in val], [10.1, 240.1, 60.1, 30.1], atol=0.05)
    ymax = max(np.abs(tr.y).max() for tr in train)
    assert 0.1 < ymax < 0.25          # about 7.7 in = 0.196 m: metres, not inches
    umax = max(tr.u.max() for tr in train)
    assert 6.9 < umax <= 7.0 and min(tr.u.min() for tr in train) == 0.0
    # sampling: median period about 0.083 s (Ch. 4.3.3) but not uniform
    dts = np.concatenate([np.diff(tr.t) for tr in train])
    assert abs(np.median(dts) - 0.083) < 1e-3
    assert dts.max() - dts.min() > 0.05


def test_validation_trials_are_slices_of_training_trials(thesis_data):
    train, val = datasets.load_soft_arm(download=False)
    for v in val:
        i, a, b = v.meta["in_train"]
        np.testing.assert_array_equal(train[i].y[a:b], v.y)
    disjoint, _ = datasets.load_soft_arm(download=False, disjoint=True)
    assert sum(len(tr) for tr in disjoint) == sum(len(tr) for tr in train) - sum(len(v) for v in val)
    train_rows = np.concatenate([tr.y for tr in disjoint])
    middle_val_rows = {tuple(v.y[len(v) // 2]) for v in val}
    assert not any(tuple(r) in middle_val_rows for r in train_rows)


def test_resampled_grid_is_uniform_and_inputs_are_held(thesis_data):
    train, _ = datasets.load_soft_arm(download=False)
    res, _ = datasets.load_soft_arm(download=False, Ts=0.1)
    tr, rs = train[0], res[0]
    np.testing.assert_allclose(np.diff(rs.t), 0.1, atol=1e-12)
    k = 500
    held = np.searchsorted(tr.t, rs.t[k], side="right") - 1
    np.testing.assert_array_equal(rs.u[k], tr.u[held])
    np.testing.assert_allclose(rs.y[k], [np.interp(rs.t[k], tr.t, c) for c in tr.y.T])


def test_reference_file_is_converted_to_metres(thesis_data):
    ref = datasets.load_reference_mat("pacman", download=False)
    assert ref["T"] == 90.0 and ref["y"].shape == (147, 2) and ref["t"].shape == (147,)
    np.testing.assert_allclose(ref["y"][0], [0.0254, 0.0254])     # (1 in, 1 in)
    with pytest.raises(ValueError, match="name: expected one of"):
        datasets.load_reference_mat("circle")


def test_download_into_cache_with_checksum(isolated, monkeypatch):
    payload = isolated["star_c11_8x8_120sec.mat"].read_bytes()
    calls = []
    _serve(monkeypatch, payload, calls)
    path = datasets.locate("star_c11_8x8_120sec.mat")
    assert path == datasets.cache_dir() / "star_c11_8x8_120sec.mat"
    assert path.read_bytes() == payload and len(calls) == 1
    assert "ref-trajectories/star_c11_8x8_120sec.mat" in calls[0]
    datasets.locate("star_c11_8x8_120sec.mat")          # now found in the cache
    assert len(calls) == 1
    assert sorted(p.name for p in path.parent.iterdir()) == ["star_c11_8x8_120sec.mat"]


def test_corrupt_download_raises_and_leaves_nothing(isolated, monkeypatch):
    payload = bytearray(isolated["star_c11_8x8_120sec.mat"].read_bytes())
    payload[100] ^= 0xFF
    _serve(monkeypatch, bytes(payload), [])
    with pytest.raises(datasets.ChecksumError, match="expected SHA-256 41cabd50"):
        datasets.locate("star_c11_8x8_120sec.mat")
    assert list(datasets.cache_dir().iterdir()) == []


def test_corrupt_local_file_is_rejected(tmp_path, monkeypatch):
    (tmp_path / "star_c11_8x8_120sec.mat").write_bytes(b"not a mat file")
    monkeypatch.setenv("SOFTKOOP_DATA", str(tmp_path))
    with pytest.raises(datasets.ChecksumError, match="star_c11_8x8_120sec.mat: expected SHA-256"):
        datasets.locate("star_c11_8x8_120sec.mat")


@pytest.fixture()
def nowhere(tmp_path, monkeypatch):
    """No $SOFTKOOP_DATA and an empty cache under tmp_path."""
    monkeypatch.delenv("SOFTKOOP_DATA", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def test_missing_file_names_the_three_places(nowhere, monkeypatch):
    with pytest.raises(FileNotFoundError, match=r"SOFTKOOP_DATA.*cache.*repository.*download=False"):
        datasets.locate(datasets.SOFT_ARM_FILE, download=False)

    def offline(url, timeout=None):
        raise URLError("no network")
    monkeypatch.setattr(datasets, "urlopen", offline)
    with pytest.raises(FileNotFoundError, match=r"cache .*softkoop.*the download failed: .*no network"):
        datasets.load_soft_arm()
    with pytest.raises(ValueError, match="name: expected one of"):
        datasets.locate("nope.mat")


@pytest.mark.parametrize("ci", [None, "true"])
def test_newcomer_without_data_sees_the_data_tests_skipped_by_name(tmp_path, ci):
    """A clone with no local copy, an empty cache and no network: each data test is skipped with one
    line saying what to set (not a KeyError, a bare FileNotFoundError or a urllib traceback); under
    CI=true the same tests fail with that line, since CI must run them."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_") and k != "CI"}
    env.update(SOFTKOOP_DATA=str(tmp_path / "empty"), XDG_CACHE_HOME=str(tmp_path / "cache"),
               https_proxy="http://127.0.0.1:9", HTTPS_PROXY="http://127.0.0.1:9")   # refused at once
    if ci:
        env["CI"] = ci
    (tmp_path / "empty").mkdir()
    refs = str(Path(__file__).with_name("test_references.py"))
    tests = [f"{__file__}::test_pinned_checksums_match_shared_files",
             f"{__file__}::test_load_soft_arm_shapes_and_units", f"{refs}::test_from_mat_matches_thesis_way_points"]
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rsE", "-p", "no:cacheprovider", *tests],
                         capture_output=True, text=True, env=env, timeout=120)
    out = run.stdout
    lines = [ln for ln in out.splitlines() if "thesis data not available (set SOFTKOOP_DATA to a folder with" in ln]
    assert "KeyError" not in out and "Traceback" not in out and "urllib" not in out, out[-3000:]
    if ci:
        assert run.returncode == 1 and "3 errors" in out, out[-3000:]
        body = [ln for ln in lines if ln.startswith("CI=true: thesis data not available")]   # one per error
        assert len(body) == 3 and all("Connection refused" in ln for ln in body), out[-3000:]
    else:
        assert run.returncode == 0 and "3 skipped" in out, out[-3000:]
        assert len(lines) == 3 and all(ln.startswith("SKIPPED [1] ") for ln in lines), out[-3000:]
        assert all("Connection refused" in ln for ln in lines)       # the cause, on the same line
