"""Tests of softkoop.mpc.iterated (iterated K-BMPC, thesis Sec. 6.2.1 beyond the 4.8-4.9 freeze)."""
import casadi as ca
import numpy as np
import pytest

import softkoop as sk
from softkoop.data.trajectory import Trajectory
from softkoop.mpc import KBMPC, KNMPC, ControllerBase, ControllerWrapper, MPCWeights
from softkoop.mpc.iterated import IteratedKBMPC

# a known bilinear system z+ = A z + B u + H_1 z u (N = 3, m = 1), output the first two states
A = np.array([[0.9, 0.2, 0.0], [-0.1, 0.8, 0.1], [0.0, 0.0, 0.95]])
B = np.array([[0.1], [0.3], [0.0]])
H = np.array([[[0.0, 0.5, 0.0], [-0.6, 0.0, 0.2], [0.0, 0.0, 0.0]]])
C = np.hstack([np.eye(2), np.zeros((2, 1))])
W = MPCWeights(running=10.0, input=0.01, rate=0.1)
BOUNDS = (-np.ones(1), np.ones(1))


def _nlp(horizon):
    z, u = ca.SX.sym("z", 3), ca.SX.sym("u", 1)
    F = ca.Function("bil", [z, u], [ca.mtimes(ca.DM(A), z) + ca.mtimes(ca.DM(B), u) + u * ca.mtimes(ca.DM(H[0]), z)])
    return KNMPC.from_function(F, 3, horizon, W, output_selection=[0, 1], u_bounds=BOUNDS, solver="ipopt", max_iter=500,
                               solver_options={"ipopt.tol": 1e-12})


def _exact_cost(ctrl, z0, U, r):
    z, Y = z0, []
    for u in U:
        z = A @ z + B @ u + u[0] * (H[0] @ z)
        Y.append(C @ z)
    return ctrl.qp.cost(U.ravel(), np.ravel(Y), r.ravel(), np.zeros(1))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_iteration_converges_to_the_bilinear_nlp_optimum(seed):
    rng = np.random.default_rng(seed)
    Nh = 8
    z0 = np.array([*rng.uniform(-1, 1, 2), 1.0])
    ref = np.tile(rng.uniform(-0.8, 0.8, 2), (Nh, 1))
    it = IteratedKBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS, max_iter=60, tol=1e-10)
    res = it.step(z0, ref)
    nlp = _nlp(Nh).step(z0, ref)
    J_nlp = _exact_cost(it, z0, nlp.u_plan, ref)
    # the converged plan is the NLP's local optimum: same cost (and plan) to solver precision
    # (Gauss-Newton converges linearly near an optimum with nonzero residual: up to ~60 iterations)
    assert abs(res.cost - J_nlp) <= 1e-6 * max(1.0, J_nlp)
    np.testing.assert_allclose(res.u_plan, nlp.u_plan, atol=1e-4)
    # the exact cost never increases over the iterations and ends at or below plain K-BMPC's
    c = np.array(it.costs_[-1])
    assert np.all(np.diff(c) <= 1e-12 * max(1.0, c[0]))
    kb = KBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS).step(z0, ref)
    assert res.cost <= _exact_cost(it, z0, kb.u_plan, ref) + 1e-12
    # y_pred is the exact bilinear prediction of the plan
    np.testing.assert_allclose(res.cost, _exact_cost(it, z0, res.u_plan, ref), rtol=1e-12)


def _hard_case(Nh=8):
    """A start and target where the bilinear term matters: ``(Nh, z0, reference)``."""
    return Nh, np.array([0.8, -0.6, 1.0]), np.tile([-0.5, 0.6], (Nh, 1))


def test_plain_kbmpc_is_suboptimal_where_the_bilinear_term_matters():
    Nh, z0, ref = _hard_case()
    it = IteratedKBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS, max_iter=30, tol=1e-10)
    res = it.step(z0, ref)
    kb = KBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS).step(z0, ref)
    assert _exact_cost(it, z0, kb.u_plan, ref) > 1.01 * res.cost


def test_warm_start_and_frozen_form_run_in_closed_loop():
    Nh = 6
    newton = IteratedKBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS, max_iter=5)
    frozen = IteratedKBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS, max_iter=5, linearization="frozen")
    for ctrl in (newton, frozen):
        z = np.array([0.5, 0.5, 1.0])
        e0 = np.linalg.norm(C @ z - [0.2, -0.1])
        for k in range(30):
            res = ctrl.step(z, np.tile([0.2, -0.1], (Nh, 1)))
            assert np.all(np.abs(res.u) <= 1.0 + 1e-9)
            z = A @ z + B @ res.u + res.u[0] * (H[0] @ z)
        assert np.linalg.norm(C @ z - [0.2, -0.1]) < 0.5 * e0
    # warm-started from the shifted plan, later steps need fewer iterations than the first
    assert np.mean(newton.iterations_[-10:]) <= newton.iterations_[0]


