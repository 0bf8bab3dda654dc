"""The load-aware test plant shared by the tests of softkoop.loads and softkoop.mpc (not a test module)."""
import numpy as np

from softkoop.data.trajectory import Trajectory


class LoadedPlant:
    """y+ = A(w) y + B u + sum_j u_j H_j(w) y + c(w): affine in [1; w], so the Ch. 5.1 models are exact."""

    def __init__(self, n=2, m=2, p=2, bilinear=False, seed=0):
        rng = np.random.default_rng(seed)
        self.n, self.m, self.p = n, m, p
        self.A = [0.6 * np.eye(n)] + [0.1 * rng.normal(size=(n, n)) for _ in range(p)]
        self.B = rng.normal(size=(n, m))
        self.c = [np.zeros(n)] + [0.2 * rng.normal(size=n) for _ in range(p)]
        self.H = [[0.05 * rng.normal(size=(n, n)) for _ in range(p + 1)] for _ in range(m)] if bilinear else None
        self.Ts, self.n_inputs, self.n_outputs = 0.1, m, n
        self.w = np.zeros(p)

    def step_from(self, y, u, w):
        wt = np.concatenate([[1.0], w])
        A = sum(a * s for a, s in zip(self.A, wt))
        yn = A @ y + self.B @ u + sum(c * s for c, s in zip(self.c, wt))
        if self.H is not None:
            for j in range(self.m):
                yn += u[j] * sum(h * s for h, s in zip(self.H[j], wt)) @ y
        return yn

    @property
    def u_bounds(self):
        return -np.ones(self.m), np.ones(self.m)

    def reset(self, w=None):
        if w is not None:
            self.w = np.asarray(w, float)
        self.y = np.zeros(self.n)
        return self.y.copy()

    def step(self, u):
        self.y = self.step_from(self.y, np.asarray(u, float), self.w)
        return self.y.copy()

    def trajectory(self, w, T, rng):
        u = rng.uniform(-1, 1, size=(T, self.m))
        y = np.zeros((T, self.n))
        for k in range(T - 1):
            y[k + 1] = self.step_from(y[k], u[k], w)
        return Trajectory(self.Ts * np.arange(T), y, u, np.tile(w, (T, 1)))


def _data(plant, n_traj=6, T=80, seed=1):
    rng = np.random.default_rng(seed)
    return [plant.trajectory(rng.uniform(-1, 1, plant.p), T, rng) for _ in range(n_traj)]
