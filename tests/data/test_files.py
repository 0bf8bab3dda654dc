"""The one trajectory-file module (issue 20, item 3): CSV (both older dialects, delimiter, column
mapping, time unit), SQLite recordings and NPZ into trajectories; bad files raise one named error
naming the file, row and column."""
import os
import sqlite3

import numpy as np
import pytest

from softkoop.data.files import (TrajectoryFileError, read_hashed, read_trajectories, read_trajectory_files,
                                 save_trajectory)
from softkoop.data.trajectory import Trajectory
from softkoop.hardware.config import ConfigError
from softkoop.hardware.recording import Recorder
from softkoop.hardware.workflow import read_recordings


def _traj(T=6, n=2, m=3, t0=0.0, w=False, seed=0):
    rng = np.random.default_rng(seed)
    return Trajectory(t0 + 0.1 * np.arange(T), rng.standard_normal((T, n)), rng.standard_normal((T, m)),
                      rng.standard_normal((T, 1)) if w else None)


def _write_csv(path, header, rows, delimiter=","):
    path.write_text(delimiter.join(header) + "\n" + "".join(delimiter.join(map(repr, map(float, r))) + "\n"
                                                           for r in rows))
    return path


def test_both_older_dialects_read_the_same_trajectory(tmp_path):
    tr = _traj(w=True)
    hw = _write_csv(tmp_path / "hw.csv", ["t", "u_0", "u_1", "u_2", "y_0", "y_1", "w_0", "segment"],
                    np.column_stack([tr.t, tr.u, tr.y, tr.w, np.zeros(6)]))
    dist = _write_csv(tmp_path / "dist.csv", ["t", "y1", "y2", "u1", "u2", "u3", "w1"],
                      np.column_stack([tr.t, tr.y, tr.u, tr.w]))
    for path in (hw, dist):
        (back,) = read_trajectories(path)
        np.testing.assert_array_equal(back.y, tr.y)
        np.testing.assert_array_equal(back.u, tr.u)
        np.testing.assert_array_equal(back.w, tr.w)
        np.testing.assert_array_equal(back.t, tr.t)
        assert back.meta["source"] == str(path)


def test_channels_are_ordered_by_index_not_by_position(tmp_path):
    tr = _traj(m=1, n=11)
    names = ["t", "u_0"] + [f"y_{j}" for j in range(11)][::-1]            # y_10 before y_2 before y_1 ...
    path = _write_csv(tmp_path / "a.csv", names, np.column_stack([tr.t, tr.u, tr.y[:, ::-1]]))
    np.testing.assert_array_equal(read_trajectories(path)[0].y, tr.y)


def test_delimiter_column_mapping_and_milliseconds(tmp_path):
    tr = _traj()
    path = _write_csv(tmp_path / "a.csv", ["time_ms", "x", "z", "p1", "p2", "p3", "note"],
                      np.column_stack([1e3 * tr.t, tr.y, tr.u, np.ones(6)]), delimiter=";")
    (back,) = read_trajectories(path, delimiter=";", time_unit="ms",
                                columns={"t": "time_ms", "y": ["x", "z"], "u": ["p1", "p2", "p3"]})
    np.testing.assert_allclose(back.t, tr.t, rtol=1e-12)
    np.testing.assert_array_equal(back.u, tr.u)
    assert back.Ts == pytest.approx(0.1)
    with pytest.raises(TrajectoryFileError, match=r"a.csv, row 1, column 'speed': expected the column 'speed' "
                                                  r"\(columns\['y'\]\) in the header"):
        read_trajectories(path, delimiter=";", columns={"t": "time_ms", "y": "speed", "u": "p1"})
    with pytest.raises(ValueError, match=r"time_unit: expected one of \['ms', 's'\], received 'h'"):
        read_trajectories(path, time_unit="h")


