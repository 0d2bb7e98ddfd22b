"""The exact static element of a beam on a Winkler foundation (issue 11, section 1).

On ``foundation="winkler"`` the rail element is the homogeneous solution of the Timoshenko /
Euler-Bernoulli beam on the foundation (transfer matrix expm(A x) of y = [w, theta, E I theta',
Q]), so the nodal values are exact for nodal loads and the clamped element's Green's function
gives the deflection and moment anywhere in an element. References: scipy's expm, the plain beam
element (k -> 0) and the continuous infinite beam on a Winkler foundation (Fourier integrals and
Hetenyi's closed forms, computed here)."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse.linalg as spla
from scipy.integrate import quad

from railsweep.kernels import integrate, irregularity, presets, simulate
from railsweep.kernels.elements import (beam_element_matrices, beam_shape,
                                        clamped_element_response, curvature_shape_into,
                                        winkler_element_response, winkler_element_stiffness,
                                        winkler_shape_into, winkler_transfer_table)
from railsweep.kernels.track import Track, assemble

RAIL = presets.UIC60
EI = RAIL.bending_stiffness
BEAMS = ["timoshenko", "euler_bernoulli"]


def _shear(beam):
    """E I / (kappa G A) [m^2] (0 for Euler-Bernoulli)."""
    return EI / RAIL.shear_stiffness if beam == "timoshenko" else 0.0


@pytest.mark.parametrize("beam", BEAMS)
@pytest.mark.parametrize("h", [0.6, 0.15, 0.0375])
@pytest.mark.parametrize("k", [50e6, 1e9])
def test_transfer_series__matches_matrix_exponential(beam, h, k):
    table = winkler_transfer_table(RAIL, h, beam, k)
    a_mat = np.array([[0.0, 1.0, 0.0, _shear(beam) / EI], [0.0, 0.0, 1.0 / EI, 0.0],
                      [0.0, 0.0, 0.0, -1.0], [k, 0.0, 0.0, 0.0]])
    scale = np.array([h, 1.0, EI / h, EI / h**2])          # w, theta, m, Q of one element
    for xi in (0.3, 1.0):
        exact = sla.expm(a_mat * xi * h)
        series = np.polynomial.polynomial.polyval(xi, table[2:])
        np.testing.assert_allclose(series / scale[:, None] * scale[None, :],
                                   exact / scale[:, None] * scale[None, :], rtol=0, atol=1e-13)


@pytest.mark.parametrize("beam", BEAMS)
@pytest.mark.parametrize("h", [0.3, 0.075])
def test_winkler_element_without_foundation__is_the_plain_beam_element(beam, h):
    table = winkler_transfer_table(RAIL, h, beam, 0.0)
    stiffness, _, _, phi = beam_element_matrices(RAIL, h, beam)
    # the closed-form IIE / Hermite stiffness (Friedman & Kosmatka 1993)
    closed = EI / ((1 + phi) * h**3) * np.array([
        [12, 6 * h, -12, 6 * h], [6 * h, (4 + phi) * h * h, -6 * h, (2 - phi) * h * h],
        [-12, -6 * h, 12, -6 * h], [6 * h, (2 - phi) * h * h, -6 * h, (4 + phi) * h * h]])
    exact = winkler_element_stiffness(table)
    np.testing.assert_allclose(exact, closed, rtol=0, atol=1e-12 * np.abs(closed).max())
    np.testing.assert_allclose(exact, stiffness, rtol=0, atol=1e-9 * np.abs(closed).max())
    shape, curvature = np.zeros(4), np.zeros(4)
    for xi in (0.0, 0.2, 0.5, 0.85, 1.0):
        winkler_shape_into(xi, table, 0, shape)
        np.testing.assert_allclose(shape, beam_shape(xi, h, phi), rtol=0, atol=1e-14)
        winkler_shape_into(xi, table, 2, shape)
        curvature_shape_into(xi, h, phi, curvature)
        np.testing.assert_allclose(shape / EI, curvature, rtol=0, atol=1e-12 / h**2)
        for xi_load in (0.1, 0.5, 0.7):
            w, moment = winkler_element_response(xi, xi_load, table)
            w0, moment0 = clamped_element_response(xi, xi_load, h, EI, _shear(beam))
            assert w == pytest.approx(w0, rel=1e-12, abs=1e-21)
            assert moment == pytest.approx(moment0, rel=1e-12, abs=1e-12 * h)


@pytest.mark.parametrize("beam", BEAMS)
def test_winkler_element__stiffness_grows_by_the_consistent_foundation_matrix(beam):
    # d K / d k = int N^T N dx at k = 0 (envelope of the element's minimum energy)
    h, k = 0.15, 1e4
    _, _, foundation, _ = beam_element_matrices(RAIL, h, beam)
    plain = winkler_element_stiffness(winkler_transfer_table(RAIL, h, beam, 0.0))
    loaded = winkler_element_stiffness(winkler_transfer_table(RAIL, h, beam, k))
    np.testing.assert_allclose((loaded - plain) / k, foundation, rtol=0,
                               atol=1e-6 * np.abs(foundation).max())


def test_winkler_green_function__is_symmetric_and_vanishes_at_the_nodes():
    table = winkler_transfer_table(RAIL, 0.3, "timoshenko", 50e6)
    for a, b in ((0.2, 0.7), (0.45, 0.5), (0.1, 0.95)):
        assert winkler_element_response(a, b, table)[0] == pytest.approx(
            winkler_element_response(b, a, table)[0], rel=1e-12)          # Maxwell-Betti
        assert abs(winkler_element_response(0.0, a, table)[0]) < 1e-21
        assert abs(winkler_element_response(1.0, a, table)[0]) < 1e-21
    assert winkler_element_response(0.5, 0.0, table) == (0.0, 0.0)


# --- static point loads against the continuous beam on the foundation ------------------------

def _continuous(beam, k, load, distance=0.0, moment=False):
    """Infinite beam on a Winkler foundation k [N/m^2] under a point load P at 0: deflection
    w(d) = 1/pi int_0^inf P (1 + s q^2) cos(q d) / (E I q^4 + k (1 + s q^2)) dq, s = E I /
    (kappa G A) (0 for Euler-Bernoulli), or (moment=True) the sagging moment at the load,
    1/pi int_0^inf P E I q^2 / (E I q^4 + k (1 + s q^2)) dq."""
    s = _shear(beam)

    def denominator(q):
        return EI * q**4 + k * (1 + s * q * q)

    if moment:
        value = quad(lambda q: load * EI * q * q / denominator(q) / np.pi, 0.0, np.inf,
                     epsabs=0.0, epsrel=1e-13, limit=500)[0]
    elif distance == 0.0:
        value = quad(lambda q: load * (1 + s * q * q) / denominator(q) / np.pi, 0.0, np.inf,
                     epsabs=0.0, epsrel=1e-13, limit=500)[0]
    else:
        beta = (k / (4 * EI)) ** 0.25          # integrate in q / beta, an O(1) integrand
        value = quad(lambda z: k * (1 + s * (beta * z)**2) / denominator(beta * z), 0.0, np.inf,
                     weight="cos", wvar=beta * distance, epsabs=1e-12, limlst=200)[0]
        value *= load / (np.pi * k) * beta
    if s == 0.0:          # Hetenyi: w = P beta / (2 k) e^(-beta d) (cos + sin), M(0) = P / (4 beta)
        beta = (k / (4 * EI)) ** 0.25
        bd = beta * distance
        closed = load / (4 * beta) if moment else \
            load * beta / (2 * k) * np.exp(-bd) * (np.cos(bd) + np.sin(bd))
        assert value == pytest.approx(closed, rel=1e-9)
    return value


def _static(track, loads):
    """Deflection and sagging moment under each load of {x [m]: P [N]} from the assembled
    model: nodal solve plus the clamped element's response to the loads in the same element."""
    model = assemble(track)
    force = np.zeros(model.n_dof)
    for x, p in loads.items():
        dofs, weights = model.point_vector(x)
        force[dofs] += p * weights
    u = spla.spsolve(model.stiffness.tocsc(), force)
    out = []
    shape = np.zeros(4)
    for x in loads:
        element, xi = (v[0] for v in model.element_at(np.array([x])))
        dofs = model.element_dofs(int(element))
        nodal = u[dofs]
        winkler_shape_into(float(xi), model.element_table(element), 0, shape)
        w = shape @ nodal
        winkler_shape_into(float(xi), model.element_table(element), 2, shape)
        moment = -shape @ nodal
        for x_load, p in loads.items():
            e_load, xi_load = (v[0] for v in model.element_at(np.array([x_load])))
            if e_load == element:
                dw, dm = model.element_response(float(xi), float(xi_load), int(element))
                w += dw * p
                moment += dm * p
        out.append((w, moment))
    return out


