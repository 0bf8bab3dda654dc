"""softkoop.loads.features: the Sec. 5.2 load vector [w1, w2, w1 w2]."""
import numpy as np
import pytest

from softkoop.data.trajectory import Trajectory
from softkoop.loads.features import product_load_features, with_load_features


def test_product_features_one_and_many():
    np.testing.assert_allclose(product_load_features([1.0, -0.5]), [1.0, -0.5, -0.5])
    W = np.array([[0.0, 1.0], [2.0, 3.0]])
    np.testing.assert_allclose(product_load_features(W), [[0.0, 1.0, 0.0], [2.0, 3.0, 6.0]])


def test_product_features_rejects_bad_shape():
    with pytest.raises(ValueError, match=r"w: expected shape \(2,\) or \(k, 2\)"):
        product_load_features([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="finite"):
        product_load_features([np.nan, 1.0])


def test_with_load_features_maps_every_row():
    t = np.arange(5) * 0.05
    tr = Trajectory(t, np.zeros((5, 6)), np.zeros((5, 3)), np.tile([1.0, np.pi / 3], (5, 1)))
    out = with_load_features([tr])
    assert out[0].w.shape == (5, 3)
    np.testing.assert_allclose(out[0].w[:, 2], np.pi / 3)
    with pytest.raises(ValueError, match="no load"):
        with_load_features(Trajectory(t, np.zeros((5, 6)), np.zeros((5, 3))))

