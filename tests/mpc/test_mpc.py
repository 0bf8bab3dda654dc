"""K-MPC and K-BMPC (thesis Algorithms 5 and 7, problems 4.1 and 4.8-4.10) in condensed form."""
import warnings

import casadi as ca
import numpy as np
import pytest

from softkoop.mpc.closed_loop import run_closed_loop
from softkoop.mpc import KBMPC, KMPC, MPCFallbackWarning, MPCWeights, SolveStatus
from softkoop.mpc.condensed import ltv_prediction

N, M, NOUT, NH = 8, 2, 3, 6
SEL = [0, 2]


def random_system(seed=0, N=N, m=M, rho=0.95):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((N, N))
    A *= rho / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((N, m))
    C = np.eye(NOUT, N)
    return A, B, C, rng


WEIGHTS = MPCWeights(running=np.diag([1.0, 2.0]), terminal=5.0, input=0.1, rate=0.05)


def sparse_qp_solution(A, B, C, z0, ref, u_prev, weights, sel, lo, hi, cons, Bfun=None):
    """The non-condensed problem (4.1): states kept as variables, solved by HiGHS through CasADi."""
    Q, Qf, R, S = weights.matrices(len(sel), B.shape[1])
    opti = ca.Opti("conic")
    Z = opti.variable(A.shape[0], NH + 1)
    U = opti.variable(B.shape[1], NH)
    Cr = np.eye(C.shape[0])[sel] @ C
    J = 0
    opti.subject_to(Z[:, 0] == z0)
    for i in range(NH):
        opti.subject_to(Z[:, i + 1] == A @ Z[:, i] + B @ U[:, i])
        if cons is not None:
            E, F, b = cons
            opti.subject_to(E @ (C @ Z[:, i]) + F @ U[:, i] <= b)
        opti.subject_to(opti.bounded(lo, U[:, i], hi))
        e = Cr @ Z[:, i + 1] - ref[i]
        W = Qf if i == NH - 1 else Q
        du = U[:, i] - (u_prev if i == 0 else U[:, i - 1])
        J += ca.bilin(W, e, e) + ca.bilin(R, U[:, i], U[:, i]) + ca.bilin(S, du, du)
    opti.minimize(J)
    opti.solver("highs", {"highs.output_flag": False})
    sol = opti.solve()
    return np.array(sol.value(U)).T, float(sol.value(J)), np.array(sol.value(Cr @ Z)).T


def test_condensed_qp_equals_sparse_qp():
    A, B, C, rng = random_system(0)
    E, F = rng.standard_normal((2, NOUT)), rng.standard_normal((2, M))
    b = np.array([2.5, 2.3])
    lo, hi = -0.4 * np.ones(M), 0.4 * np.ones(M)
    ctl = KMPC.from_matrices(A, B, C, NH, WEIGHTS, output_selection=SEL, u_bounds=(lo, hi), constraints=(E, F, b))
    u_prev = np.array([0.1, -0.2])
    ctl.reset(u_prev)
    for _ in range(3):                       # several steps: the warm start must not change the answer
        z0, ref = rng.standard_normal(N), rng.standard_normal((NH, 2))
        res = ctl.step(z0, ref)
        U, J, Y = sparse_qp_solution(A, B, C, z0, ref, u_prev, WEIGHTS, SEL, lo, hi, (E, F, b))
        assert res.status is SolveStatus.OPTIMAL
        np.testing.assert_allclose(res.u_plan, U, atol=1e-6)
        np.testing.assert_allclose(res.cost, J, rtol=1e-7)
        np.testing.assert_allclose(res.y_pred, Y, atol=1e-6)
        assert res.u.shape == (M,) and res.y_pred.shape == (NH + 1, 2) and res.solve_time > 0
        u_prev = res.u