@pytest.mark.parametrize("beam", BEAMS)
@pytest.mark.parametrize("elements_per_bay", [1, 2, 4, 8])
def test_static_point_load_at_a_node_and_inside_an_element__matches_continuous_beam(
        beam, elements_per_bay):
    k, load = 50e6, 100e3
    track = Track(rail=RAIL, beam=beam, foundation="winkler", winkler_stiffness=k,
                  sleeper_spacing=0.6, elements_per_bay=elements_per_bay, length=40.0,
                  self_weight=False)
    w_exact = _continuous(beam, k, load)
    m_exact = _continuous(beam, k, load, moment=True)
    h = track.element_length
    for xi in (0.0, 0.1, 0.5, 0.9):
        ((w, moment),) = _static(track, {20.0 + xi * h: load})
        assert w == pytest.approx(w_exact, rel=1e-9), xi
        assert moment == pytest.approx(m_exact, rel=1e-7), xi


@pytest.mark.parametrize("beam", BEAMS)
def test_two_static_loads_in_one_element__superpose_like_the_continuous_beam(beam):
    # the cross term of the clamped element's Green's function (two wheels in one element)
    k, loads = 50e6, {20.05: 100e3, 20.27: 60e3}
    track = Track(rail=RAIL, beam=beam, foundation="winkler", winkler_stiffness=k,
                  sleeper_spacing=0.6, elements_per_bay=2, length=40.0, self_weight=False)
    d = 20.27 - 20.05
    (w1, _), (w2, _) = _static(track, loads)
    assert w1 == pytest.approx(_continuous(beam, k, 100e3) + _continuous(beam, k, 60e3, d),
                               rel=1e-8)
    assert w2 == pytest.approx(_continuous(beam, k, 60e3) + _continuous(beam, k, 100e3, d),
                               rel=1e-8)


