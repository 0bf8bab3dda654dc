"""softkoop.systems.FirstOrderLag: the demo plant of the hardware stack."""
import numpy as np
import pytest

from softkoop.hardware.rigs import build_plant
from softkoop.systems import FirstOrderLag, check_plant


def test_the_lag_settles_at_gain_over_one_minus_pole():
    p = check_plant(FirstOrderLag(3, Ts=0.1, pole=0.5, gain=0.2), "plant")
    assert p.n_inputs == p.n_outputs == 3 and p.Ts == 0.1
    assert np.array_equal(p.reset(), np.zeros(3))
    np.testing.assert_allclose(p.step([1.0, 2.0, 0.0]), [0.2, 0.4, 0.0])
    for _ in range(60):
        y = p.step(np.full(3, 5.0))
    np.testing.assert_allclose(y, 5.0 * 0.2 / 0.5, rtol=1e-12)       # gain / (1 - pole) per volt
    y[:] = -1.0                                                         # a copy: the state is not exposed
    assert p.step(np.full(3, 5.0))[0] == pytest.approx(2.0)
    np.testing.assert_array_equal(p.u_bounds[1], np.full(3, 10.0))


def test_a_configuration_names_it_and_bad_values_are_named():
    assert build_plant("FirstOrderLag", {"Ts": 0.02}).Ts == 0.02
    with pytest.raises(ValueError, match="pole: expected a value in \\[0, 1\\), received 1.0"):
        FirstOrderLag(pole=1.0)
    with pytest.raises(ValueError, match="n_channels"):
        FirstOrderLag(0)
    with pytest.raises(ValueError, match="Ts"):
        FirstOrderLag(Ts=-1)
