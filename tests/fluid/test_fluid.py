"""Tests of softkoop.fluid (thesis Chapter 2: equations 2.3-2.33)."""
from __future__ import annotations

import numpy as np
import pytest

import softkoop.fluid as fl
from softkoop.fluid import designs as ds

FREE = fl.Free.from_degrees(0.080, 5e-3, 40.0)


# ---- a single FREE (2.5-2.10) -------------------------------------------------------------------
def test_constants_and_relaxed_geometry():
    g = np.radians(40.0)
    assert FREE.B == pytest.approx(0.080 / np.cos(g))                               # (2.5)
    assert FREE.N == pytest.approx(-0.080 * np.tan(g) / (2 * np.pi * 5e-3))         # (2.6)
    q0 = np.zeros(2)
    assert FREE.length(q0) == pytest.approx(0.080)                                  # (2.7)
    assert FREE.radius(q0) == pytest.approx(5e-3)                                   # (2.8)
    assert FREE.volume(q0) == pytest.approx(np.pi * 5e-3 ** 2 * 0.080)              # (2.9)


def test_jacobian_matches_finite_differences_of_volume():
    rng = np.random.default_rng(0)
    q = np.column_stack([rng.uniform(-5e-3, 5e-3, 20), rng.uniform(-1.0, 1.0, 20)])
    J = FREE.jacobian(q)                                                            # (2.10)
    h = np.array([1e-7, 1e-6])
    for k in range(2):
        e = np.zeros(2)
        e[k] = h[k]
        fd = (FREE.volume(q + e) - FREE.volume(q - e)) / (2 * h[k])
        np.testing.assert_allclose(J[:, k], fd, rtol=1e-6)
    H = FREE.volume_hessian(q)
    for k in range(2):
        e = np.zeros(2)
        e[k] = h[k]
        fd = (FREE.jacobian(q + e) - FREE.jacobian(q - e)) / (2 * h[k])
        np.testing.assert_allclose(H[:, :, k], fd, rtol=1e-5)


def test_relaxed_force_and_moment_closed_form():
    # at q = 0, (2.3) with (2.10): F = p pi R^2 (1 - 2 cot^2 G), M = p 2 pi R^3 cot G
    p, R, g = 1e5, 5e-3, np.radians(40.0)
    F, M = FREE.generalized_force(np.zeros(2), p)
    assert F == pytest.approx(p * np.pi * R ** 2 * (1 - 2 / np.tan(g) ** 2))
    assert M == pytest.approx(p * 2 * np.pi * R ** 3 / np.tan(g))
    assert fl.relaxed_force_ratio(g, R) == pytest.approx(F / M)
    # the McKibben angle arctan(sqrt 2) produces no axial force (Fig. 2.3d crosses zero)
    assert fl.relaxed_force_ratio(np.arctan(np.sqrt(2))) == pytest.approx(0.0, abs=1e-12)
    # chirality: opposite fiber angles give the same force and opposite moments
    F2, M2 = fl.Free(0.080, R, -g).generalized_force(np.zeros(2), p)
    assert (F2, M2) == pytest.approx((F, -M))


def test_axial_reversal_length():
    f = fl.Free.from_degrees(0.100, 5e-3, 48.0)
    l_rev = f.axial_reversal_length
    for dphi in (-0.5, 0.0, 0.5):
        assert f.jacobian([l_rev - f.L - 1e-6, dphi])[0] > 0 > f.jacobian([l_rev - f.L + 1e-6, dphi])[0]


@pytest.mark.parametrize("kwargs, match", [
    (dict(L=0.1, R=5e-3, Gamma=np.pi / 2), "Gamma"),
    (dict(L=0.1, R=5e-3, Gamma=-np.pi / 2), "Gamma"),
    (dict(L=0.1, R=5e-3, Gamma=0.0), "Gamma"),
    (dict(L=0.1, R=0.0, Gamma=0.5), "R"),
    (dict(L=0.1, R=-1e-3, Gamma=0.5), "R"),
    (dict(L=-0.1, R=5e-3, Gamma=0.5), "L"),
])
def test_invalid_geometry_raises(kwargs, match):
    with pytest.raises(fl.FreeGeometryError, match=match):
        fl.Free(**kwargs)


def test_length_beyond_fiber_length_raises():
    with pytest.raises(fl.FreeGeometryError, match=r"L \+ dl in \(0, B\)"):
        FREE.volume([FREE.B - FREE.L + 1e-6, 0.0])
    with pytest.raises(fl.FreeGeometryError, match="unwinds"):
        FREE.jacobian([0.0, -2 * np.pi * FREE.N])
    with pytest.raises(ValueError, match="p: expected gauge pressures >= 0"):
        FREE.generalized_force(np.zeros(2), -1.0)
    with pytest.raises(ValueError, match=r"q: expected shape \(2,\)"):
        FREE.volume([0.0, 0.0, 0.0])