def test_kernel_contact_flexibility__uses_the_winkler_green_function():
    track = Track(rail=RAIL, beam="timoshenko", foundation="winkler", winkler_stiffness=50e6,
                  length=6.0)
    model = assemble(track)
    arrays = integrate.TrackArrays(
        factor=np.zeros((1, 1)), mass=np.zeros((1, 1)), mass_diagonals=np.zeros((1, 1)),
        stiffness=np.zeros((1, 1)), damping_rows=np.zeros(0, np.int64),
        damping_cols=np.zeros(0, np.int64), damping_values=np.zeros(0), gravity=np.zeros(1),
        node_w_dof=model.node_w_dof.astype(np.int64),
        node_theta_dof=model.node_theta_dof.astype(np.int64), dof_x=np.zeros(1),
        h=model.element_length, phi=model.phi, bending_stiffness=EI,
        shear_flexibility=track.shear_flexibility, winkler_tables=model.winkler_tables,
        winkler_element_table=model.winkler_element_table)
    element, xi = np.array([3, 3, 5]), np.array([0.2, 0.6, 0.5])
    s_mat = np.zeros((3, 3))
    integrate.add_element_flexibility(arrays, element, xi, s_mat)
    expected = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            if element[i] == element[j]:
                expected[i, j] = model.element_response(xi[i], xi[j], int(element[i]))[0]
    np.testing.assert_allclose(s_mat, expected, rtol=1e-14, atol=0)
    assert s_mat[0, 1] > 0 and s_mat[0, 2] == 0.0


