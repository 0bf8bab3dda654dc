"""Tests of softkoop.analysis.metrics on hand-computed numbers: RMSE / NRMSE (3.67-3.68), mean Euclidean
error (4.18) and the zero-response-normalized error of Fig. 3.4."""
import numpy as np
import pytest

from softkoop.analysis.metrics import (mean_euclidean_error, normalized_error, nrmse, nrmse_summary, output_range,
                                       rmse)
from softkoop.data.trajectory import Trajectory

Y = np.array([[0.0, 0.0], [1.0, 2.0], [2.0, 4.0]])
Y_HAT = np.array([[0.0, 1.0], [1.0, 2.0], [2.0, 1.0]])     # errors: column 0 none, column 1 (-1, 0, 3)


def test_rmse_by_hand():
    # (3.67): sqrt(sum_k (y_j[k] - yhat_j[k])^2 / N_total)
    np.testing.assert_allclose(rmse(Y, Y_HAT), [0.0, np.sqrt(10.0 / 3.0)], rtol=1e-15)
    np.testing.assert_allclose(rmse(Y, Y), [0.0, 0.0])


def test_nrmse_by_hand_with_the_range_of_the_scored_data_labelled():
    # the older variant, only when asked for by name: RMSE / (range of y) * 100 %, ranges 2 and 4
    np.testing.assert_allclose(nrmse(Y, Y_HAT, range_from="scored"), [0.0, 100.0 * np.sqrt(10.0 / 3.0) / 4.0],
                               rtol=1e-15)


def test_nrmse_range_over_all_trials_eq_3_68():
    # (3.68): y_min/max over ALL trials; a training trial reaching y_2 = 10 widens the range of column 1 to 10
    train = Trajectory([0.0, 1.0], [[-1.0, 10.0], [0.5, 0.0]], [[0.0], [0.0]])
    val = Trajectory([0.0, 1.0, 2.0], Y, np.zeros((3, 1)))
    np.testing.assert_array_equal(output_range([train, val]), [3.0, 10.0])
    expected = [0.0, 100.0 * np.sqrt(10.0 / 3.0) / 10.0]
    np.testing.assert_allclose(nrmse(Y, Y_HAT, trials=[train, val]), expected, rtol=1e-15)
    np.testing.assert_allclose(nrmse(Y, Y_HAT, y_range=[3.0, 10.0]), expected, rtol=1e-15)
    np.testing.assert_allclose(nrmse(Y, Y_HAT, trials=[train.y, Y]), expected, rtol=1e-15)


def test_nrmse_needs_exactly_one_normalization():
    with pytest.raises(ValueError, match="expected exactly one of y_range=, trials= or range_from='scored'.*received 0"):
        nrmse(Y, Y_HAT)
    with pytest.raises(ValueError, match="received 2"):
        nrmse(Y, Y_HAT, y_range=[1.0, 1.0], range_from="scored")
    with pytest.raises(ValueError, match="range_from: expected 'scored', received 'validation'"):
        nrmse(Y, Y_HAT, range_from="validation")
    with pytest.raises(ValueError, match=r"y_range: expected shape \(2,\), received \(3,\)"):
        nrmse(Y, Y_HAT, y_range=[1.0, 1.0, 1.0])
    with pytest.raises(TypeError, match="trials: expected a non-empty list"):
        nrmse(Y, Y_HAT, trials=Y)
    with pytest.raises(ValueError, match=r"trials\[1\]: expected 2 output columns, received 1"):
        output_range([Y, Y[:, :1]])


def test_nrmse_summary_std_uses_ddof_1_as_table_3_3():
    # Table 3.3, Koopman row: per-state NRMSE 2.4 2.0 2.9 1.7 1.5 2.0 -> Avg 2.1, Std. Dev. 0.5 (ddof = 1;
    # ddof = 0 would give 0.46); State Space 5.1 3.1 9.9 3.0 1.8 4.8 -> 4.6, 2.9 (ddof = 0: 2.6)
    mean, sd = nrmse_summary([2.4, 2.0, 2.9, 1.7, 1.5, 2.0])
    assert round(mean, 1) == 2.1 and round(sd, 1) == 0.5
    mean, sd = nrmse_summary([5.1, 3.1, 9.9, 3.0, 1.8, 4.8])
    assert round(mean, 1) == 4.6 and round(sd, 1) == 2.9
    assert nrmse_summary([1.0, np.inf]) == (np.inf, np.inf)
    with pytest.raises(ValueError, match="per_output: expected at least 2 outputs"):
        nrmse_summary([1.0])


def test_nrmse_constant_column_raises():
    y = np.column_stack([np.arange(4.0), np.full(4, 2.0)])
    with pytest.raises(ValueError, match=r"y_range: expected every output to vary.*constant columns \[1\]"):
        nrmse(y, y + 0.1, range_from="scored")


def test_mean_euclidean_error_by_hand():
    # (4.18): row distances (1, 0, 3) averaged over the steps
    assert mean_euclidean_error(Y, Y_HAT) == pytest.approx(4.0 / 3.0, rel=1e-15)
    a = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert mean_euclidean_error(a, np.zeros((2, 2))) == pytest.approx(2.5)


def test_normalized_error_by_hand():
    # Fig. 3.4: error of the prediction over that of the zero response (here: staying at the origin)
    zero = np.zeros_like(Y)
    expected = (4.0 / 3.0) / ((0.0 + np.sqrt(5.0) + np.sqrt(20.0)) / 3.0)
    assert normalized_error(Y, Y_HAT, zero) == pytest.approx(expected, rel=1e-14)
    assert normalized_error(Y, zero, zero) == pytest.approx(1.0)
    assert normalized_error(Y, Y, zero) == 0.0


def test_shape_mismatch_and_nan_in_data_raise():
    with pytest.raises(ValueError, match=r"y_hat: expected shape \(3, 2\), received \(2, 2\)"):
        rmse(Y, Y_HAT[:2])
    with pytest.raises(ValueError, match=r"y_ref: expected shape \(3, 2\), received \(3, 1\)"):
        mean_euclidean_error(Y, Y_HAT[:, :1])
    with pytest.raises(ValueError, match=r"y_zero: expected shape \(3, 2\), received \(1, 2\)"):
        normalized_error(Y, Y_HAT, np.zeros((1, 2)))
    bad = Y.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="y: expected finite values"):
        rmse(bad, Y_HAT)


def test_diverged_prediction_gives_infinite_error():
    # a simulation that diverged is inf after divergence (never NaN): the error is inf, not a number
    y_hat = Y_HAT.copy()
    y_hat[2] = np.inf
    assert np.isinf(rmse(Y, y_hat)).all()
    assert mean_euclidean_error(Y, y_hat) == np.inf