def test_constraints_hold_and_bind():
    A, B, C, rng = random_system(1)
    E = np.array([[1.0, 0.0, 0.0]])          # y_1 + u_1 <= 0.2
    F = np.array([[1.0, 0.0]])
    b = np.array([0.2])
    lo, hi = np.array([-0.3, -0.1]), np.array([0.3, 0.1])
    ctl = KMPC.from_matrices(A, B, C, NH, MPCWeights(running=100.0, input=1e-3), output_selection=SEL,
                             u_bounds=(lo, hi), constraints=(E, F, b))
    z0 = np.zeros(N)
    res = ctl.step(z0, np.full(2, 5.0))      # far target: constraints must bind
    assert res.status is SolveStatus.OPTIMAL
    assert np.all(res.u_plan >= lo - 1e-9) and np.all(res.u_plan <= hi + 1e-9)
    assert np.isclose(np.abs(res.u_plan[:, 1]).max(), 0.1)   # box active
    # predicted outputs of all n model outputs from the plan
    z, g = z0.copy(), []
    for i in range(NH):
        g.append(E @ (C @ z) + F @ res.u_plan[i])
        z = A @ z + B @ res.u_plan[i]
    g = np.array(g).ravel()
    assert np.all(g <= b + 1e-9)
    assert np.isclose(g.max(), b[0], atol=1e-9)              # polyhedral constraint active


class LinearPlant:
    """z+ = A z + B u, y = z (a plant for closed-loop tests)."""

    def __init__(self, A, B, Ts=0.1):
        self.A, self.B, self.Ts = A, B, Ts
        self.n_outputs, self.n_inputs = A.shape[0], B.shape[1]
        self.u_bounds = (np.full(self.n_inputs, -np.inf), np.full(self.n_inputs, np.inf))

    def reset(self, z0=None):
        self.z = np.zeros(self.n_outputs) if z0 is None else np.asarray(z0, float)
        return self.z.copy()

    def step(self, u):
        self.z = self.A @ self.z + self.B @ u
        return self.z.copy()


def test_kmpc_tracks_a_step_without_steady_state_error():
    A = np.array([[0.9, 0.1], [0.0, 0.8]])
    B = np.array([[0.0], [0.5]])
    ctl = KMPC.from_matrices(A, B, np.eye(2), 10, MPCWeights(running=1.0, terminal=10.0, rate=0.1),
                             output_selection=[0])
    ref = np.full((80, 1), 1.5)
    out = run_closed_loop(LinearPlant(A, B), ctl, ref, progress=False)
    assert out.errors[-1] < 1e-6              # offset-free: no input-magnitude weight
    assert out.errors[0] == pytest.approx(1.5)
    assert all(s is SolveStatus.OPTIMAL for s in out.statuses)


def test_infeasible_step_falls_back_to_shifted_plan():
    A, B, C, rng = random_system(2)
    cons = (np.zeros((1, NOUT)), np.array([[1.0, 0.0]]), np.array([10.0]))
    ctl = KMPC.from_matrices(A, B, C, NH, WEIGHTS, output_selection=SEL, u_bounds=(-1.0, 1.0), constraints=cons)
    first = ctl.step(rng.standard_normal(N), rng.standard_normal((NH, 2)))
    assert first.status is SolveStatus.OPTIMAL
    ctl.constraints[2][:] = -10.0            # u_1 <= -10 contradicts the box
    ctl._b_stack[:] = -10.0
    with pytest.warns(MPCFallbackWarning, match="shifted previous plan"):
        res = ctl.step(rng.standard_normal(N), rng.standard_normal((NH, 2)))
    assert res.status is SolveStatus.FALLBACK and "exitflag" in res.message
    np.testing.assert_allclose(res.u_plan, np.vstack([first.u_plan[1:], first.u_plan[-1:]]))
    assert ctl.status is SolveStatus.FALLBACK and np.array_equal(ctl.u, res.u)


def test_kbmpc_equals_kmpc_on_the_linearized_model():
    A, B, C, rng = random_system(3)
    H = 0.1 * rng.standard_normal((M, N, N))
    kw = dict(output_selection=SEL, u_bounds=(-0.5, 0.5))
    ctl = KBMPC.from_matrices(A, B, C, NH, WEIGHTS, H=H, **kw)
    u_prev = np.zeros(M)
    for _ in range(3):
        z0, ref = rng.standard_normal(N), rng.standard_normal((NH, 2))
        B_eff = B + np.stack([H[j] @ z0 for j in range(M)], axis=1)      # (4.9)
        np.testing.assert_allclose(ctl.input_matrix(z0), B_eff)
        lin = KMPC.from_matrices(A, B_eff, C, NH, WEIGHTS, **kw)
        lin.reset(u_prev)
        res, ref_res = ctl.step(z0, ref), lin.step(z0, ref)
        np.testing.assert_allclose(res.u_plan, ref_res.u_plan, atol=1e-9)
        np.testing.assert_allclose(res.cost, ref_res.cost, rtol=1e-9)
        u_prev = res.u


