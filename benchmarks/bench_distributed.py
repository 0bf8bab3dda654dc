"""Scale-out of a fit on Dask (issue 15 section 4): case b of bench_fit.py (9 outputs, 9 inputs, 1 delay,
degree-2 linear lift, 415 regressors) with ``--factor`` times its 325,000 pairs, stored as one ``.npz``
file per 5,000-sample trajectory, fitted

  single     in one process: read every file, ``LinearKoopman(...).fit(trajectories)``;
  dask-1     ``softkoop.koopman.distributed.fit`` on a ``LocalCluster`` of 1 worker process;
  dask-2     the same with 2 worker processes (1 thread each, BLAS threads as the machine sets them).

Wall time includes reading the files (and, for Dask, the two passes and the merge; the cluster start-up
is reported apart). Peak memory: the single process's peak RSS growth; for Dask, each worker's peak RSS
(its whole process), which should not grow with the number of files. ``--scale`` runs a fraction of the
data (default 1: all 3.25 M pairs, 650 files); half the size is run first (single and dask-2), so that
the two dask-2 rows show whether worker memory stays flat as the data doubles.

Usage: ``python benchmarks/bench_distributed.py [--factor 10] [--scale 1]``. Writes
results/bench_distributed.json.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from _common import cpu_model, rss_mb, run_worker, write_bench_json

PER_FILE = 5_000


def _write_files(tmp: Path, pairs: int) -> list[str]:
    from bench_fit import CASES, _data

    from softkoop.koopman.distributed import save_trajectory

    c = CASES["b"]
    files, done, seed = [], 0, 0
    while done < pairs:
        n = min(PER_FILE * 10, pairs - done)          # generate ten files' worth at a time
        for tr in _data(c["n"], c["m"], c["d"], n, seed=seed):
            files.append(str(save_trajectory(tmp / f"traj{len(files):05d}.npz", tr)))
        done += n
        seed += 1
    return files


def worker(method: str, tmp: str) -> dict:
    import softkoop as sk
    from softkoop.koopman import distributed as dist

    files = sorted(str(p) for p in Path(tmp).glob("traj*.npz"))
    model = sk.LinearKoopman(sk.Monomials(2), n_delays=1)
    if method == "single":
        base = rss_mb()
        t0 = time.perf_counter()
        trajs = [t for f in files for t in dist.load_trajectories(f)]
        model.fit(trajs)
        return {"time_s": time.perf_counter() - t0, "peak_mb": rss_mb() - base, "pairs": model.n_snapshots_}
    from dask.distributed import Client, LocalCluster

    n = int(method.split("-")[1])
    t0 = time.perf_counter()
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        t_up = time.perf_counter() - t0
        client.run(lambda: __import__("softkoop.koopman.distributed"))    # imports are start-up too
        t_up = time.perf_counter() - t0
        t1 = time.perf_counter()
        dist.fit(files, model, client)
        dt = time.perf_counter() - t1
        peaks = client.run(lambda: __import__("resource").getrusage(0).ru_maxrss / 1024.0)
    return {"time_s": dt, "startup_s": t_up, "worker_peak_mb": sorted(peaks.values()), "peak_mb": max(peaks.values()),
            "pairs": model.n_snapshots_}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--factor", type=float, default=10.0, help="multiple of case b's 325,000 pairs")
    ap.add_argument("--scale", type=float, default=1.0, help="fraction of factor x 325,000 pairs to run")
    ap.add_argument("--worker", nargs=2, metavar=("METHOD", "TMP"))
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(*args.worker)))
        return
    pairs = int(325_000 * args.factor * args.scale)
    rows = []
    for size, methods in ((pairs // 2, ("single", "dask-2")), (pairs, ("single", "dask-1", "dask-2"))):
        with tempfile.TemporaryDirectory() as tmp:
            files = _write_files(Path(tmp), size)
            for m in methods:
                load = os.getloadavg()[0]
                rows.append({"method": m, "size": size, "files": len(files), "load": load,
                             **run_worker(__file__, [m, tmp])})
                print(f"  ran {m} at {size:,} pairs", file=sys.stderr, flush=True)
    print(f"# Distributed fit (case b lift, 415 regressors) on {cpu_model()} ({os.cpu_count()} cores)")
    print(f"{'method':<8}{'pairs':>10}{'files':>6}{'time [s]':>10}{'vs single':>10}{'peak [MB]':>11}"
          f"{'start-up [s]':>13}{'load':>6}  per-worker peak [MB]")
    single = {r["size"]: r["time_s"] for r in rows if r["method"] == "single" and "error" not in r}
    out = []
    for r in rows:
        if "error" in r:
            print(f"{r['method']:<8}{r['size']:>10,} failed: {r['error']}")
            continue
        ratio = r["time_s"] / single[r["size"]] if r["method"] != "single" and r["size"] in single else None
        rs = f"{ratio:.2f}x" if ratio else ""
        up = f"{r['startup_s']:.1f}" if "startup_s" in r else ""
        print(f"{r['method']:<8}{r['pairs']:>10,}{r['files']:>6}{r['time_s']:>10.2f}{rs:>10}{r['peak_mb']:>11.0f}"
              f"{up:>13}{r['load']:>6.1f}  {' '.join(f'{p:.0f}' for p in r.get('worker_peak_mb', []))}")
        if r["method"] != "single":
            out.append({"case": f"{r['method']} ({r['pairs']:,} pairs, {r['files']} files)", "ours_s": r["time_s"],
                        "baseline_s": single.get(r["size"]), "baseline_name": "single process (same run)",
                        "ratio": ratio, "peak_mb": r["peak_mb"], "load_avg": r["load"],
                        "worker_peak_mb": r.get("worker_peak_mb")})
    print("wrote", write_bench_json("distributed", out))


if __name__ == "__main__":
    main()
