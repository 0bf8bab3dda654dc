"""KL-MPC / KL-BMPC (thesis Algorithm 8, Ch. 5.1-5.2) as receding-horizon controllers: one delay
history, the applied input reaches the observer, load changes go through set_model."""
import numpy as np
import pytest

import softkoop as sk
from softkoop.loads import KLBMPC, KLMPC, LoadedBilinearKoopman, LoadedLinearKoopman, LoadObserver
from softkoop.mpc import KBMPC, KMPC, Controller, MPCWeights, SolveStatus, check_controller
from loaded_plant import LoadedPlant, _data

W = MPCWeights(running=10.0, input=1e-3, rate=1e-2)


class SpyObserver(LoadObserver):
    """A LoadObserver that records the input it was given at each step."""

    def reset(self, w0=None):
        super().reset(w0)
        self.seen_u = []

    def step(self, y, u_prev=None):
        self.seen_u.append(None if u_prev is None else np.array(u_prev, float))
        return super().step(y, u_prev)


@pytest.fixture(scope="module")
def models():
    lin_plant = LoadedPlant(p=1, seed=3)
    bil_plant = LoadedPlant(p=1, bilinear=True, seed=4)
    return {"linear": (LoadedLinearKoopman(sk.Monomials(1), n_delays=1).fit(_data(lin_plant, T=60)), lin_plant),
            "bilinear": (LoadedBilinearKoopman(sk.Monomials(1)).fit(_data(bil_plant, T=60)), bil_plant)}


@pytest.mark.parametrize("kind", ["linear", "bilinear"])
def test_the_observer_regresses_on_the_applied_input(models, kind):
    model, plant = models[kind]
    cls = KLBMPC if kind == "bilinear" else KLMPC
    obs = SpyObserver(model, n_window=5, n_update=2)
    ctl = cls(model, 4, W, observer=obs)
    assert isinstance(ctl, Controller) and check_controller(ctl) is ctl
    y = plant.reset(w=[0.3])
    applied = []
    for k in range(6):
        res = ctl.step(y, np.full((4, 2), 0.2))
        u = 0.5 * res.u                          # what a safety filter let through
        ctl.observe_applied(u)
        applied.append(u)
        y = plant.step(u)
    assert obs.seen_u[0] is None
    np.testing.assert_array_equal(np.array(obs.seen_u[1:]), np.array(applied[:-1]))
    # the inner controller's rate penalty and history use the applied input too
    np.testing.assert_array_equal(ctl.inner._u_prev, applied[-1])


@pytest.mark.parametrize("kind", ["linear", "bilinear"])
def test_a_load_change_updates_the_inner_model_in_place(models, kind):
    model, _ = models[kind]
    cls, inner_cls = (KLBMPC, KBMPC) if kind == "bilinear" else (KLMPC, KMPC)
    ctl = cls(model, 4, W, w=[0.1], u_bounds=(-1, 1))
    inner, solver = ctl.inner, ctl.inner._solver
    y, ref = np.array([0.05, -0.02]), np.full((4, 2), 0.2)
    ctl.step(y, ref)
    ctl.observe_applied(ctl.last_result.u)
    u_prev = ctl.last_result.u.copy()
    ctl.set_load([0.6])
    assert ctl.inner is inner and ctl.inner._solver is solver and ctl.n_updates == 1
    mats = model.matrices([0.6])
    np.testing.assert_allclose(ctl.inner.A, mats[0])
    got = ctl.step(y, ref)
    # a controller built from scratch at the new load, with the same history, gives the same plan
    extra = {"H": mats[2]} if kind == "bilinear" else {}
    fresh = inner_cls.from_matrices(mats[0], mats[1], model.C_, 4, W, **extra, lift=model.lift_,
                                    n_delays=model.n_delays, Ts=model.Ts_, u_bounds=(-1, 1))
    fresh.reset(u_prev)          # history: outputs [y, y], input u_prev; rate penalty from u_prev
    want = fresh.step(y, ref)
    assert got.status is SolveStatus.OPTIMAL and want.status is SolveStatus.OPTIMAL
    np.testing.assert_allclose(got.u_plan, want.u_plan, atol=1e-9)
    assert ctl.update_time > 0


def test_reset_returns_to_the_initial_load(models):
    model, plant = models["linear"]
    obs = LoadObserver(model, n_window=5, n_update=2, w0=[0.0])
    ctl = KLMPC(model, 4, W, observer=obs)
    y = plant.reset(w=[0.5])
    for _ in range(8):
        res = ctl.step(y, np.zeros(2))
        y = plant.step(res.u)
    assert not np.array_equal(ctl.w, [0.0])
    ctl.reset()
    np.testing.assert_array_equal(ctl.w, [0.0])
    np.testing.assert_allclose(ctl.inner.A, model.matrices([0.0])[0])
    assert obs.k == 0 and ctl.last_result is None


def test_kl_controllers_refuse_the_wrong_model(models):
    lin, bil = models["linear"][0], models["bilinear"][0]
    with pytest.raises(TypeError, match="model: KLMPC expects a linear load-aware model, received "
                                        "LoadedBilinearKoopman; use softkoop.loads.KLBMPC"):
        KLMPC(bil, 4, w=[0.0])
    with pytest.raises(TypeError, match="model: KLBMPC expects a bilinear load-aware model, received "
                                        "LoadedLinearKoopman; use softkoop.loads.KLMPC"):
        KLBMPC(lin, 4, w=[0.0])
    with pytest.raises(ValueError, match="model: KLMPC needs a fitted model, received an unfitted LoadedLinearKoopman"):
        KLMPC(LoadedLinearKoopman(), 4, w=[0.0])
    with pytest.raises(TypeError, match="model: KLMPC expects a fitted load-aware Koopman model"):
        KLMPC(sk.LinearKoopman(), 4, w=[0.0])
    with pytest.raises(TypeError, match="observer: expected a softkoop.loads.LoadObserver"):
        KLMPC(lin, 4, observer=object())
