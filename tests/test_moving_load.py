"""Moving constant force: Fryba's simply supported beam and the steady state on a damped
Winkler foundation, both against series / integral solutions computed here."""

import numpy as np
import pytest

from railsweep.kernels import presets, simulate
from railsweep.kernels.track import Track

RAIL = presets.UIC60
LOAD = 100e3


def _fryba_midspan(span, speed, times, n_modes=199):
    """Modal series for a constant force P crossing a simply supported Euler-Bernoulli beam
    from rest (Fryba, Vibration of Solids and Structures under Moving Loads, ch. 1):
    q_j'' + w_j^2 q_j = 2P/(mu L) sin(j pi v t / L), midspan w = sum q_j sin(j pi / 2)."""
    mu, ei = RAIL.mass_per_length, RAIL.bending_stiffness
    w = np.zeros_like(times)
    for j in range(1, n_modes + 1, 2):
        omega = (j * np.pi / span) ** 2 * np.sqrt(ei / mu)
        forcing = j * np.pi * speed / span
        amp = 2 * LOAD / (mu * span)
        if np.isclose(forcing, omega, rtol=1e-12):
            q = amp * (np.sin(omega * times) - omega * times * np.cos(omega * times)) / (2 * omega**2)
        else:
            q = amp / (omega**2 - forcing**2) * (np.sin(forcing * times)
                                                 - forcing / omega * np.sin(omega * times))
        w += q * np.sin(j * np.pi / 2)
    return w


@pytest.mark.parametrize("speed_parameter", [0.1, 0.25, 0.5, 0.62, 1.0])
def test_moving_force_on_simply_supported_beam__matches_fryba_series(speed_parameter):
    span = 10.0
    omega1 = (np.pi / span) ** 2 * np.sqrt(RAIL.bending_stiffness / RAIL.mass_per_length)
    critical = omega1 * span / np.pi            # speed parameter alpha = v / critical
    speed = speed_parameter * critical
    track = Track(rail=RAIL, beam="euler_bernoulli", foundation="none", end_condition="pinned",
                  length=span, sleeper_spacing=0.5, elements_per_bay=2, self_weight=False)
    dt = 2 * np.pi / omega1 / 4000
    res = simulate(track, presets.vehicle("moving_force", load=LOAD), speed, start=0.0,
                   travel=span, window=(0.0, span), dt=dt, probes=[span / 2],
                   speed_limit=None)
    ds = res.to_xarray()
    simulated = ds.probe_displacement.isel(probe=0).values
    series = _fryba_midspan(span, speed, ds.time.values)
    assert simulated.max() == pytest.approx(series.max(), rel=0.01)


def _steady_state_peak(ei, mu, k, c, speed):
    """max w(s) of the steady state EI w'''' + mu v^2 w'' - c v w' + k w = P delta(s) in the
    moving frame s = x - v t, by the Fourier integral w(s) = 1/pi Re int_0^inf W(xi) e^{i xi s}
    with W = P / (EI xi^4 - mu v^2 xi^2 + k - i c v xi)."""
    beta = (k / (4 * ei)) ** 0.25
    xi = np.linspace(0.0, 40 * beta, 80001)
    transform = LOAD / (ei * xi**4 - mu * speed**2 * xi**2 + k - 1j * c * speed * xi)
    s = np.linspace(-4 / beta, 4 / beta, 801)
    w = np.array([np.trapezoid((transform * np.exp(1j * xi * si)).real, xi) for si in s]) / np.pi
    return w.max()


@pytest.mark.parametrize("speed_ratio", [0.5, pytest.param(0.7, marks=pytest.mark.slow)])
def test_steady_moving_force_on_damped_winkler_beam__matches_fourier_solution(speed_ratio):
    ei, mu = RAIL.bending_stiffness, RAIL.mass_per_length
    k = 10e6                                   # soft foundation: critical speed ~ 515 m/s
    c = 2 * 0.1 * np.sqrt(k * mu)              # 10 % of critical damping
    critical = (4 * k * ei / mu**2) ** 0.25
    speed = speed_ratio * critical
    beta = (k / (4 * ei)) ** 0.25
    track = Track(rail=RAIL, beam="euler_bernoulli", foundation="winkler", winkler_stiffness=k,
                  winkler_damping=c, length=200.0, sleeper_spacing=0.6, elements_per_bay=4,
                  self_weight=False)
    res = simulate(track, presets.vehicle("moving_force", load=LOAD), speed, start=20.0,
                   travel=150.0, window=(0.0, 200.0), dt=2e-5, probes=[140.0],
                   speed_limit=None)   # up to 0.7 x 515 m/s: beyond the 600 km/h check
    simulated_peak = res.to_xarray().probe_displacement.isel(probe=0).values.max()
    static = LOAD * beta / (2 * k)
    daf_closed = _steady_state_peak(ei, mu, k, c, speed) / static
    assert daf_closed > 1.1                    # a real dynamic effect is being checked
    assert simulated_peak / static == pytest.approx(daf_closed, rel=0.02)


