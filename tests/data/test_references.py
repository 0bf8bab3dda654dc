"""Tests of softkoop.data.references (reference shapes of thesis Ch. 4.2, 4.3.5 and 5.3)."""
import logging

import numpy as np
import pytest
import scipy.io

from softkoop.data import references as R


def _speeds(ref):
    return np.linalg.norm(np.diff(ref.y, axis=0), axis=1) / ref.Ts


def test_polyline_is_traversed_at_constant_speed():
    ref = R.from_points([[0, 0], [1, 0], [1, 3]], Ts=0.1, duration=8.0)
    assert len(ref) == 81 and ref.Ts == pytest.approx(0.1)
    np.testing.assert_allclose(ref.y[0], [0, 0])
    np.testing.assert_allclose(ref.y[-1], [1, 3])
    v = _speeds(ref)
    np.testing.assert_allclose(np.delete(v, 20), 0.5, rtol=1e-9)     # 4 m in 8 s; sample 20 cuts the corner
    np.testing.assert_allclose(ref.y[20], [1, 0], atol=1e-12)           # corner reached at 2 s


def test_circle_radius_speed_and_closure():
    ref = R.circle(0.05, 10.0, centre=(0.1, -0.2), radius=0.1)
    np.testing.assert_allclose(np.linalg.norm(ref.y - [0.1, -0.2], axis=1), 0.1)
    np.testing.assert_allclose(ref.y[0], ref.y[-1], atol=1e-12)
    assert np.ptp(_speeds(ref)) < 1e-9


@pytest.mark.parametrize("make", [
    lambda: R.polygon(5, 0.05, 10.0, radius=0.1),
    lambda: R.star(0.05, 10.0, radius=0.1),
    lambda: R.block_m(0.05, 10.0),
])
def test_closed_shapes_return_to_start(make):
    ref = make()
    np.testing.assert_allclose(ref.y[0], ref.y[-1], atol=1e-12)
    assert len(ref) == 201


def test_star_pacman_geometry():
    st = R.star(0.05, 20.0, centre=(0, 0), radius=0.1, inner_ratio=0.4)
    r = np.linalg.norm(st.y, axis=1)
    assert r.max() == pytest.approx(0.1, rel=1e-3) and r.min() < 0.4 * 0.1 + 1e-3
    pm = R.pacman(0.05, 30.0, centre=(0.0, 0.0), radius=0.076, mouth=np.pi / 3)
    np.testing.assert_allclose(pm.y[0], 0.0)
    np.testing.assert_allclose(pm.y[-1], 0.0, atol=1e-12)
    ang = np.arctan2(pm.y[:, 1], pm.y[:, 0])
    assert np.all(np.abs(ang[np.linalg.norm(pm.y, axis=1) > 1e-6]) >= np.pi / 6 - 1e-9)   # nothing in the mouth


def test_block_m_fits_its_box_and_flips():
    ref = R.block_m(0.05, 30.0, centre=(1.0, 2.0), width=0.3, height=0.2)
    np.testing.assert_allclose(ref.y.min(0), [0.85, 1.9])
    np.testing.assert_allclose(ref.y.max(0), [1.15, 2.1])
    down = R.block_m(0.05, 30.0, centre=(1.0, 2.0), width=0.3, height=0.2, up=-1.0)
    np.testing.assert_allclose(down.y[:, 1] - 2.0, -(ref.y[:, 1] - 2.0))
    with pytest.raises(ValueError, match="style: expected"):
        R.block_m(0.05, 30.0, style="italic")


def test_three_link_m_is_reachable_and_starts_hanging():
    ref = R.three_link_m()                       # Ch. 4.2: 15 s at Ts = 0.05 s
    assert len(ref) == 301 and ref.duration == pytest.approx(15.0)
    np.testing.assert_allclose(ref.y[0], [0.0, 1.0])
    assert np.linalg.norm(ref.y, axis=1).max() <= 1.0 + 1e-12     # inside the 1 m reach (3 links, Ch. 3.2)
    corner = np.argmin(np.linalg.norm(ref.y - [-0.2, 0.9], axis=1))   # end of the lead-in
    assert np.linalg.norm(ref.y[corner:], axis=1).max() < 0.93


def test_from_mat_matches_thesis_way_points(thesis_data):
    ref = R.from_mat("star", Ts=0.083)          # Ch. 4.3.5 task 2: 120 s
    assert ref.name == "star_c11_8x8_120sec" and ref.duration == pytest.approx(120.0, abs=0.083)
    k = round(12.0 / 0.083 * 5)                  # way points every 12 s; 5th at 60 s = (5, -3.667) in
    np.testing.assert_allclose(ref.y[0], [0.0254, 0.0254])
    np.testing.assert_allclose(ref.y[k], np.array([5.0, -11 / 3]) * 0.0254, atol=0.08 * 0.0254)
    m = R.from_mat("blockM_c11_6x6_180sec.mat", Ts=0.5)
    assert len(m) == 361 and np.ptp(m.y[:, 0]) == pytest.approx(6 * 0.0254)


