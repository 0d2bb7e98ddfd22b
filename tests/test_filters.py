"""kernels/filters.py: the Butterworth filters against their closed-form response and against
scipy.signal (the reference the module replaces), and Welch's estimate against scipy.signal's."""

import re

import numpy as np
import pytest
from scipy import signal

from railsweep.kernels import filters

EPS = np.finfo(float).eps
# (kind, edges [Hz], fs [Hz]): the runs' filters at a vertical run's and a coarse rate
CASES = [("lowpass", 20.0, 1e3), ("lowpass", 100.0, 2e4), ("lowpass", 20.0, 2e4),
         ("bandpass", (0.4, 10.0), 1e3), ("bandpass", (0.4, 10.0), 2e4),
         ("bandpass", (0.1, 4.5), 2e4), ("highpass", 0.4, 2e4)]


def _response(sections, frequency, fs):
    """|H(exp(i 2 pi f / fs))| of the cascade, from its sections' polynomials, in extended
    precision: near z = 1 a section's denominator is ~ (1 - |p|)^2 ~ 1e-8 at 20 kHz, so double
    precision would leave eps / 1e-8 of it."""
    angle = 2 * np.pi * np.longdouble(frequency) / np.longdouble(fs)
    z = np.cos(angle) + 1j * np.sin(angle)
    h = np.ones_like(z)
    for b0, b1, b2, a0, a1, a2 in sections.astype(np.longdouble):
        h *= (b0 + b1 / z + b2 / z**2) / (a0 + a1 / z + a2 / z**2)
    return float(np.abs(h))


def _circle_distance(sections):
    """1 - the largest pole radius: a section's a2 is its poles' |p|^2."""
    return 1.0 - np.sqrt(sections[:, 5].max())