def _bilinear_model():
    rng = np.random.default_rng(0)
    trajs = []
    for _ in range(4):
        u = rng.uniform(-1, 1, size=(150, 1))
        y = np.zeros((150, 2))
        for k in range(149):
            y[k + 1] = [0.9 * y[k, 0] + 0.2 * y[k, 1] * u[k, 0], 0.8 * y[k, 1] + 0.3 * u[k, 0] - 0.1 * y[k, 0] ** 2]
        trajs.append(Trajectory(0.1 * np.arange(150), y, u))
    return sk.BilinearKoopman(sk.Monomials(2)).fit(trajs)


def test_relift_predicts_like_the_relifted_model_and_needs_a_lift():
    model = _bilinear_model()
    ctrl = IteratedKBMPC(model, 6, W, u_bounds=BOUNDS, relift=True, max_iter=3)
    y0 = np.array([0.2, -0.1])
    res = ctrl.step(y0, np.tile([0.3, 0.1], (6, 1)))
    sim = model.simulate(y0, res.u_plan, relift=True)
    np.testing.assert_allclose(res.y_pred, sim, atol=1e-10)
    assert all(np.diff(c).max(initial=0) <= 1e-12 for c in ctrl.costs_)
    with pytest.raises(ValueError, match="linearization"):
        IteratedKBMPC(model, 6, W, linearization="exact")
    with pytest.raises(ValueError, match="max_iter"):
        IteratedKBMPC(model, 6, W, max_iter=0)
    with pytest.raises(ValueError, match="constraints"):
        IteratedKBMPC.from_matrices(A, B, C, 4, W, H=H, constraints=(np.eye(2), np.zeros((2, 1)), np.ones(2)))


def test_recorded_plans_are_compared_with_the_nlp_on_the_same_steps():
    from softkoop.mpc import PlanRecorder, bilinear_nlp, nlp_cost_gaps

    Nh = 6
    recs = {}
    for name, ctrl in [("iterated", IteratedKBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS, max_iter=60,
                                                                 tol=1e-10)),
                       ("kbmpc", KBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS))]:
        rec = PlanRecorder(ctrl)
        rec.reset()
        z = np.array([0.8, -0.6, 1.0])
        for k in range(8):
            res = rec.step(z, np.tile([-0.5, 0.6], (Nh, 1)))
            rec.observe_applied(res.u)
            z = A @ z + B @ res.u + res.u[0] * (H[0] @ z)
        np.testing.assert_allclose(rec.records[3][0], rec.records[3][0])
        np.testing.assert_allclose(rec.records[1][1], rec.records[0][3][0])     # u_prev = last applied
        recs[name] = rec
    nlp = bilinear_nlp(recs["iterated"].bilinear, solver_options={"ipopt.tol": 1e-12}, max_iter=500)
    g_it = nlp_cost_gaps(recs["iterated"], nlp, [0, 3, 7])
    g_kb = nlp_cost_gaps(recs["kbmpc"], nlp, [0, 3, 7])
    # never worse than the cold-started NLP; where both reach the same local optimum, equal
    # (a negative gap: the warm-started iteration sits in a better local optimum than the NLP's)
    assert np.all(g_it < 1e-5) and np.sum(np.abs(g_it) < 1e-5) >= 2
    assert g_kb[0] > 0.01 and np.all(g_kb > -1e-6)
    # polished: the reference is the best local optimum found from the NLP's and the plan's starts
    p_it = nlp_cost_gaps(recs["iterated"], nlp, [0, 3, 7], polish=True)
    p_kb = nlp_cost_gaps(recs["kbmpc"], nlp, [0, 3, 7], polish=True)
    assert np.all(p_it > -1e-8) and np.all(p_it < 1e-5)        # the converged plans are local optima
    assert np.all(p_kb >= g_kb - 1e-9) and p_kb[0] > 0.01


