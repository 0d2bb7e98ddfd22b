"""The signal processing of a run's histories, one definition for every kernel: zero-phase
Butterworth filters and Welch's spectral estimate.

Used by the vertical run's low-passed contact force (``contact_force_lowpass``,
:mod:`railsweep.kernels.simulation`, at the run's ``lowpass_cutoff``, default 100 Hz: the
P2-type force) and its contact-force spectrum, by the lateral run's EN 14363-style estimates
(:mod:`railsweep.kernels.lateral_summaries`, 20 Hz low pass, 0.4-10 Hz band pass) [1], and by
the irregularity samplers' PSD check (:func:`railsweep.kernels.irregularity.welch_check`).

The filters. A 4th-order Butterworth low pass at ``cutoff`` [Hz], or band pass between two
edges (a high pass when the upper edge is at or above Nyquist), designed as the digital
filter of the analog prototype through the bilinear transform with pre-warped edges [2]:
prototype poles p_k = exp(i pi (2k + N - 1) / (2N)), k = 1..N; s = w p (low pass), w / p
(high pass), or the roots of s^2 - p B s + w0^2 = 0 (band pass, B = w_u - w_l, w0^2 = w_l w_u),
with w = 2 fs tan(pi f / fs) at each edge f; z = (2 fs + s) / (2 fs - s); the zeros at z = -1
(low pass), +1 (high pass) or N of each (band pass); the gain making |H| = 1 at z = 1, -1, or
at the image of i w0. Second-order sections of the conjugate pole pairs, each taking the two
nearest zeros, the pairs nearest the unit circle first, then ordered with those last (the
gain in the first section): the arrangement of ``scipy.signal.butter(..., output="sos")``.
Applied forward and backward (zero phase, magnitude squared, so -6 dB at an edge) along axis 0
over the whole history, in transposed direct form II (y = b0 x + z0, z0 = b1 x - a1 y + z1,
z1 = b2 x - a2 y), with odd-extension padding of min(n - 1, 27) samples at each end and each
pass started from the sections' steady state under its first sample (z0 = (G - b0) u,
z1 = (b2 - a2 G) u, G = sum b / sum a, u the section's input: the sample times the gains of
the sections before it): what ``scipy.signal.sosfiltfilt`` does. The recursion is
:func:`railsweep.kernels.cascade.cascade` (Numba), imported when a history is filtered, so
that importing this module loads NumPy only. A history is returned
unfiltered (a float copy) when the cut-off is at or above Nyquist or it has 12 rows or fewer.

The spectrum (:func:`welch`): Welch's estimate [3] of the one-sided power spectral density
[unit^2 / Hz] along the last axis, periodic Hann window of ``nperseg`` samples, segments
overlapping by half (``nperseg // 2``) with the trailing partial segment left out, each
segment's mean removed, density scaling 1 / (fs sum w^2), every bin but 0 and Nyquist doubled,
the mean over the segments: the defaults of ``scipy.signal.welch``.

Why not scipy.signal itself: importing it costs about 0.5 s (it imports scipy.stats), which was
a third of a user's one run in a fresh process (issue 29: ``simulate`` + ``to_xarray``). The
tests hold these functions to scipy.signal's within rounding (``tests/test_filters.py``); the
numbers are not bit for bit scipy's (its section coefficients come from its own polynomial
arithmetic, its FFT from its own pocketfft build).

[1] EN 14363:2016, Railway applications - Testing and simulation for the acceptance of running
    characteristics of railway vehicles - Running behaviour and stationary tests, CEN, 2016.
[2] A.V. Oppenheim, R.W. Schafer, Discrete-Time Signal Processing, 3rd ed., Pearson, 2010,
    sections 7.2 (bilinear transformation) and 7.3 (Butterworth; frequency transformations).
[3] P.D. Welch, The use of fast Fourier transform for the estimation of power spectra: a method
    based on time averaging over short, modified periodograms, IEEE Transactions on Audio and
    Electroacoustics 15 (1967) 70-73.
"""