def test_embed_and_circle_3d():
    flat = R.circle(0.1, 5.0, radius=0.1)
    up = R.embed(flat, origin=(0, 0, 1.0), e1=(1, 0, 0), e2=(1, 0, 1))
    np.testing.assert_allclose(up.y[:, 1], 0.0, atol=1e-12)               # plane x-z through (0,0,1)
    np.testing.assert_allclose(np.linalg.norm(up.y - [0, 0, 1], axis=1), 0.1)
    c = R.circle_3d(0.05, 10.0, centre=(0.1, 0.2, -0.5), radius=0.1, normal=(0, 1, 1))
    assert c.y.shape == (201, 3)
    np.testing.assert_allclose((c.y - [0.1, 0.2, -0.5]) @ np.array([0, 1, 1]), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(c.y - [0.1, 0.2, -0.5], axis=1), 0.1)
    with pytest.raises(ValueError, match="e2: expected a direction not parallel"):
        R.embed(flat, e1=(1, 0, 0), e2=(2, 0, 0))
    with pytest.raises(ValueError, match="ref: expected a 2-D reference"):
        R.embed(c)


def test_window_pads_with_last_row():
    ref = R.Reference(np.arange(5) * 0.1, np.arange(10.0).reshape(5, 2))
    np.testing.assert_array_equal(R.window(ref, 0, 2), [[2, 3], [4, 5]])
    np.testing.assert_array_equal(ref.window(2, 4), [[6, 7], [8, 9], [8, 9], [8, 9]])
    np.testing.assert_array_equal(R.window(ref.y, 10, 1), [[8, 9]])
    with pytest.raises(ValueError, match="horizon: expected an integer >= 1"):
        R.window(ref, 0, 0)
    with pytest.raises(TypeError, match="k: expected an integer"):
        R.window(ref, 1.5, 2)


def test_bad_arguments():
    with pytest.raises(ValueError, match="Ts: expected a finite number > 0"):
        R.circle(0.0, 1.0)
    with pytest.raises(ValueError, match="points: expected at least 2 way points"):
        R.from_points([[0, 0]], 0.1, 1.0)
    with pytest.raises(ValueError, match="points: expected finite values"):
        R.from_points([[0, 0], [np.nan, 1]], 0.1, 1.0)
    with pytest.raises(ValueError, match=r"centre: expected shape \(2,\)"):
        R.star(0.1, 1.0, centre=(0, 0, 0))
    with pytest.raises(ValueError, match="t: expected strictly increasing"):
        R.Reference([0.0, 0.0], [[0, 0], [1, 1]])
    with pytest.raises(ValueError, match="mouth: expected an angle"):
        R.pacman(0.1, 1.0, mouth=7.0)


def test_from_mat_takes_the_unit_explicitly(tmp_path):
    # issue 12: a file in metres must not become a 2.5 cm block M by a silent inch default
    path = tmp_path / "my_square.mat"
    way = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]])      # a 10 cm square, metres
    scipy.io.savemat(path, {"ref": {"name": "my_square", "T": 3.0, "t": np.arange(4.0), "y": way}})
    with pytest.raises(ValueError, match="unit: cannot tell the length unit of .*my_square.mat.*pass unit="):
        R.from_mat(path, Ts=0.5)
    ref = R.from_mat(path, Ts=0.5, unit="m")
    np.testing.assert_allclose(ref.y[-1], [0.0, 0.1])
    np.testing.assert_allclose(R.from_mat(path, Ts=0.5, unit="cm").y[-1], [0.0, 0.001])
    np.testing.assert_allclose(R.from_mat(path, Ts=0.5, unit=0.5).y[-1], [0.0, 0.05])
    with pytest.raises(ValueError, match="unit: expected 'auto', one of .* received 'feet'"):
        R.from_mat(path, Ts=0.5, unit="feet")
    with pytest.raises(ValueError, match="unit: expected a finite number > 0"):
        R.from_mat(path, Ts=0.5, unit=-1.0)


def test_from_mat_logs_the_inch_unit_it_chose_for_a_thesis_file(caplog, thesis_data):
    # the thesis's own files are in inches: "auto" says so in the log
    with caplog.at_level(logging.INFO, logger="softkoop.data.references"):
        star = R.from_mat("star", Ts=0.083)
    assert "chose inch for star" in caplog.text
    np.testing.assert_allclose(star.y, R.from_mat("star", Ts=0.083, unit="inch").y)