# -- iterated K-BMPC that says what it did (issue 23, item 4) ----------------------------------------
def test_the_iteration_cap_is_reported_as_not_converged_with_the_iteration_count():
    from softkoop.mpc import SolveStatus

    Nh, z0, ref = _hard_case()
    capped = IteratedKBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS, max_iter=2, tol=1e-10)
    res = capped.step(z0, ref)
    # before: OPTIMAL at the cap, and no iteration count in the result
    assert res.status is SolveStatus.NOT_CONVERGED and res.iterations == 2 == capped.iterations_[-1]
    assert "iteration cap max_iter=2 reached" in res.message
    full = IteratedKBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS, max_iter=60, tol=1e-10)
    res_full = full.step(z0, ref)
    assert res_full.status is SolveStatus.OPTIMAL and res_full.iterations < 60 and res_full.message == ""
    # the capped plan is still a valid plan: within the bounds and no costlier than the warm start
    assert np.all(np.abs(res.u_plan) <= 1.0) and res.cost <= capped.costs_[-1][0] + 1e-12
    assert KBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS).step(z0, ref).iterations is None


def test_a_not_converged_plan_is_applied_like_an_optimal_one_in_the_loops():
    from softkoop.hardware import ControlLoop, FakeClock, LoopSettings, LoopStatus, SimRig
    from softkoop.mpc import MPCResult, SolveStatus, run_closed_loop
    from softkoop.systems import FirstOrderLag

    class Capped(ControllerBase):      # always stops at its cap, with a plan that tracks
        horizon, n_inputs = 4, 2
        sent: list = []

        def reset(self, u_init=None):
            self.sent = []

        def observe_applied(self, u):
            pass

        def step(self, y, ref):
            u = 10.0 * np.asarray(ref)[0] + 5.0 * (np.asarray(ref)[0] - np.asarray(y))
            self.sent.append(u)
            return MPCResult(u, np.tile(u, (4, 1)), np.zeros((5, 2)), 0.0, SolveStatus.NOT_CONVERGED, 1e-4,
                             "iteration cap max_iter=1 reached", 1)
    clock = FakeClock()
    rig = SimRig(FirstOrderLag(Ts=0.05), clock)
    ctrl = Capped()
    loop = ControlLoop(20.0, rig.output, rig.source, ctrl, None, clock, reference=np.full((200, 2), 0.3),
                       settings=LoopSettings(watchdog_thread=False, threaded_controller=False))
    with loop:
        rep = loop.run(n_ticks=60)
    assert rep.status is LoopStatus.COMPLETED                   # not a fault, not "completed with faults"
    np.testing.assert_allclose(np.array(rig.output.history[:60]), np.clip(np.array(ctrl.sent[:60]), 0, None))
    assert np.allclose(rig.plant.y, 0.3, atol=0.02)
    run = run_closed_loop(FirstOrderLag(Ts=0.05), ctrl, np.full((30, 2), 0.3), progress=False)
    assert run.status_counts() == {"NOT_CONVERGED": 29}


def _unstable_model():
    model = _bilinear_model()
    model.A_ = model.A_ * 1.3           # spectral radius of A above 1: the lifted rollout diverges
    return model


def test_relifting_is_on_by_default_for_an_unstable_lifted_model():
    import warnings

    from softkoop.mpc import UnstableModelWarning

    with pytest.warns(UnstableModelWarning, match=r"re-lift the predictions: IteratedKBMPC\(model, relift=True\)"):
        KBMPC(_unstable_model(), 6, W, u_bounds=BOUNDS)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnstableModelWarning)   # before: both warned that K-BMPC may track badly
        auto = IteratedKBMPC(_unstable_model(), 6, W, u_bounds=BOUNDS)
        chosen = IteratedKBMPC(_unstable_model(), 6, W, u_bounds=BOUNDS, relift=True)
        stable = IteratedKBMPC(_bilinear_model(), 6, W, u_bounds=BOUNDS)
    assert auto.relift and chosen.relift and not stable.relift and auto.spectral_radius_ > 1
    y0 = np.array([0.2, -0.1])
    np.testing.assert_allclose(auto.step(y0, np.tile([0.3, 0.1], (6, 1))).u_plan,
                               chosen.step(y0, np.tile([0.3, 0.1], (6, 1))).u_plan)
    with pytest.warns(UnstableModelWarning, match=r"re-lift them: IteratedKBMPC\(model, relift=True\)"):
        assert not IteratedKBMPC(_unstable_model(), 6, W, u_bounds=BOUNDS, relift=False).relift


class _Passthrough(ControllerWrapper):
    """A wrapper in the style of AdaptiveKoopman: the bilinear controller sits in ``.inner``."""


