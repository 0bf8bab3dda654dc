"""Every controller meets the one Controller contract (softkoop.mpc.protocol), the one that
run_closed_loop and the hardware loop check at the door."""
import casadi as ca
import numpy as np
import pytest

import softkoop as sk
from softkoop.baselines import SubspaceModel
from softkoop.data.trajectory import Trajectory
from softkoop.loads import KLBMPC, KLMPC, LoadedBilinearKoopman, LoadedLinearKoopman, LoadObserver
from softkoop.mpc import (KBMPC, KMPC, KNMPC, KNMPCLL, Controller, MPCResult, MPCWeights, OpenLoopPlan,
                          check_controller, subspace_mpc)
from softkoop.mpc.closed_loop import run_closed_loop
from loaded_plant import LoadedPlant, _data

W = MPCWeights(running=10.0, input=1e-3)


class Plant2:
    """y+ = 0.9 y + 0.1 u (2 outputs, 2 inputs)."""

    Ts, n_outputs, n_inputs = 0.1, 2, 2
    u_bounds = (-np.ones(2), np.ones(2))

    def reset(self):
        self.y = np.zeros(2)
        return self.y.copy()

    def step(self, u):
        self.y = 0.9 * self.y + 0.1 * np.asarray(u)
        return self.y.copy()


def _trajectories(seed=0, n=3, T=80):
    rng = np.random.default_rng(seed)
    plant, out = Plant2(), []
    for _ in range(n):
        u = rng.uniform(-1, 1, (T, 2))
        y = np.empty((T, 2))
        y[0] = plant.reset()
        for k in range(T - 1):
            y[k + 1] = plant.step(u[k])
        out.append(Trajectory(0.1 * np.arange(T), y, u))
    return out


def _controllers():
    data = _trajectories()
    lin = sk.LinearKoopman(sk.Monomials(2)).fit(data)
    bil = sk.BilinearKoopman(sk.Monomials(2)).fit(data)
    nl = sk.NonlinearKoopman(sk.Monomials(1)).fit(data)
    knmpc = KNMPC(nl, 3, W)
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    plan = OpenLoopPlan(np.zeros((20, 2)), np.zeros((19, 2)))
    loaded_plant = LoadedPlant(p=1, seed=3)
    lin_w = LoadedLinearKoopman(sk.Monomials(1)).fit(_data(loaded_plant, T=40))
    bil_w = LoadedBilinearKoopman(sk.Monomials(1)).fit(_data(LoadedPlant(p=1, bilinear=True, seed=4), T=40))
    return {
        "KMPC": KMPC(lin, 3, W),
        "KBMPC": KBMPC(bil, 3, W),
        "KNMPC": knmpc,
        "KNMPCLL": KNMPCLL(ca.Function("f", [x, u], [0.9 * x + 0.1 * u]), 2, plan, 3, W),
        "L-MPC": subspace_mpc(SubspaceModel(order=2, block_rows=5).fit(data), 3, W, n_past=3),
        "KLMPC": KLMPC(lin_w, 3, W, observer=LoadObserver(lin_w, n_window=5, n_update=2)),
        "KLBMPC": KLBMPC(bil_w, 3, W, w=[0.2]),
    }


@pytest.fixture(scope="module")
def controllers():
    return _controllers()


@pytest.mark.parametrize("name", ["KMPC", "KBMPC", "KNMPC", "KNMPCLL", "L-MPC", "KLMPC", "KLBMPC"])
def test_every_controller_meets_the_contract_and_runs_in_the_loop(controllers, name):
    ctl = controllers[name]
    assert isinstance(ctl, Controller)
    assert check_controller(ctl) is ctl
    assert ctl.horizon == 3 and ctl.n_inputs == 2
    res = run_closed_loop(Plant2(), ctl, np.tile([0.1, -0.1], (6, 1)), progress=False)
    assert res.trajectory.u.shape == (6, 2) and np.all(np.isfinite(res.trajectory.u))
    ctl.reset(np.array([0.1, 0.2]))
    out = ctl.step(np.zeros(2), np.zeros((3, 2)))
    assert isinstance(out, MPCResult) and out.u.shape == (2,)
    ctl.observe_applied(np.clip(out.u, -0.01, 0.01))
    with pytest.raises(ValueError, match=r"u: expected shape \(2,\)"):
        ctl.observe_applied(np.zeros(3))


def test_check_controller_names_what_is_missing():
    class StepOnly:
        def step(self, y, r):
            return None

    assert not isinstance(StepOnly(), Controller)
    with pytest.raises(TypeError, match="ctl: expected a softkoop.mpc.Controller .* StepOnly lacks horizon, "
                                        "n_inputs, n_ref, output_selection, Ts, observe_applied, reset"):
        check_controller(StepOnly(), "ctl")


def test_contract_members_have_defaults_in_one_base_and_wrappers_delegate_through_one_mechanism(controllers):
    from softkoop.hardware.playback import Playback
    from softkoop.mpc import ControllerBase, ControllerWrapper

    play = Playback(np.zeros((4, 2)))
    assert isinstance(play, ControllerBase) and check_controller(play) is play
    assert (play.n_ref, play.output_selection, play.Ts) == (None, None, None)
    kl = controllers["KLMPC"]
    assert isinstance(kl, ControllerWrapper)
    # nothing forwarded by hand: the contract members are the inner controller's, read through
    assert not {"horizon", "n_inputs", "n_ref", "output_selection", "Ts", "u_bounds"} & set(vars(kl))
    assert (kl.horizon, kl.n_ref, kl.Ts) == (kl.inner.horizon, kl.inner.n_ref, kl.inner.Ts)
    assert kl.output_selection is kl.inner.output_selection
    with pytest.raises(AttributeError, match=r"KLMPC \(wrapping KMPC\) has no attribute 'nonsense'"):
        kl.nonsense

    class Plain(ControllerWrapper):
        pass

    wrapped = Plain(controllers["KMPC"])
    out = run_closed_loop(Plant2(), wrapped, np.tile([0.1, -0.1], (6, 1)), progress=False)
    assert out.trajectory.u.shape == (6, 2) and wrapped.last_result is controllers["KMPC"].last_result
    with pytest.raises(TypeError, match="controller: expected a softkoop.mpc.Controller .* object lacks horizon"):
        Plain(object())
