"""Tests of softkoop.koopman.distributed: fits from trajectory files on a dask LocalCluster equal the
single-process fit (the normal equations (3.17) are sums over snapshot pairs, so partial Gram matrices
merge exactly), file formats, parameter sweeps and the errors."""
import sys

import numpy as np
import pytest

import softkoop as sk
from softkoop.data.files import TrajectoryFileError
from softkoop.data.trajectory import Trajectory
from softkoop.koopman import distributed as dist


def _trajs(n_traj=5, T=300, n=2, m=2, seed=0, loads=False):
    rng = np.random.default_rng(seed)
    A = np.array([[0.9, 0.2], [-0.1, 0.8]])
    out = []
    for i in range(n_traj):
        u = rng.uniform(-1, 1, (T, m))
        y = np.zeros((T, n))
        w = np.full((T, 1), 0.1 * i) if loads else None
        for k in range(T - 1):
            y[k + 1] = A @ y[k] + 0.3 * u[k] + 0.2 * np.tanh(y[k]) * u[k, 0] + (0 if w is None else 0.2 * w[k, 0])
        out.append(Trajectory(np.arange(T) * 0.05, y + 1e-3 * rng.standard_normal(y.shape), u, w))
    return out


def _files(tmp_path, trajs):
    return [dist.save_trajectory(tmp_path / f"traj{i:02d}.npz", t) for i, t in enumerate(trajs)]


def _same(a, b, attrs, tr, **kw):
    """One-step predictions from 40 measured states agree to 1e-10 of the output range; the coefficients
    to the accuracy their normal equations allow (summation order differs, cond(G) ~ 1e6-1e8)."""
    d = a.n_delays
    pa, pb = [], []
    for k in range(d + 5, d + 45):
        hist = (tr.y[k - d:k], tr.u[k - d:k]) if d else None
        pa.append(a.simulate(tr.y[k], tr.u[k:k + 1], history=hist, **kw)[1])
        pb.append(b.simulate(tr.y[k], tr.u[k:k + 1], history=hist, **kw)[1])
    span = np.ptp(tr.y, axis=0).max()
    np.testing.assert_allclose(pa, pb, rtol=0, atol=1e-10 * span)
    for name in attrs:
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_allclose(x, y, rtol=1e-7, atol=1e-7 * max(1.0, np.abs(y).max()), err_msg=name)


@pytest.mark.parametrize("make, attrs", [
    (lambda: sk.LinearKoopman(sk.Monomials(2), n_delays=1), ("A_", "B_", "C_")),
    (lambda: sk.BilinearKoopman(sk.Monomials(2), n_delays=1, projection=True), ("A_", "B_", "H_", "P_")),
    (lambda: sk.NonlinearKoopman(sk.Monomials(2)), ("W_",)),
    (lambda: sk.LinearKoopman(sk.Monomials(2), lam=0.5), ("A_", "B_")),
])
def test_sharded_fit_in_process_equals_the_single_fit(tmp_path, make, attrs):
    trajs = _trajs()
    ref = make().fit(trajs)
    got = dist.fit(_files(tmp_path, trajs), make(), None, n_batches=3)
    _same(got, ref, attrs, trajs[0])
    assert got.n_snapshots_ == ref.n_snapshots_ and got.rank_ == ref.rank_
    np.testing.assert_array_equal(got.y_range_, ref.y_range_)
    np.testing.assert_array_equal(got.u_range_, ref.u_range_)
    np.testing.assert_allclose(got.lift_.center, ref.lift_.center, rtol=0, atol=0)


def test_load_aware_fit_through_files(tmp_path):
    from softkoop.loads import LoadedLinearKoopman
    trajs = _trajs(loads=True)
    ref = LoadedLinearKoopman(sk.Monomials(2), n_delays=1).fit(trajs)
    got = dist.fit(_files(tmp_path, trajs), LoadedLinearKoopman(sk.Monomials(2), n_delays=1), None)
    arrays = [a for a in ref._array_attrs if isinstance(getattr(ref, a, None), np.ndarray)]
    assert arrays
    _same(got, ref, arrays, trajs[2], w=trajs[2].w[0])


