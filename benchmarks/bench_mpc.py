"""Per-step time of the softkoop.mpc controllers, each beside its bare solver on the same problems.

Cases (random stable models, seeded, unless stated):

* K-MPC, N=36, m=3, Nh=24, box bounds (the soft-arm size of thesis Sec. 4.3);
* K-MPC, N=231, m=9, Nh=12, box bounds (the payload size of Ch. 5);
* K-BMPC, N=84, m=3, Nh=10 (the 3-link arm's rho = 3 bilinear size) and N=36, m=3, Nh=24;
* a KL-MPC load change at N=231, m=9, Nh=12: rebuilding the controller vs ``set_model``;
* K-NMPC on the Ch. 4.2 fast-mode model (3-link arm, 8 trials x 10 s, rho = 3 nonlinear Koopman,
  220 basis functions, Nh=10), in closed loop with the arm on the block-M task, with and without
  ``u_bounds=arm.u_bounds``: ``solver="rti"`` and the default ``sqpmethod`` (bounded sqpmethod, which
  takes minutes, only without ``--quick``); wall and CPU time per step (the CPU time leaves out
  the time the process waited for a core on a loaded machine);
* do-mpc (the alternative a user would pick) on the first K-MPC problem.

"bare" replays the exact QP data each K-MPC/K-BMPC step produced (recorded during the run) through a
fresh ``daqp.Model``: ``update + solve`` with the same arguments the controller's DaqpQP passed.
"softkoop" is the wall time of the whole ``step`` call (validation, lifting, QP data, solve,
result); controller and bare runs alternate three times and the lowest median of each is kept.

Run: ``.venv/bin/python benchmarks/bench_mpc.py [--quick]`` (do-mpc from
benchmarks/requirements.txt). Writes results/bench_mpc.json (``benchmarks/_common.write_bench_json``).
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time
import warnings

import daqp
import numpy as np

from _common import write_bench_json
from softkoop.mpc import KBMPC, KMPC, KNMPC, MPCWeights


def cpu_name() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return platform.processor() or "unknown CPU"


def stable_system(N, m, n_out, seed):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((N, N)) / np.sqrt(N)
    A *= 0.98 / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((N, m)) / np.sqrt(N)
    C = np.eye(n_out, N)
    return A, B, C, rng


def reference(T, n_ref, seed):
    t = np.arange(T)[:, None]
    phase = np.random.default_rng(seed).uniform(0, 2 * np.pi, n_ref)
    return 0.5 * np.sin(2 * np.pi * t / 120 + phase)


class Recorder:
    """Wraps a controller's DaqpQP to record what each solve hands to ``daqp.Model``: H (or None),
    f, and the bounds only when DaqpQP passes them on (a different array object than the last call's,
    see :meth:`softkoop.mpc.condensed.DaqpQP.solve`). Used on an untimed run only
    (:func:`recorded_and_timed`)."""

    def __init__(self, solver):
        self.solver, self.calls = solver, []
        self._solve = solver.solve
        self._last = (None, None)
        solver.solve = self

    def __call__(self, H, f, A, bu, bl):
        fresh = self.solver.needs_setup or not (bu is self._last[0] and bl is self._last[1])
        self._last = (bu, bl)
        self.calls.append((None if H is None else H.copy(), f.copy(), A,
                           bu.copy() if fresh and bu.size else None, bl.copy() if fresh and bu.size else None))
        return self._solve(H, f, A, bu, bl)


def bare_daqp(calls):
    """Per-call time of daqp.Model on recorded calls (setup once, then update + solve): the limit a
    wrapper around DAQP can reach on the same QP data."""
    times, model = [], None
    H0 = next(c[0] for c in calls if c[0] is not None)
    bu0 = next(c[3] for c in calls if c[3] is not None)
    bl0 = next(c[4] for c in calls if c[4] is not None)
    for H, f, A, bu, bl in calls:
        t0 = time.perf_counter()
        if model is None:
            model = daqp.Model()
            model.setup(H0 if H is None else H, f, A, bu0 if bu is None else bu, bl0 if bl is None else bl)
        elif bu is not None:
            model.update(H=H, f=f, bupper=bu, blower=bl)
        else:
            model.update(H=H, f=f)
        model.solve()
        times.append(time.perf_counter() - t0)
    return np.array(times)


def run_linear(ctl, A, B, ref, z0, steps, bilinear_H=None, log=None):
    """Closed loop on the model itself; returns the wall time of each ``ctl.step`` call (and appends
    each step's ``(z, window)`` to ``log`` if given)."""
    z, times = z0.copy(), []
    Nh = ctl.horizon
    for k in range(steps):
        win = ref[np.minimum(np.arange(k + 1, k + 1 + Nh), len(ref) - 1)]
        if log is not None:
            log.append((z.copy(), win))
        t0 = time.perf_counter()
        res = ctl.step(z, win)
        times.append(time.perf_counter() - t0)
        z_next = A @ z + B @ res.u
        if bilinear_H is not None:
            z_next += np.einsum("j,jik,k->i", res.u, bilinear_H, z)
        z = z_next
    return np.array(times)


def recorded_and_timed(build, A, B, ref, z0, steps, bilinear_H=None):
    """The same closed loop twice, on two controllers from ``build()``: first with a :class:`Recorder`
    on its solver (the DAQP calls for "bare", the states for "floor"), then timed with nothing added
    to the step (the recorder's copies would otherwise count as the controller's time). The loop is
    deterministic; the two runs' states are checked to be equal. Returns ``(times, calls, ctl, log)``."""
    ctl = build()
    rec, log = Recorder(ctl._solver), []
    run_linear(ctl, A, B, ref, z0, steps, bilinear_H=bilinear_H, log=log)
    ctl, log2 = build(), []
    t = run_linear(ctl, A, B, ref, z0, steps, bilinear_H=bilinear_H, log=log2)
    if not all(np.array_equal(a[0], b[0]) for a, b in zip(log, log2)):
        raise RuntimeError("the recorded and the timed closed loops differ; the bare row would not replay them")
    return t, rec.calls, ctl, log


def _floor(log, qp_data, H0, lo, hi, m):
    """Per-step times of ``H, f = qp_data(z, window)`` (``H`` None: keep ``H0``), one finiteness check
    of ``f``, DAQP ``setup`` (first step) or ``update + solve``, the projection of the plan onto the
    box ``[lo, hi]`` and the copy of the first input, over the logged states of a closed loop: no
    argument checks, no result object, one Python call for the problem's own data."""
    import math
    A0 = np.zeros((0, lo.size))
    model, times = None, []
    for z, win in log:
        t0 = time.perf_counter()
        H, f = qp_data(z, win)
        if not math.isfinite(f.dot(f)):
            raise ValueError("non-finite f")
        if model is None:
            model = daqp.Model()
            model.setup(H0 if H is None else H, f, A0, hi, lo)
        else:
            model.update(H=H, f=f)
        x = model.solve()[0]
        np.minimum(x, hi, out=x)
        np.maximum(x, lo, out=x)
        x[:m].copy()
        times.append(time.perf_counter() - t0)
    return np.array(times)


def floor_kmpc(ctl, log):
    """The least a K-MPC step written in Python must do on the same states (see :func:`_floor`): ``f``
    from ``[z0; r]`` (one concatenation, one matrix-vector product) and DAQP with its fixed Hessian.
    The controller's distance to this row is its own overhead; this row's distance to "bare" is work
    any wrapper has to do."""
    Mf = ctl._Mf
    return _floor(log, lambda z, win: (None, Mf @ np.concatenate((z, win.ravel()))), ctl._H,
                  ctl.qp.lo, ctl.qp.hi, ctl.n_inputs)


def floor_kbmpc(ctl, log):
    """The least a K-BMPC step written in Python must do on the same states (see :func:`_floor`): the
    Markov stack of the input matrix relinearized at ``z0`` (4.9) from the precomputed ``S1 B`` and
    ``S1 H_j`` (one matrix-vector product, one add, one gather), then ``f`` and the condensed Hessian
    (two products) for DAQP ``update(H, f)``."""
    p, m = ctl.n_ref, ctl.n_inputs
    SB, SH, idx, Phi, Hu = ctl._SB, ctl._SH, ctl._flat_idx, ctl._Phi, ctl.qp.H_u
    q2, Qbar2 = ctl._q2, ctl._Qbar2
    mk = np.zeros(((ctl.horizon + 1) * p, m))

    def qp_data(z, win):
        np.add(SB, (SH @ z).reshape(SB.shape), out=mk[p:])
        G = mk.ravel().take(idx)
        QG = G * q2 if q2 is not None else Qbar2 @ G
        return QG.T @ G + Hu, QG.T @ (Phi @ z - win.ravel())
    return _floor(log, qp_data, None, ctl.qp.lo, ctl.qp.hi, m)


def stats(t, skip=5):
    t = np.asarray(t)[skip:] * 1e3       # ms; the first steps include setup
    return np.median(t), np.percentile(t, 95)


def _interleaved(run, repeats, floor=None):
    """Median per-step time of the controller and of bare DAQP on the same calls (and of ``floor(ctl,
    log)`` if given), ``repeats`` times alternately (so that all see the same machine load); the
    lowest median of each is kept."""
    ours, bare, low = [], [], []
    for _ in range(repeats):
        t, calls, ctl, log = run()
        ours.append(t)
        bare.append(bare_daqp(calls))
        if floor is not None:
            low.append(floor(ctl, log))
    pick = lambda ts: min(ts, key=lambda t: np.median(t[5:]))
    return pick(ours), pick(bare), (pick(low) if low else None)


def bench_kmpc(N, m, Nh, steps, seed, label, repeats=3):
    A, B, C, rng = stable_system(N, m, 2, seed)
    W = MPCWeights(running=0.1, terminal=100.0, input=1e-4)   # (4.17) plus a small input weight

    def run():
        return recorded_and_timed(lambda: KMPC.from_matrices(A, B, C, Nh, W, u_bounds=(-1.0, 1.0)),
                                  A, B, reference(steps + Nh + 1, 2, seed), np.zeros(N), steps)
    t, tb, tf = _interleaved(run, repeats, floor_kmpc)
    return [(label, "softkoop KMPC.step", *stats(t)), (label, "bare daqp.Model", *stats(tb)),
            (label, "floor: f, update+solve, projection", *stats(tf))], (A, B, C, W)


def bench_kbmpc(N, m, Nh, steps, seed, label, repeats=3):
    A, B, C, rng = stable_system(N, m, 2, seed)
    H = 0.05 * rng.standard_normal((m, N, N)) / N
    W = MPCWeights(running=10.0, terminal=100.0, input=1e-3)

    def run():
        return recorded_and_timed(lambda: KBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=(-1.0, 1.0)),
                                  A, B, reference(steps + Nh + 1, 2, seed), np.zeros(N), steps, bilinear_H=H)
    t, tb, tf = _interleaved(run, repeats, floor_kbmpc)
    return [(label, "softkoop KBMPC.step", *stats(t)), (label, "bare daqp.Model (H and f updated)", *stats(tb)),
            (label, "floor: Markov stack, f, H, update+solve, projection", *stats(tf))]


