"""EDMD fit time and peak memory against the bare BLAS work of the same fit, measured in the same run.

Cases (issue "Foundation" section 8, issue 15 section 3):
  (a) 12,000 pairs, 6 outputs, 3 inputs, degree-3 bilinear (336 lifts)
  (b) 325,000 pairs of a 27-variable delayed snapshot (9 outputs, 9 inputs, 1 delay), degree-2 linear (406 + 9)
  (c) the same data, degree-2 bilinear (4,060 lifts)

Rows per case, every one in a fresh subprocess:
  softkoop   the fit (``LinearKoopman``/``BilinearKoopman(...).fit(trajectories)``): lifting, accumulation,
             solve, model assembly;
  blas       the bare BLAS work over the same chunks: ``dsyrk`` (``G += Phi^T Phi``) and ``Phi^T Y`` per
             chunk of the same regressor, timed alone (the lifting that makes the chunks is not timed), in
             both memory layouts of a chunk (samples as rows; ``Phi^T`` in C order, as the fit writes it),
             alternating chunk by chunk; the faster layout's time is the baseline;
             the fit's ratio to it is the number issue 15 asks for (target <= 1.3x). The same worker
             also times one lift ``g(x)`` of every state on its own ("lift"): work any fit must add to
             the BLAS passes, and which on 2 cores cannot hide behind a ``dsyrk`` that uses both;
  lstsq      ``numpy.linalg.lstsq`` on the dense regressor (a, b; for c it would need 10.6 GB);
  pykoopman  ``pykoopman.Koopman(Polynomial(2), EDMDc())`` (case b), in benchmarks/.venv-pykoopman;
  pykoop     ``pykoop.KoopmanPipeline(SplitPipeline(PolynomialLiftingFn(2)), Edmd())`` (case b), in
             benchmarks/.venv-pykoop.
"blas" and "softkoop" run alternately ``--repeats`` times (default 3 for cases a and b, 1 for c) and
the fastest run of each is kept, so that both see the same machine load. The peers get the same snapshot pairs through .npy files and report time, peak memory and their one-step
predictions of the outputs on 2,000 held-out pairs; "agree" is the largest difference from softkoop's,
relative to the output range. Peak memory is the growth of the peak resident set size over the process's
size once its data exist.

Usage: ``python benchmarks/bench_fit.py [--scale F] [--cases a,b,c] [--no-peers] [--no-lstsq]`` (``--quick``: scale 0.1).
Writes results/bench_fit.json.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import rss_mb, run_worker, write_bench_json

HERE = Path(__file__).resolve().parent
CASES = {
    "a": dict(n=6, m=3, d=0, pairs=12_000, degree=3, kind="bilinear"),
    "b": dict(n=9, m=9, d=1, pairs=325_000, degree=2, kind="linear"),
    "c": dict(n=9, m=9, d=1, pairs=325_000, degree=2, kind="bilinear"),
}
PEERS = {"pykoopman": HERE / ".venv-pykoopman", "pykoop": HERE / ".venv-pykoop"}
N_TEST = 2000


def _data(n, m, d, pairs, seed=0):
    import numpy as np

    from softkoop.data.trajectory import Trajectory

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= 0.9 / max(abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, m)) * 0.3
    n_traj = -(-pairs // 5_000)
    per = -(-pairs // n_traj) + d + 1
    trajs = []
    for _ in range(n_traj):
        u = rng.uniform(-1, 1, (per, m))
        y = np.zeros((per, n))
        for k in range(per - 1):
            y[k + 1] = A @ y[k] + B @ u[k] + 0.05 * np.tanh(y[k]) * u[k, 0]
        trajs.append(Trajectory(np.arange(per) * 0.01, y + 1e-3 * rng.normal(size=y.shape), u))
    return trajs


def _case(case: str, scale: float) -> dict:
    c = dict(CASES[case])
    c["pairs"] = max(2_000, int(c["pairs"] * scale))
    return c


def _test_pairs(c: dict):
    from softkoop.data.snapshots import snapshot_pairs

    return snapshot_pairs(_data(c["n"], c["m"], c["d"], N_TEST, seed=1), c["d"])


def _one_step(model, P):
    """Our one-step prediction of the outputs from each test pair."""
    import numpy as np

    Z = model.lift_(P.x)
    Zn = Z @ model.A_.T + P.u @ model.B_.T
    if hasattr(model, "H_"):
        Zn += np.einsum("kj,jil,kl->ki", P.u, model.H_, Z)
    return Zn[:, :model.n_outputs_]


def worker(case: str, method: str, scale: float, tmp: str) -> dict:
    import numpy as np

    import softkoop as sk
    from softkoop.data.snapshots import snapshot_pairs
    from softkoop.koopman.lifting import chunk_rows

    c = _case(case, scale)
    trajs = _data(c["n"], c["m"], c["d"], c["pairs"])
    cls = sk.BilinearKoopman if c["kind"] == "bilinear" else sk.LinearKoopman
    base = rss_mb()
    out = {"case": case, "method": method, "pairs": sum(len(t) - c["d"] - 1 for t in trajs)}
    if method == "softkoop":
        t0 = time.perf_counter()
        model = cls(sk.Monomials(c["degree"]), n_delays=c["d"]).fit(trajs)
        out.update(time_s=time.perf_counter() - t0, peak_mb=rss_mb() - base, n_lift=model.n_basis_)
        if tmp:
            np.save(Path(tmp) / f"pred_{case}_softkoop.npy", _one_step(model, _test_pairs(c)))
        return out
    if method == "blas":
        from scipy.linalg import blas

        # the regressor and target of the fit, chunk by chunk; only the BLAS calls are timed
        model = cls(sk.Monomials(c["degree"]), n_delays=c["d"])
        P = snapshot_pairs(trajs, c["d"])
        x = P.x
        lo, hi = x.min(0), x.max(0)
        g = sk.Monomials(c["degree"]).bind(x.shape[1], None, (hi + lo) / 2, np.where(hi > lo, (hi - lo) / 2, 1.0))

        def regressor(x, u):
            G = g(x)
            if c["kind"] == "bilinear":
                return np.hstack([G, u] + [G * u[:, [j]] for j in range(c["m"])])
            return np.hstack([G, u])

        nf = g.n_features * (c["m"] + 1) + c["m"] if c["kind"] == "bilinear" else g.n_features + c["m"]
        chunk = model.chunk_size or chunk_rows(nf)
        # both memory layouts of the chunk, alternating chunk by chunk (same load): sample-major (rows are
        # samples, C order) and feature-major (Phi^T in C order, as the fit writes it); the faster is "bare"
        Gm = [np.zeros((nf, nf), order="F") for _ in range(2)]
        R = [np.zeros((nf, g.n_features)) for _ in range(2)]
        t_syrk, t_gemm, t_lift = [0.0, 0.0], [0.0, 0.0], 0.0
        for s in range(0, len(P), chunk):
            t0 = time.perf_counter()
            g(P.x[s:s + chunk])                # one lift of each state: the least lifting a fit does
            t_lift += time.perf_counter() - t0
            Phi, Y = regressor(P.x[s:s + chunk], P.u[s:s + chunk]), g(P.x_next[s:s + chunk])
            Phit, Yt = np.ascontiguousarray(Phi.T), np.ascontiguousarray(Y.T)
            for i, (a, trans, left, right) in enumerate([(Phi.T, 0, Phi.T, Y), (Phit.T, 1, Phit, Yt.T)]):
                t0 = time.perf_counter()
                blas.dsyrk(1.0, a, beta=1.0, c=Gm[i], trans=trans, overwrite_c=1)
                t1 = time.perf_counter()
                R[i] += left @ right
                t2 = time.perf_counter()
                t_syrk[i] += t1 - t0
                t_gemm[i] += t2 - t1
        tot = [t_syrk[i] + t_gemm[i] for i in range(2)]
        i = int(np.argmin(tot))
        out.update(time_s=tot[i], syrk_s=t_syrk[i], gemm_s=t_gemm[i], lift_s=t_lift, layout=("sample", "feature")[i],
                   sample_major_s=tot[0], feature_major_s=tot[1], peak_mb=rss_mb() - base, n_lift=nf)
        return out
    if method == "lstsq":
        P = snapshot_pairs(trajs, c["d"])
        t0 = time.perf_counter()
        g = sk.Monomials(c["degree"]).bind(P.x.shape[1])
        G, Gn = g(P.x), g(P.x_next)
        if c["kind"] == "bilinear":
            Phi = np.hstack([G, P.u] + [G * P.u[:, [j]] for j in range(c["m"])])
        else:
            Phi = np.hstack([G, P.u])
        np.linalg.lstsq(Phi, Gn, rcond=None)
        out.update(time_s=time.perf_counter() - t0, peak_mb=rss_mb() - base, n_lift=Phi.shape[1])
        return out
    raise ValueError(f"method: expected softkoop, blas or lstsq, received {method!r}")


def _export_pairs(case: str, scale: float, tmp: str) -> None:
    """The snapshot pairs (and the test pairs) as .npy files for the peers' environments."""
    import numpy as np

    from softkoop.data.snapshots import snapshot_pairs

    c = _case(case, scale)
    trajs = _data(c["n"], c["m"], c["d"], c["pairs"])
    P, T = snapshot_pairs(trajs, c["d"]), _test_pairs(c)
    ep = np.concatenate([np.full(len(t) - c["d"] - 1, i) for i, t in enumerate(trajs)])   # trajectory of each pair
    for name, arr in dict(x=P.x, u=P.u, xn=P.x_next, tx=T.x, tu=T.u, ep=ep).items():
        np.save(Path(tmp) / f"{case}_{name}.npy", arr)


