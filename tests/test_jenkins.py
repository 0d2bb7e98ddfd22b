"""The P2 force at a change of rail slope against Jenkins' formula (irregularity reference [6]).

Jenkins et al. (1974) model the wheel and the track under it as two masses: the unsprung mass
M_u, in rigid contact with an equivalent track mass M_t on an equivalent track stiffness K_t and
damping C_t. A change of slope 2 alpha met at speed V gives, after the P1 impact, the P2 force

    P2 = P0 + 2 alpha V sqrt(M_u / (M_u + M_t)) (1 - C_t pi / (4 sqrt(K_t (M_u + M_t)))) sqrt(K_t M_u),

the formula the British railway standards quote for dipped joints. Here the track equivalents
are not assumed: they are the single-degree-of-freedom fit K_t - omega^2 M_t + i omega C_t to the
track's own dynamic stiffness 1 / receptance over 5-80 Hz (the P2 band, below the P1 range).
The rail profile is Jenkins' idealisation, one slope change of 2 alpha (a V dip would add the
transients of its entry and exit), and P2 is read as the peak of the contact force low-passed at
100 Hz. The formula is first order in the damping (the exact damped two-mass peak of the fitted
system is 9 % above it), so the dynamic increment P2 - P0 is checked to 12 %.
"""

import numpy as np
import pytest

from railsweep.kernels import presets, response, simulate
from railsweep.kernels.irregularity import RailProfile
from railsweep.kernels.simulation import evaluation_window, run_length

pytestmark = pytest.mark.slow

EVALUATION, RUN_IN, BOUNDARY = 8.0, 5.0, 5.0
DX = 0.01


def _track_equivalents(track):
    """(K_t [N/m], M_t [kg], C_t [N s/m]) fitted to 1 / receptance mid-span, 5-80 Hz."""
    frequency = np.linspace(5.0, 80.0, 76)
    omega = 2 * np.pi * frequency
    receptance = response.receptance(track, frequency, position=0.5 * track.sleeper_spacing)
    stiffness = 1.0 / receptance.receptance.values[:, 0]
    k_t, m_t = np.linalg.lstsq(np.column_stack([np.ones_like(omega), -omega**2]),
                               stiffness.real, rcond=None)[0]
    c_t = np.linalg.lstsq(omega[:, None], stiffness.imag, rcond=None)[0][0]
    return k_t, m_t, c_t


def _jenkins_p2(p0, total_angle, speed, m_u, k_t, m_t, c_t):
    return p0 + (total_angle * speed * np.sqrt(m_u / (m_u + m_t))
                 * (1 - c_t * np.pi / (4 * np.sqrt(k_t * (m_u + m_t)))) * np.sqrt(k_t * m_u))


@pytest.mark.parametrize("speed_kmh", [60.0, 100.0, 140.0])
def test_p2_force_at_a_slope_change__matches_jenkins(speed_kmh):
    track = presets.track("freight_685")
    wheel_mass = 900.0
    vehicle = presets.vehicle("quarter_bogie", wheel_mass=wheel_mass, bogie_mass=600.0,
                              extra_load=110e3)
    total_angle = 0.01                                        # 2 alpha [rad]
    length = run_length(vehicle, EVALUATION, RUN_IN, BOUNDARY)
    window_start, _ = evaluation_window(vehicle, EVALUATION, RUN_IN, BOUNDARY)
    x = np.arange(0.0, length + DX, DX)
    # the rail rises at 2 alpha from 2 m into the window (r > 0 is down)
    profile = RailProfile(0.0, DX, -total_angle * np.maximum(x - (window_start + 2.0), 0.0))
    speed = speed_kmh / 3.6
    res = simulate(track, vehicle, speed, contact="hertz", irregularity=profile,
                   evaluation_length=EVALUATION, run_in=RUN_IN, boundary=BOUNDARY)
    assert res.ok, res.reason
    p0 = float(vehicle.wheel_loads[0])
    inside = res.wheel_in_window()[:, 0]
    p2 = res.to_xarray().contact_force_lowpass.values[inside, 0].max()
    reference = _jenkins_p2(p0, total_angle, speed, wheel_mass, *_track_equivalents(track))
    assert reference - p0 > 0.15 * p0                       # a real P2, not a ripple
    assert p2 - p0 == pytest.approx(reference - p0, rel=0.12)
