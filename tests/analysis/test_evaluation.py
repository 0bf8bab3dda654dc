import numpy as np
import pytest

import softkoop as sk
from softkoop.analysis.evaluation import compare_models, history_length, score_models, windows, zero_response_error
from softkoop.analysis.metrics import mean_euclidean_error, nrmse, output_range
from softkoop.baselines import NARX, SubspaceModel, score_over_seeds
from softkoop.data.snapshots import add_measurement_noise


def _linear_data(n_traj, T, seed):
    rng = np.random.default_rng(seed)
    A = np.array([[0.9, 0.2], [-0.2, 0.85]])
    B = np.array([[0.4], [0.1]])
    out = []
    for _ in range(n_traj):
        u = rng.uniform(-1, 1, (T, 1))
        y = np.zeros((T, 2))
        y[0] = rng.normal(size=2)
        for k in range(T - 1):
            y[k + 1] = A @ y[k] + B @ u[k]
        out.append(sk.Trajectory(np.arange(T) * 0.1, y, u))
    return out


def test_compare_models_ranks_the_true_model_first_and_reports_failures():
    train, val = _linear_data(3, 200, 0), _linear_data(2, 100, 1)
    scores = compare_models({"linear rho=1": sk.LinearKoopman(sk.Monomials(1)),
                             "continuous (too little data)": sk.ContinuousKoopman(sk.Monomials(1))},
                            train[:1], val, progress=False)
    s = {x.name: x for x in scores}
    assert s["linear rho=1"].error < 1e-10 and not s["linear rho=1"].diverged
    assert s["linear rho=1"].n_basis == 4 and len(s["linear rho=1"].predictions) == 2
    # the zero response error is positive, so the normalized error is finite and tiny
    assert 0 <= s["linear rho=1"].normalized_error < 1e-9
    cont = s["continuous (too little data)"]
    assert (cont.failure == "") == np.isfinite(cont.error)


def test_zero_response_error_is_distance_to_the_reference():
    val = [sk.Trajectory([0.0, 1.0], [[3.0, 4.0], [0.0, 0.0]], [[0.0], [0.0]])]
    assert zero_response_error(val, np.zeros(2)) == pytest.approx(2.5)


def test_measurement_noise_is_seeded_and_validated():
    tr = _linear_data(1, 50, 0)
    a, b = add_measurement_noise(tr, 0.01, seed=3), add_measurement_noise(tr, 0.01, seed=3)
    assert np.array_equal(a[0].y, b[0].y)
    assert 0.005 < np.std(a[0].y - tr[0].y) < 0.015
    assert np.array_equal(a[0].u, tr[0].u)
    with pytest.raises(ValueError, match="std: expected finite values >= 0"):
        add_measurement_noise(tr, -1.0)


# -- the one scoring protocol (issue 12) -------------------------------------------------------
A_OSC = np.array([[0.95, 0.25], [-0.25, 0.95]])
B_OSC = np.array([[0.0], [0.3]])


