"""The PSD check's pieces shared by the report's irregularity section and ``railsweep
irregularity`` (:mod:`railsweep.pipeline.checks.irregularity`): the Welch segment, the range a correct
sampler's band-mean Welch / target ratio lies in, and the wavelength axis. Light to import
(NumPy, SciPy and matplotlib are imported when called): the CLI registers its parser from
:mod:`railsweep.pipeline.checks.irregularity`, which imports this module.

The band mean of a Welch estimate over its target, R = sum_k S^_k / sum_k S_k, scatters like
chi2(nu) / nu, nu its equivalent degrees of freedom [1, 2]: K independent periodogram values of
equal weight give nu = 2K; overlapping Hann segments, neighbouring bins and unequal targets S_k
give fewer (:func:`welch_ratio_dof`). Its central interval is ``scipy.stats.chi2.ppf`` / nu
(:func:`welch_ratio_interval`).

References: [1] Welch, The use of fast Fourier transform for the estimation of power spectra,
IEEE Trans. Audio Electroacoust. 15 (1967) 70-73. [2] Percival, Walden, Spectral Analysis for
Physical Applications, Cambridge 1993, sec. 6.17 (equivalent degrees of freedom).
"""

from __future__ import annotations

import math


def welch_segment(n_samples: int, band, dx: float) -> int:
    """Welch segment length [samples] of a PSD check: the power of 2 >= 8 lambda_max / dx [m],
    so the band's longest wavelength spans several bins, capped by the record (the default of
    ``irregularity.welch_check``, passed to it so that the check and its range use one
    length)."""
    return int(min(int(n_samples), 2 ** int(math.ceil(math.log2(8 * max(band) / dx)))))


def welch_ratio_dof(target, nperseg: int, n_samples: int, records: int = 1,
                    window: str = "hann", noverlap: int | None = None) -> float:
    """Equivalent degrees of freedom nu of R = sum_k S^_k / sum_k S_k, the band mean of a Welch
    estimate (``window``, by default the Hann window of the check's estimate,
    :func:`railsweep.kernels.filters.welch`; segments of ``nperseg`` samples overlapping by
    ``noverlap``, by default half of them, of records of ``n_samples``) averaged over
    ``records`` independent records, over its target S_k at the contiguous bins k of the
    band [1, 2].

    For a Gaussian process whose spectrum is flat over a bin's window, the periodograms of
    segments s, t at bins k, l have cov = S_k S_l rho(t - s, k - l) (Isserlis), with
    rho(d, m) = |sum_n w_n w_(n + d D) exp(-2 pi i m n / N)|^2 / (sum_n w_n^2)^2, N = nperseg,
    D = N - noverlap the segment step. Over K = (n_samples - N) // D + 1 segments,
    var R = sum_d (K - |d|) sum_(k,l) S_k S_l rho(d, k - l) / (records K^2 (sum_k S_k)^2) and
    nu = 2 / var R (R ~ chi2(nu) / nu has mean 1 and variance 2 / nu). K segments of a
    rectangular window without overlap at M bins of equal S give nu = 2 K M records."""
    import numpy as np
    from scipy import signal
    weights = np.asarray(target, float)
    nperseg, n_samples, records = int(nperseg), int(n_samples), int(records)
    if weights.size == 0 or nperseg < 1 or n_samples < nperseg or records < 1:
        return math.nan
    w = signal.get_window(window, nperseg)
    step = nperseg - (nperseg // 2 if noverlap is None else int(noverlap))
    segments = (n_samples - nperseg) // step + 1
    lags = np.abs(np.subtract.outer(np.arange(weights.size), np.arange(weights.size)))
    power = float(np.sum(w ** 2)) ** 2
    total = 0.0
    for d in range(-(segments - 1), segments):
        shift = abs(d) * step
        if shift >= nperseg:
            continue
        product = np.zeros(nperseg)
        product[:nperseg - shift] = w[:nperseg - shift] * w[shift:]
        rho = np.abs(np.fft.fft(product)) ** 2 / power      # rho(d, m), m = 0 .. N - 1
        total += (segments - abs(d)) * float(weights @ rho[lags] @ weights)
    variance = total / (records * segments ** 2 * float(weights.sum()) ** 2)
    return 2.0 / variance


def welch_ratio_interval(dof: float, confidence: float = 0.95) -> tuple[float, float]:
    """Central ``confidence`` interval of chi2(dof) / dof: where the band-mean Welch / target
    ratio of a correct sampler lies with that probability (``scipy.stats.chi2``)."""
    from scipy import stats
    if not (math.isfinite(dof) and dof > 0):
        return math.nan, math.nan
    half = (1.0 - confidence) / 2.0
    return (float(stats.chi2.ppf(half, dof) / dof), float(stats.chi2.ppf(1.0 - half, dof) / dof))


WAVELENGTH_TICKS = ((1, 2, 3, 4, 5, 7, 10, 15, 20, 25, 30, 40, 50, 70, 100, 150, 200),
                    (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000))   # [m]


def wavelength_axis(ax, band) -> None:
    """A log x axis of wavelength [m] spanning (lambda_min, lambda_max), labelled in metres at
    round wavelengths (3, 5, 10, 15, 20, 25 over EN 13848 D1; 1, 2, 5, 10 ... over several
    decades)."""
    from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter
    low, high = float(min(band)), float(max(band))
    ax.set_xscale("log")
    ax.set_xlim(low, high)
    for candidates in WAVELENGTH_TICKS:
        ticks = [t for t in candidates if low * (1 - 1e-9) <= t <= high * (1 + 1e-9)]
        if len(ticks) <= 8:
            break
    if len(ticks) < 3:
        ticks = sorted(set(ticks) | {low, high, math.sqrt(low * high)})
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_locator(FixedLocator([]))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("wavelength [m]")
