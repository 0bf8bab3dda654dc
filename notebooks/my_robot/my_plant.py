"""A two-chamber soft bending actuator that is not part of softkoop: the plant of "Your own robot".

Two pressure chambers side by side (inputs: valve commands 0-10 V) bend a 0.3 m segment and
stretch it. Each chamber's pressure follows its command with a first-order lag; the tip
position (x, z) in m follows from the bending angle and the length (constant curvature).
softkoop needs only these six members (its Plant contract): Ts, n_inputs, n_outputs, u_bounds,
reset() and step(u).
"""
import numpy as np


class BendingSegment:
    def __init__(self, Ts=0.1, tau=0.4, length=0.3, bend=0.12, stretch=0.004):
        self.Ts, self.n_inputs, self.n_outputs = Ts, 2, 2
        self.u_bounds = (np.zeros(2), np.full(2, 10.0))
        self.a = np.exp(-Ts / tau)                    # pressure lag per step
        self.length, self.bend, self.stretch = length, bend, stretch
        self.p = np.zeros(2)

    def _tip(self):
        theta = self.bend * (self.p[0] - self.p[1])   # rad, chamber 0 bends one way, chamber 1 the other
        ell = self.length + self.stretch * self.p.sum()
        if abs(theta) < 1e-9:
            return np.array([0.0, ell])
        return ell / theta * np.array([1.0 - np.cos(theta), np.sin(theta)])

    def reset(self):
        self.p = np.zeros(2)
        return self._tip()

    def step(self, u):
        u = np.clip(np.asarray(u, float), *self.u_bounds)
        self.p = self.a * self.p + (1.0 - self.a) * u
        return self._tip()