def test_segments_become_trajectories_in_file_order(tmp_path):
    a, b = _traj(T=5), _traj(T=7, seed=1)                  # both start at t = 0
    path = save_trajectory(tmp_path / "two.csv", [a, b])
    back = read_trajectories(path)
    assert [len(t) for t in back] == [5, 7] and [t.meta["segment"] for t in back] == [0.0, 1.0]
    np.testing.assert_array_equal(back[1].y, b.y)
    np.testing.assert_array_equal(back[0].t, a.t)


def test_trials_joined_without_segment_name_the_row_and_give_a_hint(tmp_path):
    a, b = _traj(T=5), _traj(T=4, seed=1)
    rows = np.vstack([np.column_stack([t.t, t.y, t.u]) for t in (a, b)])
    path = _write_csv(tmp_path / "joined.csv", ["t", "y_0", "y_1", "u_0", "u_1", "u_2"], rows)
    msg = (r"joined.csv, row 7, column 't': expected increasing times, received t = 0.4 s at row 6 and then "
           r"0 s; trials joined in one file\? add a 'segment' column")
    with pytest.raises(TrajectoryFileError, match=msg):
        read_trajectories(path)
    with pytest.raises(ConfigError, match=r"recording: .*joined.csv, row 7, column 't'"):   # softkoop fit/evaluate
        read_recordings([path])


@pytest.mark.parametrize("cell, msg", [("abc", r"row 4, column 'y_1': expected a number, received 'abc'"),
                                       ("", r"row 4, column 'y_1': expected a number, received ''"),
                                       ("nan", r"row 4, column 'y_1': expected a finite number, received 'nan'")])
def test_a_bad_cell_names_its_row_and_column(tmp_path, cell, msg):
    lines = ["t,y_0,y_1,u_0", "0,1,2,3", "0.1,1,2,3", f"0.2,1,{cell},3", "0.3,1,2,3"]
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(TrajectoryFileError, match=msg) as err:
        read_trajectories(path)
    assert (err.value.path, err.value.row, err.value.column) == (str(path), 4, "y_1")


def test_header_problems_are_named(tmp_path):
    path = tmp_path / "h.csv"
    for text, msg in [("t,y_0,u_x\n0,1,2\n", r"row 1, column 'u_x': expected columns named t, y_<i>, u_<i>"),
                      ("t,y_0\n0,1\n", r"row 1: expected a column for 'u' \(u_0, ... or columns="),
                      ("t,y_0,y_0,u_0\n0,1,1,2\n", r"column 'y_0': expected unique column names"),
                      ("t,y_0,u_0\n0,1,2\n0.1,1\n", r"row 3: expected 3 fields like the header"),
                      ("t,y_0,u_0\n", r"row 2: expected at least one data row"),
                      ("", r"row 1: expected a header row, received an empty file")]:
        path.write_text(text)
        with pytest.raises(TrajectoryFileError, match=msg):
            read_trajectories(path)