def test_fit_on_a_local_cluster_equals_the_single_fit(tmp_path):
    dd = pytest.importorskip("dask.distributed")
    trajs = _trajs(n_traj=6)
    files = _files(tmp_path, trajs)
    ref = sk.BilinearKoopman(sk.Monomials(2), n_delays=1).fit(trajs)
    with dd.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            dd.Client(cluster) as client:
        got = dist.fit(files, sk.BilinearKoopman(sk.Monomials(2), n_delays=1), client)
        # a sweep through the same client, in grid order
        out = dist.map_sweep(client, _sweep_point, [1.0, 10.0, 100.0], files=[str(f) for f in files])
    _same(got, ref, ("A_", "B_", "H_"), trajs[1])
    assert [lam for lam, _ in out] == [1.0, 10.0, 100.0]
    zeros = [z for _, z in out]
    assert zeros == [_sweep_point(lam, files=[str(f) for f in files])[1] for lam in (1.0, 10.0, 100.0)]
    assert zeros[0] < zeros[2]


def _sweep_point(lam, files):
    trajs = [t for f in files for t in dist.load_trajectories(f)]
    m = sk.LinearKoopman(sk.Monomials(2), n_delays=1, lam=lam).fit(trajs)
    return lam, int(np.sum(m.A_ == 0))


def test_threads_of_one_process_read_npz_files_one_at_a_time(tmp_path, monkeypatch):
    """numpy parses .npy headers with ast.literal_eval, which CPython 3.11 cannot run in two threads at
    once (SystemError "AST constructor recursion depth mismatch", gh-106905; it failed the cluster test
    above once in 8 suite runs under load, with LocalCluster(processes=False)). load_trajectories holds
    a lock while it reads: 8 threads never read concurrently, and each gets its trajectory."""
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    files = _files(tmp_path, _trajs(n_traj=8, T=20))
    inside, peak, lock = [0], [0], threading.Lock()
    real_load = np.load

    def slow_load(*args, **kwargs):
        with lock:
            inside[0] += 1
            peak[0] = max(peak[0], inside[0])
        time.sleep(0.02)                  # a thread switch while a file is open
        with lock:
            inside[0] -= 1
        return real_load(*args, **kwargs)

    monkeypatch.setattr(dist.np, "load", slow_load)
    with ThreadPoolExecutor(8) as ex:
        got = list(ex.map(dist.load_trajectories, files))
    assert peak[0] == 1
    assert [len(t) for (t,) in got] == [20] * 8


def test_worker_tasks_survive_pickling(tmp_path, monkeypatch):
    # a process-based cluster ships every task through cloudpickle (the realization hook, a bound method)
    cloudpickle = pytest.importorskip("cloudpickle")

    def runner(client):
        def run(fn, batches, *args):
            return [cloudpickle.loads(cloudpickle.dumps(fn(*cloudpickle.loads(cloudpickle.dumps((b, *args))))))
                    for b in batches]
        return run

    trajs = _trajs()
    monkeypatch.setattr(dist, "_runner", runner)
    got = dist.fit(_files(tmp_path, trajs), sk.BilinearKoopman(sk.Monomials(2), n_delays=1), None)
    _same(got, sk.BilinearKoopman(sk.Monomials(2), n_delays=1).fit(trajs), ("A_", "H_"), trajs[0])


def test_csv_and_npz_round_trip(tmp_path):
    tr = _trajs(n_traj=1, loads=True)[0]
    back = dist.load_trajectories(dist.save_trajectory(tmp_path / "a.npz", tr))[0]
    np.testing.assert_array_equal(back.y, tr.y)
    np.testing.assert_array_equal(back.w, tr.w)
    path = tmp_path / "a.csv"
    np.savetxt(path, np.column_stack([tr.t, tr.y, tr.u, tr.w]), delimiter=",", header="t,y1,y2,u1,u2,w1",
               comments="")
    csv = dist.load_trajectories(path)[0]
    np.testing.assert_allclose(csv.y, tr.y, rtol=1e-15)
    np.testing.assert_allclose(csv.w, tr.w, rtol=1e-15)
    np.savetxt(tmp_path / "bad.csv", np.ones((3, 3)), delimiter=",", header="time,a,b", comments="")
    with pytest.raises(TrajectoryFileError, match=r"bad.csv, row 1, column 'time': expected columns named t, y_<i>"):
        dist.load_trajectories(tmp_path / "bad.csv")


