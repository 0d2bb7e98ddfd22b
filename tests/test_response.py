"""The track on its own (kernels.response) against closed forms computed here."""

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.optimize import brentq

from railsweep.kernels import presets, response
from railsweep.kernels.track import GRAVITY, Track
from railsweep.kernels.vehicle import Vehicle

RAIL = presets.UIC60
EI = RAIL.bending_stiffness
SHEAR = RAIL.shear_stiffness          # kappa G A
MASS = RAIL.mass_per_length           # rho A


def _rotary(track: Track) -> float:
    """rho I of the track's rail mass: the beam's rotary inertia setting."""
    return RAIL.rotary_inertia_per_length if track.has_rotary_inertia else 0.0


# --- closed forms ------------------------------------------------------------------------------

def infinite_beam_receptance(x, foundation, omega, beam, rotary, bending=EI):
    """w(x) / F of an infinite beam on a foundation of dynamic stiffness ``foundation`` [N/m^2]
    under a harmonic point force at 0: w = (1/2pi) int W(k) e^{ikx} dk closed in the upper half
    plane, W = N(k) / P(k).

    Euler-Bernoulli / Rayleigh: P = EI k^4 - rho I w^2 k^2 + D, N = 1;
    Timoshenko (S = kappa G A): P = S EI k^4 + (D EI - S rho I w^2) k^2 + D (S - rho I w^2),
    N = EI k^2 + S - rho I w^2, with D = foundation - rho A w^2.
    """
    dynamic = foundation - MASS * omega**2
    if beam == "timoshenko":
        coeffs = [SHEAR * bending, 0.0, dynamic * bending - SHEAR * rotary * omega**2, 0.0,
                  dynamic * (SHEAR - rotary * omega**2)]

        def numerator(k):
            return bending * k * k + SHEAR - rotary * omega**2
    else:
        coeffs = [bending, 0.0, -rotary * omega**2, 0.0, dynamic]

        def numerator(k):
            return 1.0
    roots = np.roots(coeffs)
    upper = roots[roots.imag > 0]
    derivative = np.polyder(np.poly1d(coeffs))
    return complex(1j * sum(numerator(k) / derivative(k) * np.exp(1j * k * abs(x)) for k in upper))


def simply_supported_frequency(span, mode, beam, rotary):
    """Natural frequency [Hz] of mode ``mode`` of a simply supported span [m] (k = n pi / L):
    Euler-Bernoulli / Rayleigh w^2 = EI k^4 / (rho A + rho I k^2); Timoshenko the lower root of
    rho A rho I w^4 - (rho A (EI k^2 + S) + rho I S k^2) w^2 + S EI k^4 = 0."""
    k = mode * np.pi / span
    if beam == "euler_bernoulli":
        omega2 = EI * k**4 / (MASS + rotary * k * k)
    else:
        a2, a1, a0 = MASS * rotary, -(MASS * (EI * k * k + SHEAR) + rotary * SHEAR * k * k), \
            SHEAR * EI * k**4
        omega2 = -a0 / a1 if a2 == 0 else (-a1 - np.sqrt(a1 * a1 - 4 * a2 * a0)) / (2 * a2)
    return np.sqrt(omega2) / (2 * np.pi)


def _winkler(beam, elements_per_bay, length=60.0, stiffness=50e6, damping=0.0):
    return Track(rail=RAIL, beam=beam, foundation="winkler", winkler_stiffness=stiffness,
                 winkler_damping=damping, sleeper_spacing=0.6, elements_per_bay=elements_per_bay,
                 length=length, self_weight=False)


# --- static deflection ---------------------------------------------------------------------------

