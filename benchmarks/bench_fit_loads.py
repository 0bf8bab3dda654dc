"""Load-aware EDMD at the size of thesis Ch. 5.3: 325,732 snapshot pairs of a 27-variable delayed
snapshot (9 outputs, 9 inputs, 1 delay), one load (payload), lift (5.24) of 231 functions:
g = 27 identity + 84 SVD-chosen degree-2 terms (N = 111), gamma = [g; g w] (222), plus u (9).

Rows, every one in a fresh subprocess:
  softkoop  :class:`softkoop.loads.LoadedLinearKoopman` ``.fit_pairs``: lifting, accumulation, solve,
            model assembly (also on one tenth of the pairs: its memory does not grow with the pairs);
  blas      the bare BLAS work of the same regression: ``dsyrk`` (``G += Phi^T Phi``) and ``Phi^T Y``
            over chunks of the full regressor, only these calls timed (the fit's ratio to it is the
            number issue 15 asks for, target <= 1.3x); its column "lift" is the untimed time it spent
            building those chunks (g(x), g(x_next), load_lift, hstack);
  lift      lifting every state once, g(x) of all pairs (the least lifting any fit must do, which the
            blas row leaves out): the split of the fit's time into lifting and the rest;
  lstsq     ``numpy.linalg.lstsq`` on the same regressor built densely (not with ``--no-lstsq``).
Peak memory is the growth of the peak resident set size once the snapshot pairs exist. The SVD basis
selection (3.56-3.58) is done once, outside the timing, on every 10th pair.

Usage: ``python benchmarks/bench_fit_loads.py [--quick] [--no-lstsq] [--blas-threads N]`` (quick: one
tenth of the pairs; ``--blas-threads``: OPENBLAS_NUM_THREADS for every worker).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

from _common import rss_mb, run_worker, write_bench_json

PAIRS, N_OUT, N_IN, DELAYS, RANK = 325_732, 9, 9, 1, 84
PAYLOADS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)


def _data(pairs: int, seed: int = 0):
    """Trajectories of a stable system whose dynamics depend on the payload w (kg)."""
    import numpy as np

    from softkoop.data.trajectory import Trajectory

    rng = np.random.default_rng(seed)
    n, m = N_OUT, N_IN
    A = rng.normal(size=(n, n))
    A *= 0.9 / max(abs(np.linalg.eigvals(A)))
    A1 = 0.3 * rng.normal(size=(n, n)) / n
    B = rng.normal(size=(n, m)) * 0.3
    c = rng.normal(size=n)
    n_traj = 49
    q = pairs // n_traj
    trajs = []
    for i in range(n_traj):
        per = (q if i < n_traj - 1 else pairs - q * (n_traj - 1)) + DELAYS + 1   # exactly `pairs` in all
        w = PAYLOADS[i % len(PAYLOADS)]
        u = rng.uniform(0, 1, (per, m))
        y = np.zeros((per, n))
        for k in range(per - 1):
            y[k + 1] = (A + w * A1) @ y[k] + B @ u[k] - w * c + 0.05 * np.tanh(y[k]) * u[k, 0]
        trajs.append(Trajectory(np.arange(per) * 0.083, y + 1e-3 * rng.normal(size=y.shape), u,
                                np.full((per, 1), w)))
    return trajs


def _lift(trajs):
    import numpy as np

    import softkoop as sk
    from softkoop.data.snapshots import snapshot_pairs

    x = snapshot_pairs(trajs, DELAYS).x
    c, s = (x.max(0) + x.min(0)) / 2, (x.max(0) - x.min(0)) / 2
    base = sk.Monomials(2).bind(x.shape[1], center=c, scale=np.where(s > 0, s, 1.0))
    return sk.koopman.reduction.svd_reduce(base, x[::10], rank=RANK)


def worker(method: str, pairs: int) -> dict:
    import numpy as np

    from softkoop.loads import LoadedLinearKoopman, load_lift
    from softkoop.data.snapshots import snapshot_pairs

    trajs = _data(pairs)
    lift = _lift(trajs)
    P = snapshot_pairs(trajs, DELAYS)      # the data: built before the memory baseline
    base = rss_mb()
    t0 = time.perf_counter()
    if method == "softkoop":
        model = LoadedLinearKoopman(lift, n_delays=DELAYS).fit_pairs(P)
        n_lift, K = model.n_basis_, model.n_snapshots_
    elif method == "blas":
        # the bare BLAS work of the same fit: dsyrk and Phi^T Y over the same chunks, only they are timed
        from scipy.linalg import blas

        from softkoop.koopman.lifting import chunk_rows

        g = lift.bind(P.x.shape[1])
        n_lift = 2 * g.n_features + P.u.shape[1]
        chunk, K = chunk_rows(n_lift), len(P)
        G, R = np.zeros((n_lift, n_lift), order="F"), np.zeros((n_lift, g.n_features))
        t_blas = t_lift = 0.0
        for s in range(0, K, chunk):
            sl = slice(s, s + chunk)
            t1 = time.perf_counter()
            Phi, Y = np.hstack([load_lift(g(P.x[sl]), P.w[sl]), P.u[sl]]), g(P.x_next[sl])
            t2 = time.perf_counter()
            blas.dsyrk(1.0, Phi.T, beta=1.0, c=G, trans=0, overwrite_c=1)
            R += Phi.T @ Y
            t_blas, t_lift = t_blas + time.perf_counter() - t2, t_lift + t2 - t1
        return {"method": method, "time_s": t_blas, "lift_s": t_lift, "peak_mb": rss_mb() - base, "n_lift": n_lift,
                "pairs": K}
    elif method == "lift":
        # every state lifted once, into one reused chunk buffer, as the fit does
        from softkoop.koopman.lifting import chunk_rows
        from softkoop.loads.lifting import _lift_into

        g = lift.bind(P.x.shape[1])
        n_lift, K = 2 * g.n_features + P.u.shape[1], len(P)
        chunk = chunk_rows(n_lift)
        buf = np.empty((chunk, g.n_features))
        for s in range(0, K, chunk):
            _lift_into(g, P.x[s:s + chunk], buf[:min(chunk, K - s)])
    else:
        g = lift.bind(P.x.shape[1])
        Phi = np.hstack([load_lift(g(P.x), P.w), P.u])
        np.linalg.lstsq(Phi, g(P.x_next), rcond=None)
        n_lift, K = Phi.shape[1], len(P)
    return {"method": method, "time_s": time.perf_counter() - t0, "peak_mb": rss_mb() - base,
            "n_lift": n_lift, "pairs": K}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-lstsq", action="store_true", help="skip numpy lstsq on the dense regressor")
    ap.add_argument("--blas-threads", type=int, help="OPENBLAS_NUM_THREADS for every worker (default: unset)")
    ap.add_argument("--worker", nargs=2, metavar=("METHOD", "PAIRS"))
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker[0], int(args.worker[1]))))
        return
    if args.blas_threads:
        os.environ["OPENBLAS_NUM_THREADS"] = os.environ["OMP_NUM_THREADS"] = str(args.blas_threads)
    full = PAIRS // 10 if args.quick else PAIRS
    runs = [("softkoop", full // 10), ("blas", full), ("lift", full), ("softkoop", full)] + (
        [] if args.no_lstsq else [("lstsq", full)])
    rows = []
    load0 = os.getloadavg()[0]   # other work on a shared machine slows every row alike
    for method, pairs in runs:
        load = os.getloadavg()[0]
        rows.append({"method": method, "pairs": pairs, "load": load, **run_worker(__file__, [method, str(pairs)])})
        print(f"  ran {method} at {pairs:,} pairs", file=sys.stderr, flush=True)
    print(f"# Load-aware EDMD (Ch. 5.3 size) on {platform.node()} ({platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores), Python {platform.python_version()}, "
          f"load average {load0:.1f} before the runs and {os.getloadavg()[0]:.1f} after, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print(f"{'method':<10}{'pairs':>9}{'lifts':>7}{'time [s]':>10}{'lift [s]':>10}{'peak [MB]':>11}{'vs lstsq':>10}"
          f"{'vs BLAS':>9}{'load':>6}")
    ref = next((r for r in rows if r.get("method") == "lstsq" and "error" not in r), None)
    bare = next((r for r in rows if r.get("method") == "blas" and "error" not in r), None)
    once = next((r for r in rows if r.get("method") == "lift" and "error" not in r), None)
    out = []
    for r in rows:
        if "error" in r:
            print(f"{r['method']:<10}{r['pairs']:>9,} failed: {r['error']}")
            continue
        same = r["method"] == "softkoop" and ref and r["pairs"] == ref["pairs"]
        ratio = f"{r['time_s'] / ref['time_s']:.2f}x" if same else ""
        vs = r["time_s"] / bare["time_s"] if bare and r["method"] != "blas" and r["pairs"] == bare["pairs"] else None
        vs_s = f"{vs:.2f}x" if vs else ""
        lift_s = f"{r['lift_s']:.2f}" if "lift_s" in r else ""
        print(f"{r['method']:<10}{r['pairs']:>9,}{r['n_lift']:>7}{r['time_s']:>10.2f}{lift_s:>10}{r['peak_mb']:>11.0f}"
              f"{ratio:>10}{vs_s:>9}{r['load']:>6.1f}")
        if r["method"] in ("softkoop", "lstsq"):
            out.append({"case": f"load-aware {r['method']} ({r['pairs']:,} pairs x {r['n_lift']} lifts)",
                        "ours_s": r["time_s"], "baseline_s": bare["time_s"] if vs else None,
                        "baseline_name": "bare dsyrk + Phi^T Y (same run)" if vs else None, "ratio": vs,
                        "peak_mb": r["peak_mb"], "load_avg": r["load"]})
            if vs and r["method"] == "softkoop":   # the split: lifting (not in the baseline) and BLAS
                out[-1].update(lift_once_s=once["time_s"] if once and once["pairs"] == r["pairs"] else None,
                               bare_lift_s=bare["lift_s"])
    print("wrote", write_bench_json("fit_loads", out))


if __name__ == "__main__":
    main()