def _oscillator(n_traj, T, seed):
    """y = x_1 of a lightly damped oscillator started far from rest: a state-space model needs history."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_traj):
        u = rng.uniform(-1, 1, (T, 1))
        x, ys = 3 * rng.normal(size=2), []
        for k in range(T):
            ys.append(x[:1].copy())
            x = A_OSC @ x + B_OSC @ u[k]
        out.append(sk.Trajectory(0.1 * np.arange(T), np.array(ys), u))
    return out


def test_same_history_reverses_the_unfair_ranking():
    train, val = _oscillator(3, 300, 0), _oscillator(4, 60, 1)
    noisy = add_measurement_noise(train, 0.02, seed=5)
    ss = SubspaceModel(order=2, block_rows=5).fit(train)          # exact, but needs its state estimated
    koop = sk.LinearKoopman(sk.Monomials(1), n_delays=1).fit(noisy)
    Y = np.vstack([v.y for v in val])
    # the old way: the state-space model starts from a steady-state guess (no history), Koopman gets d = 1
    unfair_ss = mean_euclidean_error(Y, np.vstack([ss.simulate(v.y[0], v.u[:-1]) for v in val]))
    unfair_koop = mean_euclidean_error(Y, np.vstack([koop.predict_trajectory(v) for v in val]))
    assert unfair_koop < 0.5 * unfair_ss
    # the protocol: both get the same h = 1 past sample and start on the same sample
    scores = {s.name: s for s in score_models({"ss": ss, "koop": koop}, val, y_range=output_range(train + val))}
    assert scores["ss"].history == scores["koop"].history == 1
    assert scores["ss"].n_windows == scores["koop"].n_windows == 4
    assert scores["ss"].error < 1e-9 < 0.1 < scores["koop"].error
    assert scores["koop"].mode == "lifted" and scores["ss"].mode == ""


def test_windows_depend_on_history_and_data_only():
    val = _oscillator(2, 50, 1)
    w = windows(val, 3, length=10, start=0)
    assert [(x.trial, x.start) for x in w] == [(0, 3), (0, 13), (0, 23), (0, 33), (1, 3), (1, 13), (1, 23), (1, 33)]
    assert [x.start for x in windows(val, 3, length=10, start=5, stride=20)] == [5, 25, 5, 25]
    assert [(x.trial, x.start, x.length) for x in windows(val, 2)] == [(0, 2, 47), (1, 2, 47)]
    assert history_length({"a": sk.LinearKoopman(n_delays=0), "b": NARX(delays=3)}) == 3
    assert history_length([sk.LinearKoopman(n_delays=0)]) == 1      # at least 1
    with pytest.raises(ValueError, match="trials: expected at least one window of 60 steps"):
        windows(val, 1, length=60)
    train = _oscillator(2, 200, 0)
    d2 = sk.LinearKoopman(sk.Monomials(1), n_delays=2).fit(train)
    with pytest.raises(ValueError, match="history: expected an integer >= 2, received 1"):
        score_models({"d2": d2}, val, y_range=[1.0], history=1)


def test_both_rollout_modes_are_scored_and_labelled():
    train, val = _oscillator(3, 200, 0), _oscillator(2, 60, 1)
    koop = sk.LinearKoopman(sk.Monomials(2), n_delays=1).fit(add_measurement_noise(train, 0.05, seed=1))
    ss = SubspaceModel(order=2, block_rows=5).fit(train)
    scores = score_models({"K": koop, "SS": ss}, val, y_range=output_range(train + val), both_modes=True)
    assert [(s.name, s.mode) for s in scores] == [("K, lifted", "lifted"), ("K, re-lifted", "re-lifted"), ("SS", "")]
    lifted, relifted = scores[0], scores[1]
    assert lifted.error != relifted.error                       # the modes differ for a degree-2 lift
    row = relifted.row()
    assert row["model"] == "K, re-lifted" and row["history"] == 1 and row["windows"] == 2 and "nrmse_y1" in row
    explicit = score_models({"K relift": (koop, {"relift": True})}, val, y_range=output_range(train + val))[0]
    assert explicit.mode == "re-lifted" and explicit.error == relifted.error


def test_compare_models_scores_predicted_samples_with_the_all_trials_range():
    train, val = _linear_data(3, 200, 0), _linear_data(2, 100, 1)
    s = compare_models({"koop": sk.LinearKoopman(sk.Monomials(1), n_delays=1)}, train, val, progress=False)[0]
    assert s.history == 1 and s.predictions[0].shape == val[0].y.shape
    np.testing.assert_array_equal(s.predictions[0][:2], val[0].y[:2])     # history and start are measured
    P = np.vstack([p[2:] for p in s.predictions])
    Y = np.vstack([v.y[2:] for v in val])
    rng_all = output_range(train + val)
    np.testing.assert_allclose(s.nrmse, nrmse(Y, P, y_range=rng_all))   # (3.68): range over all trials
    assert s.nrmse_std == pytest.approx(np.std(s.nrmse, ddof=1))
    assert s.error == pytest.approx(mean_euclidean_error(Y, P))


def test_score_over_seeds_reports_mean_and_spread():
    train, val = _oscillator(2, 200, 0), _oscillator(2, 60, 1)
    spread = score_over_seeds("NARX", lambda seed: NARX(hidden=5, delays=1, max_iter=40, seed=seed), [0, 1, 2],
                              train, val, y_range=output_range(train + val))
    errs = [s.error for s in spread.scores]
    assert len(set(errs)) == 3                                       # the seeds differ
    assert spread.error_mean == pytest.approx(np.mean(errs)) and spread.error_sd == pytest.approx(np.std(errs, ddof=1))
    again = score_over_seeds("NARX", lambda seed: NARX(hidden=5, delays=1, max_iter=40, seed=seed), [0, 1, 2],
                             train, val, y_range=output_range(train + val))
    assert [s.error for s in again.scores] == errs                   # bit-identical re-run
    with pytest.raises(ValueError, match="seeds: expected at least 3 seeds"):
        score_over_seeds("NARX", NARX, [0, 1], train, val, y_range=[1.0])


def test_history_covers_what_a_state_space_model_needs_to_observe_its_state():
    # order 6 with 2 outputs: y0 and 2 past samples give 6 equations for the 6 states, so h >= 2
    assert SubspaceModel(order=6).history_needed(2) == 2
    assert SubspaceModel(order=4).history_needed(2) == 1 and SubspaceModel(order=2).history_needed(1) == 1
    assert history_length([SubspaceModel(order=6), sk.LinearKoopman(n_delays=1)], n_outputs=2) == 2
    assert history_length([SubspaceModel(order=6)]) == 1             # unknown n: the minimum
    train, val = _oscillator(3, 200, 0), _oscillator(2, 60, 1)
    s = compare_models({"ss": SubspaceModel(order=3, block_rows=5)}, train, val, progress=False)[0]
    assert s.history == 2                                            # ceil(3 / 1) - 1


def test_one_score_type_for_scoring_fitting_and_seeds():
    import dataclasses

    from softkoop.analysis.evaluation import Score, mean_over_seeds

    train, val = _linear_data(3, 200, 0), _linear_data(2, 100, 1)
    fitted = compare_models({"koop": sk.LinearKoopman(sk.Monomials(1), n_delays=1)}, train, val, progress=False)[0]
    scored = score_models({"koop": fitted.model}, val, y_range=output_range(train + val), history=fitted.history)[0]
    assert type(fitted) is type(scored) is Score
    assert fitted.fit_time >= 0 and fitted.model is not None and scored.model is None
    # score_models' predictions carry the same given history as compare_models': one meaning of the field
    assert scored.predictions[0].shape == val[0].y.shape
    np.testing.assert_array_equal(scored.predictions[0], fitted.predictions[0])
    with pytest.raises(TypeError):
        Score("positional", "", 1)                      # keyword-only: no rows built from positions
    twin = dataclasses.replace(scored, error=2 * scored.error, nrmse=2 * scored.nrmse)
    m = mean_over_seeds("koop (mean of 2 seeds)", [scored, twin], [0, 1])
    assert m.error == pytest.approx(1.5 * scored.error) and m.seeds == (0, 1) and m.history == scored.history
    np.testing.assert_allclose(m.nrmse, 1.5 * scored.nrmse)
    with pytest.raises(ValueError, match="expected one score per seed"):
        mean_over_seeds("x", [scored], [0, 1])
    import softkoop.analysis.evaluation as ev
    with pytest.warns(DeprecationWarning, match=r"ModelScore moved to softkoop\.analysis\.score\.Score"):
        assert ev.ModelScore is Score