@pytest.mark.parametrize("elements_per_bay", [2, 4, 8])
def test_static_deflection_winkler_euler_bernoulli__matches_closed_form_anywhere_in_element(
        elements_per_bay):
    """Exact under the load for any xi and any mesh: the rail element is the exact static
    element of the beam on the foundation and the load point adds its clamped-element Green's
    function (round-off, ~1e-12, where the element interpolation alone erred by O((beta h)^4))."""
    rtol = 1e-9
    track = _winkler("euler_bernoulli", elements_per_bay)
    k, load = track.winkler_stiffness, 100e3
    beta = (k / (4 * EI)) ** 0.25
    h = track.element_length
    for xi in np.arange(10) / 10:
        x0 = 30.0 + xi * h
        ds = response.static_deflection(track, {x0: load})
        under = float(ds.deflection_under_load[0])
        assert under == pytest.approx(load * beta / (2 * k), rel=rtol), xi
        s = np.abs(ds.x.values - x0)
        hetenyi = load * beta / (2 * k) * np.exp(-beta * s) * (np.cos(beta * s) + np.sin(beta * s))
        assert np.abs(ds.rail_deflection.values - hetenyi).max() < rtol * hetenyi.max()
        assert float(ds.total_foundation_reaction) == pytest.approx(load, rel=1e-9)


@pytest.mark.parametrize("elements_per_bay", [2, 4, 8])
def test_static_deflection_winkler_timoshenko__matches_closed_form_anywhere_in_element(
        elements_per_bay):
    """As for Euler-Bernoulli: exact for any xi and any mesh (the exact Timoshenko element on the
    foundation, with its clamped Green's function under the load), to round-off."""
    track = _winkler("timoshenko", elements_per_bay)
    k, load = track.winkler_stiffness, 100e3
    closed = load * infinite_beam_receptance(0.0, k, 0.0, "timoshenko", 0.0).real
    h = track.element_length
    for xi in np.arange(10) / 10:
        ds = response.static_deflection(track, {30.0 + xi * h: load})
        assert float(ds.deflection_under_load[0]) == pytest.approx(closed, rel=1e-9), xi


@pytest.mark.parametrize("beam", ["euler_bernoulli", "timoshenko"])
def test_static_deflection_inside_element__equals_a_node_of_a_finer_mesh(beam):
    """On discrete supports the static solution is exact for any mesh: a load at xi inside an
    element of the 4-element bay deflects the rail as the same load at a node of a 40-element
    bay (the nodes of both meshes being exact)."""
    coarse = presets.track("ballasted_uic60", beam=beam, elements_per_bay=4, n_supports=61)
    fine = coarse.replace(elements_per_bay=40)
    for xi in (0.1, 0.3, 0.5, 0.7, 0.9):
        x0 = 18.0 + 0.15 * (1 + xi)
        a = response.static_deflection(coarse, [(x0, 100e3), (x0 + 0.6, 50e3)])
        b = response.static_deflection(fine, [(x0, 100e3), (x0 + 0.6, 50e3)])
        np.testing.assert_allclose(a.deflection_under_load, b.deflection_under_load, rtol=1e-8)
        np.testing.assert_allclose(a.pad_force, b.pad_force, rtol=1e-7, atol=1e-6)


@pytest.mark.parametrize("beam", ["euler_bernoulli", "timoshenko"])
def test_static_deflection_simply_supported_span__matches_closed_form_anywhere(beam):
    """Bare span L, load P at a (b = L - a): w(a) = P a^2 b^2 / (3 EI L) + [P a b / (kappa G A L)
    for Timoshenko], exact for any a, on a coarse mesh of 0.6 m elements."""
    span = 3.0
    track = Track(rail=RAIL, beam=beam, foundation="none", end_condition="pinned", length=span,
                  elements_per_bay=1, self_weight=False)
    for a in (0.1, 0.45, 1.23, 1.5, 2.77):
        b = span - a
        closed = a * a * b * b / (3 * EI * span) + (a * b / (SHEAR * span) if beam == "timoshenko"
                                                     else 0.0)
        ds = response.static_deflection(track, {a: 1.0})
        assert float(ds.deflection_under_load[0]) == pytest.approx(closed, rel=1e-9), a


