"""Track irregularity: rail profiles r(x), random profiles from PSDs, deterministic defects.

Sign: r(x) [m] is the rail surface position measured **downward** from its nominal level, in the
same direction as the displacements, so a dip is r > 0 and the contact compression is
delta = w_wheel - w_rail - r(X) - f(s).

Spectra
-------
All spectra are one-sided vertical-profile power spectral densities S(Omega) [m^2/(rad/m)] of the
angular spatial frequency Omega = 2 pi / lambda [rad/m] (lambda: wavelength [m]), normalised so
that the variance of the profile is the integral of S over Omega >= 0:
sigma^2 = int_0^inf S(Omega) dOmega [m^2]. A spectrum in cycles per metre, S_f(f) with
f = Omega / (2 pi) [1/m], converts as S(Omega) = S_f(Omega / (2 pi)) / (2 pi).

``fra1`` ... ``fra6``
    US (FRA track class) vertical profile spectra in the form and with the parameters tabulated
    by Zhai [1] (after Hamid & Yang [2]):
    S = k A_v Omega_c^2 / (Omega^2 (Omega^2 + Omega_c^2)), k = 0.25, Omega_c = 0.8245 rad/m,
    A_v = 1.2107, 1.0181, 0.6816, 0.5376, 0.2095, 0.0339 cm^2 rad/m for classes 1 ... 6
    (x 1e-4 to m^2 rad/m). Valid for wavelengths 1.524 - 304.8 m (5 - 1000 ft), the range of
    the US track-recording measurements the fit was made to, as quoted in [1].
``german_low`` / ``german_high``
    German high-speed spectra (low / high disturbance) as tabulated in [1]:
    S = A_v Omega_c^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2)), Omega_c = 0.8246 rad/m,
    Omega_r = 0.0206 rad/m, A_v = 4.032e-7 (low) and 1.080e-6 (high) m rad.
    Validity chosen here: wavelengths 1 - 305 m, i.e. Omega from Omega_r (2 pi / 0.0206 = 305 m,
    the low-frequency corner built into the formula, below which the spectrum is flat by
    construction rather than by measurement) up to 2 pi rad/m (1 m, the short-wavelength end of
    track-geometry recording; shorter wavelengths are rail roughness, outside these spectra).
``chinese_hsr``
    Chinese ballastless high-speed track, vertical profile, TB/T 3352-2014 [3]: piecewise power
    law S_f = A / f^n [mm^2/(1/m)] of f [1/m], breakpoints 0.0187, 0.0474, 0.1533 1/m,
    A = 1.0544e-5, 3.5588e-3, 1.9784e-2, 3.9488e-4, n = 3.3891, 1.9271, 1.3643, 3.4516.
    Valid for f = 0.005 - 0.5 1/m (wavelengths 2 - 200 m) as stated in [3].
    S(Omega) = 1e-6 S_f(Omega / (2 pi)) / (2 pi).
``psd_from_table``
    A user table of wavelength [m] or Omega [rad/m] against S [m^2/(rad/m)], interpolated
    linearly in log S vs log Omega, valid over the table range.

Sampling
--------
:func:`sample` draws a Gaussian random profile by the spectral representation method [4]:
r(x) = sum_k sqrt(2 S(Omega_k) dOmega_k) cos(Omega_k x + phi_k), phi_k ~ U[0, 2 pi), over the
lines Omega_k = k 2 pi / L of an FFT grid of period L that fall in a wavelength band
[lambda_min, lambda_max] (EN 13848-1 [5]: D1 = 3 - 25 m, D2 = 25 - 70 m, D3 = 70 - 150 m).

References
----------
[1] W. Zhai, "Vehicle-Track Coupled Dynamics: Theory and Applications", Springer 2020,
    chapter on track irregularity spectra (US and German spectra, parameter tables).
[2] A. Hamid, T.L. Yang, "Analytical description of track-geometry variations",
    Transportation Research Record 838 (1981) 19-26.
[3] TB/T 3352-2014, "PSD of ballastless track irregularities of high-speed railway",
    National Railway Administration of the P.R. China, 2014.
[4] M. Shinozuka, G. Deodatis, "Simulation of stochastic processes by spectral representation",
    Applied Mechanics Reviews 44 (1991) 191-204.
[5] EN 13848-1:2019, "Railway applications - Track - Track geometry quality - Part 1:
    Characterisation of track geometry"; EN 13848-6:2014 (quality classes of track geometry).
[6] D.R. Jenkins, J.E. Stephenson, G.A. Clayton, G.W. Morland, D. Lyon, "The effect of track and
    vehicle parameters on wheel/rail vertical dynamic forces", Railway Engineering Journal 3
    (1974) 2-16 (dipped rail joints, total dip angle 2 alpha).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .contact import WheelDefect  # noqa: F401  (a wheel's defect: defined with the contact)
from .track import SUPPORT_LAYERS, WINKLER_LAYERS, Track


@dataclass(frozen=True)
class RailProfile:
    """A vertical rail profile r(x) [m, positive downward] sampled on a regular grid.

    x0 [m] is the position of values[0], dx [m] the grid step. Between samples r is linearly
    interpolated; outside the grid it is held at the end values. All wheels of a vehicle roll
    over this same profile, each at its own position.
    """

    x0: float
    dx: float
    values: np.ndarray

    def __post_init__(self):
        values = np.ascontiguousarray(self.values, dtype=float)
        if values.ndim != 1 or values.size < 2:
            raise ValueError("irregularity.values must be a 1-D array with at least 2 samples")
        if not np.all(np.isfinite(values)):
            raise ValueError("irregularity.values must be finite")
        if not self.dx > 0:
            raise ValueError(f"irregularity.dx must be > 0 m, got {self.dx!r}")
        object.__setattr__(self, "values", values)

    @property
    def x(self) -> np.ndarray:
        return self.x0 + self.dx * np.arange(self.values.size)

    def __call__(self, x) -> np.ndarray:
        return np.interp(np.asarray(x, float), self.x, self.values)

    @classmethod
    def zero(cls, length: float = 1.0) -> "RailProfile":
        return cls(0.0, float(length), np.zeros(2))


def sinusoid(amplitude: float, wavelength: float, length: float, dx: float = 0.01,
             start: float = 0.0, extent: float | None = None, x0: float = 0.0) -> RailProfile:
    """r(x) = amplitude sin(2 pi (x - start) / wavelength) for start <= x <= start + extent
    (the whole grid when extent is None), zero elsewhere. amplitude [m], wavelength [m]."""
    if not wavelength > 0:
        raise ValueError(f"irregularity.wavelength must be > 0 m, got {wavelength!r}")
    if not length > 0:
        raise ValueError(f"irregularity.length must be > 0 m, got {length!r}")
    x = x0 + dx * np.arange(int(np.ceil(length / dx)) + 1)
    r = amplitude * np.sin(2 * np.pi * (x - start) / wavelength)
    if extent is not None:
        r[(x < start) | (x > start + extent)] = 0.0
    return RailProfile(x0, dx, r)


# ==============================================================================================
# Power spectral densities
# ==============================================================================================

TWO_PI = 2.0 * math.pi

from .names import BAND_D1  # noqa: E402  EN 13848-1 wavelength range D1 [m] [5]
BAND_D2 = (25.0, 70.0)   # EN 13848-1 wavelength range D2 [m] [5]
BAND_D3 = (70.0, 150.0)  # EN 13848-1 wavelength range D3 [m] [5]

PSD_UNITS = "m^2/(rad/m)"


@dataclass(frozen=True)
class PSD:
    """A one-sided vertical profile spectrum S(Omega) [m^2/(rad/m)] of Omega [rad/m].

    ``density`` is the vectorised S(Omega); calling the PSD calls it. ``valid_band`` =
    (Omega_min, Omega_max) [rad/m] is where the spectrum is defined by its source (sampling
    and integration refuse bands outside it). ``source`` names the formula, its parameters,
    the reference and the validity range; ``breakpoints`` [rad/m] are points where S or its
    slope jumps (piecewise spectra, table nodes), passed to the quadrature.
    """

    name: str
    density: Callable[[np.ndarray], np.ndarray]
    valid_band: tuple[float, float]
    source: str
    units: str = PSD_UNITS
    breakpoints: tuple[float, ...] = ()

    def __post_init__(self):
        low, high = (float(v) for v in self.valid_band)
        if not (np.isfinite(low) and np.isfinite(high) and 0 < low < high):
            raise ValueError(
                f"psd.valid_band must be (Omega_min, Omega_max) with 0 < Omega_min < Omega_max "
                f"rad/m, got {self.valid_band!r}"
            )
        object.__setattr__(self, "valid_band", (low, high))
        object.__setattr__(self, "breakpoints", tuple(float(b) for b in self.breakpoints))

    def __call__(self, omega) -> np.ndarray:
        return self.density(np.asarray(omega, dtype=float))

    @property
    def valid_wavelengths(self) -> tuple[float, float]:
        """(lambda_min, lambda_max) [m] = (2 pi / Omega_max, 2 pi / Omega_min)."""
        return TWO_PI / self.valid_band[1], TWO_PI / self.valid_band[0]


def fra_density(omega, roughness, cutoff, scale):
    """S = k A Omega_c^2 / (Omega^2 (Omega^2 + Omega_c^2)) [m^2/(rad/m)], A in m^2 rad/m: the
    FRA spectra's shape (vertical profile A_v, alignment A_a: railsweep.kernels.lateral_irregularity)."""
    omega_sq = omega * omega
    return scale * roughness * cutoff**2 / (omega_sq * (omega_sq + cutoff**2))