def _run_peer(peer: str, case: str, tmp: str) -> dict:
    py = PEERS[peer] / "bin" / "python"
    if not py.exists():
        return {"error": f"{PEERS[peer].name} missing (make bench creates it)"}
    out = subprocess.run([str(py), str(HERE / "peers.py"), peer, case, tmp, str(CASES[case]["n"]),
                          str(CASES[case]["degree"])], capture_output=True, text=True)
    if out.returncode != 0:
        return {"error": (out.stderr.strip().splitlines() or [f"exit {out.returncode}"])[-1]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="scale 0.1")
    ap.add_argument("--scale", type=float, default=None, help="fraction of each case's pairs (default 1)")
    ap.add_argument("--cases", default="a,b,c")
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--no-lstsq", action="store_true", help="skip numpy lstsq (minutes at full size)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="alternating blas/softkoop runs per case a and b (case c runs once)")
    ap.add_argument("--worker", nargs=4, metavar=("CASE", "METHOD", "SCALE", "TMP"))
    args = ap.parse_args()
    if args.worker:
        case, method, scale, tmp = args.worker
        print(json.dumps(worker(case, method, float(scale), tmp if tmp != "-" else "")))
        return
    import numpy as np

    scale = args.scale if args.scale is not None else (0.1 if args.quick else 1.0)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    rows = []
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            repeats = 1 if case == "c" else max(1, args.repeats)
            best: dict[str, dict] = {}
            for method in ["blas", "softkoop"] * repeats:
                load = os.getloadavg()[0]
                r = {"case": case, "method": method, "load": load,
                     **run_worker(__file__, [case, method, str(scale), tmp])}
                old = best.get(method)
                if old is None or ("error" not in r and ("error" in old or r["time_s"] < old["time_s"])):
                    best[method] = r
                print(f"  ran {case}/{method}", file=sys.stderr, flush=True)
            rows += [best["blas"], best["softkoop"]]
            if case != "c" and not args.no_lstsq:
                load = os.getloadavg()[0]
                rows.append({"case": case, "method": "lstsq", "load": load,
                             **run_worker(__file__, [case, "lstsq", str(scale), tmp])})
                print(f"  ran {case}/lstsq", file=sys.stderr, flush=True)
            if case == "b" and not args.no_peers:
                _export_pairs(case, scale, tmp)
                ours = np.load(Path(tmp) / f"pred_{case}_softkoop.npy")
                span = np.ptp(np.load(Path(tmp) / f"{case}_xn.npy")[:, :CASES[case]["n"]], axis=0).max()
                for peer in PEERS:
                    load = os.getloadavg()[0]
                    r = _run_peer(peer, case, tmp)
                    if "error" not in r:
                        theirs = np.load(Path(tmp) / f"pred_{case}_{peer}.npy")
                        r["agree"] = float(np.abs(theirs - ours).max() / span)
                    rows.append({"case": case, "method": peer, "load": load, **r})
                    print(f"  ran {case}/{peer}", file=sys.stderr, flush=True)
    from _common import cpu_model

    print(f"# EDMD fit benchmark, scale {scale:g} of the pairs, on {cpu_model()} ({os.cpu_count()} cores); "
          f"load average {load0:.1f} before, {os.getloadavg()[0]:.1f} after")
    print(f"{'case':<5}{'method':<11}{'pairs':>9}{'lifts':>7}{'time [s]':>10}{'peak [MB]':>11}{'vs BLAS':>9}"
          f"{'agree':>10}{'load':>6}")
    blas_t = {r["case"]: r["time_s"] for r in rows if r["method"] == "blas" and "error" not in r}
    lift_t = {r["case"]: r["lift_s"] for r in rows if r["method"] == "blas" and "error" not in r}
    json_rows = []
    for r in rows:
        if "error" in r:
            print(f"{r['case']:<5}{r['method']:<11} failed: {r['error']}")
            continue
        ratio = r["time_s"] / blas_t[r["case"]] if r["case"] in blas_t and r["method"] != "blas" else None
        extra = (f" ({r['layout']}-major, the faster layout: dsyrk {r['syrk_s']:.2f} + Phi^T Y {r['gemm_s']:.2f}; "
                 f"sample-major {r['sample_major_s']:.2f}, feature-major {r['feature_major_s']:.2f}; one lift of every state alone "
                 f"{r['lift_s']:.2f} s = {r['lift_s'] / r['time_s']:.2f}x the BLAS time)" if r["method"] == "blas" else "")
        rs = f"{ratio:.2f}x" if ratio else ""
        ag = f"{r['agree']:.1e}" if "agree" in r else ""
        print(f"{r['case']:<5}{r['method']:<11}{r['pairs']:>9,}{r.get('n_lift') or 0:>7}{r['time_s']:>10.2f}"
              f"{r['peak_mb']:>11.0f}{rs:>9}{ag:>10}{r['load']:>6.1f}{extra}")
        if r["method"] != "blas":
            size = f"{r['pairs']:,} pairs" + (f" x {r['n_lift']} lifts" if r.get("n_lift") else "")
            json_rows.append({"case": f"{r['case']}/{r['method']} ({size})",
                              "ours_s": r["time_s"], "baseline_s": blas_t.get(r["case"]),
                              "baseline_name": "bare dsyrk + Phi^T Y (same run)", "ratio": ratio,
                              "peak_mb": r["peak_mb"], "load_avg": r["load"], "agree": r.get("agree"),
                              "lift_alone_s": lift_t.get(r["case"])})
    if "c" in cases:
        print("c    lstsq      not run: the dense regressor alone would need "
              f"{_case('c', scale)['pairs'] * 4069 * 8 / 1e9:.1f} GB")
    print("wrote", write_bench_json("fit", json_rows))


if __name__ == "__main__":
    main()
