"""K-NMPC (Algorithm 6, problems 4.2 and 4.6) and K-NMPC+LL (4.3-4.5)."""
import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from softkoop.mpc import KMPC, KNMPC, KNMPCLL, MPCFallbackWarning, MPCWeights, OpenLoopPlan, SolveStatus, discretize

NX, M, NH = 4, 2, 5
W = MPCWeights(running=np.diag([1.0, 2.0]), terminal=5.0, input=0.1, rate=0.05)


def linear_system(seed=0):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((NX, NX))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((NX, M))
    return A, B, rng


def casadi_map(A, B):
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u", M)
    return ca.Function("lin", [x, u], [ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u)])


def test_knmpc_on_a_linear_map_equals_kmpc():
    A, B, rng = linear_system(0)
    kw = dict(output_selection=[0, 2], u_bounds=(-0.5, 0.5))
    nm = KNMPC.from_function(casadi_map(A, B), NX, NH, W, **kw)
    lin = KMPC.from_matrices(A, B, np.eye(NX), NH, W, **kw)
    for _ in range(3):                           # warm-started steps
        x0, ref = rng.standard_normal(NX), rng.standard_normal((NH, 2))
        a, b = nm.step(x0, ref), lin.step(x0, ref)
        assert a.status is SolveStatus.OPTIMAL
        np.testing.assert_allclose(a.u_plan, b.u_plan, atol=1e-6)
        np.testing.assert_allclose(a.y_pred, b.y_pred, atol=1e-6)
        np.testing.assert_allclose(a.cost, b.cost, rtol=1e-6)


def test_nonlinear_plan_respects_model_and_bounds():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("pend", [x, u], [ca.vertcat(x[0] + 0.1 * x[1], x[1] - 0.1 * ca.sin(x[0]) + 0.1 * u[0])])
    nm = KNMPC.from_function(f, 2, 8, MPCWeights(running=10.0, input=0.01), output_selection=[0],
                             u_bounds=(-1.0, 1.0))
    res = nm.step(np.zeros(2), np.full(1, 0.5))
    assert res.status is SolveStatus.OPTIMAL
    assert np.all(np.abs(res.u_plan) <= 1.0 + 1e-8)
    xk, ys = np.zeros(2), [0.0]
    for uk in res.u_plan:                        # the predicted outputs follow the model (4.2)
        xk = np.asarray(f(xk, uk)).ravel()
        ys.append(xk[0])
    np.testing.assert_allclose(res.y_pred[:, 0], ys, atol=1e-7)
    assert res.y_pred[-1, 0] > 0.2               # it moves towards the target


def test_continuous_variant_discretizes_by_zero_order_hold():
    A, B, rng = linear_system(1)
    y, u = ca.SX.sym("y", NX), ca.SX.sym("u", M)
    fc = ca.Function("vf", [y, u], [ca.mtimes(ca.DM(A - np.eye(NX)), y) + ca.mtimes(ca.DM(B), u)])
    Ts = 0.1
    F = discretize(fc, Ts, rk_steps=4)
    Md = scipy.linalg.expm(np.block([[A - np.eye(NX), B], [np.zeros((M, NX + M))]]) * Ts)
    x0, u0 = rng.standard_normal(NX), rng.standard_normal(M)
    np.testing.assert_allclose(np.asarray(F(x0, u0)).ravel(), Md[:NX, :NX] @ x0 + Md[:NX, NX:] @ u0, atol=1e-8)
    nm = KNMPC.from_function(fc, NX, NH, W, continuous=True, Ts=Ts, output_selection=[0, 1])
    assert nm.continuous and nm.step(x0, np.zeros(2)).status is SolveStatus.OPTIMAL


def test_knmpc_failure_falls_back():
    A, B, rng = linear_system(2)
    cons = (np.zeros((1, NX)), np.array([[1.0, 0.0]]), np.array([-2.0]))   # u_1 <= -2 but u_1 >= -1
    nm = KNMPC.from_function(casadi_map(A, B), NX, NH, W, output_selection=[0, 2], u_bounds=(-1.0, 1.0),
                             constraints=cons)
    with pytest.warns(MPCFallbackWarning):
        res = nm.step(rng.standard_normal(NX), np.zeros(2))
    assert res.status is SolveStatus.FALLBACK and res.message
    np.testing.assert_allclose(res.u_plan, 0.0)          # no previous plan: the previous input held
    assert res.y_pred.shape == (NH + 1, 2) and np.isfinite(res.cost)