from __future__ import annotations

import numpy as np

FILTER_ORDER = 4           # Butterworth order (before the forward-backward pass doubles it)
MIN_FILTERED_ROWS = 12     # a history of at most this many rows is returned unfiltered
MAX_PAD_ROWS = 27          # the odd-extension padding, capped at n - 1 rows
KINDS = ("lowpass", "highpass", "bandpass")


def butterworth_sections(kind: str, edges, fs: float, order: int = FILTER_ORDER) -> np.ndarray:
    """(order / 2 or order, 6) second-order sections [b0, b1, b2, 1, a1, a2] of the digital
    Butterworth filter of the module docstring: ``kind`` one of KINDS, ``edges`` [Hz] its
    cut-off (one value) or its two band edges, below Nyquist, sampled at ``fs`` [Hz];
    ``order`` even."""
    if kind not in KINDS:
        raise ValueError(f"filters.kind must be one of {', '.join(KINDS)}, got {kind!r}")
    if order < 2 or order % 2:
        raise ValueError(f"filters.order must be an even number >= 2, got {order!r}")
    edges = np.atleast_1d(np.asarray(edges, float))
    if edges.size != (2 if kind == "bandpass" else 1) or not (
            np.all(edges > 0) and np.all(edges < 0.5 * fs) and np.all(np.diff(edges) > 0)):
        what = "two increasing frequencies" if kind == "bandpass" else "one frequency"
        raise ValueError(f"filters.edges of a {kind} must be {what} in (0, {0.5 * fs:g}) Hz "
                         f"(Nyquist), got {edges.tolist()}")
    bilinear = 2.0 * fs
    warped = bilinear * np.tan(np.pi * edges / fs)           # [rad/s] the analog edges
    prototype = np.exp(1j * np.pi * (2 * np.arange(1, order + 1) + order - 1) / (2 * order))
    if kind == "lowpass":
        poles, zeros, reference = warped[0] * prototype, np.full(order, -1.0), 1.0 + 0j
    elif kind == "highpass":
        poles, zeros, reference = warped[0] / prototype, np.full(order, 1.0), -1.0 + 0j
    else:
        width, centre = warped[1] - warped[0], np.sqrt(warped[0] * warped[1])
        half = 0.5 * width * prototype
        root = np.sqrt(half * half - centre * centre)
        poles = np.concatenate([half + root, half - root])
        zeros = np.concatenate([np.full(order, 1.0), np.full(order, -1.0)])
        reference = (bilinear + 1j * centre) / (bilinear - 1j * centre)
    poles = (bilinear + poles) / (bilinear - poles)
    gain = 1.0 / abs(np.prod(reference - zeros) / np.prod(reference - poles))
    upper = poles[poles.imag > 0]
    upper = upper[np.argsort(1.0 - np.abs(upper), kind="stable")]   # nearest the circle first
    remaining = list(zeros)
    sections = []
    for pole in upper:
        nearest = sorted(range(len(remaining)), key=lambda k: abs(remaining[k] - pole))[:2]
        pair = [remaining[k] for k in nearest]
        for k in sorted(nearest, reverse=True):
            del remaining[k]
        sections.append([1.0, -(pair[0] + pair[1]), pair[0] * pair[1],
                         1.0, -2.0 * pole.real, abs(pole) ** 2])
    sections = np.array(sections[::-1], float)                       # nearest the circle last
    sections[0, :3] *= gain
    return sections


def steady_states(sections: np.ndarray) -> np.ndarray:
    """(section, 2) the sections' states under a unit constant input of the cascade (the
    module docstring's z0, z1 per section, times the gains of the sections before it)."""
    states = np.zeros((sections.shape[0], 2))
    scale = 1.0
    for s, (b0, b1, b2, a0, a1, a2) in enumerate(sections):
        dc = (b0 + b1 + b2) / (a0 + a1 + a2)
        states[s] = scale * (dc - b0), scale * (b2 - a2 * dc)
        scale *= dc
    return states