def german_density(omega, roughness, cutoff, corner):
    """S = A Omega_c^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2)) [m^2/(rad/m)]: the German
    spectra's shape (vertical profile A_v, alignment A_a)."""
    omega_sq = omega * omega
    return roughness * cutoff**2 / ((omega_sq + corner**2) * (omega_sq + cutoff**2))


def _power_law_density(omega, breaks, coefficients, exponents):
    """S(Omega) = 1e-6 S_f(Omega / 2 pi) / (2 pi), S_f = A_i / f^n_i [mm^2/(1/m)] on the segment
    [f_i, f_i+1) holding f = Omega / (2 pi) [1/m]."""
    frequency = omega / TWO_PI
    segment = np.searchsorted(breaks, frequency, side="right")
    s_f = coefficients[segment] / frequency ** exponents[segment]   # [mm^2/(1/m)]
    return 1e-6 * s_f / TWO_PI


def _loglog_density(omega, log_omega_table, log_density_table):
    """log S linearly interpolated in log Omega between table nodes (end values held)."""
    with np.errstate(divide="ignore"):
        log_omega = np.log(omega)
    return np.exp(np.interp(log_omega, log_omega_table, log_density_table))


FRA_ROUGHNESS = {  # A_v [cm^2 rad/m] of FRA classes 1..6 [1]
    1: 1.2107, 2: 1.0181, 3: 0.6816, 4: 0.5376, 5: 0.2095, 6: 0.0339,
}
FRA_CUTOFF = 0.8245          # Omega_c [rad/m] [1]
FRA_SCALE = 0.25             # k [-] [1]
FRA_WAVELENGTHS = (1.524, 304.8)   # [m], 5 - 1000 ft [1, 2]

GERMAN_ROUGHNESS = {"low": 4.032e-7, "high": 1.080e-6}   # A_v [m rad] [1]
GERMAN_CUTOFF = 0.8246       # Omega_c [rad/m] [1]
GERMAN_CORNER = 0.0206       # Omega_r [rad/m] [1]
GERMAN_BAND = (GERMAN_CORNER, TWO_PI)   # [rad/m]: 305 m - 1 m (choice documented above)

CHINESE_HSR_BREAKS = (0.0187, 0.0474, 0.1533)                  # f [1/m] [3]
CHINESE_HSR_COEFFICIENTS = (1.0544e-5, 3.5588e-3, 1.9784e-2, 3.9488e-4)   # A [3]
CHINESE_HSR_EXPONENTS = (3.3891, 1.9271, 1.3643, 3.4516)       # n [3]
CHINESE_HSR_FREQUENCIES = (0.005, 0.5)                         # f [1/m] [3]