def test_knmpc_bad_arguments_raise():
    A, B, _ = linear_system()
    with pytest.raises(TypeError, match="model: KNMPC expects a fitted nonlinear Koopman model, received object"):
        KNMPC(object(), NH, W)
    with pytest.raises(ValueError, match="solver: expected 'sqpmethod', 'ipopt' or 'rti'"):
        KNMPC.from_function(casadi_map(A, B), NX, NH, W, solver="snopt")
    with pytest.raises(ValueError, match="n_delays: expected n \\+ \\(n \\+ m\\) d = 4"):
        KNMPC.from_function(casadi_map(A, B), 2, NH, W)
    with pytest.raises(ValueError, match="Ts: a continuous model needs the sampling period"):
        KNMPC.from_function(casadi_map(A, B), NX, NH, W, continuous=True)


def test_local_linearization_feedback():
    A, B, rng = linear_system(3)
    f = casadi_map(A, B)
    nm = KNMPC.from_function(f, NX, NH, W, output_selection=[0, 1], u_bounds=(-2.0, 2.0))
    ref = np.column_stack([np.linspace(0, 1, 30), np.zeros(30)])
    plan = nm.plan(np.zeros(NX), ref, progress=False)
    assert isinstance(plan, OpenLoopPlan) and plan.x.shape == (30, NX) and plan.u.shape == (29, M)
    ll = KNMPCLL.from_knmpc(nm, plan)
    # on the plan there is nothing to correct (4.5 with du = 0)
    for k in range(3):
        res = ll.step(plan.x[k])
        np.testing.assert_allclose(res.u, plan.u[k], atol=1e-9)
    # a disturbed run: the feedback brings the state back towards the plan, open loop does not
    x_ol = x_ll = plan.x[0] + np.array([0.5, -0.5, 0.3, 0.0])
    ll.reset()
    for k in range(29):
        x_ll = A @ x_ll + B @ ll.step(x_ll).u
        x_ol = A @ x_ol + B @ plan.u[k]
    assert np.linalg.norm((x_ll - plan.x[-1])[:2]) < 0.5 * np.linalg.norm((x_ol - plan.x[-1])[:2])
    with pytest.raises(ValueError, match="track: expected 'plan' or 'reference'"):
        KNMPCLL(f, NX, plan, NH, W, track="both")
    with pytest.raises(ValueError, match="plan: expected x"):
        KNMPCLL(f, NX, OpenLoopPlan(plan.x[:, :2], plan.u), NH, W)


def test_failed_sqp_step_is_retried_with_ipopt():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("pend", [x, u], [ca.vertcat(x[0] + 0.1 * x[1], x[1] - 0.1 * ca.sin(x[0]) + 0.1 * u[0])])
    kw = dict(output_selection=[0], u_bounds=(-1.0, 1.0))
    W1 = MPCWeights(running=10.0, input=0.01)
    quick = KNMPC.from_function(f, 2, 8, W1, solver="sqpmethod", max_iter=1, **kw)
    full = KNMPC.from_function(f, 2, 8, W1, solver="ipopt", **kw)
    a, b = quick.step(np.zeros(2), np.full(1, 2.0)), full.step(np.zeros(2), np.full(1, 2.0))
    assert a.status is SolveStatus.OPTIMAL and "retried with ipopt" in a.message
    np.testing.assert_allclose(a.u_plan, b.u_plan, atol=1e-6)
    with pytest.raises(ValueError, match="retry_solver: expected 'ipopt', 'sqpmethod' or None"):
        KNMPC.from_function(f, 2, 8, W1, retry_solver="snopt", **kw)