@pytest.mark.parametrize("integrator", ["newmark", "hht"])
@pytest.mark.parametrize("beam", BEAMS)
def test_fast_kernel__matches_reference_solver_on_winkler_foundation(beam, integrator):
    # with HHT the moving field's inertia and foundation damping carry their own rates
    track = Track(rail=RAIL, beam=beam, foundation="winkler", winkler_stiffness=50e6,
                  winkler_damping=30e3, elements_per_bay=2)
    profile = irregularity.sinusoid(2e-4, 0.9, 200.0, dx=0.01)
    kwargs = dict(evaluation_length=2.0, run_in=1.0, boundary=3.0, travel=1.0, dt=1e-4,
                  irregularity=profile, contact="hertz", integrator=integrator)
    fast = simulate(track, presets.vehicle("quarter_bogie"), 83.3, **kwargs)
    slow = simulate(track, presets.vehicle("quarter_bogie"), 83.3, solver="reference", **kwargs)
    assert fast.ok and slow.ok
    for name in ("contact_force", "rail_displacement", "rail_moment"):
        a, b = getattr(fast.record, name), getattr(slow.record, name)
        assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max(), name


# --- foundation stiffness varying along the track (issue 14) --------------------------------

def _joined_beams(beam, k_left, k_right, load, load_x, x_eval):
    """Deflection w [m] and sagging moment [N m] at x_eval of an infinite beam with foundation
    k_left for x < 0 and k_right for x > 0 under a point load P at load_x: the continuous
    solution of y' = A(k) y, y = [w, theta, m = E I theta', Q] (w' = theta + Q / (kappa G A),
    theta' = m / E I, m' = -Q, Q' = k w), one exponential mode sum exp(lambda x) v per stretch
    of constant k: the two modes decaying to -inf on the far left, the two decaying to +inf on
    the far right, all four between step and load; y continuous at the step, Q jumping by -P at
    the load. Eigenvectors of the 4x4 A(k) only, nothing of the element code."""
    s = 1.0 / RAIL.shear_stiffness if beam == "timoshenko" else 0.0

    def modes(k):
        a_mat = np.array([[0.0, 1.0, 0.0, s], [0.0, 0.0, 1.0 / EI, 0.0],
                          [0.0, 0.0, 0.0, -1.0], [k, 0.0, 0.0, 0.0]])
        return np.linalg.eig(a_mat.astype(complex))

    first, last = min(0.0, load_x), max(0.0, load_x)
    jump_load = np.array([0.0, 0.0, 0.0, -load])
    lam_l, vec_l = modes(k_left)
    lam_r, vec_r = modes(k_right)
    left = vec_l[:, lam_l.real > 0], lam_l[lam_l.real > 0]
    right = vec_r[:, lam_r.real < 0], lam_r[lam_r.real < 0]
    stretches = [left]                     # (vectors, eigenvalues, reference x) per stretch
    if last > first:
        lam_m, vec_m = modes(k_right if load_x > 0 else k_left)
        stretches.append((vec_m, lam_m))
    stretches.append(right)
    starts = [first] + ([first] if last > first else []) + [last]
    counts = [v.shape[1] for v, _ in stretches]
    offsets = np.concatenate([[0], np.cumsum(counts)])
    n = offsets[-1]
    matrix = np.zeros((n, n), complex)
    rhs = np.zeros(n, complex)
    points = [first] + ([last] if last > first else [])
    for row, x_joint in enumerate(points):
        for side, sign in ((row, -1.0), (row + 1, 1.0)):
            vectors, lam = stretches[side]
            cols = slice(offsets[side], offsets[side + 1])
            matrix[4 * row:4 * row + 4, cols] = sign * vectors * np.exp(
                lam * (x_joint - starts[side]))
        rhs[4 * row:4 * row + 4] = jump_load if x_joint == load_x else 0.0
    coefficients = np.linalg.solve(matrix, rhs)
    boundaries = [first] + ([last] if last > first else [])
    side = int(np.searchsorted(boundaries, x_eval, side="right"))
    if x_eval == load_x:
        side = min(side, len(stretches) - 1)
    vectors, lam = stretches[side]
    state = vectors @ (coefficients[offsets[side]:offsets[side + 1]]
                       * np.exp(lam * (x_eval - starts[side])))
    assert np.abs(state.imag).max() <= 1e-9 * np.abs(state.real).max()
    return state.real[0], -state.real[2]