def test_a_fifo_a_folder_a_missing_file_and_an_unknown_suffix_are_refused(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    with pytest.raises(TrajectoryFileError, match="pipe.csv: expected a regular file"):
        read_trajectories(fifo)                             # returns at once, never blocks on the FIFO
    with pytest.raises(TrajectoryFileError, match="expected a regular file"):
        read_trajectories(tmp_path)
    with pytest.raises(TrajectoryFileError, match=r"none.csv: expected an existing trajectory file"):
        read_trajectories(tmp_path / "none.csv")
    (tmp_path / "x.parquet").write_bytes(b"PAR1")
    with pytest.raises(TrajectoryFileError, match=r"x.parquet: expected a file ending in one of \.csv"):
        read_trajectories(tmp_path / "x.parquet")


def test_npz_round_trip_and_bad_archives(tmp_path):
    tr = _traj(w=True)
    (back,) = read_trajectories(save_trajectory(tmp_path / "a.npz", tr))
    np.testing.assert_array_equal(back.w, tr.w)
    np.savez(tmp_path / "b.npz", t=tr.t, y=tr.y)
    with pytest.raises(TrajectoryFileError, match=r"b.npz: expected arrays t, y, u .*missing \['u'\]"):
        read_trajectories(tmp_path / "b.npz")
    np.savez(tmp_path / "c.npz", t=tr.t[::-1], y=tr.y, u=tr.u)
    with pytest.raises(TrajectoryFileError, match=r"c.npz, column 't': t: expected strictly increasing"):
        read_trajectories(tmp_path / "c.npz")
    (tmp_path / "d.npz").write_bytes((tmp_path / "a.npz").read_bytes()[:100])
    with pytest.raises(TrajectoryFileError, match=r"d.npz: expected a readable .npz archive"):
        read_trajectories(tmp_path / "d.npz")


def _recording(path, T=12):
    with Recorder(path, 2, 2) as rec:
        for k in range(T):
            rec.append({"seq": k, "t_mono": 0.1 * k, "t_wall": 1e9 + 0.1 * k, "deadline": 0.1 * k,
                        "lateness": 0.0, "skipped": 0, "meas_age": 0.0, "frame": k, "miss": 0, "fault": 0,
                        "solve_time": 0.0, "status": "OPTIMAL", "u_req": [0.1 * k, 0.0],
                        "u_app": [0.1 * k, 0.0], "y": [0.01 * k, 0.0]})
    return path


def test_sqlite_recordings_and_foreign_databases(tmp_path):
    (tr,) = read_trajectories(_recording(tmp_path / "r.sqlite"))
    assert len(tr) == 12 and tr.u[3].tolist() == pytest.approx([0.3, 0.0])
    with pytest.raises(TrajectoryFileError, match=r"r.sqlite: time_unit='ms' applies to CSV and NPZ files"):
        read_trajectories(tmp_path / "r.sqlite", time_unit="ms")
    foreign = tmp_path / "f.sqlite"
    with sqlite3.connect(foreign) as db:
        db.execute("CREATE TABLE other (x REAL)")
    with pytest.raises(TrajectoryFileError, match=r"f.sqlite: expected a softkoop hardware recording \(SQLite\), "
                                                  r"received OperationalError: no such table: ticks"):
        read_trajectories(foreign)
    (tmp_path / "g.db").write_bytes(b"not a database at all" * 10)
    with pytest.raises(TrajectoryFileError, match=r"g.db: expected a softkoop hardware recording .*DatabaseError"):
        read_trajectories(tmp_path / "g.db")


def test_read_files_in_order_and_refuse_a_file_without_trajectories(tmp_path):
    a, b = save_trajectory(tmp_path / "a.npz", _traj(T=5)), save_trajectory(tmp_path / "b.csv", _traj(T=8))
    assert [len(t) for t in read_trajectory_files([b, a])] == [8, 5]
    empty = _recording(tmp_path / "e.sqlite", T=1)          # one row: no segment of 2 samples
    with pytest.raises(TrajectoryFileError, match="e.sqlite: expected at least one usable trajectory"):
        read_trajectory_files([a, empty])


def test_the_digest_is_of_the_bytes_read(tmp_path):
    path = save_trajectory(tmp_path / "a.csv", _traj())
    _, d1 = read_hashed(path)
    path.write_text(path.read_text().replace("\n0.1", "\n0.10", 1))      # same numbers, other bytes
    _, d2 = read_hashed(path)
    assert d1 != d2 and len(d1) == 64



def test_fit_recordings_passes_the_reader_options(tmp_path):
    from softkoop.hardware.workflow import fit_recordings

    rng = np.random.default_rng(3)
    u = rng.uniform(-1, 1, (80, 1))
    y = np.zeros((80, 1))
    for k in range(79):
        y[k + 1] = 0.9 * y[k] + 0.2 * u[k]
    path = _write_csv(tmp_path / "ms.csv", ["time", "pos", "volts"], np.column_stack([83.0 * np.arange(80), y, u]),
                      delimiter="\t")
    model, _, _ = fit_recordings([path], "linear", 1, 0, read_options={
        "delimiter": "\t", "time_unit": "ms", "columns": {"t": "time", "y": "pos", "u": "volts"}})
    assert model.Ts_ == pytest.approx(0.083)