def test_errors_name_the_argument(tmp_path, monkeypatch):
    files = _files(tmp_path, _trajs(n_traj=2))
    with pytest.raises(ValueError, match="reduce: the PCA reduction needs all snapshots"):
        dist.fit(files, sk.LinearKoopman(sk.Monomials(2), reduce=0.99))
    with pytest.raises(FileNotFoundError, match="files: expected existing trajectory files"):
        dist.fit([tmp_path / "nope.npz"], sk.LinearKoopman())
    with pytest.raises(ValueError, match="files: expected at least one"):
        dist.fit([], sk.LinearKoopman())
    with pytest.raises(TypeError, match="model: expected a softkoop Koopman model"):
        dist.fit(files, object())
    with pytest.raises(TypeError, match="client: expected a dask.distributed.Client or None"):
        dist.fit(files, sk.LinearKoopman(), client="localhost:8786")
    slow = _trajs(n_traj=1)[0]
    dist.save_trajectory(tmp_path / "slow.npz", Trajectory(slow.t * 2, slow.y, slow.u))
    with pytest.raises(ValueError, match=r"files: expected one sampling period, received Ts = 0.05 s in \S+traj00.npz "
                                         r"and 0.1 s in \S+slow.npz"):
        dist.fit(files + [tmp_path / "slow.npz"], sk.LinearKoopman(), n_batches=3)
    with pytest.raises(ValueError, match="path: expected a .npz or .csv file name"):
        dist.save_trajectory(tmp_path / "x.txt", slow)
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    with pytest.raises(ImportError, match=r"pip install softkoop\[distributed\]"):
        dist.map_sweep(object(), abs, [1])


def test_a_file_changed_between_the_passes_is_refused_by_name(tmp_path, monkeypatch):
    """Issue 21 item 9: the ranges come from the first pass and the data from the second; a file
    rewritten in between (here: its outputs scaled by 10) was fitted silently."""
    trajs = _trajs(n_traj=3)
    files = _files(tmp_path, trajs)
    real_runner = dist._runner

    def runner(client):
        run = real_runner(client)

        def between(fn, batches, *args):
            if fn is dist._partial_gram:          # after the summary pass, before the accumulation
                tr = trajs[1]
                dist.save_trajectory(files[1], Trajectory(tr.t, 10 * tr.y, tr.u))
            return run(fn, batches, *args)
        return between

    monkeypatch.setattr(dist, "_runner", runner)
    with pytest.raises(TrajectoryFileError, match=r"traj01.npz: the file changed between the two passes"):
        dist.fit(files, sk.LinearKoopman(sk.Monomials(2), n_delays=1), n_batches=2)


def test_reading_errors_name_the_file(tmp_path):
    files = _files(tmp_path, _trajs(n_traj=2))
    data = files[1].read_bytes()
    files[1].write_bytes(data[:len(data) // 2])                     # truncated .npz
    with pytest.raises(TrajectoryFileError, match=r"traj01.npz: expected a readable .npz archive, received "
                                                  r"BadZipFile"):
        dist.fit(files, sk.LinearKoopman(sk.Monomials(2)))
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"SQLite format 3\x00" + b"\x07" * 300)       # a corrupt database
    with pytest.raises(TrajectoryFileError, match=r"bad.sqlite: expected a softkoop hardware recording \(SQLite\), "
                                                  r"received DatabaseError"):
        dist.fit([files[0], bad], sk.LinearKoopman(sk.Monomials(2)))
    csv = tmp_path / "bad.csv"
    csv.write_text("t,y_0,u_0\n0,1,2\n0.1,x,2\n")
    with pytest.raises(TrajectoryFileError, match=r"bad.csv, row 3, column 'y_0': expected a number, received 'x'"):
        dist.fit([files[0], csv], sk.LinearKoopman(sk.Monomials(2)))