def test_joined_beams_oracle__is_hetenyi_for_one_k_and_continuous_at_the_load():
    k, load = 50e6, 100e3
    beta = (k / (4 * EI)) ** 0.25
    for d in (0.0, 0.7, -1.9):
        w, moment = _joined_beams("euler_bernoulli", k, k, load, 0.4, 0.4 + d)
        bd = beta * abs(d)
        assert w == pytest.approx(load * beta / (2 * k) * np.exp(-bd) * (np.cos(bd) + np.sin(bd)),
                                  rel=1e-10)
        assert moment == pytest.approx(load / (4 * beta) * np.exp(-bd) * (np.cos(bd) - np.sin(bd)),
                                       rel=1e-9, abs=1e-9 * load / beta)
    # w and M continuous across the load and across the step
    for x in (0.0, 0.3):
        below = _joined_beams("timoshenko", k, 4 * k, load, 0.3, x - 1e-9)
        above = _joined_beams("timoshenko", k, 4 * k, load, 0.3, x + 1e-9)
        np.testing.assert_allclose(below, above, rtol=1e-6)


def _step_track(beam, k_left, k_right, elements_per_bay, length=60.0, **changes):
    """A sized Winkler track with k_left on [0, length / 2] and k_right beyond (step at a node)."""
    track = Track(rail=RAIL, beam=beam, foundation="winkler", winkler_stiffness=k_left,
                  sleeper_spacing=0.6, elements_per_bay=elements_per_bay, length=length,
                  self_weight=False, **changes)
    k = np.where(track.element_positions() < length / 2, k_left, k_right)
    return track.replace(winkler_stiffness=k)


def test_uniform_winkler_stiffness_as_an_array__equals_the_scalar_bit_for_bit():
    scalar = Track(rail=RAIL, foundation="winkler", winkler_stiffness=50e6, winkler_damping=30e3,
                   elements_per_bay=2, length=30.0)
    n = scalar.n_elements
    array = scalar.replace(winkler_stiffness=np.full(n, 50e6), winkler_damping=np.full(n, 30e3))
    a, b = assemble(scalar), assemble(array)
    for name in ("stiffness", "mass", "damping"):
        assert (getattr(a, name) != getattr(b, name)).nnz == 0, name
    np.testing.assert_array_equal(a.gravity_load, b.gravity_load)
    np.testing.assert_array_equal(a.winkler_tables, b.winkler_tables)
    assert a.winkler_tables.shape[0] == 1
    profile = irregularity.sinusoid(2e-4, 0.9, 200.0, dx=0.01)
    kwargs = dict(evaluation_length=2.0, run_in=1.0, boundary=3.0, travel=1.0, dt=1e-4,
                  irregularity=profile, contact="hertz")
    vehicle = presets.vehicle("quarter_bogie")
    unsized = Track(rail=RAIL, foundation="winkler", winkler_stiffness=50e6,
                    winkler_damping=30e3, elements_per_bay=2)
    fast_scalar = simulate(unsized, vehicle, 50.0, **kwargs)
    sized = fast_scalar.setup.track
    m = sized.n_elements
    fast_array = simulate(sized.replace(winkler_stiffness=np.full(m, 50e6),
                                        winkler_damping=np.full(m, 30e3)), vehicle, 50.0, **kwargs)
    assert fast_scalar.ok and fast_array.ok
    for name in ("contact_force", "rail_displacement", "rail_moment", "wheel_displacement"):
        np.testing.assert_array_equal(getattr(fast_scalar.record, name),
                                      getattr(fast_array.record, name), err_msg=name)


