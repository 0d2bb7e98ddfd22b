"""Integrator checks: SDOF period elongation and HHT damping vs the algorithms' amplification
matrices, and the observed order of accuracy of the coupled kernel."""

import numpy as np
import pytest

from railsweep.kernels import irregularity, presets, simulate
from railsweep.kernels.integrate import integrate_linear, newmark_coefficients


def _amplification(omega_dt, alpha):
    """Hilber-Hughes-Taylor amplification matrix for (u, dt v, dt^2 a) of an undamped SDOF,
    written out from M a1 + (1+alpha) K u1 - alpha K u0 = 0 and the Newmark relations."""
    beta, gamma = (1 - alpha) ** 2 / 4, 0.5 - alpha
    w2 = omega_dt**2
    # unknowns at n+1: u1, V1 = dt v1, A1 = dt^2 a1 ; rows: equation of motion, u and v updates
    lhs = np.array([[(1 + alpha) * w2, 0.0, 1.0], [1.0, 0.0, -beta], [0.0, 1.0, -gamma]])
    rhs = np.array([[alpha * w2, 0.0, 0.0], [1.0, 1.0, 0.5 - beta], [0.0, 1.0, 1.0 - gamma]])
    return np.linalg.solve(lhs, rhs)


@pytest.mark.parametrize("alpha", [0.0, -0.05, -0.1, -0.3])
@pytest.mark.parametrize("steps_per_period", [10, 20, 40])
def test_sdof_period_and_decay__match_amplification_matrix(alpha, steps_per_period):
    omega = 2 * np.pi
    dt = 1.0 / steps_per_period
    eig = np.linalg.eigvals(_amplification(omega * dt, alpha))
    principal = eig[np.argmax(np.abs(eig.imag))]
    period_ratio = omega * dt / abs(np.angle(principal))      # numerical / exact period
    radius = abs(principal)
    n_steps = 100 * steps_per_period
    u = integrate_linear([[1.0]], [[0.0]], [[omega**2]], [1.0], [0.0], dt, n_steps, alpha)[:, 0]
    # period from the upward zero crossings over 100 periods
    crossings = np.flatnonzero((u[:-1] < 0) & (u[1:] >= 0))
    t_cross = (crossings - u[crossings] / (u[crossings + 1] - u[crossings])) * dt
    measured_period = np.polyfit(np.arange(t_cross.size), t_cross, 1)[0]
    assert measured_period / (2 * np.pi / omega) == pytest.approx(period_ratio, rel=1e-3)
    if alpha == 0.0:
        # average acceleration: no numerical damping, phase 2 atan(omega dt / 2)
        assert radius == pytest.approx(1.0, abs=1e-12)
        assert period_ratio == pytest.approx(omega * dt / (2 * np.arctan(omega * dt / 2)), rel=1e-12)
        assert np.abs(u).max() == pytest.approx(1.0, rel=1e-3)
    else:
        # amplitude after 100 periods decays as radius^n (spurious root decays much faster)
        peaks = np.abs(u[-2 * steps_per_period:]).max()
        expected = radius ** (n_steps - steps_per_period)
        assert peaks == pytest.approx(expected, rel=2e-2 + 1e-3 * steps_per_period)


def test_hht_coefficients__follow_hilber():
    assert newmark_coefficients(1e-4, 0.0) == (0.25, 0.5)
    beta, gamma = newmark_coefficients(1e-4, -0.3)
    assert beta == pytest.approx(1.3**2 / 4) and gamma == pytest.approx(0.8)
    with pytest.raises(ValueError, match="alpha"):
        newmark_coefficients(1e-4, 0.1)


@pytest.mark.parametrize("integrator", ["newmark", "hht"])
def test_coupled_kernel__is_second_order_in_dt(integrator):
    # A rail whose contact compliance is smooth in the wheel position (Rayleigh beam: Hermite
    # elements with rotary inertia; its clamped-element flexibility a^3 b^3 / (3 EI h^3) is C2
    # at the nodes) shows the integrator's order. With a Timoshenko rail the shear part of that
    # flexibility has a slope jump at every node (compensated by the IIE interpolation only
    # statically), which limits the observed order at these steps to about 1.5.
    track = presets.track("ballasted_uic60", elements_per_bay=2, beam="euler_bernoulli",
                          rotary_inertia=True)
    vehicle = presets.vehicle("quarter_bogie")
    profile = irregularity.sinusoid(3e-4, 2.0, 200.0, dx=0.005)
    forces = []
    base = 1.6e-4
    for refine in (1, 2, 4, 8):
        res = simulate(track, vehicle, 50.0, contact="hertz", irregularity=profile,
                       integrator=integrator, alpha=-0.05, dt=base / refine,
                       evaluation_length=2.0, run_in=1.0, boundary=3.0, travel=1.6)
        assert res.ok
        forces.append(res.record.contact_force[::refine, 0])
    e1 = np.abs(forces[0] - forces[1]).max()
    e2 = np.abs(forces[1] - forces[2]).max()
    e3 = np.abs(forces[2] - forces[3]).max()
    order = np.log2(e2 / e3)
    assert 1.8 < np.log2(e1 / e2) < 2.3 or 1.8 < order < 2.3
    assert 1.8 < order < 2.3