def _build_library() -> dict[str, PSD]:
    library = {}
    for number, roughness_cm2 in FRA_ROUGHNESS.items():
        name = f"fra{number}"
        library[name] = PSD(
            name=name,
            density=functools.partial(fra_density, roughness=roughness_cm2 * 1e-4,
                                      cutoff=FRA_CUTOFF, scale=FRA_SCALE),
            valid_band=(TWO_PI / FRA_WAVELENGTHS[1], TWO_PI / FRA_WAVELENGTHS[0]),
            source=(f"FRA track class {number}, vertical profile: S = k A_v Omega_c^2 / "
                    f"(Omega^2 (Omega^2 + Omega_c^2)), k = {FRA_SCALE}, A_v = {roughness_cm2} "
                    f"cm^2 rad/m, Omega_c = {FRA_CUTOFF} rad/m (Zhai 2020, after Hamid & Yang "
                    f"1981); valid for wavelengths {FRA_WAVELENGTHS[0]} - {FRA_WAVELENGTHS[1]} m"),
        )
    for level, roughness in GERMAN_ROUGHNESS.items():
        name = f"german_{level}"
        library[name] = PSD(
            name=name,
            density=functools.partial(german_density, roughness=roughness,
                                      cutoff=GERMAN_CUTOFF, corner=GERMAN_CORNER),
            valid_band=GERMAN_BAND,
            source=(f"German high-speed track, {level} disturbance, vertical profile: "
                    f"S = A_v Omega_c^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2)), "
                    f"A_v = {roughness} m rad, Omega_c = {GERMAN_CUTOFF} rad/m, Omega_r = "
                    f"{GERMAN_CORNER} rad/m (Zhai 2020); validity taken as wavelengths 1 - 305 m "
                    f"(Omega_r to 2 pi rad/m)"),
        )
    library["chinese_hsr"] = PSD(
        name="chinese_hsr",
        density=functools.partial(
            _power_law_density, breaks=np.array(CHINESE_HSR_BREAKS),
            coefficients=np.array(CHINESE_HSR_COEFFICIENTS),
            exponents=np.array(CHINESE_HSR_EXPONENTS)),
        valid_band=(TWO_PI * CHINESE_HSR_FREQUENCIES[0], TWO_PI * CHINESE_HSR_FREQUENCIES[1]),
        source=("TB/T 3352-2014 ballastless high-speed track, vertical profile: S_f = A / f^n "
                "mm^2/(1/m), breakpoints f = 0.0187, 0.0474, 0.1533 1/m, A = 1.0544e-5, "
                "3.5588e-3, 1.9784e-2, 3.9488e-4, n = 3.3891, 1.9271, 1.3643, 3.4516; "
                "S(Omega) = 1e-6 S_f(Omega / 2 pi) / (2 pi); valid for f = 0.005 - 0.5 1/m "
                "(wavelengths 2 - 200 m)"),
        breakpoints=tuple(TWO_PI * f for f in CHINESE_HSR_BREAKS),
    )
    return library


_LIBRARY = _build_library()
from .names import PSD_NAMES  # noqa: E402  the library above holds exactly these


def psd(name: str) -> PSD:
    """The library spectrum called ``name`` (one of :data:`PSD_NAMES`; see the module docstring
    for formulas, sources and validity ranges)."""
    try:
        return _LIBRARY[name]
    except (KeyError, TypeError):
        raise ValueError(f"irregularity.psd must be one of {PSD_NAMES}, got {name!r}") from None


def _read_table(path) -> tuple[np.ndarray, np.ndarray]:
    rows = []
    with open(path, encoding="utf-8") as handle:
        for number, line in enumerate(handle, start=1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            cells = [cell.strip() for cell in line.replace(";", ",").split(",")]
            try:
                rows.append((float(cells[0]), float(cells[1])))
            except (ValueError, IndexError):
                if rows:
                    raise ValueError(
                        f"psd table {os.fspath(path)!r} line {number}: expected two numbers "
                        f"'x, S', got {line!r}"
                    ) from None
                # a header line before the first row of numbers
    if not rows:
        raise ValueError(f"psd table {os.fspath(path)!r} holds no rows of numbers")
    table = np.array(rows)
    return table[:, 0], table[:, 1]


def psd_from_table(path_or_arrays, column: str = "wavelength", name: str | None = None) -> PSD:
    """A spectrum from a table of x against S [m^2/(rad/m)].

    path_or_arrays: a CSV file (two columns ``x, S``; an optional header line; ``#`` comments)
    or a pair of arrays (x, S). column: what x is, ``"wavelength"`` lambda [m] or ``"omega"``
    Omega [rad/m]. S is interpolated linearly in log S against log Omega between the nodes and
    the spectrum is valid over the table range only [Omega_min, Omega_max] (end values are held
    outside it, but sampling and integration refuse bands that leave it).
    """
    if column not in ("wavelength", "omega"):
        raise ValueError(f"psd_table.column must be 'wavelength' or 'omega', got {column!r}")
    if isinstance(path_or_arrays, (str, os.PathLike)):
        x, density = _read_table(path_or_arrays)
        label = name or os.path.splitext(os.path.basename(os.fspath(path_or_arrays)))[0]
        origin = f"table {os.fspath(path_or_arrays)!r}"
    else:
        x, density = (np.asarray(a, dtype=float).ravel() for a in path_or_arrays)
        label = name or "table"
        origin = "table (arrays)"
    if x.size != density.size or x.size < 2:
        raise ValueError(
            f"psd_table must have at least 2 rows of (x, S) of equal length, got {x.size} and "
            f"{density.size} values"
        )
    if not (np.all(np.isfinite(x)) and np.all(x > 0)):
        raise ValueError(f"psd_table.{column} must be finite and > 0")
    if not (np.all(np.isfinite(density)) and np.all(density > 0)):
        raise ValueError("psd_table.S must be finite and > 0 m^2/(rad/m) (log-log interpolation)")
    omega = TWO_PI / x if column == "wavelength" else x
    order = np.argsort(omega)
    omega, density = omega[order], density[order]
    if np.any(np.diff(omega) <= 0):
        raise ValueError(f"psd_table.{column} must not repeat a value")
    return PSD(
        name=label,
        density=functools.partial(_loglog_density, log_omega_table=np.log(omega),
                                  log_density_table=np.log(density)),
        valid_band=(float(omega[0]), float(omega[-1])),
        source=(f"user {origin}: S [m^2/(rad/m)] against {column}, log-log interpolation; valid "
                f"for Omega = {omega[0]:.6g} - {omega[-1]:.6g} rad/m (wavelengths "
                f"{TWO_PI / omega[-1]:.6g} - {TWO_PI / omega[0]:.6g} m)"),
        breakpoints=tuple(float(w) for w in omega[1:-1]),
    )


# ==============================================================================================
# Sampling random profiles
# ==============================================================================================

MIN_PERIOD_WAVELENGTHS = 20   # the FFT period is at least this many lambda_max (see sample)
_BAND_TOLERANCE = 1e-9        # relative slack when comparing a band to a validity range


def _check_band(band, spectrum: PSD) -> tuple[float, float]:
    """(lambda_min, lambda_max) [m] after checking 0 < lambda_min < lambda_max inside validity."""
    try:
        lambda_min, lambda_max = (float(v) for v in band)
    except (TypeError, ValueError):
        raise ValueError(
            f"irregularity.band must be two wavelengths (lambda_min, lambda_max) in m, got {band!r}"
        ) from None
    if not (np.isfinite(lambda_min) and np.isfinite(lambda_max) and 0 < lambda_min < lambda_max):
        raise ValueError(
            f"irregularity.band must satisfy 0 < lambda_min < lambda_max (m), got {band!r}"
        )
    valid_min, valid_max = spectrum.valid_wavelengths
    if (lambda_min < valid_min * (1 - _BAND_TOLERANCE)
            or lambda_max > valid_max * (1 + _BAND_TOLERANCE)):
        raise ValueError(
            f"irregularity.band must lie within the validity of psd {spectrum.name!r}, "
            f"wavelengths {valid_min:.6g} - {valid_max:.6g} m, got {band!r}"
        )
    return lambda_min, lambda_max


def _check_count(field: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"irregularity.{field} must be an integer >= 0, got {value!r}")
    return int(value)


def _check_positive(field: str, value, unit: str) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"irregularity.{field} must be a number > 0 {unit}, got {value!r}"
        ) from None
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"irregularity.{field} must be > 0 {unit}, got {value!r}")
    return value