@pytest.mark.parametrize("beam", BEAMS)
def test_static_load_far_from_a_step_in_k__matches_the_infinite_beam_of_the_local_k(beam):
    k_soft, k_stiff, load = 50e6, 200e6, 100e3
    track = _step_track(beam, k_soft, k_stiff, elements_per_bay=2, length=100.0)
    h = track.element_length
    # 25 m from the step and the ends: exp(-beta 25) < 2e-13 for the softer foundation
    for x, k in ((25.0 + 0.3 * h, k_soft), (75.0 + 0.6 * h, k_stiff)):
        ((w, moment),) = _static(track, {x: load})
        assert w == pytest.approx(_continuous(beam, k, load), rel=1e-11)
        assert moment == pytest.approx(_continuous(beam, k, load, moment=True), rel=1e-9)


@pytest.mark.parametrize("beam", BEAMS)
@pytest.mark.parametrize("elements_per_bay", [1, 4])
def test_static_load_at_and_near_a_step_in_k__matches_two_joined_semi_infinite_beams(
        beam, elements_per_bay):
    k_soft, k_stiff, load = 50e6, 400e6, 100e3
    track = _step_track(beam, k_soft, k_stiff, elements_per_bay)
    model = assemble(track)
    assert model.winkler_tables.shape[0] == 2
    h, step = track.element_length, 30.0
    for offset in (0.0, 0.4 * h, -0.3 * h, 1.5 * h + 0.2 * h, -2.0 * h):
        ((w, moment),) = _static(track, {step + offset: load})
        w_exact, m_exact = _joined_beams(beam, k_soft, k_stiff, load, offset, offset)
        assert w == pytest.approx(w_exact, rel=1e-11), offset
        assert moment == pytest.approx(m_exact, rel=1e-10, abs=1e-12 * load * h), offset
    # the nodal deflections along the rail under the load at the step
    force = np.zeros(model.n_dof)
    dofs, weights = model.point_vector(step)
    force[dofs] += load * weights
    u = spla.spsolve(model.stiffness.tocsc(), force)
    for x in (step - 2.4, step - 0.6, step + 0.6, step + 1.8):
        node = int(round(x / model.element_length))
        assert u[model.node_w_dof[node]] == pytest.approx(
            _joined_beams(beam, k_soft, k_stiff, load, 0.0, x - step)[0], rel=1e-10,
            abs=1e-12 * _joined_beams(beam, k_soft, k_stiff, load, 0.0, 0.0)[0])


@pytest.mark.parametrize("beam", BEAMS)
def test_static_equilibrium_of_a_wheel_next_to_a_step_in_k__matches_two_joined_beams(beam):
    # the simulation's static state: wheel on its Hertz spring, the clamped-element
    # flexibility of the element under the wheel with that element's own k
    k_soft, k_stiff = 50e6, 400e6
    track = _step_track(beam, k_soft, k_stiff, elements_per_bay=2)
    vehicle = presets.vehicle("quarter_bogie")
    for offset in (0.35 * track.element_length, -0.6 * track.element_length):
        result = simulate(track, vehicle, 0.0, duration=1e-4, start=30.0 + offset,
                          window=(0.0, track.total_length), dt=1e-4)
        assert result.ok
        load = float(vehicle.wheel_loads[0])
        assert result.record.contact_force[0, 0] == pytest.approx(load, rel=1e-9)
        w_exact, m_exact = _joined_beams(beam, k_soft, k_stiff, load, offset, offset)
        assert result.record.rail_displacement[0, 0] == pytest.approx(w_exact, rel=1e-10)
        assert result.record.rail_moment[0, 0] == pytest.approx(m_exact, rel=1e-9)


