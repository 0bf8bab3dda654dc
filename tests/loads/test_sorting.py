"""softkoop.loads.sorting: one pick-and-place trial (Sec. 5.3.6) on a plant that follows its input."""
from types import SimpleNamespace

import numpy as np
import pytest

from softkoop.data.references import Reference
from softkoop.loads.sorting import sort_object


class _Plant:
    """The 'tip' (outputs 0..2) goes where the input says: perfect tracking."""
    Ts = 0.1

    def reset(self, payload=None, seed=None):
        self.y = np.zeros(3)
        return self.y

    def step(self, u):
        self.y = np.asarray(u, float)
        return self.y


class _Controller:
    horizon = 3

    def __init__(self, estimate):
        self.w, self.estimating, self._est = np.zeros(1), True, estimate

    def reset(self):
        self.w = np.zeros(1)

    def step(self, y, ref):
        if self.estimating:
            self.w = np.array([self._est])
        return SimpleNamespace(u=np.asarray(ref)[0])


CUPS = 0.08 * np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 6)[:5]])


def _ref():
    t = np.arange(0, 2.0, 0.1)
    return Reference(t, np.column_stack([0.05 * np.cos(t), 0.05 * np.sin(t), np.full_like(t, -0.6)]))


def test_right_cup_is_sorted():
    r = sort_object(_Plant(), _Controller(0.13), 0.135, _ref(), CUPS, drop_time=6.0, cup_radius=0.045,
                    height=-0.655, tip=(0, 1, 2))
    assert r.cup == 2 and r.sorted and r.miss < 1e-9          # 130 g -> cup 100-150 g, reached exactly
    assert r.path.shape == (len(_ref()) - 1 + 60, 3)


def test_wrong_estimate_is_not_sorted():
    r = sort_object(_Plant(), _Controller(0.02), 0.135, _ref(), CUPS, drop_time=6.0, cup_radius=0.045,
                    height=-0.655, tip=(0, 1, 2))
    assert r.cup == 0 and not r.sorted


def test_bad_arguments():
    with pytest.raises(ValueError, match="cups"):
        sort_object(_Plant(), _Controller(0.1), 0.1, _ref(), np.zeros((2, 3)), drop_time=1.0, cup_radius=0.045,
                    height=0.0, tip=(0, 1, 2))
    with pytest.raises(TypeError, match="estimation_reference"):
        sort_object(_Plant(), _Controller(0.1), 0.1, np.zeros((5, 3)), CUPS, drop_time=1.0, cup_radius=0.045,
                    height=0.0, tip=(0, 1, 2))