def test_static_deflection__support_forces_carry_the_loads():
    track = presets.track("ballasted_uic60")                        # three-layer support
    ds = response.static_deflection(track, {0.3: 100e3})           # mid-span
    assert float(ds.total_ground_reaction) == pytest.approx(100e3, rel=1e-9)
    assert float(ds.pad_force.sum()) == pytest.approx(100e3, rel=1e-9)
    assert float(ds.ballast_force.sum()) == pytest.approx(100e3, rel=1e-9)
    near = ds.pad_force.sel(support=ds.support[np.isclose(ds.support_x, 0.0) |
                                               np.isclose(ds.support_x, 0.6)])
    assert near.values[0] == pytest.approx(near.values[1], rel=1e-9)   # symmetric about mid-span
    # the unsized preset is measured from a support: equal to a sized track's support
    sized = track.replace(n_supports=ds.sizes["support"])
    origin = ds.attrs["x_origin"]
    again = response.static_deflection(sized, {0.3 + origin: 100e3})
    np.testing.assert_allclose(again.deflection_under_load, ds.deflection_under_load, rtol=1e-12)


# --- receptance ----------------------------------------------------------------------------------

@pytest.mark.parametrize("beam, elements_per_bay", [("euler_bernoulli", 4), ("timoshenko", 16)])
def test_receptance_winkler__matches_infinite_beam(beam, elements_per_bay):
    """Direct and cross receptance of a long damped Winkler track vs the infinite beam: 1 % up to
    1.5 kHz, 2 % at 2 kHz (the Timoshenko element's mass converges as h^2: 16 elements per bay;
    with 4 it errs by 1.2 % at 1 kHz and 4 % at 2 kHz at a node)."""
    track = _winkler(beam, elements_per_bay, length=75.0, damping=50e3)
    frequencies = np.array([0.0, 20, 80, 140, 150, 200, 400, 700, 1000, 1500, 2000])
    offsets = np.array([0.0, 0.6, 1.5])
    ds = response.receptance(track, frequencies, 37.5, response_positions=37.5 + offsets)
    rotary = _rotary(track)
    for i, f in enumerate(frequencies):
        omega = 2 * np.pi * f
        for j, dx in enumerate(offsets):
            closed = infinite_beam_receptance(dx, 50e6 + 1j * omega * 50e3, omega, beam, rotary)
            model = complex(ds.receptance.values[i, j])
            tolerance = 1e-2 if f <= 1500 else 2e-2     # FE dispersion grows with f and dx
            assert abs(model - closed) <= tolerance * abs(closed), (f, dx, model, closed)


def test_receptance_hysteretic_rail_and_foundation__matches_infinite_beam():
    track = _winkler("euler_bernoulli", 4, length=75.0)
    frequencies = np.array([0.0, 100, 300, 1000])
    eta_rail, eta_foundation = 0.2, 0.5          # waves decay well before the ends
    ds = response.receptance(track, frequencies, 37.5,
                             loss_factors={"rail": eta_rail, "winkler": eta_foundation})
    for i, f in enumerate(frequencies):
        closed = infinite_beam_receptance(0.0, 50e6 * (1 + 1j * eta_foundation), 2 * np.pi * f,
                                          "euler_bernoulli", _rotary(track),
                                          bending=EI * (1 + 1j * eta_rail))
        assert complex(ds.receptance.values[i, 0]) == pytest.approx(closed, rel=5e-3)
    assert "hysteretic" in ds.attrs["damping_model"]


def test_receptance_loss_factors_equal_to_c_omega_over_k__reproduce_viscous_at_that_frequency():
    track = presets.track("ballasted_uic60")
    f0 = 250.0
    omega = 2 * np.pi * f0
    eta = {"pad": omega * track.pad_damping / track.pad_stiffness,
           "ballast": omega * track.ballast_damping / track.ballast_stiffness,
           "subgrade": omega * track.subgrade_damping / track.subgrade_stiffness}
    viscous = response.receptance(track, [f0], 0.3, response_positions=[0.0, 0.3])
    hysteretic = response.receptance(track, [f0], 0.3, response_positions=[0.0, 0.3],
                                     loss_factors=eta)
    np.testing.assert_allclose(hysteretic.receptance.values, viscous.receptance.values,
                               rtol=1e-9)