def _n_samples(length: float, dx: float) -> int:
    """Samples of a grid of step dx covering [0, length]: ceil(length / dx) + 1."""
    return int(math.ceil(length / dx - 1e-9)) + 1


def fft_length(n: int) -> int:
    """The smallest even 2^a 3^b 5^c >= n (a fast FFT length; pure, library independent)."""
    best = None
    power2 = 2
    while True:
        power3 = power2
        while True:
            power5 = power3
            while power5 < n:
                power5 *= 5
            best = power5 if best is None else min(best, power5)
            if power3 >= n:
                break
            power3 *= 3
        if power2 >= n:
            break
        power2 *= 2
    return best


def sampling_grid(length: float, band, dx: float) -> tuple[int, int]:
    """(n_record, n_period): samples returned by :func:`sample` and the FFT length.

    n_record = ceil(length / dx) + 1; the FFT period L = n_period dx is the smallest fast FFT
    length holding both the record and MIN_PERIOD_WAVELENGTHS lambda_max, so the band holds at
    least MIN_PERIOD_WAVELENGTHS (lambda_max / lambda_min - 1) spectral lines even for a short
    record, and a record never repeats within itself.
    """
    n_record = _n_samples(length, dx)
    n_minimum = max(n_record, int(math.ceil(MIN_PERIOD_WAVELENGTHS * float(band[1]) / dx)))
    return n_record, fft_length(n_minimum)