def test_rti_on_a_linear_map_equals_kmpc_with_bounds():
    # on a linear map the Gauss-Newton QP is the K-MPC QP (4.1), so one iteration is exact
    A, B, rng = linear_system(3)
    kw = dict(output_selection=[0, 2], u_bounds=(-0.3, 0.3))
    rti = KNMPC.from_function(casadi_map(A, B), NX, NH, W, solver="rti", **kw)
    lin = KMPC.from_matrices(A, B, np.eye(NX), NH, W, **kw)
    active = 0
    for _ in range(4):
        x0, ref = 2 * rng.standard_normal(NX), 2 * rng.standard_normal((NH, 2))
        a, b = rti.step(x0, ref), lin.step(x0, ref)
        assert a.status is SolveStatus.OPTIMAL
        np.testing.assert_allclose(a.u_plan, b.u_plan, atol=1e-7)
        np.testing.assert_allclose(a.y_pred, b.y_pred, atol=1e-7)
        np.testing.assert_allclose(a.cost, b.cost, rtol=1e-7)
        active += int(np.sum(np.isclose(np.abs(a.u_plan), 0.3)))
    assert active > 0                                # the bounds were active


def test_rti_converges_to_the_nlp_solution_on_a_nonlinear_map():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("pend", [x, u], [ca.vertcat(x[0] + 0.1 * x[1], x[1] - 0.1 * ca.sin(x[0]) + 0.1 * u[0])])
    w = MPCWeights(running=10.0, input=0.01)
    kw = dict(output_selection=[0], u_bounds=(-1.0, 1.0))
    nlp = KNMPC.from_function(f, 2, 8, w, **kw).step(np.zeros(2), np.full(1, 0.5))
    gn = KNMPC.from_function(f, 2, 8, w, solver="rti", max_iter=30, **kw).step(np.zeros(2), np.full(1, 0.5))
    # a fixed point of the Gauss-Newton iteration (exact gradient, approximate Hessian) is a stationary
    # point of the NLP (4.2), so many iterations reach the NLP's solution
    np.testing.assert_allclose(gn.u_plan, nlp.u_plan, atol=1e-5)
    assert np.all(np.abs(gn.u_plan) <= 1.0) and gn.cost == pytest.approx(nlp.cost, rel=1e-6)
    one = KNMPC.from_function(f, 2, 8, w, solver="rti", **kw)
    assert one.step(np.zeros(2), np.full(1, 0.5)).status is SolveStatus.OPTIMAL


def test_rti_arguments():
    A, B, _ = linear_system(4)
    with pytest.raises(ValueError, match="constraints: solver='rti' takes input bounds only"):
        KNMPC.from_function(casadi_map(A, B), NX, NH, W, solver="rti",
                            constraints=(np.eye(NX)[:1], np.zeros((1, M)), np.ones(1)))
    with pytest.raises(ValueError, match="solver: expected 'sqpmethod', 'ipopt' or 'rti'"):
        KNMPC.from_function(casadi_map(A, B), NX, NH, W, solver="sqp-rti")


def test_rti_falls_back_when_the_rollout_diverges():
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    f = ca.Function("blowup", [x, u], [x ** 3 + u])
    ctl = KNMPC.from_function(f, 1, 4, MPCWeights(input=0.1), solver="rti")
    with pytest.warns(MPCFallbackWarning, match="rollout of the shifted plan is not finite"):
        res = ctl.step(np.array([1e30]), np.zeros(1))
    assert res.status is SolveStatus.FALLBACK and np.all(res.u_plan == 0.0)


def test_rti_never_returns_a_non_finite_plan(monkeypatch):
    """Seen in the Ch. 4.3 full run: a non-finite Gauss-Newton step became u = NaN at step 1477.
    A non-finite step (or linearization) is a solver failure: the shifted plan is used instead."""
    A, B, rng = linear_system(3)
    rti = KNMPC.from_function(casadi_map(A, B), NX, NH, W, solver="rti", output_selection=[0, 2], u_bounds=(-0.3, 0.3))
    x0, ref = rng.standard_normal(NX), rng.standard_normal((NH, 2))
    assert rti.step(x0, ref).status is SolveStatus.OPTIMAL
    solve = rti._rti._solver.solve
    monkeypatch.setattr(rti._rti._solver, "solve", lambda *a: (np.full_like(solve(*a)[0], np.nan), 1, 0.0))
    with pytest.warns(MPCFallbackWarning, match="non-finite step"):
        res = rti.step(x0, ref)
    assert res.status is SolveStatus.FALLBACK and np.isfinite(res.u).all() and np.isfinite(res.u_plan).all()