@pytest.mark.parametrize("beam", ["euler_bernoulli", "timoshenko"])
def test_receptance_at_zero_frequency__is_the_exact_static_flexibility(beam):
    """H(0) inside an element, direct and cross within the element, equals the static deflection
    of the simply supported span under a unit load (closed form with shear for Timoshenko)."""
    span = 3.0
    track = Track(rail=RAIL, beam=beam, foundation="none", end_condition="pinned", length=span,
                  elements_per_bay=1, self_weight=False)
    a, x = 1.43, 1.31                       # both inside the element [1.2, 1.8]
    ds = response.receptance(track, [0.0], a, response_positions=[a, x])
    b = span - a
    shear = 1 / SHEAR if beam == "timoshenko" else 0.0
    direct = a * a * b * b / (3 * EI * span) + a * b * shear / span
    cross = b * x * (span * span - b * b - x * x) / (6 * EI * span) + b * x * shear / span
    np.testing.assert_allclose(ds.receptance.values[0], [direct, cross], rtol=1e-9)


def test_receptance_default_margin__free_of_end_reflections():
    """The default model track (90 m beyond the points) gives the receptance of a track twice as
    long to 0.5 %, away from the pinned-pinned peak, with viscous and with hysteretic damping."""
    track = presets.track("ballasted_uic60")
    frequencies = np.geomspace(20.0, 2000.0, 120)
    away = np.abs(frequencies / response.pinned_pinned_frequency(track) - 1) > 0.05
    for loss_factors in (None, {"rail": 0.02, "pad": 0.25, "ballast": 1.0, "subgrade": 0.5}):
        default = response.receptance(track, frequencies, 0.3, loss_factors=loss_factors)
        longer = response.receptance(track, frequencies, 0.3, loss_factors=loss_factors,
                                     margin=180.0)
        assert default.attrs["model_length"] > 180.0
        np.testing.assert_allclose(default.receptance.values[away],
                                   longer.receptance.values[away], rtol=5e-3)


@pytest.mark.parametrize("beam, elements_per_bay", [("euler_bernoulli", 4), ("timoshenko", 16)])
def test_receptance_pinned_pinned_peak__matches_simply_supported_span(beam, elements_per_bay):
    track = presets.track("ballasted_uic60", beam=beam, elements_per_bay=elements_per_bay)
    closed = simply_supported_frequency(track.sleeper_spacing, 1, beam, _rotary(track))
    frequencies = np.linspace(0.85 * closed, 1.15 * closed, 241)
    ds = response.receptance(track, frequencies, 0.3, response_positions=[0.3, 0.0])
    mid = ds.receptance_magnitude.values[:, 0]
    peaks, _ = response.peak_frequencies(frequencies, mid)
    assert peaks.size == 1
    assert peaks[0] == pytest.approx(closed, rel=3e-3)
    # the support is a node of the pinned-pinned mode: the cross receptance is small there
    at_peak = np.argmin(np.abs(frequencies - peaks[0]))
    assert ds.receptance_magnitude.values[at_peak, 1] < 0.5 * mid[at_peak]
    assert response.pinned_pinned_frequency(track) == pytest.approx(closed, rel=1e-12)