def test_static_deflection_and_receptance_on_a_step__carry_the_load_with_the_local_k():
    from railsweep.kernels.response import receptance, static_deflection
    k_soft, k_stiff, load = 50e6, 400e6, 100e3
    track = _step_track("timoshenko", k_soft, k_stiff, elements_per_bay=4)
    ds = static_deflection(track, {30.07: load})
    assert float(ds["total_foundation_reaction"]) == pytest.approx(load, rel=1e-9)
    assert float(ds["deflection_under_load"][0]) == pytest.approx(
        _joined_beams("timoshenko", k_soft, k_stiff, load, 0.07, 0.07)[0], rel=1e-9)
    x = ds["x"].values
    k_local = np.where(x < 30.0, k_soft, k_stiff)
    inside = (x > 0.1) & (x < 59.9) & (np.abs(x - 30.0) > 1e-9)
    np.testing.assert_allclose(ds["foundation_pressure"].values[inside],
                               k_local[inside] * ds["rail_deflection"].values[inside], rtol=1e-14)
    h0 = receptance(track, [0.0], 30.07)["receptance"].values[0, 0]
    assert h0.real * load == pytest.approx(float(ds["deflection_under_load"][0]), rel=1e-9)


def test_modes_of_a_step_in_k__the_lowest_lives_on_the_soft_side():
    from railsweep.kernels.response import modes
    k_soft, k_stiff = 50e6, 400e6
    track = _step_track("euler_bernoulli", k_soft, k_stiff, elements_per_bay=1, length=40.0)
    ds = modes(track, n=2)
    m = RAIL.mass_per_length
    f_soft = np.sqrt(k_soft / m) / (2 * np.pi)      # a rigid rail on the soft foundation
    f0 = float(ds["natural_frequency"][0])
    assert f_soft * (1 - 1e-3) <= f0 <= f_soft * 1.05
    shape = ds["rail_mode_shape"].values[0]
    soft = ds["x"].values < 20.0
    assert np.sum(shape[soft] ** 2) > 0.9 * np.sum(shape ** 2)


def test_fast_kernel__matches_reference_solver_on_a_winkler_transition_and_hanging_zone():
    from railsweep.kernels.simulation import evaluation_window, run_length
    vehicle = presets.vehicle("quarter_bogie")
    kwargs = dict(evaluation_length=4.0, run_in=2.0, boundary=3.0, dt=1e-4, contact="hertz")
    window_start, _ = evaluation_window(vehicle, 4.0, 2.0, 3.0)
    track = Track(rail=RAIL, foundation="winkler", winkler_stiffness=50e6, winkler_damping=30e3,
                  elements_per_bay=2).sized_for(run_length(vehicle, 4.0, 2.0, 3.0))
    track = irregularity.stiffness_transition(track, window_start + 1.0, 3.0, 1.0,
                                              layers=("winkler_stiffness", "winkler_damping"))
    track = irregularity.hanging_zone(track, window_start + 2.5, 0.6, factor=0.0)
    assert np.count_nonzero(track.layer("winkler_stiffness") == 0.0) == 2
    fast = simulate(track, vehicle, 30.0, **kwargs)
    slow = simulate(track, vehicle, 30.0, solver="reference", **kwargs)
    assert fast.ok and slow.ok
    for name in ("contact_force", "rail_displacement", "rail_moment"):
        a, b = getattr(fast.record, name), getattr(slow.record, name)
        assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max(), name
    # the transition and the void are felt: the contact force varies beyond the static load
    assert np.ptp(fast.record.contact_force[:, 0]) > 1e-3 * vehicle.wheel_loads[0]