def bench_model_update(N, m, Nh, reps, seed, label):
    """A load change in KL-MPC: rebuilding the controller (what it did before) vs ``set_model``."""
    A, B, C, rng = stable_system(N, m, 3, seed)
    A2 = A + 1e-3 * rng.standard_normal((N, N))
    W = MPCWeights(running=1e3, input=1e-4, rate=1.0)
    kw = dict(u_bounds=(-1.0, 1.0))
    ctl = KMPC.from_matrices(A, B, C, Nh, W, **kw)
    z, r = np.zeros(N), np.zeros(3)
    ctl.step(z, r)
    rebuild, update = [], []
    for i in range(reps):
        t0 = time.perf_counter()
        KMPC.from_matrices(A2 if i % 2 else A, B, C, Nh, W, **kw).step(z, r)
        rebuild.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ctl.set_model(A2 if i % 2 else A, B)
        ctl.step(z, r)
        update.append(time.perf_counter() - t0)
    return [(label, "rebuild KMPC + first step (before)", *stats(rebuild, 0)),
            (label, "set_model + step (now)", *stats(update, 0))]


def bench_knmpc(full):
    """K-NMPC on the Ch. 4.2 fast-mode model (3-link arm, 8 trials x 10 s, rho = 3 nonlinear Koopman),
    block M, Nh = 10, cost (4.11), in closed loop with the arm: wall and CPU time per step, tracking
    error (4.18) and statuses, with and without ``u_bounds=arm.u_bounds``."""
    import softkoop as sk
    from softkoop.data.collect import collect
    from softkoop.data.inputs import RampAndHold
    from softkoop.data.references import three_link_m, window
    from softkoop.data.snapshots import add_measurement_noise
    from softkoop.systems import ThreeLinkArm

    arm = ThreeLinkArm()
    lo, hi = arm.u_bounds
    rng = np.random.default_rng(0)
    src = RampAndHold(lo, hi, arm.Ts, ramp_time=1.0, hold_time=(0.0, 1.0), stagger=1.0 / 3)
    data = add_measurement_noise(collect(arm, src, n_trials=8, duration=10.0, seed=rng, progress=False), 1e-3, rng)
    model = sk.NonlinearKoopman(sk.Monomials(3)).fit(data)
    y_rest = arm.reset()
    ref = three_link_m(arm.Ts, 15.0, start=tuple(y_rest[4:]))
    W = MPCWeights(running=10.0, terminal=100.0, input=1e-3 * np.array([3.0, 2.0, 1.0]))
    cases = [("rti", True), ("sqpmethod", False), ("rti", False)] + ([("sqpmethod", True)] if full else [])
    rows, extra = [], []
    for solver, bounded in cases:
        ctl = KNMPC(model, 10, W, output_selection=[4, 5], solver=solver,
                    u_bounds=arm.u_bounds if bounded else None)
        y = arm.reset()
        wall, cpu, errs, statuses = [], [], [], {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for k in range(len(ref) - 1):
                t0, c0 = time.perf_counter(), time.process_time()
                res = ctl.step(y, window(ref, k, 10))
                wall.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
                statuses[res.status.name] = statuses.get(res.status.name, 0) + 1
                y = arm.step(res.u)
                errs.append(np.linalg.norm(y[4:] - ref.y[k + 1]))
        label = (f"K-NMPC 3-link rho=3 block M Nh=10, {'bounded' if bounded else 'unbounded'}, {solver} "
                 f"(mean error {np.mean(errs):.4f}; {statuses})")
        rows += [(label, "wall time per step", *stats(wall, 1)), (label, "CPU time per step", *stats(cpu, 1))]
        extra.append({"case": label, "ours_s": float(np.median(wall[1:])), "p95_s": float(np.percentile(wall[1:], 95)),
                      "cpu_median_s": float(np.median(cpu[1:])), "cpu_p95_s": float(np.percentile(cpu[1:], 95)),
                      "mean_error": float(np.mean(errs)), "statuses": statuses})
    return rows, extra


def bench_do_mpc(A, B, C, W, Nh, steps):
    try:
        import do_mpc
        import casadi as ca
    except ImportError:
        return [("K-MPC N=36 m=3 Nh=24", "do-mpc: not installed (benchmarks/requirements.txt)", np.nan, np.nan)]
    N, m = B.shape
    model = do_mpc.model.Model("discrete")
    z = model.set_variable("_x", "z", shape=(N, 1))
    u = model.set_variable("_u", "u", shape=(m, 1))
    r = model.set_variable("_tvp", "r", shape=(2, 1))
    model.set_rhs("z", ca.mtimes(ca.DM(A), z) + ca.mtimes(ca.DM(B), u))
    e = ca.mtimes(ca.DM(C), z) - r
    model.set_expression("cost", ca.sumsqr(e))
    model.setup()
    mpc = do_mpc.controller.MPC(model)
    mpc.settings.n_horizon = Nh
    mpc.settings.t_step = 1.0
    mpc.settings.store_full_solution = False
    mpc.settings.supress_ipopt_output()
    mpc.set_objective(lterm=0.1 * model.aux["cost"], mterm=100.0 * model.aux["cost"])
    mpc.set_rterm(u=1e-4)
    mpc.bounds["lower", "_u", "u"] = -np.ones(m)
    mpc.bounds["upper", "_u", "u"] = np.ones(m)
    ref = reference(steps + Nh + 2, 2, 0)
    tvp = mpc.get_tvp_template()
    state = {"k": 0}

    def tvp_fun(t_now):
        k = state["k"]
        for i in range(Nh + 1):
            tvp["_tvp", i, "r"] = ref[min(k + i, len(ref) - 1)]
        return tvp
    mpc.set_tvp_fun(tvp_fun)
    mpc.setup()
    zk = np.zeros((N, 1))
    mpc.x0 = zk
    mpc.set_initial_guess()
    times = []
    for k in range(steps):
        state["k"] = k
        t0 = time.perf_counter()
        uk = mpc.make_step(zk)
        times.append(time.perf_counter() - t0)
        zk = A @ zk + B @ uk
    return [("K-MPC N=36 m=3 Nh=24", "do-mpc 5.1.2 (IPOPT, states kept)", *stats(times))]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer steps; K-NMPC bounded with sqpmethod left out")
    args = ap.parse_args()
    steps = 100 if args.quick else 400
    rows, kmpc36 = bench_kmpc(36, 3, 24, steps, 0, "K-MPC N=36 m=3 Nh=24")
    rows += bench_kmpc(231, 9, 12, steps, 1, "K-MPC N=231 m=9 Nh=12 (payload size)")[0]
    rows += bench_kbmpc(84, 3, 10, steps, 2, "K-BMPC N=84 m=3 Nh=10 (3-link arm size)")
    rows += bench_kbmpc(36, 3, 24, steps, 3, "K-BMPC N=36 m=3 Nh=24")
    updates = bench_model_update(231, 9, 12, 10 if args.quick else 30, 1, "KL-MPC load change N=231 m=9 Nh=12")
    rows += updates
    rows += bench_do_mpc(*kmpc36, 24, 30 if args.quick else 100)
    nm_rows, nm_json = bench_knmpc(not args.quick)
    rows += nm_rows
    print(f"machine: {platform.machine()}, {cpu_name()}, {platform.system()} {platform.release()}; "
          f"python {platform.python_version()}, numpy {np.__version__}; load average {os.getloadavg()[0]:.1f}")
    print("times per step in ms (the first 5 QP steps and the first NLP step, which include setup, are left out)\n")
    w = max(len(r[0]) for r in rows)
    v = max(len(r[1]) for r in rows)
    print(f"{'problem':<{w}}  {'implementation':<{v}}  {'median':>9}  {'p95':>9}")
    for prob, impl, med, p95 in rows:
        print(f"{prob:<{w}}  {impl:<{v}}  {med:9.4f}  {p95:9.4f}")
    base = {prob: (impl, med) for prob, impl, med, _ in rows if impl.startswith("bare")}
    floor = {prob: (impl, med) for prob, impl, med, _ in rows if impl.startswith("floor")}
    json_rows = []
    print("\nratio of the controller's median step to its bare solver's median (target <= 1.5x), and of the "
          "least a Python step does (floor) to the same bare solver:")
    for prob, impl, med, p95 in rows:
        if (impl.startswith("softkoop") or impl.startswith("floor")) and prob in base:
            vs_floor = f", {med / floor[prob][1]:.2f}x the floor" if prob in floor and impl.startswith("softkoop") else ""
            print(f"  {prob}, {impl}: {med / base[prob][1]:.2f}x bare{vs_floor}")
            json_rows.append({"case": f"{prob}: {impl}", "ours_s": med / 1e3, "p95_s": p95 / 1e3,
                              "baseline_s": base[prob][1] / 1e3, "baseline_name": base[prob][0]})
    json_rows.append({"case": updates[1][0] + ": set_model + step", "ours_s": updates[1][2] / 1e3,
                      "baseline_s": updates[0][2] / 1e3, "baseline_name": updates[0][1]})
    json_rows += nm_json
    print("\nwrote", write_bench_json("mpc", json_rows))


if __name__ == "__main__":
    main()