def test_receptance_two_layer_smeared_support__peaks_match_closed_form():
    """Rail on pads, sleeper mass and ballast smeared per metre (supports every 0.1 m): the
    point receptance equals the infinite beam on the two-layer foundation of dynamic stiffness
    s_p* (s_b* - m_s w^2) / (s_p* + s_b* - m_s w^2); its two peaks lie near the 2-DOF
    frequencies of rail and sleeper mass per metre."""
    pad, pad_c = 100e6 / 0.6, 15e3 / 0.6           # per metre [N/m^2, N s/m^2]
    sleeper = 160.0 / 0.6                          # [kg/m]
    ballast, ballast_c = 50e6 / 0.6, 12e3 / 0.6
    a = 0.1
    track = Track(rail=RAIL, beam="euler_bernoulli", sleeper_spacing=a, elements_per_bay=1,
                  pad_stiffness=pad * a, pad_damping=pad_c * a, sleeper_mass=sleeper * a,
                  ballast_stiffness=ballast * a, ballast_damping=ballast_c * a, self_weight=False)
    frequencies = np.linspace(5.0, 600.0, 600)
    ds = response.receptance(track, frequencies, 0.0)
    closed = []
    for f in frequencies:
        omega = 2 * np.pi * f
        sp_, sb_ = pad + 1j * omega * pad_c, ballast + 1j * omega * ballast_c
        foundation = sp_ * (sb_ - sleeper * omega**2) / (sp_ + sb_ - sleeper * omega**2)
        closed.append(infinite_beam_receptance(0.0, foundation, omega, "euler_bernoulli",
                                               _rotary(track)))
    closed = np.array(closed)
    np.testing.assert_allclose(ds.receptance.values[:, 0], closed, rtol=5e-3)
    model_peaks, _ = response.peak_frequencies(frequencies, ds.receptance_magnitude.values[:, 0])
    closed_peaks, _ = response.peak_frequencies(frequencies, np.abs(closed))
    assert model_peaks.size == closed_peaks.size == 2
    np.testing.assert_allclose(model_peaks, closed_peaks, rtol=1e-3)
    two_dof = np.sqrt(sla.eigh(np.array([[pad, -pad], [-pad, pad + ballast]]),
                               np.diag([MASS, sleeper]), eigvals_only=True)) / (2 * np.pi)
    np.testing.assert_allclose(model_peaks, two_dof, rtol=2e-2)


# --- modes ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("beam, elements_per_bay, rtol", [("euler_bernoulli", 4, 5e-4),
                                                          ("timoshenko", 16, 2e-3)])
def test_modes_simply_supported_span__match_series(beam, elements_per_bay, rtol):
    span = 3.0
    track = Track(rail=RAIL, beam=beam, foundation="none", end_condition="pinned", length=span,
                  elements_per_bay=elements_per_bay, self_weight=False)
    ds = response.modes(track, 5)
    series = [simply_supported_frequency(span, n, beam, _rotary(track)) for n in range(1, 6)]
    np.testing.assert_allclose(ds.natural_frequency, series, rtol=rtol)
    # mode 1 is a half sine scaled to +1 at mid-span
    shape = ds.rail_mode_shape.values[0]
    x = ds.x.values
    np.testing.assert_allclose(shape, np.sin(np.pi * x / span), atol=1e-3)


def test_modes_discrete_track__lowest_modes_at_the_support_chain_frequency():
    """The long-wave modes of a uniform track bounce rail (its mass per bay), sleeper and ballast
    mass on pad, ballast and subgrade: the lowest natural frequencies cluster at the 3-DOF
    chain's first frequency (bending adds little at long wavelengths); the receptance peaks sit
    near its three frequencies."""
    track = presets.track("ballasted_uic60")
    rail_mass = MASS * track.sleeper_spacing
    pad, ballast, subgrade = track.pad_stiffness, track.ballast_stiffness, track.subgrade_stiffness
    stiffness = np.array([[pad, -pad, 0.0], [-pad, pad + ballast, -ballast],
                          [0.0, -ballast, ballast + subgrade]])
    masses = np.diag([rail_mass, track.sleeper_mass, track.ballast_mass])
    chain = np.sqrt(sla.eigh(stiffness, masses, eigvals_only=True)) / (2 * np.pi)
    f = response.modes(track, 4).natural_frequency.values
    np.testing.assert_allclose(f, chain[0], rtol=1e-3)
    frequencies = np.geomspace(20.0, 500.0, 300)
    ds = response.receptance(track, frequencies, 0.0)
    peaks, _ = response.peak_frequencies(frequencies, ds.receptance_magnitude.values[:, 0])
    np.testing.assert_allclose(peaks, chain, rtol=2e-2)