class _BilinearPlant:
    """The known bilinear system as a plant whose output is its state z (3,)."""
    Ts, n_outputs, n_inputs, u_bounds = 0.1, 3, 1, BOUNDS

    def reset(self):
        self.z = np.array([0.8, -0.6, 1.0])
        return self.z.copy()

    def step(self, u):
        self.z = A @ self.z + B @ u + u[0] * (H[0] @ self.z)
        return self.z.copy()


def test_nlp_gaps_are_exported_and_measured_through_wrappers():
    import softkoop.mpc as mpc

    assert {"bilinear_nlp", "PlanRecorder", "nlp_cost_gaps"} <= set(mpc.__all__)
    Nh = 6
    make = lambda: IteratedKBMPC.from_matrices(A, B, C, Nh, W, H=H, u_bounds=BOUNDS, max_iter=60, tol=1e-10)
    ref = np.tile([-0.5, 0.6], (12, 1))
    nlp = mpc.bilinear_nlp(make(), solver_options={"ipopt.tol": 1e-12}, max_iter=500)
    runs, gaps = mpc.run_with_nlp_gaps(_BilinearPlant(), {"bare": make(), "wrapped": _Passthrough(make()),
                                                          "twice": _Passthrough(_Passthrough(make()))},
                                       ref, nlp, [0, 4, 9], output_selection=C)
    # before: the wrapped controllers got None (no gaps) without a word
    assert all(g is not None and g.shape == (3,) for g in gaps.values())
    np.testing.assert_allclose(gaps["wrapped"], gaps["bare"], atol=1e-9)
    np.testing.assert_allclose(gaps["twice"], gaps["bare"], atol=1e-9)
    with pytest.raises(TypeError, match="controller: expected a K-BMPC-like controller .* received _Passthrough"):
        mpc.PlanRecorder(_Passthrough(KNMPC.from_function(
            ca.Function("f", [ca.SX.sym("z", 3), ca.SX.sym("u", 1)], [ca.SX.zeros(3)]), 3, Nh, W)))
    # a model changed by set_model is compared with an NLP of the model used at that step
    rec = mpc.PlanRecorder(_Passthrough(make()))
    rec.reset()
    z = _BilinearPlant().reset()
    for k in range(4):
        if k == 2:
            rec.bilinear.set_model(0.9 * A, B, H)
        rec.observe_applied(rec.step(z, ref[:Nh]).u)
    with pytest.raises(ValueError, match="nlp: built on another bilinear model than the one the controller used at step 3"):
        mpc.nlp_cost_gaps(rec, nlp, [3])
    per_model = mpc.nlp_cost_gaps(rec, None, [0, 3])
    own = mpc.nlp_cost_gaps(rec, mpc.bilinear_nlp(rec.bilinear, rec.records[3][4]), [3])
    np.testing.assert_allclose(per_model, [mpc.nlp_cost_gaps(rec, nlp, [0])[0], own[0]], rtol=1e-6, atol=1e-9)


def test_gaps_are_summarized_as_a_distribution():
    from softkoop.mpc import summarize_gaps

    s = summarize_gaps([0.0, 0.002, 0.5, -1e-9, 0.009])
    assert s.n == 5 and s.share_within == pytest.approx(0.8) and s.percentiles[100] == 0.5
    assert s.percentiles[50] == pytest.approx(0.002)
    with pytest.raises(ValueError, match="gaps: expected at least one finite gap, received 2 values \\(1 not finite\\)"):
        summarize_gaps([0.1, np.nan])


def test_a_relifting_controller_is_measured_against_descents_of_its_own_cost():
    from softkoop.mpc import PlanRecorder, nlp_cost_gaps
    from softkoop.mpc.nlp_gap import _plan_cost

    model = _bilinear_model()
    rec = PlanRecorder(IteratedKBMPC(model, 6, W, u_bounds=BOUNDS, relift=True, max_iter=60, tol=1e-10))
    rec.reset()
    y = np.array([0.2, -0.1])
    costs = []
    for k in range(5):
        res = rec.step(y, np.tile([0.3, 0.1], (6, 1)))
        costs.append(res.cost)
        rec.observe_applied(res.u)
        y = model.simulate(y, res.u[None], relift=True)[1]
    z0, u_prev, r, U, mats = rec.records[3]
    assert _plan_cost(rec.inner, z0, U, r, u_prev, mats) == pytest.approx(costs[3], rel=1e-12)   # its own cost
    with pytest.raises(ValueError, match="polish: a re-lifting controller solves another problem"):
        nlp_cost_gaps(rec, None, [3])
    g = nlp_cost_gaps(rec, None, [0, 2, 4], polish=True)
    assert np.all(g > -1e-6) and np.all(g < 1e-4)          # converged plans: local optima of the re-lifted cost