# ---- elastomer, equilibrium and stiffness regression (2.11-2.13) ---------------------------------
def test_equilibrium_balances_forces():
    el = fl.LinearElastomer(2e4, 2.0, 0.06)
    load = np.array([0.0, -19e-3])
    eq = fl.solve_equilibrium(FREE, el, 80e3, load)
    assert eq.status is fl.EquilibriumStatus.CONVERGED
    net = FREE.generalized_force(eq.q, 80e3) + el.force(eq.q) + load
    np.testing.assert_allclose(net, 0.0, atol=1e-9)
    assert eq.q[1] > 0  # the FREE twists counter-clockwise (Gamma > 0) despite the load


def test_stiffness_regression_recovers_known_stiffness():
    truth = fl.LinearElastomer(1.5e4, 1.2, 0.15)
    p = np.linspace(0.0, 150e3, 31)  # above ~215 kPa this FREE has no equilibrium (it unwinds)
    q = fl.equilibrium_path(FREE, truth, p)
    reg = fl.StiffnessRegression(FREE).fit(q, p)                                    # (2.12-2.13)
    np.testing.assert_allclose(reg.K_, truth.K, rtol=1e-6)
    assert np.max(np.abs(reg.residual_)) < 1e-8
    # with a known external load the same regression still recovers K
    load = np.array([0.0, -10e-3])
    q_l = fl.equilibrium_path(FREE, truth, p, load)
    np.testing.assert_allclose(fl.StiffnessRegression(FREE).fit(q_l, p, load).K_, truth.K, rtol=1e-6)


def test_stiffness_regression_matches_pseudoinverse_with_noise():
    truth = ds.synthetic_truth(0.080)
    p = np.linspace(0.0, 300e3, 31)
    q = fl.synthetic_free_test(FREE, truth, p, None, ds.SYNTHETIC_NOISE, seed=3)
    reg = fl.StiffnessRegression(FREE).fit(q, p)
    Q = np.zeros((62, 3))
    Q[0::2, :2], Q[1::2, 1:] = q, q
    T = FREE.generalized_force(q, p).reshape(-1)
    np.testing.assert_allclose([reg.K_[0, 0], reg.K_[0, 1], reg.K_[1, 1]], np.linalg.pinv(Q) @ T, rtol=1e-8)
    with pytest.raises(ValueError, match="p: expected shape"):
        fl.StiffnessRegression(FREE).fit(q, p[:-1])
    with pytest.raises(ValueError, match=r"load: expected shape \(2,\) or \(31, 2\)"):
        fl.StiffnessRegression(FREE).fit(q, p, np.zeros((3, 2)))


def test_synthetic_data_is_seeded():
    truth = ds.synthetic_truth(0.080)
    p = np.linspace(0.0, 100e3, 6)
    a = fl.synthetic_free_test(FREE, truth, p, None, ds.SYNTHETIC_NOISE, seed=1)
    b = fl.synthetic_free_test(FREE, truth, p, None, ds.SYNTHETIC_NOISE, seed=1)
    c = fl.synthetic_free_test(FREE, truth, p, None, ds.SYNTHETIC_NOISE, seed=2)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


# ---- parallel combinations (2.17-2.22) -----------------------------------------------------------
def test_transmission_matches_thesis_2_28_to_2_30():
    arr = ds.thesis_platform()
    D = arr.transmissions()
    expected = [[0, 0, 1, 0, -0.013, 0], [0, 0, 1, 0.011, 0.006, 0], [0, 0, 1, -0.011, 0.006, 0]]
    for i in range(3):
        np.testing.assert_allclose(D[i][:, 0], expected[i], atol=1e-15)
        np.testing.assert_allclose(D[i][:, 1], [0, 0, 0, 0, 0, 1], atol=1e-15)
    d = np.array([0.1, -0.2, 0.3])
    a = np.array([0.3, 0.5, -0.2])
    np.testing.assert_allclose(fl.cross_matrix(d) @ a, np.cross(d, a))              # (2.17)


def test_jacobian_x_sums_actuator_wrenches():
    arr = ds.thesis_platform()
    x = np.array([3e-3, np.radians(10)])
    p = np.array([20e3, 50e3, 80e3])
    tau = arr.wrench(x, p)                                                          # (2.21)
    manual = sum(D @ f.generalized_force(x, pi) for D, f, pi in zip(arr.transmissions(), arr.frees, p))
    np.testing.assert_allclose(tau, manual)                                         # (2.20)
    assert arr.jacobian(x).shape == (3, 6)