def test_modes_wheel_on_winkler_track__matches_closed_form_frequency():
    """A wheel mass m on its linearised Hertz spring k_H = 3/2 C_H^(2/3) P0^(1/3) on a Winkler
    rail: below the track's cut-on the coupled frequency solves m w^2 (1/k_H + H(w)) = 1 with
    H the (real) receptance of the infinite beam."""
    wheel_mass = 1100.0
    wheel = Vehicle("wheel", np.array([[wheel_mass]]), np.zeros((1, 1)), np.zeros((1, 1)),
                    np.array([wheel_mass * GRAVITY]), np.array([0]), np.array([0.0]),
                    wheel_radius=0.46, dof_names=("wheel",))
    hertz = 9.0e10
    k_hertz = 1.5 * hertz ** (2 / 3) * (wheel_mass * GRAVITY) ** (1 / 3)
    track = _winkler("euler_bernoulli", 4, length=40.0)
    rotary = _rotary(track)

    def mismatch(f):
        omega = 2 * np.pi * f
        h = infinite_beam_receptance(0.0, 50e6, omega, "euler_bernoulli", rotary).real
        return wheel_mass * omega**2 * (1 / k_hertz + h) - 1.0

    cut_on = np.sqrt(50e6 / MASS) / (2 * np.pi)
    closed = brentq(mismatch, 1.0, 0.99 * cut_on)
    ds = response.modes(track, 1, vehicle=wheel, position=20.0, hertz_constant=hertz)
    assert float(ds.natural_frequency[0]) == pytest.approx(closed, rel=1e-4)
    assert float(ds.vehicle_energy_fraction[0]) > 0.5
    # the same wheel inside an element: its spring is in series with the element flexibility
    inside = response.modes(track, 1, vehicle=wheel, position=20.05, hertz_constant=hertz)
    assert float(inside.natural_frequency[0]) == pytest.approx(closed, rel=1e-4)


def test_modes_full_car_on_track__body_modes_low_and_wheelsets_on_track():
    ds = response.modes(presets.track("ballasted_uic60"), 8, vehicle=presets.vehicle("full_car_hs"))
    f = ds.natural_frequency.values
    assert np.all(np.diff(f) >= -1e-9) and f[0] > 0
    assert f[0] < 2.0                                   # body bounce / pitch on the suspension
    assert np.all(ds.vehicle_energy_fraction.values[:6] > 0.99)


# --- outputs and inputs --------------------------------------------------------------------------

def test_every_returned_variable__has_units_and_long_name():
    track = presets.track("freight_685")
    datasets = [
        response.static_deflection(track, {0.0: 100e3}),
        response.static_deflection(_winkler("timoshenko", 4), {30.0: 1e3}),
        response.receptance(track, [10.0, 100.0], 0.0, response_positions=[0.0, 0.3425]),
        response.modes(track, 3, vehicle=presets.vehicle("quarter_bogie")),
    ]
    for ds in datasets:
        for name, variable in ds.variables.items():
            assert variable.attrs.get("units") and variable.attrs.get("long_name"), name


BAD_CALLS = {
    "loads_shape": (lambda t: response.static_deflection(t, [1.0, 2.0, 3.0]), "loads must be"),
    "load_off_track": (lambda t: response.static_deflection(t.replace(n_supports=11), {7.0: 1e3}),
                       "positions must lie on the 6.85 m track"),
    "negative_frequency": (lambda t: response.receptance(t, [-1.0], 0.0), "frequencies must"),
    "two_positions": (lambda t: response.receptance(t, [1.0], [0.0, 0.3]), "position must be one"),
    "unknown_layer": (lambda t: response.receptance(t, [1.0], 0.0, loss_factors={"sleeper": 0.1}),
                      "loss_factors: layer must be one of"),
    "absent_layer": (lambda t: response.receptance(t, [1.0], 0.0, loss_factors={"winkler": 0.1}),
                     "has no 'winkler' layer"),
    "negative_eta": (lambda t: response.receptance(t, [1.0], 0.0, loss_factors={"pad": -0.1}),
                     "loss_factors['pad'] must be a number >= 0"),
    "zero_modes": (lambda t: response.modes(t, 0), "n must be an integer >= 1"),
    "moving_force": (lambda t: response.modes(t, 2, vehicle=presets.vehicle("moving_force")),
                     "moving force without degrees of freedom"),
}