def test_delay_history_from_outputs_matches_explicit_state():
    """With d = 1, step(y) builds x = [y_k, y_{k-1}, u_{k-1}] (4.15) from its own history."""
    rng = np.random.default_rng(4)
    n, m = 2, 1
    nx = n + (n + m)
    A = 0.5 * rng.standard_normal((nx + 1, nx + 1)) / np.sqrt(nx)
    B = rng.standard_normal((nx + 1, m))
    C = np.eye(n, nx + 1)
    lift = lambda x: np.concatenate([x, [x[0] * x[1]]])          # noqa: E731
    kw = dict(lift=lift, n_delays=1, u_bounds=(-1.0, 1.0))
    a = KMPC.from_matrices(A, B, C, 4, MPCWeights(input=0.1), **kw)
    b = KMPC.from_matrices(A, B, C, 4, MPCWeights(input=0.1), **kw)
    y0, y1 = rng.standard_normal(n), rng.standard_normal(n)
    r0 = a.step(y0, np.ones(n))
    b.step(np.concatenate([y0, y0, [0.0]]), np.ones(n))         # history starts at rest
    r1 = a.step(y1, np.ones(n))
    r1b = b.step(np.concatenate([y1, y0, r0.u]), np.ones(n))
    np.testing.assert_allclose(r1.u_plan, r1b.u_plan)


def test_ltv_prediction_matches_rollout():
    rng = np.random.default_rng(5)
    A = [rng.standard_normal((4, 4)) for _ in range(5)]
    B = [rng.standard_normal((4, 2)) for _ in range(5)]
    Cr = rng.standard_normal((3, 4))
    Phi, Gamma = ltv_prediction(A, B, Cr)
    d, V = rng.standard_normal(4), rng.standard_normal((5, 2))
    x, ys = d.copy(), []
    for i in range(5):
        x = A[i] @ x + B[i] @ V[i]
        ys.append(Cr @ x)
    np.testing.assert_allclose(Phi @ d + Gamma @ V.ravel(), np.concatenate(ys), atol=1e-12)


# -- named errors ---------------------------------------------------------------------------------
@pytest.mark.parametrize("weights, match", [
    (MPCWeights(running=-1.0), "weights.running: expected a weight >= 0"),
    (MPCWeights(input=np.array([1.0, -1.0])), "weights.input: expected diagonal entries >= 0"),
    (MPCWeights(terminal=np.array([[1.0, 2.0], [2.0, 1.0]])), "weights.terminal: expected a positive semidefinite"),
    (MPCWeights(rate=np.ones(3)), r"weights.rate: expected a diagonal of length 2"),
    (MPCWeights(running=np.array([[1.0, 0.5], [0.0, 1.0]])), "weights.running: expected a symmetric"),
])
def test_bad_weights_raise(weights, match):
    A, B, C, _ = random_system()
    with pytest.raises(ValueError, match=match):
        KMPC.from_matrices(A, B, C, NH, weights, output_selection=SEL)


def test_singular_hessian_raises():
    A, B, C, _ = random_system()
    with pytest.raises(ValueError, match="singular"):
        KMPC.from_matrices(A, B, C, NH, MPCWeights(running=1.0, input=0.0), output_selection=[0])