def zero_phase(sections: np.ndarray, values, padlen: int) -> np.ndarray:
    """``values`` (time, ...) through ``sections`` forward and backward along axis 0, each end
    padded by the odd extension of ``padlen`` (< n) samples, each pass started from the steady
    state (:func:`steady_states`) under its first sample."""
    from .cascade import cascade
    values = np.asarray(values, float)
    shape = values.shape
    rows = values.reshape(shape[0], -1)
    head = 2.0 * rows[0] - rows[padlen:0:-1]
    tail = 2.0 * rows[-1] - rows[-2:-padlen - 2:-1] if padlen else rows[:0]
    extended = np.ascontiguousarray(np.concatenate([head, rows, tail]))
    unit = steady_states(sections)[:, :, None]
    cascade(sections, extended, unit * extended[0])
    backward = np.ascontiguousarray(extended[::-1])
    cascade(sections, backward, unit * backward[0])
    return backward[::-1][padlen:padlen + shape[0]].reshape(shape).copy()


def _filter(kind: str, values, dt: float, edges) -> np.ndarray:
    values = np.asarray(values, float)
    n_rows = values.shape[0]
    sections = butterworth_sections(kind, edges, 1.0 / dt)
    return zero_phase(sections, values, min(n_rows - 1, MAX_PAD_ROWS))


def butterworth_lowpass(values, dt: float, cutoff: float) -> np.ndarray:
    """``values`` (time, ...) sampled every ``dt`` [s] low-passed at ``cutoff`` [Hz] along
    axis 0 as the module docstring says (zero phase); a float copy when it cannot filter."""
    values = np.asarray(values, float)
    if cutoff < 0.5 / dt and values.shape[0] > MIN_FILTERED_ROWS:
        return _filter("lowpass", values, dt, cutoff)
    return values.copy()


def butterworth_bandpass(values, dt: float, low: float, high: float) -> np.ndarray:
    """``values`` (time, ...) sampled every ``dt`` [s] band-passed between ``low`` and
    ``high`` [Hz] along axis 0 (module docstring; zero phase); ``high`` at or above Nyquist
    leaves a high pass at ``low``; a float copy when the history is too short to filter."""
    values = np.asarray(values, float)
    nyquist = 0.5 / dt
    if values.shape[0] <= MIN_FILTERED_ROWS or not low < nyquist:
        return values.copy()
    if high < nyquist:
        return _filter("bandpass", values, dt, [low, high])
    return _filter("highpass", values, dt, low)


def hann_window(n: int) -> np.ndarray:
    """The periodic Hann window of ``n`` samples, w_k = (1 - cos(2 pi k / n)) / 2 (a DFT
    period: the window of a Welch segment)."""
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(int(n)) / int(n))


def welch(values, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """(frequency [Hz], density [unit^2 / Hz]) of ``values`` (..., samples) sampled at ``fs``
    [Hz]: Welch's estimate along the last axis (module docstring), segments of ``nperseg``
    samples (at most the record's)."""
    values = np.asarray(values, float)
    n = values.shape[-1]
    nperseg = min(int(nperseg), n)
    if nperseg < 2:
        raise ValueError(f"filters.welch.nperseg must be >= 2 samples (and the record's at "
                         f"most), got {nperseg}")
    step = nperseg - nperseg // 2
    starts = np.arange((n - nperseg) // step + 1) * step
    segments = values[..., starts[:, None] + np.arange(nperseg)]      # (..., segment, sample)
    segments = segments - segments.mean(axis=-1, keepdims=True)
    window = hann_window(nperseg)
    power = np.abs(np.fft.rfft(segments * window, axis=-1)) ** 2 / (fs * np.sum(window**2))
    power[..., 1:nperseg - nperseg // 2 if nperseg % 2 == 0 else None] *= 2.0
    return np.fft.rfftfreq(nperseg, 1.0 / fs), power.mean(axis=-2)