@pytest.mark.parametrize("case", sorted(BAD_CALLS))
def test_bad_input__one_line_value_error(case):
    call, expected = BAD_CALLS[case]
    with pytest.raises(ValueError) as info:
        call(presets.track("freight_685"))
    message = str(info.value)
    assert expected in message and "\n" not in message


# --- railsweep track -----------------------------------------------------------------------------

def test_track_subcommand__prints_tables_and_writes_png_and_csv(tmp_path, capsys):
    from railsweep.pipeline.cli import main

    png, csv = tmp_path / "receptance.png", tmp_path / "receptance.csv"
    code = main(["track", "--track", "ballasted_uic60", "--beam", "euler_bernoulli",
                 "--fmin", "20", "--fmax", "1600", "--points", "300", "--modes", "3",
                 "--vehicle", "quarter_bogie", "--plot", str(png), "--csv", str(csv)])
    out = capsys.readouterr().out
    assert code == 0
    for expected in ("static point load 100 kN", "at a support", "at mid-span", "pinned-pinned",
                     "lowest 3 natural frequencies", "quarter_bogie",
                     "modes of the undamped system; damping ratio = the dampers projected"):
        assert expected in out, expected
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert table.shape == (300, 5)
    # the printed pinned-pinned frequency is the mid-span peak near the simply supported span's
    line = next(line for line in out.splitlines() if "pinned-pinned" in line)
    found = float(line.split()[1])
    track = presets.track("ballasted_uic60", beam="euler_bernoulli")
    assert found == pytest.approx(simply_supported_frequency(0.6, 1, "euler_bernoulli",
                                                             _rotary(track)), rel=1e-2)


BAD_TRACK_ARGS = {
    "load": (["--load-kn", "-5"], "track.load_kn must be in (0, 10000] kN"),
    "beam": (["--beam", "rayleigh"], "track.beam must be one of"),
    "preset": (["--track", "slab"], "track preset must be one of"),
    "plot_suffix": (["--plot", "{tmp}/out.jpg"], "--plot must end in .png"),
    "csv_directory": (["--csv", "{tmp}/missing/out.csv"], "does not exist"),
    "vehicle_without_modes": (["--vehicle", "full_car_hs"], "needs --modes"),
    "band": (["--fmin", "100", "--fmax", "50"], "0 < fmin < fmax <= 20000 Hz"),
    "points_type": (["--points", "many"], "invalid int value"),
    "vehicle_preset": (["--modes", "2", "--vehicle", "tram"], "vehicle preset must be one of"),
    "loss_factor_format": (["--loss-factor", "pad"], "must be LAYER=ETA"),
    "loss_factor_layer": (["--receptance", "--loss-factor", "sleeper=0.1"],
                          "loss_factors: layer must be one of"),
}


@pytest.mark.parametrize("case", sorted(BAD_TRACK_ARGS))
def test_track_subcommand_bad_argument__one_line_exit_2(case, tmp_path, capsys):
    from railsweep.pipeline.cli import main

    argv, expected = BAD_TRACK_ARGS[case]
    assert main(["track", *(a.replace("{tmp}", str(tmp_path)) for a in argv)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.startswith("railsweep track: error: ") and "\n" not in err, err
    assert expected in err, err
    assert not list(tmp_path.iterdir())


def test_track_summary_line__takes_a_foundation_that_varies_along_the_track():
    from railsweep.pipeline.checks.track import _describe
    stiffness = np.linspace(40e6, 60e6, 200)
    track = Track(rail=presets.UIC60, foundation="winkler", winkler_stiffness=stiffness,
                  winkler_damping=30e3)
    line = _describe(track)
    assert f"{stiffness.mean() / 1e6:g} MN/m^2" in line and "along the track" in line