@pytest.mark.parametrize("kind, edges, fs", CASES)
def test_butterworth__is_minus_3_db_at_each_edge_and_1_in_the_pass_band(kind, edges, fs):
    # the analog Butterworth |H|^2 = 1 / (1 + eps^(2N)) with eps = 1 at a (pre-warped) edge,
    # and 1 at the pass band's reference point (DC, Nyquist, or the centre sqrt(w_l w_u));
    # within what double-precision sections can hold: a pole pair d = 1 - |p| from the circle
    # is held by a1 = -2 Re p and a2 = |p|^2 to within eps, which moves its response near it by
    # up to ~ eps / d^2 (4e-13 at 1 kHz, 2e-6 for the 0.1 Hz edge at 20 kHz)
    sections = filters.butterworth_sections(kind, edges, fs)
    tolerance = max(EPS / _circle_distance(sections) ** 2, 1e-13)
    assert sections.shape == (filters.FILTER_ORDER // 2 * (2 if kind == "bandpass" else 1), 6)
    for edge in np.atleast_1d(edges):
        assert _response(sections, edge, fs) == pytest.approx(np.sqrt(0.5), rel=tolerance)
    if kind == "lowpass":
        reference = 0.0
    elif kind == "highpass":
        reference = 0.5 * fs
    else:
        warped = np.tan(np.pi * np.asarray(edges) / fs)
        reference = fs / np.pi * np.arctan(np.sqrt(warped[0] * warped[1]))
    assert _response(sections, reference, fs) == pytest.approx(1.0, rel=tolerance)


@pytest.mark.parametrize("kind, edges, fs", CASES)
def test_butterworth_sections__are_scipy_signals_within_rounding(kind, edges, fs):
    # the same poles, zeros, pairing and order of sections: the coefficients differ by a few
    # rounding errors of the largest
    mine = filters.butterworth_sections(kind, edges, fs)
    scipys = signal.butter(filters.FILTER_ORDER, edges, btype=kind, fs=fs, output="sos")
    np.testing.assert_allclose(mine, scipys, rtol=0, atol=8 * EPS * np.abs(scipys).max())


@pytest.mark.parametrize("kind, edges, fs", CASES)
@pytest.mark.parametrize("walk", [False, True])
def test_zero_phase__is_scipy_sosfiltfilt_within_the_sections_conditioning(kind, edges, fs, walk):
    # Both run the same recursion on coefficients a few rounding errors apart. A relative
    # change eps of a pole radius near the unit circle, 1 - |p| = d, moves the section's
    # response near its resonance by ~ eps / d, and the recursion carries it over the pole's
    # memory of ~ 1 / d samples: the outputs differ by ~ eps / d^2 of their size (white noise,
    # and a random walk, whose power sits at the lowest frequencies, near the poles)
    rng = np.random.default_rng(11)
    values = rng.normal(size=(6000, 3))
    values = values.cumsum(axis=0) if walk else values
    mine = filters.butterworth_sections(kind, edges, fs)
    scipys = signal.butter(filters.FILTER_ORDER, edges, btype=kind, fs=fs, output="sos")
    out = filters.zero_phase(mine, values, filters.MAX_PAD_ROWS)
    expected = signal.sosfiltfilt(scipys, values, axis=0, padlen=filters.MAX_PAD_ROWS)
    bound = 4 * EPS / _circle_distance(mine) ** 2
    np.testing.assert_allclose(out, expected, rtol=0, atol=bound * np.abs(expected).max())


def test_zero_phase__keeps_a_constant_and_pads_short_histories_as_scipy():
    # the passes start from the steady state under their first sample: a constant comes out
    # unchanged (the low pass's DC gain 1), a history shorter than the padding pads n - 1 rows
    sections = filters.butterworth_sections("lowpass", 20.0, 1e3)
    np.testing.assert_allclose(filters.zero_phase(sections, np.full((300, 2), 7.5), 27), 7.5,
                               rtol=1e-12)
    values = np.random.default_rng(3).normal(size=(15, 2))
    scipys = signal.butter(4, 20.0, fs=1e3, output="sos")
    np.testing.assert_allclose(filters.butterworth_lowpass(values, 1e-3, 20.0),
                               signal.sosfiltfilt(scipys, values, axis=0, padlen=14),
                               rtol=0, atol=1e-12 * np.abs(values).max())


def test_filters__keep_the_shape_and_leave_what_they_cannot_filter():
    values = np.random.default_rng(4).normal(size=(200, 2, 3))
    assert filters.butterworth_lowpass(values, 1e-3, 20.0).shape == values.shape
    np.testing.assert_array_equal(filters.butterworth_lowpass(values, 1e-3, 20.0)[:, 1, 2],
                                  filters.butterworth_lowpass(values[:, 1, 2], 1e-3, 20.0))
    assert np.array_equal(filters.butterworth_lowpass(values, 1e-3, 600.0), values)  # > Nyquist
    assert np.array_equal(filters.butterworth_lowpass(values[:12], 1e-3, 20.0), values[:12])
    assert np.array_equal(filters.butterworth_bandpass(values, 1e-3, 600.0, 700.0), values)
    high = signal.butter(4, 0.4, btype="highpass", fs=1e3, output="sos")
    np.testing.assert_allclose(filters.butterworth_bandpass(values, 1e-3, 0.4, 800.0),
                               signal.sosfiltfilt(high, values, axis=0, padlen=27),
                               rtol=0, atol=1e-9 * np.abs(values).max())


@pytest.mark.parametrize("kind, edges, message", [
    ("notch", 10.0, "kind must be one of lowpass, highpass, bandpass"),
    ("lowpass", 600.0, re.escape("edges of a lowpass must be one frequency in (0, 500) Hz")),
    ("bandpass", (10.0, 0.4), "edges of a bandpass must be two increasing frequencies"),
    ("bandpass", 10.0, "two increasing frequencies")])
def test_butterworth_sections__refuses_what_it_cannot_design(kind, edges, message):
    with pytest.raises(ValueError, match=message):
        filters.butterworth_sections(kind, edges, 1e3)
    with pytest.raises(ValueError, match="order must be an even number"):
        filters.butterworth_sections("lowpass", 10.0, 1e3, order=3)


def test_hann_window__is_scipys_periodic_hann():
    for n in (2, 8, 255, 1024):
        np.testing.assert_allclose(filters.hann_window(n), signal.get_window("hann", n),
                                   rtol=0, atol=4 * EPS)


@pytest.mark.parametrize("nperseg", [256, 255, 1000, 4000])
def test_welch__is_scipy_signal_welch_within_rounding(nperseg):
    # the same segments, window, mean removal, density scaling and one-sided doubling; the
    # FFTs are two builds of pocketfft (a few rounding errors of the largest value); a segment
    # longer than the record is the record
    values = np.random.default_rng(6).normal(size=(2, 3, 3000))
    frequency, density = filters.welch(values, 100.0, nperseg)
    expected_f, expected = signal.welch(values, fs=100.0, nperseg=min(nperseg, 3000),
                                        detrend="constant")
    np.testing.assert_array_equal(frequency, expected_f)
    np.testing.assert_allclose(density, expected, rtol=0, atol=64 * EPS * expected.max())


def test_welch__of_white_noise_integrates_to_its_variance():
    # one-sided density of white noise of variance s^2 at fs: 2 s^2 / fs at every bin but the
    # ends; the Hann window's power normalisation keeps the mean (within the estimate's spread)
    rng = np.random.default_rng(7)
    values = 3.0 * rng.normal(size=200_000)
    frequency, density = filters.welch(values, 50.0, 512)
    assert np.mean(density[1:-1]) == pytest.approx(2 * 9.0 / 50.0, rel=0.01)