def spectral_lines(spectrum: PSD, band, period: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(k, Omega_k, dOmega_k) of the FFT lines Omega_k = k 2 pi / period in the band.

    Each line carries the part of the band nearest to it: cell edges are midway between
    neighbouring lines and the outer cells end at the band edges, so sum(dOmega_k) is exactly
    the band width 2 pi / lambda_min - 2 pi / lambda_max and sum(S(Omega_k) dOmega_k) is a
    midpoint-type quadrature of int S dOmega over the band.
    """
    omega_low, omega_high = TWO_PI / float(band[1]), TWO_PI / float(band[0])
    spacing = TWO_PI / period
    first = int(math.ceil(omega_low / spacing - 1e-9))
    last = int(math.floor(omega_high / spacing + 1e-9))
    if last < first:
        raise ValueError(
            f"irregularity.band {tuple(band)!r} m holds no spectral line of the FFT grid "
            f"(period {period:.6g} m); widen the band"
        )
    k = np.arange(first, last + 1)
    omega = k * spacing
    edges = np.concatenate([[omega_low], 0.5 * (omega[1:] + omega[:-1]), [omega_high]])
    return k, omega, np.diff(edges)


def sample(psd: PSD, length: float, seed: int, realisation: int,
           band=BAND_D1, dx: float = 0.05, x0: float = 0.0,
           target_std: float | None = None, stream: tuple = ()) -> RailProfile:
    """One random rail profile r(x) [m, downward] of the spectrum over a wavelength band.

    Spectral representation [4], synthesised with one inverse real FFT:

        r(x) = sum_k sqrt(2 S(Omega_k) dOmega_k) cos(Omega_k (x - x0) + phi_k),

    Omega_k = k 2 pi / L the FFT lines in [2 pi / lambda_max, 2 pi / lambda_min] (band =
    (lambda_min, lambda_max) [m], default EN 13848-1 D1 = (3, 25) m [5]; ``BAND_D2`` = (25, 70));
    dOmega_k the band part nearest each line (:func:`spectral_lines`); phi_k ~ U[0, 2 pi)
    independent. L = n_period dx from :func:`sampling_grid`. Over a whole period the variance is
    exactly sum_k S(Omega_k) dOmega_k ~ int_band S dOmega; the returned record is the first
    ceil(length / dx) + 1 samples, x = x0 + j dx, dx [m] (<= lambda_min / 4).

    target_std [m]: if given, the record is rescaled so that numpy.std(values) == target_std
    (e.g. an EN 13848-6 quality-class standard deviation [5]); the spectral shape is kept.

    Randomness: the phases come only from numpy.random.default_rng(SeedSequence(seed,
    spawn_key=(realisation,))) -- the same stream as SeedSequence(seed).spawn(n)[realisation] --
    so realisation i of seed s is a pure function of (s, i, spectrum, band, length, dx),
    whatever process or order computes it. ``stream`` extends the spawn key,
    (realisation, *stream), for further independent profiles of one realisation (the
    cross-level of :func:`sample_two_rails` uses stream (1,)); the default () is the stream
    above.
    """
    spectrum = psd
    if not isinstance(spectrum, PSD):
        raise ValueError(
            f"irregularity.psd must be a PSD (see irregularity.psd(name)), got {spectrum!r}"
        )
    band = _check_band(band, spectrum)
    dx = _check_positive("dx", dx, "m")
    if dx > band[0] / 4:
        raise ValueError(
            f"irregularity.dx must be <= lambda_min / 4 = {band[0] / 4:.6g} m (4 samples per "
            f"shortest wavelength), got {dx!r}"
        )
    length = _check_positive("length", length, "m")
    seed = _check_count("seed", seed)
    realisation = _check_count("realisation", realisation)
    if target_std is not None:
        target_std = _check_positive("target_std", target_std, "m")
    x0 = float(x0)
    if not np.isfinite(x0):
        raise ValueError(f"irregularity.x0 must be finite (m), got {x0!r}")

    n_record, n_period = sampling_grid(length, band, dx)
    k, omega, d_omega = spectral_lines(spectrum, band, n_period * dx)
    amplitude = np.sqrt(2.0 * spectrum(omega) * d_omega)            # [m]
    stream = tuple(_check_count("stream", key) for key in stream)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(realisation, *stream)))
    phase = rng.uniform(0.0, TWO_PI, size=n_period // 2 + 1)[k]     # one phase per FFT line
    half_spectrum = np.zeros(n_period // 2 + 1, dtype=complex)
    # irfft: x_j = (2 / N) Re sum_k X_k exp(i 2 pi k j / N) for 0 < k < N / 2
    half_spectrum[k] = 0.5 * n_period * amplitude * np.exp(1j * phase)
    values = np.fft.irfft(half_spectrum, n=n_period)[:n_record]
    if target_std is not None:
        values = values * (target_std / np.std(values))
    return RailProfile(x0, dx, values)


def band_std(psd: PSD, band=BAND_D1) -> float:
    """sigma = sqrt(int S(Omega) dOmega) [m] over Omega = 2 pi / lambda_max ... 2 pi / lambda_min.

    Adaptive quadrature (scipy.integrate.quad) in u = ln Omega, int S(e^u) e^u du, with the
    spectrum's breakpoints as split points.
    """
    import scipy.integrate
    spectrum = psd
    lambda_min, lambda_max = _check_band(band, spectrum)
    log_low, log_high = math.log(TWO_PI / lambda_max), math.log(TWO_PI / lambda_min)
    points = [math.log(b) for b in spectrum.breakpoints if log_low < math.log(b) < log_high]

    def integrand(log_omega):
        omega = math.exp(log_omega)
        return float(spectrum(omega)) * omega

    variance, _ = scipy.integrate.quad(integrand, log_low, log_high, points=points or None,
                                       limit=max(200, 4 * len(points)), epsrel=1e-10)
    return math.sqrt(variance)


def welch_check(profiles, dx: float, psd: PSD, band=BAND_D1, nperseg: int | None = None):
    """(Omega [rad/m], estimated S, target S [m^2/(rad/m)]) over the band, for a PSD check.

    profiles: a RailProfile, a sequence of them, or an array (one record per row) sampled every
    dx [m]; records are cut to the shortest. Welch's method
    (:func:`railsweep.kernels.filters.welch`: Hann window, 50 % overlap, mean removed) gives the
    one-sided density S_f [m^2/(1/m)] of f [1/m]; it is converted to S(Omega) = S_f / (2 pi) at
    Omega = 2 pi f and averaged over the records.
    nperseg defaults to the power of 2 >= 8 lambda_max / dx (capped by the record), so the
    longest wavelength of the band spans several frequency bins.
    """
    spectrum = psd
    band = _check_band(band, spectrum)
    dx = _check_positive("dx", dx, "m")
    if isinstance(profiles, RailProfile):
        profiles = [profiles]
    if isinstance(profiles, np.ndarray):
        records = [row for row in np.atleast_2d(np.asarray(profiles, dtype=float))]
    else:
        records = []
        for profile in profiles:
            if isinstance(profile, RailProfile):
                if not math.isclose(profile.dx, dx, rel_tol=1e-12):
                    raise ValueError(
                        f"irregularity.dx is {dx!r} but a profile has dx {profile.dx!r}"
                    )
                records.append(profile.values)
            else:
                records.append(np.asarray(profile, dtype=float))
    if not records:
        raise ValueError("welch_check needs at least one profile")
    n = min(record.size for record in records)
    if n < 8:
        raise ValueError(f"welch_check needs records of at least 8 samples, got {n}")
    from .filters import welch

    stacked = np.stack([record[:n] for record in records])
    if nperseg is None:
        nperseg = min(n, 2 ** int(math.ceil(math.log2(8 * band[1] / dx))))
    frequency, density_f = welch(stacked, 1.0 / dx, int(nperseg))
    omega = TWO_PI * frequency
    estimate = density_f.mean(axis=0) / TWO_PI
    inside = (omega >= TWO_PI / band[1]) & (omega <= TWO_PI / band[0])
    return omega[inside], estimate[inside], spectrum(omega[inside])


# ==============================================================================================
# Cross-level: left and right rail profiles
# ==============================================================================================
#
# Cross-level c(x) [m] is the height difference between the rails, here c = r_right - r_left
# (both downward, so c > 0 when the right rail is lower). With the mean vertical profile
# r_v = (r_left + r_right) / 2 the rails are r_left = r_v - c/2, r_right = r_v + c/2; r_v and c
# are sampled as independent Gaussian processes (the usual assumption of the spectra below [1]).
#
# ``fra1`` ... ``fra6`` (cross-level)
#     S_c = 4 k A_v Omega_c^2 / ((Omega^2 + Omega_c^2)(Omega^2 + Omega_s^2)) [cm^2/(rad/m)],
#     k = 0.25, A_v of the class (as the vertical profile), Omega_c = 0.8245 rad/m and
#     Omega_s = 0.6046, 0.9308, 0.8520, 1.1312, 0.8209, 0.4380 rad/m for classes 1 ... 6, as
#     tabulated by Zhai [1] after Hamid & Yang [2]; the height difference between the rails,
#     x 1e-4 to m^2/(rad/m); valid for wavelengths 1.524 - 304.8 m as the vertical spectra.
# ``german_low`` / ``german_high`` (cross-level)
#     The German spectra give cross-level as an angle over the rail distance 2 b, b = 0.75 m [1]:
#     S_angle = (A_v / b^2) Omega_c^2 Omega^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2)
#     (Omega^2 + Omega_s^2)) [rad^2/(rad/m)] with the vertical A_v, Omega_c, Omega_r and
#     Omega_s = 0.4380 rad/m; the height difference over 2 b has S_c = (2 b)^2 S_angle
#     = 4 A_v Omega_c^2 Omega^2 / (...) [m^2/(rad/m)]. Validity as the vertical spectra.
# A user table (:func:`psd_from_table`) is a cross-level spectrum too: any :class:`PSD` is.

FRA_CROSS_LEVEL_CORNER = {  # Omega_s [rad/m] of FRA classes 1..6 [1]
    1: 0.6046, 2: 0.9308, 3: 0.8520, 4: 1.1312, 5: 0.8209, 6: 0.4380,
}
GERMAN_CROSS_LEVEL_CORNER = 0.4380   # Omega_s [rad/m] [1]
GERMAN_CROSS_LEVEL_HALF_DISTANCE = 0.75   # b [m] [1]


def _fra_cross_level_density(omega, roughness, cutoff, corner, scale):
    """S_c = 4 k A_v Omega_c^2 / ((Omega^2 + Omega_c^2)(Omega^2 + Omega_s^2)) [m^2/(rad/m)]."""
    omega_sq = omega * omega
    return 4.0 * scale * roughness * cutoff**2 / ((omega_sq + cutoff**2) * (omega_sq + corner**2))


def _german_cross_level_density(omega, roughness, cutoff, corner, cross_corner):
    """S_c = 4 A_v Omega_c^2 Omega^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2)
    (Omega^2 + Omega_s^2)) [m^2/(rad/m)] (height difference over 2 b; module notes)."""
    omega_sq = omega * omega
    return (4.0 * roughness * cutoff**2 * omega_sq
            / ((omega_sq + corner**2) * (omega_sq + cutoff**2) * (omega_sq + cross_corner**2)))


def _build_cross_level_library() -> dict[str, PSD]:
    library = {}
    for number, roughness_cm2 in FRA_ROUGHNESS.items():
        corner = FRA_CROSS_LEVEL_CORNER[number]
        name = f"fra{number}"
        library[name] = PSD(
            name=f"{name}_cross_level",
            density=functools.partial(_fra_cross_level_density, roughness=roughness_cm2 * 1e-4,
                                      cutoff=FRA_CUTOFF, corner=corner, scale=FRA_SCALE),
            valid_band=(TWO_PI / FRA_WAVELENGTHS[1], TWO_PI / FRA_WAVELENGTHS[0]),
            source=(f"FRA track class {number}, cross-level (height difference of the rails): "
                    f"S_c = 4 k A_v Omega_c^2 / ((Omega^2 + Omega_c^2)(Omega^2 + Omega_s^2)), "
                    f"k = {FRA_SCALE}, A_v = {roughness_cm2} cm^2 rad/m, Omega_c = {FRA_CUTOFF} "
                    f"rad/m, Omega_s = {corner} rad/m (Zhai 2020, after Hamid & Yang 1981); "
                    f"valid for wavelengths {FRA_WAVELENGTHS[0]} - {FRA_WAVELENGTHS[1]} m"),
        )
    for level, roughness in GERMAN_ROUGHNESS.items():
        name = f"german_{level}"
        library[name] = PSD(
            name=f"{name}_cross_level",
            density=functools.partial(_german_cross_level_density, roughness=roughness,
                                      cutoff=GERMAN_CUTOFF, corner=GERMAN_CORNER,
                                      cross_corner=GERMAN_CROSS_LEVEL_CORNER),
            valid_band=GERMAN_BAND,
            source=(f"German high-speed track, {level} disturbance, cross-level as the height "
                    f"difference over 2 b = {2 * GERMAN_CROSS_LEVEL_HALF_DISTANCE} m: S_c = "
                    f"(2 b)^2 (A_v / b^2) Omega_c^2 Omega^2 / ((Omega^2 + Omega_r^2)(Omega^2 + "
                    f"Omega_c^2)(Omega^2 + Omega_s^2)), A_v = {roughness} m rad, Omega_c = "
                    f"{GERMAN_CUTOFF}, Omega_r = {GERMAN_CORNER}, Omega_s = "
                    f"{GERMAN_CROSS_LEVEL_CORNER} rad/m (Zhai 2020); validity as the vertical "
                    f"spectrum"),
        )
    return library


_CROSS_LEVEL_LIBRARY = _build_cross_level_library()
from .names import CROSS_LEVEL_PSD_NAMES  # noqa: E402  the library above holds exactly these


def cross_level_psd(name: str) -> PSD:
    """The cross-level spectrum of family ``name`` (one of :data:`CROSS_LEVEL_PSD_NAMES`:
    fra1 ... fra6, german_low, german_high), of the height difference r_right - r_left."""
    try:
        return _CROSS_LEVEL_LIBRARY[name]
    except (KeyError, TypeError):
        raise ValueError(f"irregularity.cross_level_psd must be one of {CROSS_LEVEL_PSD_NAMES}, "
                         f"got {name!r}") from None


CROSS_LEVEL_STREAM = (1,)   # spawn-key suffix of the cross-level (the vertical profile: ())


def sample_two_rails(vertical_psd: PSD, cross_level: PSD, length: float, seed: int,
                     realisation: int, band=BAND_D1, dx: float = 0.05, x0: float = 0.0,
                     target_std: float | None = None, cross_level_band=None,
                     cross_level_std: float | None = None) -> tuple[RailProfile, RailProfile]:
    """(left, right) rail profiles [m, downward] of one realisation from a vertical-profile and a
    cross-level spectrum: r_left = r_v - c/2, r_right = r_v + c/2.

    r_v is :func:`sample` of ``vertical_psd`` with (seed, realisation) -- the very profile a
    one-rail run of that realisation gets -- and c an independent :func:`sample` of
    ``cross_level`` from the stream (realisation, 1) of the same seed, over
    ``cross_level_band`` (default: ``band``), optionally scaled to ``cross_level_std`` [m];
    target_std [m] scales r_v. Both profiles share one grid (x0, dx)."""
    mean = sample(vertical_psd, length, seed, realisation, band=band, dx=dx, x0=x0,
                  target_std=target_std)
    cross = sample(cross_level, length, seed, realisation,
                   band=band if cross_level_band is None else cross_level_band, dx=dx, x0=x0,
                   target_std=cross_level_std, stream=CROSS_LEVEL_STREAM)
    half = 0.5 * cross.values
    return RailProfile(x0, dx, mean.values - half), RailProfile(x0, dx, mean.values + half)


def welch_check_two_rails(pairs, dx: float, vertical_psd: PSD, cross_level: PSD, band=BAND_D1,
                          cross_level_band=None, nperseg: int | None = None) -> dict:
    """:func:`welch_check` of (left, right) profile pairs: ``{"vertical": (Omega, estimate,
    target)}`` of the mean profile (r_left + r_right)/2 against ``vertical_psd`` and
    ``{"cross_level": ...}`` of r_right - r_left against ``cross_level``."""
    pairs = list(pairs)
    if not pairs:
        raise ValueError("welch_check_two_rails needs at least one (left, right) pair")
    for pair in pairs:
        if len(pair) != 2 or not all(isinstance(p, RailProfile) for p in pair):
            raise ValueError("welch_check_two_rails takes (left, right) pairs of RailProfiles")
    mean = np.stack([0.5 * (left.values + right.values) for left, right in pairs])
    cross = np.stack([right.values - left.values for left, right in pairs])
    return {
        "vertical": welch_check(mean, dx, vertical_psd, band, nperseg),
        "cross_level": welch_check(cross, dx, cross_level,
                                   band if cross_level_band is None else cross_level_band,
                                   nperseg),
    }


# ==============================================================================================
# Deterministic rail defects
# ==============================================================================================

def _defect_grid(grid_length: float, dx: float, x0: float) -> np.ndarray:
    grid_length = _check_positive("grid_length", grid_length, "m")
    dx = _check_positive("dx", dx, "m")
    x0 = float(x0)
    if not np.isfinite(x0):
        raise ValueError(f"irregularity.x0 must be finite (m), got {x0!r}")
    return x0 + dx * np.arange(_n_samples(grid_length, dx))


def _check_inside(field: str, low: float, high: float, x: np.ndarray) -> None:
    if low < x[0] - 1e-9 or high > x[-1] + 1e-9:
        raise ValueError(
            f"irregularity.{field} must keep the defect [{low:.6g}, {high:.6g}] m inside the grid "
            f"[{x[0]:.6g}, {x[-1]:.6g}] m"
        )


def dipped_joint(position: float, dip_angle_total: float, length: float, grid_length: float,
                 dx: float = 0.01, x0: float = 0.0) -> RailProfile:
    """A dipped rail joint: a symmetric V dip of total angle 2 alpha [rad] over ``length`` [m].

    Both rail ends slope down into the joint at angle alpha = dip_angle_total / 2 (small angles,
    tan alpha = alpha) [6]:

        r(x) = alpha (length / 2 - |x - position|)   for |x - position| <= length / 2,
        r(x) = 0                                      elsewhere,

    so the dip depth at the joint is alpha length / 2 = dip_angle_total length / 4 [m] (r > 0:
    down) and the slope changes by 2 alpha at the joint. Grid x = x0 + j dx over grid_length
    [m]; put ``position`` on a grid point to keep the exact depth (linear interpolation between
    samples cuts the tip otherwise). dip_angle_total in (0, 0.2] rad (small-angle geometry).
    """
    x = _defect_grid(grid_length, dx, x0)
    length = _check_positive("length", length, "m")
    dip_angle_total = float(dip_angle_total)
    if not (np.isfinite(dip_angle_total) and 0 < dip_angle_total <= 0.2):
        raise ValueError(
            f"irregularity.dip_angle_total must be in (0, 0.2] rad, got {dip_angle_total!r}"
        )
    position = float(position)
    _check_inside("position", position - length / 2, position + length / 2, x)
    alpha = dip_angle_total / 2
    r = alpha * np.maximum(length / 2 - np.abs(x - position), 0.0)
    return RailProfile(float(x[0]), float(dx), r)


def joint_step(position: float, height: float, grid_length: float, dx: float = 0.01,
               x0: float = 0.0) -> RailProfile:
    """A step at a rail joint: r(x) = 0 for x < position, r(x) = height for x >= position.

    height [m] > 0 means the rail beyond the joint (in +x, the running direction) is lower: a
    step down; height < 0 a step up. On the grid x = x0 + j dx the step is the first sample at
    or after ``position``, so with linear interpolation it rises over one grid interval dx
    (slope height / dx); choose dx for the sharpness wanted.
    """
    x = _defect_grid(grid_length, dx, x0)
    height = float(height)
    if not np.isfinite(height):
        raise ValueError(f"irregularity.height must be finite (m), got {height!r}")
    position = float(position)
    _check_inside("position", position, position, x)
    r = np.where(x >= position - 1e-12, height, 0.0)
    return RailProfile(float(x[0]), float(dx), r)


def combine(*profiles: RailProfile) -> RailProfile:
    """The sum of rail profiles on one common grid.

    The grid spans all the profiles (from the smallest x0 to the largest end) with the finest
    of their steps; each profile is evaluated there by its own interpolation (end values held
    beyond its grid, as in :class:`RailProfile`) and the values are added.
    """
    if not profiles:
        raise ValueError("combine needs at least one RailProfile")
    for profile in profiles:
        if not isinstance(profile, RailProfile):
            raise ValueError(f"combine takes RailProfile objects, got {type(profile).__name__}")
    start = min(p.x0 for p in profiles)
    end = max(p.x[-1] for p in profiles)
    dx = min(p.dx for p in profiles)
    x = start + dx * np.arange(_n_samples(end - start, dx))
    return RailProfile(start, dx, np.sum([p(x) for p in profiles], axis=0))


def rail_pair(left: RailProfile, right: RailProfile) -> tuple[RailProfile, RailProfile]:
    """(left, right) rail profiles on one common grid, as a two-rail run takes them.

    The grid spans both profiles (from the smaller x0 to the larger end) with the finer of
    their steps; each profile is evaluated there by its own interpolation (end values held
    beyond its grid). A profile already on that grid is returned unchanged, so a pair from
    :func:`sample_two_rails` passes through as it is."""
    for profile in (left, right):
        if not isinstance(profile, RailProfile):
            raise ValueError(f"rail_pair takes RailProfile objects, got {type(profile).__name__}")
    start = min(left.x0, right.x0)
    end = max(left.x[-1], right.x[-1])
    dx = min(left.dx, right.dx)
    n = _n_samples(end - start, dx)

    def on_grid(profile):
        if profile.x0 == start and profile.dx == dx and profile.values.size == n:
            return profile
        return RailProfile(start, dx, profile(start + dx * np.arange(n)))
    return on_grid(left), on_grid(right)


# ==============================================================================================
# Support defects (data on the track arrays)
# ==============================================================================================

VOIDED_SUPPORT_FLOOR = 1e-6   # smallest factor a voided support keeps [-] (see hanging_sleeper)
SUPPORT_SPRING_LAYERS = tuple(name for name in SUPPORT_LAYERS if not name.endswith("_mass"))


DEFAULT_TRANSITION_LAYERS = {"discrete": ("ballast_stiffness", "subgrade_stiffness"),
                             "winkler": ("winkler_stiffness",)}


def _check_support_track(track: Track, who: str, layers,
                         foundations=("discrete",)) -> tuple[str, ...]:
    if not isinstance(track, Track):
        raise ValueError(f"{who} takes a Track, got {type(track).__name__}")
    if track.foundation not in foundations:
        kinds = " or ".join({"discrete": "discrete-support", "winkler": "Winkler"}[f]
                            for f in foundations)
        raise ValueError(f"{who} needs a {kinds} track, got foundation {track.foundation!r}")
    if not track.is_sized:
        size = "track.n_supports" if track.foundation == "discrete" else "track.length"
        raise ValueError(
            f"{who} needs a sized track ({size} set): use track.sized_for(length) first"
        )
    if layers is None:
        layers = DEFAULT_TRANSITION_LAYERS[track.foundation]
    layers = (layers,) if isinstance(layers, str) else tuple(layers)
    allowed = SUPPORT_SPRING_LAYERS if track.foundation == "discrete" else WINKLER_LAYERS
    bad = [name for name in layers if name not in allowed]
    if bad or not layers:
        raise ValueError(f"{who}.layers must be among {allowed}, got {layers!r}")
    return layers


def hanging_sleeper(track: Track, sleepers, factor: float = 0.0,
                    layers=("ballast_stiffness",), rail: int | None = None) -> Track:
    """A copy of a sized track with voided (hanging) sleepers.

    At the support indices ``sleepers`` (0 ... n_supports - 1, support j at x = j a) the named
    layers are multiplied by max(factor, VOIDED_SUPPORT_FLOOR), factor in [0, 1]: factor 0 is a
    fully voided sleeper that hangs from the rail on its pad. The floor 1e-6 keeps the layer
    > 0 as the track model requires (the sleeper stays attached to the rail through the pad, so
    the model is not singular either way); 1e-6 of a 100 MN/m ballast is 100 N/m, negligible
    against the pad. Scale ``("ballast_stiffness", "ballast_damping")`` to void the damping
    too. A linear model: the gap never closes under load. On a two-rail track ``rail`` (0 left,
    1 right) voids the support under one rail seat only (None: under both).
    """
    layers = _check_support_track(track, "hanging_sleeper", layers)
    rail = _check_rail(track, "hanging_sleeper", rail)
    indices = np.atleast_1d(np.asarray(sleepers))
    if indices.size == 0 or indices.dtype.kind not in "iu" or indices.ndim != 1:
        raise ValueError(
            f"hanging_sleeper.sleepers must be support indices (integers), got {sleepers!r}"
        )
    if indices.min() < 0 or indices.max() >= track.n_supports:
        raise ValueError(
            f"hanging_sleeper.sleepers must be in [0, {track.n_supports - 1}], got {sleepers!r}"
        )
    factor = float(factor)
    if not (np.isfinite(factor) and 0.0 <= factor <= 1.0):
        raise ValueError(f"hanging_sleeper.factor must be in [0, 1], got {factor!r}")
    scale = np.ones(track.n_supports)
    scale[indices] = max(factor, VOIDED_SUPPORT_FLOOR)
    return track.scale_layers(layers, _one_side(scale, rail))


def stiffness_transition(track: Track, position: float, ratio: float, ramp_length: float = 0.0,
                         layers=None, rail: int | None = None) -> Track:
    """A copy of a sized track whose support layers change by ``ratio`` beyond ``position``.

    Discrete supports: each support at x_j = j a [m] has its named layers (default ballast and
    subgrade stiffness) multiplied by g(x_j); Winkler foundation: each rail element has its
    ``winkler_stiffness`` (default; ``winkler_damping`` may be named too) multiplied by g at its
    centre x_e = (e + 1/2) h, so a sudden change lies at the node nearest ``position`` and a
    ramp is a staircase of elements, each the exact element of its own k, with

        g(x) = 1                                            for x <= position,
        g(x) = 1 + (ratio - 1) (x - position) / ramp_length  for position < x < position + ramp,
        g(x) = ratio                                        for x >= position + ramp_length,

    (ramp_length = 0: a sudden change, ratio for every support with x > position). ratio > 0
    [-] (e.g. 4 for an embankment-to-bridge transition), position [m], ramp_length [m] >= 0.
    On a two-rail track ``rail`` (0 left, 1 right) changes the layers under one rail only
    (None: under both).
    """
    layers = _check_support_track(track, "stiffness_transition", layers,
                                  foundations=("discrete", "winkler"))
    rail = _check_rail(track, "stiffness_transition", rail)
    ratio = float(ratio)
    if not (np.isfinite(ratio) and ratio > 0):
        raise ValueError(f"stiffness_transition.ratio must be > 0, got {ratio!r}")
    position = float(position)
    if not np.isfinite(position):
        raise ValueError(f"stiffness_transition.position must be finite (m), got {position!r}")
    ramp_length = float(ramp_length)
    if not (np.isfinite(ramp_length) and ramp_length >= 0):
        raise ValueError(f"stiffness_transition.ramp_length must be >= 0 m, got {ramp_length!r}")
    x = track.support_positions() if track.foundation == "discrete" else \
        track.element_positions()
    if ramp_length > 0:
        progress = np.clip((x - position) / ramp_length, 0.0, 1.0)
    else:
        progress = (x > position).astype(float)
    return track.scale_layers(layers, _one_side(1.0 + (ratio - 1.0) * progress, rail))


def _check_rail(track: Track, who: str, rail):
    if rail is None:
        return None
    if track.rails != 2:
        raise ValueError(f"{who}.rail needs a two-rail track (track.rails = 2), got rail={rail!r}")
    if isinstance(rail, bool) or rail not in (0, 1):
        raise ValueError(f"{who}.rail must be 0 (left) or 1 (right), got {rail!r}")
    if track.foundation != "discrete":
        raise ValueError(f"{who}.rail needs discrete supports (a {track.foundation!r} "
                         f"foundation lies under both rails), got rail={rail!r}")
    return int(rail)


def _one_side(scale: np.ndarray, rail) -> np.ndarray:
    """Per-support factors -> (n_supports, 2) factors acting under one rail seat only."""
    if rail is None:
        return scale
    both = np.ones((scale.size, 2))
    both[:, rail] = scale
    return both


def hanging_zone(track: Track, start: float, length: float, factor: float = 0.0,
                 layers=("winkler_stiffness",)) -> Track:
    """A copy of a sized Winkler track with a voided (hanging) stretch of foundation.

    The rail elements whose centre lies in [start, start + length] [m] (the zone rounded to
    whole elements: its ends move to the nearest nodes) have the named layers
    (``winkler_stiffness``, and ``winkler_damping`` to void the damping too) multiplied by
    ``factor`` in [0, 1]; factor 0 removes the foundation there and the rail spans the void as a
    free beam (each element stays the exact element of its own k, here k = 0). The Winkler
    counterpart of :func:`hanging_sleeper`; a linear model: the gap never closes under load.
    """
    layers = _check_support_track(track, "hanging_zone", layers, foundations=("winkler",))
    start, length, factor = float(start), float(length), float(factor)
    if not np.isfinite(start):
        raise ValueError(f"hanging_zone.start must be finite (m), got {start!r}")
    if not (np.isfinite(length) and length > 0):
        raise ValueError(f"hanging_zone.length must be > 0 m, got {length!r}")
    if not (np.isfinite(factor) and 0.0 <= factor <= 1.0):
        raise ValueError(f"hanging_zone.factor must be in [0, 1], got {factor!r}")
    x = track.element_positions()
    inside = (x >= start) & (x <= start + length)
    if not np.any(inside):
        h = track.total_length / track.n_elements
        raise ValueError(f"hanging_zone [{start:g}, {start + length:g}] m holds no element "
                         f"centre of the {track.total_length:g} m track (elements of {h:g} m)")
    return track.scale_layers(layers, np.where(inside, factor, 1.0))
