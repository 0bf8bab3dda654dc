"""Tests of softkoop.mpc.lmpc: the one L-MPC, a subspace model under K-MPC (thesis Ch. 4.3.5, Ch. 5.3)."""
import numpy as np
import pytest

from softkoop.baselines import SubspaceModel
from softkoop.mpc.lmpc import WindowStateEstimator, augmented_matrices, subspace_mpc
from softkoop.mpc import MPCWeights
from softkoop.data.trajectory import Trajectory

A = np.array([[0.9, 0.1, 0.0], [0.0, 0.8, 0.2], [0.0, 0.0, 0.7]])
B = np.array([[0.0, 0.1], [0.1, 0.0], [0.2, 0.1]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
OFF = np.array([0.3, -0.2])


def simulate(u, x0=np.zeros(3)):
    x, ys = x0.copy(), []
    for uk in u:
        ys.append(C @ x + OFF)
        x = A @ x + B @ uk
    return np.array(ys)


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 1, (2000, 2))
    return SubspaceModel(order=3).fit(Trajectory(0.1 * np.arange(2000), simulate(u), u))


def test_augmented_model_reproduces_simulate(model):
    Aa, Ba, Ca = augmented_matrices(model)
    rng = np.random.default_rng(1)
    u = rng.uniform(0, 1, (50, 2))
    y_ref = model.simulate(np.array([0.3, -0.2]), u)
    xa = np.append(model.initial_state(y_ref[0], u[0]), 1.0)
    ys = []
    for k in range(50):
        ys.append(Ca @ xa)
        xa = Aa @ xa + Ba @ u[k]
    assert np.allclose(np.array(ys), y_ref[:50], atol=1e-9)


def test_window_estimator_recovers_the_output_prediction(model):
    rng = np.random.default_rng(2)
    u = rng.uniform(0, 1, (40, 2))
    y = simulate(u, np.array([0.5, -0.3, 0.2]))
    est = WindowStateEstimator(model, 3)
    k = 30
    x = np.concatenate([y[k - 3:k + 1][::-1].ravel(), u[k - 3:k][::-1].ravel()])
    xa = est(x)
    Aa, Ba, Ca = augmented_matrices(model)
    assert np.allclose(Ca @ xa, y[k], atol=1e-6)                        # estimate reproduces y_k
    assert np.allclose(Ca @ (Aa @ xa + Ba @ u[k]), y[k + 1], atol=1e-6)  # and predicts y_{k+1}
    with pytest.raises(ValueError, match="snapshot state"):
        est(np.zeros(5))


def test_lmpc_tracks_a_set_point_on_the_identified_plant(model):
    ctrl = subspace_mpc(model, 15, MPCWeights(running=10.0, terminal=100.0, rate=1e-3), u_bounds=(0, 1))
    u_ss = np.array([0.5, 0.4])                                   # a reachable steady state
    target = C @ np.linalg.solve(np.eye(3) - A, B @ u_ss) + OFF
    x = np.zeros(3)
    for _ in range(80):
        y = C @ x + OFF
        u = ctrl.step(y, target).u
        assert np.all(u >= -1e-9) and np.all(u <= 1 + 1e-9)
        x = A @ x + B @ u
    assert np.linalg.norm(C @ x + OFF - target) < 1e-3


def test_too_short_estimator_window_is_refused(model):
    with pytest.raises(ValueError, match="n_past"):
        subspace_mpc(model, 10, MPCWeights(running=1.0, rate=1e-3), n_past=0)


def test_single_output_needs_a_window_as_long_as_the_state(model):
    one = SubspaceModel(order=3)
    rng = np.random.default_rng(3)
    u = rng.uniform(0, 1, (1500, 2))
    one.fit(Trajectory(0.1 * np.arange(1500), simulate(u)[:, :1], u))
    with pytest.raises(ValueError, match="observable"):
        subspace_mpc(one, 10, MPCWeights(running=1.0, rate=1e-3), n_past=1)
    assert subspace_mpc(one, 10, MPCWeights(running=1.0, rate=1e-3)).n_delays == 10   # default: the horizon


def test_unfitted_model_is_refused():
    with pytest.raises(ValueError, match="model: L-MPC needs a fitted model, received an unfitted SubspaceModel"):
        augmented_matrices(SubspaceModel())
    with pytest.raises(TypeError, match="model: L-MPC expects a fitted softkoop.baselines.SubspaceModel, "
                                        "received object"):
        subspace_mpc(object(), 5)


class LinearPlant:
    """x+ = A x + B u, y = C x + y0: a model of the subspace class, so it is identified exactly."""

    Ts, n_inputs, n_outputs = 0.1, 2, 2

    def __init__(self):
        self.A = np.array([[0.8, 0.1], [-0.1, 0.7]])
        self.B = np.array([[0.5, 0.0], [0.1, 0.4]])
        self.C = np.array([[1.0, 0.2], [0.0, 1.0]])
        self.y0 = np.array([0.3, -0.2])

    @property
    def u_bounds(self):
        return -np.ones(2), np.ones(2)

    def reset(self):
        self.x = np.zeros(2)
        return self.C @ self.x + self.y0

    def step(self, u):
        self.x = self.A @ self.x + self.B @ np.asarray(u, float)
        return self.C @ self.x + self.y0


def _plant_data(plant, rng, n=4, T=200):
    out = []
    for _ in range(n):
        u = rng.uniform(-1, 1, (T, 2))
        y = np.empty((T, 2))
        y[0] = plant.reset()
        for k in range(T - 1):
            y[k + 1] = plant.step(u[k])
        out.append(Trajectory(plant.Ts * np.arange(T), y, u))
    return out


def test_lmpc_in_closed_loop_reaches_a_set_point_without_offset_and_keeps_constraints():
    from softkoop.mpc.closed_loop import run_closed_loop
    plant = LinearPlant()
    model = SubspaceModel(order=2, block_rows=5).fit(_plant_data(plant, np.random.default_rng(0)))
    target = plant.y0 + plant.C @ np.linalg.solve(np.eye(2) - plant.A, plant.B @ np.array([0.4, -0.3]))
    ctrl = subspace_mpc(model, 8, MPCWeights(running=10.0, rate=1e-3), n_past=4, u_bounds=plant.u_bounds)
    res = run_closed_loop(plant, ctrl, np.tile(target, (80, 1)), progress=False)
    assert res.errors[-10:].max() < 1e-3
    assert np.all(np.abs(res.trajectory.u) <= 1.0 + 1e-9)
    # an output constraint y_0 <= target_0 - 0.05 holds (to the model's accuracy) and costs the offset
    cons = (np.array([[1.0, 0.0]]), np.zeros((1, 2)), np.array([target[0] - 0.05]))
    ctrl = subspace_mpc(model, 8, MPCWeights(running=10.0, rate=1e-3), n_past=4, u_bounds=plant.u_bounds,
                        constraints=cons)
    res = run_closed_loop(plant, ctrl, np.tile(target, (80, 1)), progress=False)
    assert res.trajectory.y[:, 0].max() <= target[0] - 0.05 + 1e-6
    assert abs(res.trajectory.y[-1, 0] - (target[0] - 0.05)) < 1e-3


def test_lmpc_rejects_a_non_integer_window():
    plant = LinearPlant()
    model = SubspaceModel(order=2, block_rows=5).fit(_plant_data(plant, np.random.default_rng(1), n=2, T=80))
    with pytest.raises(TypeError, match="n_past"):
        subspace_mpc(model, 5, n_past=2.5)