def _fryba_midspan_with_exit(span, speed, times, n_modes=199):
    """As :func:`_fryba_midspan`, continued after the force leaves at T = L / v by the free
    vibration of each mode from its state at T: q(t) = q(T) cos w(t - T) + q'(T)/w sin w(t - T)."""
    mu, ei = RAIL.mass_per_length, RAIL.bending_stiffness
    exit_time = span / speed
    w = np.zeros_like(times)
    for j in range(1, n_modes + 1, 2):
        omega = (j * np.pi / span) ** 2 * np.sqrt(ei / mu)
        forcing = j * np.pi * speed / span
        amp = 2 * LOAD / (mu * span) / (omega**2 - forcing**2)
        during = np.minimum(times, exit_time)
        q = amp * (np.sin(forcing * during) - forcing / omega * np.sin(omega * during))
        q_exit = amp * (np.sin(forcing * exit_time) - forcing / omega * np.sin(omega * exit_time))
        v_exit = amp * forcing * (np.cos(forcing * exit_time) - np.cos(omega * exit_time))
        after = times > exit_time
        s = times[after] - exit_time
        q[after] = q_exit * np.cos(omega * s) + v_exit / omega * np.sin(omega * s)
        w += q * np.sin(j * np.pi / 2)
    return w


@pytest.mark.parametrize("speed_parameter", [1.5, 2.5])
def test_moving_force_leaving_a_simply_supported_beam__matches_fryba_free_vibration(
        speed_parameter):
    span = 10.0
    omega1 = (np.pi / span) ** 2 * np.sqrt(RAIL.bending_stiffness / RAIL.mass_per_length)
    speed = speed_parameter * omega1 * span / np.pi
    period = 2 * np.pi / omega1
    track = Track(rail=RAIL, beam="euler_bernoulli", foundation="none", end_condition="pinned",
                  length=span, sleeper_spacing=0.5, elements_per_bay=2, self_weight=False)
    duration = span / speed + 1.5 * period
    res = simulate(track, presets.vehicle("moving_force", load=LOAD), speed, start=0.0,
                   duration=duration, window=(0.0, span), dt=period / 4000, probes=[span / 2],
                   speed_limit=None)   # 2.5 x the critical 103 m/s: beyond the 600 km/h check
    assert res.ok
    ds = res.to_xarray()
    assert ds.time.values[-1] == pytest.approx(duration, abs=res.setup.dt)
    series = _fryba_midspan_with_exit(span, speed, ds.time.values)
    # the case checked: the largest deflection comes after the force has left the span
    assert ds.time.values[np.argmax(series)] > span / speed
    simulated = ds.probe_displacement.isel(probe=0).values
    assert simulated.max() == pytest.approx(series.max(), rel=0.01)
    assert np.abs(simulated - series).max() < 0.02 * series.max()
    # off the track the force is gone: zero contact force, no rail under it
    off = ds.time.values > span / speed + 2 * res.setup.dt
    assert np.all(ds.contact_force.values[off, 0] == 0.0)
    assert np.all(np.isnan(ds.rail_displacement.values[off, 0]))


def test_duration_and_travel_together__are_refused():
    track = Track(rail=RAIL, beam="euler_bernoulli", foundation="none", end_condition="pinned",
                  length=10.0, sleeper_spacing=0.5, elements_per_bay=2, self_weight=False)
    with pytest.raises(ValueError, match="travel .* or duration"):
        simulate(track, presets.vehicle("moving_force"), 50.0, start=0.0, duration=0.1,
                 travel=5.0)


def test_vehicle_with_wheels__may_not_leave_the_track():
    track = presets.track("ballasted_uic60", n_supports=41)
    with pytest.raises(ValueError, match="only a moving force may leave"):
        simulate(track, presets.vehicle("quarter_bogie"), 50.0, start=20.0, duration=1.0)