def test_parallel_validation():
    f = ds.single_free()
    with pytest.raises(ValueError, match="axes"):
        fl.ParallelFrees((f,), [[0, 0, 0]], [[1.0, 0, 0]], 1e5)
    with pytest.raises(ValueError, match="p_max"):
        fl.ParallelFrees((f,), [[0, 0, 0]], [[0, 0, 1.0]], -1.0)
    with pytest.raises(ValueError, match=r"attachments: expected shape \(1, 3\)"):
        fl.ParallelFrees((f,), [[0, 0]], [[0, 0, 1.0]], 1e5)


# ---- force zonotope (2.23) -----------------------------------------------------------------------
def test_two_actuator_zonotope_is_its_parallelogram():
    arr = ds.thesis_platform().subset([0, 1])
    z = fl.force_zonotope(arr, [0.0, 0.0])
    g1, g2 = z.generators
    # hand computation: the parallelogram 0, g1, g1 + g2, g2, area |det [g1 g2]|
    assert z.measure == pytest.approx(abs(g1[0] * g2[1] - g1[1] * g2[0]))
    corners = np.array([[0, 0], g1, g1 + g2, g2])
    v = z.vertices
    assert len(v) == 4
    for c in corners:
        assert np.min(np.linalg.norm(v - c, axis=1)) < 1e-12
    # both FREEs contract, so the origin is a corner: no authority with two actuators
    assert not z.has_authority()
    assert z.contains((g1 + g2) / 2).all() and not z.contains(-(g1 + g2) / 2).any()


def test_zonotope_is_hull_of_vertex_pressures():
    arr = ds.thesis_platform()
    x = [0.0, np.radians(20)]
    z = fl.force_zonotope(arr, x)
    pts = arr.wrench(x, fl.vertex_pressures(arr.p_max))[:, [2, 5]]
    np.testing.assert_allclose(np.sort(z.points, axis=0), np.sort(pts, axis=0))
    # every force of the pressure set (2.33) lies inside
    inner = arr.wrench(x, ds.pressure_set())[:, [2, 5]]
    assert inner.shape == (125, 2) and z.contains(inner).all()
    assert z.support([1.0, 0.0]) == pytest.approx(z.extent("F_z")[1])


def test_authority_check_flags_fig_2_9_subset():
    arr = ds.four_free_example()
    flags = [fl.force_zonotope(arr.subset(range(k)), [0.0, 0.0]).has_authority() for k in (1, 2, 3, 4)]
    assert flags == [False, False, False, True]
    # the thesis's well-designed three-FREE platform has authority (Fig. 2.10)
    assert fl.force_zonotope(ds.thesis_platform(), [0.0, 0.0]).has_authority()


def test_contracting_force_vanishes_at_reversal_length():
    arr = ds.thesis_platform()
    dz = fl.crossing_state(lambda s: fl.force_zonotope(arr, [s, 0.0]).generators[:, 0].min(), (-0.03, 0.0))
    assert dz == pytest.approx(arr.frees[0].axial_reversal_length - 0.100, abs=1e-8)
    assert fl.force_zonotope(arr, [dz - 1e-4, 0.0]).extent("F_z")[0] == 0.0
    assert not fl.force_zonotope(arr, [dz - 1e-4, 0.0]).has_authority()


def test_pressure_set_and_components_validation():
    P = ds.pressure_set()
    assert P.shape == (125, 3) and P.max() == pytest.approx(103.4e3)
    with pytest.raises(ValueError, match="components"):
        fl.force_zonotope(ds.thesis_platform(), [0, 0], components=("F_q",))


def test_no_equilibrium_beyond_the_fold_raises():
    # with a linear spring the model's moment outgrows the stiffness as the fibers unwind
    el = fl.LinearElastomer(1.5e4, 1.2, 0.15)
    with pytest.raises(fl.EquilibriumError, match=r"pressures\[\d+\] = .* Pa: no equilibrium"):
        fl.equilibrium_path(FREE, el, np.linspace(0.0, 300e3, 31))


def test_three_component_zonotope_volume_is_parallelepiped():
    # three generators in (F_z, M_x, M_z): the zonotope is a parallelepiped of volume |det G|
    arr = ds.thesis_platform()
    z = fl.force_zonotope(arr, [0.0, 0.0], components=("F_z", "M_x", "M_z"))
    assert z.dim == 3 and len(z.vertices) == 8
    assert z.measure == pytest.approx(abs(np.linalg.det(z.generators)), rel=1e-9)


def test_flat_zonotope_has_zero_measure_and_segment_vertices():
    arr = ds.thesis_platform().subset([2])
    z = fl.force_zonotope(arr, [0.0, 0.0])
    assert z.rank == 1 and z.measure == 0.0 and z.margin == 0.0 and not z.has_authority()
    v = z.vertices
    assert len(v) == 2
    np.testing.assert_allclose(sorted(np.linalg.norm(v, axis=1)), [0.0, np.linalg.norm(z.generators[0])])