def test_bad_shapes_and_horizons_raise():
    A, B, C, _ = random_system()
    with pytest.raises(ValueError, match=r"A: expected shape \(8, 8\)"):
        KMPC.from_matrices(A[:, :7], B, C, NH)
    with pytest.raises(ValueError, match=r"B: expected shape \(8, \?\)"):
        KMPC.from_matrices(A, B[:5], C, NH)
    with pytest.raises(ValueError, match="horizon: expected an integer >= 1"):
        KMPC.from_matrices(A, B, C, 0, MPCWeights(input=1.0))
    with pytest.raises(TypeError, match="horizon: expected an integer"):
        KMPC.from_matrices(A, B, C, 2.5, MPCWeights(input=1.0))
    with pytest.raises(TypeError, match="weights: expected softkoop.mpc.MPCWeights"):
        KMPC.from_matrices(A, B, C, NH, {"running": 1.0})
    with pytest.raises(ValueError, match="u_bounds: expected lo <= hi"):
        KMPC.from_matrices(A, B, C, NH, MPCWeights(input=1.0), u_bounds=(1.0, -1.0))
    with pytest.raises(ValueError, match="output_selection: expected distinct output indices"):
        KMPC.from_matrices(A, B, C, NH, MPCWeights(input=1.0), output_selection=[0, 5])
    with pytest.raises(ValueError, match=r"constraints F: expected shape \(2, 2\)"):
        KMPC.from_matrices(A, B, C, NH, MPCWeights(input=1.0), constraints=(np.ones((2, 3)), np.ones((1, 2)), [1, 1]))
    with pytest.raises(ValueError, match=r"H: expected shape \(2, 8, 8\)"):
        KBMPC.from_matrices(A, B, C, NH, MPCWeights(input=1.0), H=np.zeros((2, 8, 7)))
    ctl = KMPC.from_matrices(A, B, C, NH, MPCWeights(input=1.0), output_selection=SEL)
    with pytest.raises(ValueError, match=r"reference: expected shape \(6, 2\)"):
        ctl.step(np.zeros(N), np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"x: expected the snapshot state of shape \(8,\)"):
        ctl.step(np.zeros(7), np.zeros((NH, 2)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ctl.step(np.zeros(N), np.zeros((NH + 1, 2))).status is SolveStatus.OPTIMAL


def test_observe_applied_replaces_the_last_input_in_the_rate_penalty_and_history():
    import numpy as np
    import pytest

    from softkoop.mpc import KMPC, MPCWeights

    A, B, C = np.array([[0.9]]), np.array([[0.5]]), np.array([[1.0]])
    ctl = KMPC.from_matrices(A, B, C, 5, MPCWeights(running=1.0, rate=10.0))
    r = np.ones((5, 1))
    u_free = ctl.step(np.array([0.0]), r).u.copy()
    ctl.reset()
    ctl.step(np.array([0.0]), r)
    ctl.observe_applied([0.0])            # the loop clamped the command to zero
    after_zero = ctl.step(np.array([0.0]), r).u
    ctl.reset()
    ctl.step(np.array([0.0]), r)
    after_free = ctl.step(np.array([0.0]), r).u
    # with a rate penalty the next command starts from what was applied, not from what was asked
    assert u_free[0] > 0
    assert after_zero[0] < after_free[0] - 1e-6
    with pytest.raises(ValueError, match="u: expected shape"):
        ctl.observe_applied([0.0, 1.0])


@pytest.mark.parametrize("bilinear", [False, True])
def test_set_model_equals_a_fresh_controller_and_keeps_the_solver(bilinear):
    A, B, C, rng = random_system(11)
    A2, B2, _, _ = random_system(12)
    H = 0.05 * rng.standard_normal((M, N, N)) if bilinear else None
    H2 = 0.05 * rng.standard_normal((M, N, N)) if bilinear else None
    cons = (np.eye(NOUT)[:1], np.zeros((1, M)), np.array([0.4]))
    kw = dict(output_selection=SEL, u_bounds=(-0.5, 0.5), constraints=cons)
    cls = KBMPC if bilinear else KMPC
    extra = (lambda h: {"H": h}) if bilinear else (lambda h: {})
    ctl = cls.from_matrices(A, B, C, NH, WEIGHTS, **extra(H), **kw)
    ref = rng.uniform(-1, 1, (NH, len(SEL)))
    z = 0.1 * rng.standard_normal(N)
    for _ in range(3):
        assert ctl.step(z, ref).status is SolveStatus.OPTIMAL
    solver, workspace = ctl._solver, ctl._solver._model
    u_prev = ctl.last_result.u.copy()          # the rate penalty's previous input
    ctl.set_model(A2, B2, H2)
    got = ctl.step(z, ref)
    fresh = cls.from_matrices(A2, B2, C, NH, WEIGHTS, **extra(H2), **kw)
    fresh.reset(u_prev)
    want = fresh.step(z, ref)
    assert got.status is SolveStatus.OPTIMAL and want.status is SolveStatus.OPTIMAL
    np.testing.assert_allclose(got.u_plan, want.u_plan, atol=1e-9)
    np.testing.assert_allclose(got.y_pred, want.y_pred, atol=1e-9)
    assert got.cost == pytest.approx(want.cost, abs=1e-9)
    assert ctl._solver is solver and ctl._solver._model is workspace

    assert not np.allclose(got.u_plan, ctl.__class__.from_matrices(A, B, C, NH, WEIGHTS, **extra(H), **kw)
                           .step(z, ref).u_plan, atol=1e-6)     # the model change mattered


def test_set_model_arguments():
    A, B, C, rng = random_system(13)
    ctl = KMPC.from_matrices(A, B, C, NH, WEIGHTS, output_selection=SEL)
    with pytest.raises(TypeError, match="H: KMPC controls a linear model"):
        ctl.set_model(A, B, np.zeros((M, N, N)))
    with pytest.raises(ValueError, match=r"B: expected shape \(8, 2\), received \(8, 3\)"):
        ctl.set_model(A, np.zeros((N, 3)))
    bil = KBMPC.from_matrices(A, B, C, NH, WEIGHTS, H=np.zeros((M, N, N)), output_selection=SEL)
    with pytest.raises(ValueError, match="H: expected the bilinear matrices"):
        bil.set_model(A, B)
    with pytest.raises(ValueError, match=r"H: expected shape \(2, 8, 8\)"):
        bil.set_model(A, B, np.zeros((M, N, N + 1)))


def _arrays(obj):
    """Every array attribute of a controller (and of its condensed QP), copied, by name."""
    out = {}
    for owner, o in (("ctl", obj), ("qp", obj.qp)):
        for k, v in vars(o).items():
            if isinstance(v, np.ndarray):
                out[f"{owner}.{k}"] = v.copy()
            elif isinstance(v, tuple):
                out.update({f"{owner}.{k}[{i}]": x.copy() for i, x in enumerate(v) if isinstance(x, np.ndarray)})
    return out


@pytest.mark.parametrize("bilinear", [False, True])
@pytest.mark.parametrize("bad, why", [(lambda A, B: (1e30 * np.eye(N), B), "output_stack is not finite"),
                                      (lambda A, B: (1e200 * np.eye(N), B), "output_stack is not finite"),
                                      (lambda A, B: (3 * np.eye(N), B), "output_stack reaches 2.06e\\+14, above max_prediction_gain = 1e\\+12"),
                                      (lambda A, B: (A, 1e8 * B), "condensed Hessian (has a condition number of .* above max_condition"
                                       "|is not positive definite)")])
def test_a_refused_set_model_leaves_the_old_model_in_use(bilinear, bad, why):
    # before: 1e30 I raised but left A, the power stacks and the Hessian swapped (after a reset the next
    # step returned zeros); 1e200 I was accepted and every later step raised
    A, B, C, rng = random_system(14, rho=0.99)
    H = 0.05 * rng.standard_normal((M, N, N)) if bilinear else None
    cls, extra = (KBMPC, {"H": H}) if bilinear else (KMPC, {})
    kw = dict(output_selection=SEL, u_bounds=(-0.5, 0.5))
    ctl, old = cls.from_matrices(A, B, C, 30, WEIGHTS, **extra, **kw), cls.from_matrices(A, B, C, 30, WEIGHTS, **extra, **kw)
    z = 0.1 * rng.standard_normal(N)
    ref = rng.uniform(-1, 1, (30, len(SEL)))
    for c in (ctl, old):
        c.step(z, ref)
    before = _arrays(ctl)
    A2, B2 = bad(A, B)
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # no overflow warnings from the refused build either
        with pytest.raises(ValueError, match=f"set_model: the new model was refused \\(its .*{why}.*\\); the previous model stays in use"):
            ctl.set_model(A2, B2, H)
    after = _arrays(ctl)
    assert before.keys() == after.keys()
    for k in before:
        np.testing.assert_array_equal(after[k], before[k], err_msg=k)
    for reset in (False, True):
        if reset:
            ctl.reset(), old.reset()
        for _ in range(3):
            got, want = ctl.step(z, ref), old.step(z, ref)
            np.testing.assert_array_equal(got.u_plan, want.u_plan)
            assert got.status is SolveStatus.OPTIMAL
    ctl.set_model(A, B, H)                       # a good model is still taken


# -- the kind of model each controller accepts (issue 10 sec. 2, issue 13 row 20) ------------------
def _small_data(seed=0, T=60):
    from softkoop.data.trajectory import Trajectory
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(3):
        u = rng.uniform(-1, 1, (T, 1))
        y = np.zeros((T, 2))
        for k in range(T - 1):
            y[k + 1] = 0.9 * y[k] + 0.1 * np.array([u[k, 0], y[k, 0] * u[k, 0]])
        out.append(Trajectory(0.1 * np.arange(T), y, u))
    return out


@pytest.fixture(scope="module")
def fitted_models():
    import softkoop as sk
    data = _small_data()
    return {"linear": sk.LinearKoopman(sk.Monomials(2)).fit(data),
            "bilinear": sk.BilinearKoopman(sk.Monomials(2)).fit(data),
            "nonlinear": sk.NonlinearKoopman(sk.Monomials(2)).fit(data)}


def test_each_controller_refuses_the_wrong_kind_of_model(fitted_models):
    from softkoop.mpc import KNMPC
    lin, bil, nl = fitted_models["linear"], fitted_models["bilinear"], fitted_models["nonlinear"]
    with pytest.raises(TypeError, match="model: KBMPC expects a bilinear model, received LinearKoopman, a linear "
                                        "model; use softkoop.mpc.KMPC"):
        KBMPC(lin, 4)
    with pytest.raises(TypeError, match="model: KMPC expects a linear model, received BilinearKoopman, a bilinear "
                                        "model; use softkoop.mpc.KBMPC"):
        KMPC(bil, 4)
    with pytest.raises(TypeError, match="model: KMPC expects a linear model, received NonlinearKoopman"):
        KMPC(nl, 4)
    with pytest.raises(TypeError, match="model: KNMPC expects a nonlinear model, received LinearKoopman"):
        KNMPC(lin, 4)
    with pytest.raises(TypeError, match="model: KNMPC expects a nonlinear model, received BilinearKoopman"):
        KNMPC(bil, 4)
    # the right kinds build
    assert KMPC(lin, 4).n_inputs == KBMPC(bil, 4).n_inputs == KNMPC(nl, 4).n_inputs == 1


def test_each_controller_refuses_an_unfitted_model():
    import softkoop as sk
    from softkoop.mpc import KNMPC
    for cls, model in [(KMPC, sk.LinearKoopman()), (KBMPC, sk.BilinearKoopman()), (KNMPC, sk.NonlinearKoopman())]:
        with pytest.raises(ValueError, match=f"model: {cls.__name__} needs a fitted model, received an unfitted "
                                             f"{type(model).__name__} \\(call fit"):
            cls(model, 4)


def test_u_bounds_of_the_wrong_length_are_named(fitted_models):
    A, B, C, _ = random_system(20, m=3)
    with pytest.raises(ValueError, match=r"u_bounds: expected 2 arrays of length m=3, received lengths \(2, 3\)"):
        KMPC.from_matrices(A, B, C, NH, WEIGHTS, output_selection=SEL, u_bounds=(np.zeros(2), np.ones(3)))
    with pytest.raises(ValueError, match=r"u_bounds: expected 2 arrays of length m=3, received 3 arrays"):
        KMPC.from_matrices(A, B, C, NH, WEIGHTS, output_selection=SEL, u_bounds=(0, 1, 2))
    with pytest.raises(ValueError, match=r"u_bounds: expected 2 arrays of length m=3, received shapes \(3, 1\)"):
        KMPC.from_matrices(A, B, C, NH, WEIGHTS, output_selection=SEL, u_bounds=(np.zeros((3, 1)), np.ones(3)))
    # a scalar bound applies to every input
    ctl = KMPC.from_matrices(A, B, C, NH, WEIGHTS, output_selection=SEL, u_bounds=(-1.0, np.ones(3)))
    np.testing.assert_array_equal(ctl.u_bounds[0], -np.ones(3))


@pytest.mark.parametrize("bad, err, match", [
    (None, ValueError, "reference: expected the reference window .* received None"),
    (np.full((NH, 2), np.nan), ValueError, "reference: expected finite values"),
    (np.array([[1.0 + 2j, 0.0]] * NH), TypeError, "reference: expected real values, received complex"),
    ([[0.1, 0.2]] * NH + [[0.0, np.inf]], ValueError, "reference: expected finite values"),
])
def test_bad_references_are_refused_by_name(bad, err, match):
    A, B, C, _ = random_system(21)
    for ctl in (KMPC.from_matrices(A, B, C, NH, WEIGHTS, output_selection=SEL),
                KBMPC.from_matrices(A, B, C, NH, WEIGHTS, H=np.zeros((M, N, N)), output_selection=SEL)):
        with pytest.raises(err, match=match):
            ctl.step(np.zeros(N), bad)


def test_complex_and_non_finite_measurements_are_refused():
    A, B, C, _ = random_system(22)
    ctl = KMPC.from_matrices(A, B, C, NH, WEIGHTS, output_selection=SEL, lift=lambda x: np.r_[x, np.zeros(N - NOUT)],
                             n_delays=0)
    with pytest.raises(TypeError, match="x: expected real values .*received complex"):
        ctl.step(np.array([1.0 + 1j, 0.0, 0.0]), np.zeros(2))
    with pytest.raises(ValueError, match="x: expected finite values"):
        ctl.step(np.array([np.nan, 0.0, 0.0]), np.zeros(2))


def test_kbmpc_warns_when_the_lifted_rollout_is_unstable():
    from softkoop.mpc import UnstableModelWarning
    A, B, C, _ = random_system(30, rho=1.05)
    with pytest.warns(UnstableModelWarning, match=r"spectral radius of A = 1.05 > 1"):
        ctl = KBMPC.from_matrices(A, B, C, NH, WEIGHTS, H=np.zeros((M, N, N)), output_selection=SEL)
    assert ctl.spectral_radius_ == pytest.approx(1.05)
    A, B, C, _ = random_system(30, rho=1.0)          # a constant basis function: eigenvalue exactly 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnstableModelWarning)
        KBMPC.from_matrices(A, B, C, NH, WEIGHTS, H=np.zeros((M, N, N)), output_selection=SEL)


@pytest.mark.parametrize("bilinear", [False, True])
def test_lazy_predictions_belong_to_their_step(bilinear):
    """y_pred and cost are computed on access, from that step's data: later steps, set_model or a
    caller that reuses its state buffer do not change them."""
    from softkoop.mpc.result import LazyMPCResult
    A, B, C, rng = random_system(40)
    Hb = 0.05 * rng.standard_normal((M, N, N))
    extra = {"H": Hb} if bilinear else {}
    cls = KBMPC if bilinear else KMPC
    ctl = cls.from_matrices(A, B, C, NH, WEIGHTS, output_selection=SEL, u_bounds=(-0.5, 0.5), **extra)
    twin = cls.from_matrices(A, B, C, NH, WEIGHTS, output_selection=SEL, u_bounds=(-0.5, 0.5), **extra)
    z, ref = 0.1 * rng.standard_normal(N), rng.uniform(-1, 1, (NH, 2))
    z0 = z.copy()
    first = ctl.step(z, ref)
    eager = twin.step(z0, ref)
    y_want, cost_want = eager.y_pred, eager.cost     # evaluated at once on the twin
    assert isinstance(first, LazyMPCResult)
    z[:] = 5.0                                       # the caller reuses its buffer
    ctl.step(z, ref)
    ctl.set_model(0.5 * A, B, **({"H": np.zeros((M, N, N))} if bilinear else {}))
    ctl.step(z, ref)
    np.testing.assert_allclose(first.y_pred, y_want, atol=1e-12)
    assert first.cost == pytest.approx(cost_want, abs=1e-12)
    # and they are the model's: the first predicted output is Cr (A z0 + B_lin u[0]) (4.9)
    B_lin = B + (Hb @ z0).T if bilinear else B
    np.testing.assert_allclose(first.y_pred[1], (C @ (A @ z0 + B_lin @ first.u))[SEL], atol=1e-10)


def test_plan_within_solver_tolerance_of_the_bounds_is_projected_onto_them(monkeypatch):
    A, B = np.array([[0.9, 0.1], [0.0, 0.8]]), np.array([[0.0], [0.5]])
    ctl = KMPC.from_matrices(A, B, np.eye(2), 4, MPCWeights(running=1.0, input=1e-3), u_bounds=(-1.0, 1.0))
    solve = ctl._solver.solve

    def loose(*args):                      # DAQP meets bounds to about 1e-6: emulate an overshoot
        U, flag, fval = solve(*args)
        return U + 1e-6 * np.sign(U), flag, fval

    monkeypatch.setattr(ctl._solver, "solve", loose)
    res = ctl.step(np.zeros(2), np.tile([5.0, 5.0], (4, 1)))    # far target: the bound is active
    assert res.u[0] == 1.0 and np.all(np.abs(res.u_plan) <= 1.0)
