"""Atomic writes (issue 21, item 5, library side): a kill or a full disk during an overwrite never
costs the previous file, and no partial file is left under the final name."""
import errno
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from softkoop import LinearKoopman, Monomials, Trajectory, load_model
from softkoop._io import atomic_path, atomic_write, write_text
from softkoop.koopman.distributed import save_trajectory

ROOT = Path(__file__).resolve().parents[1]


def _model(gain=0.9):
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, (120, 1))
    y = np.zeros((120, 2))
    for k in range(119):
        y[k + 1] = [gain * y[k, 0] + 0.2 * u[k, 0], 0.7 * y[k, 1] + 0.3 * y[k, 0] ** 2]
    return LinearKoopman(Monomials(2)).fit(Trajectory(0.1 * np.arange(120), y, u))


def _leftovers(folder):
    return sorted(p.name for p in Path(folder).iterdir() if p.name.endswith(".tmp"))


def test_atomic_write_replaces_only_on_success(tmp_path):
    path = tmp_path / "a.txt"
    write_text(path, "old")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_write(path, "w") as fh:
            fh.write("new, half written")
            raise RuntimeError("boom")
    assert path.read_text() == "old" and _leftovers(tmp_path) == []
    with atomic_write(path, "w") as fh:
        fh.write("new")
    assert path.read_text() == "new" and _leftovers(tmp_path) == []


def test_atomic_write_keeps_the_usual_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        write_text(tmp_path / "p.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "p.txt").stat().st_mode & 0o777 == 0o644


def test_atomic_write_refuses_a_folder_and_a_bad_mode(tmp_path):
    with pytest.raises(IsADirectoryError, match="expected a file name, received the folder"):
        write_text(tmp_path, "x")
    with pytest.raises(ValueError, match="mode: expected 'wb' or 'w', received 'a'"):
        with atomic_write(tmp_path / "x", "a"):
            pass


def test_atomic_path_removes_the_temporary_file_on_error(tmp_path):
    path = tmp_path / "db.sqlite"
    path.write_bytes(b"previous")
    with pytest.raises(OSError, match="No space left"):
        with atomic_path(path) as tmp:
            tmp.write_bytes(b"partial")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert path.read_bytes() == b"previous" and _leftovers(tmp_path) == []


def _disk_full_after(n_bytes):
    """A ``write_array`` that writes part of the array, then fails as a full disk does."""
    def write_array(fp, array, *args, **kw):
        fp.write(array.tobytes()[:n_bytes])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return write_array


def test_a_full_disk_during_a_model_overwrite_keeps_the_previous_model(tmp_path, monkeypatch):
    path = _model(0.9).save(tmp_path / "m.npz")
    before = path.read_bytes()
    monkeypatch.setattr(np.lib.format, "write_array", _disk_full_after(16))
    with pytest.raises(OSError, match="No space left"):
        _model(0.5).save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before and _leftovers(tmp_path) == []
    np.testing.assert_allclose(load_model(path).A_, _model(0.9).A_)


def test_a_full_disk_at_fsync_keeps_the_previous_trajectory(tmp_path, monkeypatch):
    tr = Trajectory(np.arange(5.0), np.ones((5, 1)), np.zeros((5, 1)))
    path = save_trajectory(tmp_path / "t.npz", tr)
    before = path.read_bytes()

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr("softkoop._io.os.fsync", full)
    with pytest.raises(OSError, match="No space left"):
        save_trajectory(path, Trajectory(np.arange(9.0), np.zeros((9, 1)), np.zeros((9, 1))))
    assert path.read_bytes() == before and _leftovers(tmp_path) == []


_KILL_CHILD = textwrap.dedent("""
    import os, signal, sys
    import numpy.lib.format as F
    import softkoop
    model = softkoop.load_model(sys.argv[1])
    model.A_ = model.A_ * 0.5
    orig, seen = F.write_array, []
    def write_array(fp, array, *a, **k):
        seen.append(1)
        if len(seen) == int(sys.argv[2]):
            fp.write(array.tobytes()[:8]); fp.flush()
            os.kill(os.getpid(), signal.SIGKILL)      # killed in the middle of the overwrite
        return orig(fp, array, *a, **k)
    F.write_array = write_array
    model.save(sys.argv[1])
""")


@pytest.mark.parametrize("kill_at", [1, 2, 4])
def test_sigkill_during_a_model_overwrite_keeps_the_previous_model(tmp_path, kill_at):
    path = _model().save(tmp_path / "m.npz")
    before = path.read_bytes()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", _KILL_CHILD, str(path), str(kill_at)], env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert path.read_bytes() == before
    np.testing.assert_array_equal(load_model(path).A_, _model().A_)


def test_check_output_path_refuses_what_must_not_be_written(tmp_path):
    from softkoop._io import OutputPathError, check_output_path

    model = _model().save(tmp_path / "model.npz")
    with pytest.raises(OutputPathError, match=r"-o: '.*model.npz' exists; pass overwrite"):
        check_output_path(tmp_path / "model", suffix=".npz", name="-o")      # the final name is checked
    assert check_output_path(tmp_path / "model", suffix=".npz", overwrite=True) == model
    with pytest.raises(OutputPathError, match="expected a file name, received the folder"):
        check_output_path(tmp_path, suffix=".npz", overwrite=True)
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    with pytest.raises(OutputPathError, match="dangling symbolic link"):
        check_output_path(tmp_path / "dangling", overwrite=True)
    with pytest.raises(OutputPathError, match="expected an existing folder"):
        check_output_path(tmp_path / "no" / "x.sqlite")
    (tmp_path / "link.npz").symlink_to(model)
    with pytest.raises(OutputPathError, match=r"expected an output other than the inputs, .*which is the input"):
        check_output_path(tmp_path / "link.npz", overwrite=True, inputs=[model])
    assert check_output_path(tmp_path / "run.sqlite", inputs=[model]) == tmp_path / "run.sqlite"
