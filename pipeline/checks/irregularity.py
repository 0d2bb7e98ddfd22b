"""``railsweep irregularity``: check sampled rail profiles against their target PSD.

Samples ``--realisations`` profiles of ``--length`` m from a spectrum over a wavelength band,
prints the sampled standard deviation against sigma = sqrt(int_band S dOmega) [m] and the
band-mean Welch / target ratio with the range a correct sampler's ratio lies in (95 %,
chi-square with the estimate's equivalent degrees of freedom), and draws the Welch estimate of
S(Omega) [m^2/(rad/m)] against the target spectrum vs wavelength [m] (log-log, band marked) to
a PNG:

    railsweep irregularity --psd german_low --band 3 25 --plot out.png \
        [--realisations 20 --length 1000 --seed 1 --dx 0.05]

``--psd`` takes a library name (railsweep.kernels.irregularity.PSD_NAMES) or the path of a CSV
table (wavelength [m], S [m^2/(rad/m)]; ``--table-column omega`` for Omega [rad/m]).
``--cross-level-psd`` (a cross-level family, CROSS_LEVEL_PSD_NAMES, or a CSV table) samples
left / right pairs (``irregularity.sample_two_rails``) and checks the cross-level
r_right - r_left against it as well, and the mean (r_left + r_right) / 2 against ``--psd``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from typing import TYPE_CHECKING

from railsweep.kernels.names import BAND_D1, CROSS_LEVEL_PSD_NAMES, PSD_NAMES

from ..report import psd as report_psd

if TYPE_CHECKING:   # annotations only: the command imports the kernels when it runs
    from railsweep.kernels import irregularity


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``irregularity`` subcommand on an argparse subparsers object."""
    parser = subparsers.add_parser(
        "irregularity",
        help="sample rail irregularity profiles and check them against the target PSD",
        description=__doc__.split("\n\n")[1],
    )
    parser.add_argument("--psd", default="german_low",
                        help=f"spectrum name {PSD_NAMES} or a CSV table path "
                             "(default german_low)")
    parser.add_argument("--table-column", choices=("wavelength", "omega"), default="wavelength",
                        help="first column of a CSV table: wavelength [m] or omega [rad/m]")
    parser.add_argument("--cross-level-psd", default=None,
                        help=f"two rails: cross-level spectrum {CROSS_LEVEL_PSD_NAMES} or a CSV "
                             "table path; checks the cross-level of left/right pairs too")
    parser.add_argument("--band", nargs=2, type=float, metavar=("LAMBDA_MIN", "LAMBDA_MAX"),
                        default=list(BAND_D1),
                        help="wavelength band [m] (default EN 13848-1 D1: 3 25)")
    parser.add_argument("--realisations", type=int, default=20, help="number of profiles (20)")
    parser.add_argument("--length", type=float, default=1000.0, help="profile length [m] (1000)")
    parser.add_argument("--seed", type=int, default=1, help="seed (1); profile i uses (seed, i)")
    parser.add_argument("--dx", type=float, default=0.05, help="sampling step [m] (0.05)")
    parser.add_argument("--plot", default=None, help="write the PSD check figure to this PNG")
    parser.set_defaults(func=run)
    return parser


def _spectrum(name: str, column: str) -> irregularity.PSD:
    from railsweep.kernels import irregularity
    if name in irregularity.PSD_NAMES:
        return irregularity.psd(name)
    if os.path.isfile(name):
        return irregularity.psd_from_table(name, column=column)
    return irregularity.psd(name)   # raises the error naming the accepted spectra


def _cross_level_spectrum(name: str, column: str) -> irregularity.PSD:
    from railsweep.kernels import irregularity
    if name in irregularity.CROSS_LEVEL_PSD_NAMES:
        return irregularity.cross_level_psd(name)
    if os.path.isfile(name):
        return irregularity.psd_from_table(name, column=column)
    return irregularity.cross_level_psd(name)   # raises the error naming the families


def _psd_figure(path: str, title: str, omega, estimate, estimate_label: str, estimate_color: str,
                target, target_label: str = "target S(Omega)", decorate=None) -> None:
    """Welch estimate against the target PSD on log axes vs wavelength 2 pi / Omega [m], saved
    to ``path``; ``decorate(axes)`` adds what one check shows besides (the spectrum's valid
    range, the band) and returns the wavelengths [m] the axis spans (default: the estimate's)."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(8.5, 4.5))
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    wavelength = 2 * np.pi / np.asarray(omega, float)
    span = decorate(axes) if decorate is not None else None
    axes.loglog(wavelength, estimate, color=estimate_color, lw=1.2, label=estimate_label)
    axes.loglog(wavelength, target, color="C3", lw=1.5, ls="--", label=target_label)
    report_psd.wavelength_axis(axes, span or (wavelength.min(), wavelength.max()))
    axes.set_ylabel("S(Omega) [m^2/(rad/m)]")
    axes.set_title(title)
    axes.grid(True, which="both", lw=0.3)
    axes.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    figure.savefig(path, dpi=110, bbox_inches="tight")


def _plot_cross_level(path: str, spectrum, band, omega, estimate, target, n_pairs: int) -> None:
    _psd_figure(path, f"Cross-level PSD check: {spectrum.name} (band {band[0]:g} - {band[1]:g} m)",
                omega, estimate, f"Welch estimate of r_right - r_left, {n_pairs} pair(s)", "C1",
                target, "target S_c(Omega)", decorate=lambda axes: band)


def _plot(path: str, spectrum, band, omega, estimate, target, n_profiles: int) -> None:
    import numpy as np

    def decorate(axes):
        low, high = spectrum.valid_band          # [rad/m]
        curve = np.geomspace(low, high, 400)
        axes.loglog(2 * np.pi / curve, spectrum(curve), color="0.6", lw=1.0,
                    label=f"{spectrum.name} (valid range)")
        axes.axvspan(band[0], band[1], color="C2", alpha=0.12,
                     label=f"band {band[0]:g} - {band[1]:g} m")
        # the band and a decade of the valid range either side of it
        return (max(2 * np.pi / high, band[0] / 10), min(2 * np.pi / low, band[1] * 10))

    _psd_figure(path, f"Vertical profile PSD check: {spectrum.name}", omega, estimate,
                f"Welch estimate, {n_profiles} profile(s)", "C0", target, decorate=decorate)


MAX_PROFILE_BYTES = 2e9   # the profiles and one FFT working set [bytes]


def _check_size(length: float, band, dx: float, realisations: int) -> None:
    """Refuse, with the estimate, profiles that would not fit in memory (before sampling)."""
    if not (math.isfinite(length) and length > 0 and math.isfinite(dx) and dx > 0):
        raise ValueError(f"irregularity.length and dx must be finite and > 0 m, got {length!r} "
                         f"and {dx!r}")
    n_record = length / dx + 1
    size = 8.0 * realisations * n_record + 32.0 * max(n_record, 2.0 * band[1] / dx)
    if size > MAX_PROFILE_BYTES:
        raise ValueError(f"--length {length:g} m at --dx {dx:g} m x {realisations} profile(s) "
                         f"needs ~{size / 1e9:.3g} GB; accepted: at most "
                         f"{MAX_PROFILE_BYTES / 1e9:g} GB")


def _expected(target, nperseg: int, n_samples: int, records: int) -> str:
    """'; a correct sampler: 0.71 - 1.32 (95 %, chi-square, nu = 40.2)' for the printed ratio."""
    dof = report_psd.welch_ratio_dof(target, nperseg, n_samples, records)
    low, high = report_psd.welch_ratio_interval(dof)
    if not math.isfinite(low):
        return ""
    return f"; a correct sampler: {low:.2f} - {high:.2f} (95 %, chi-square, nu = {dof:.1f})"


def run(args) -> int:
    """Sample, compare sigma and the Welch PSD with the target, draw the figure. Returns 0, or 2
    with a message on stderr when an input is invalid."""
    import numpy as np
    from railsweep.kernels import irregularity
    try:
        spectrum = _spectrum(args.psd, getattr(args, "table_column", "wavelength"))
        band = tuple(args.band)
        if args.realisations < 1:
            raise ValueError(f"irregularity.realisations must be >= 1, got {args.realisations!r}")
        _check_size(args.length, band, args.dx, args.realisations)
        cross, pairs = None, None
        if getattr(args, "cross_level_psd", None) is not None:
            cross = _cross_level_spectrum(args.cross_level_psd,
                                          getattr(args, "table_column", "wavelength"))
            pairs = [irregularity.sample_two_rails(spectrum, cross, args.length, args.seed, i,
                                                   band=band, dx=args.dx)
                     for i in range(args.realisations)]
            profiles = [irregularity.RailProfile(left.x0, left.dx, 0.5 * (left.values
                                                                           + right.values))
                        for left, right in pairs]
            cross_check = irregularity.welch_check_two_rails(
                pairs, args.dx, spectrum, cross, band,
                nperseg=report_psd.welch_segment(min(p.values.size for p, _ in pairs), band,
                                                   args.dx))["cross_level"]
        else:
            profiles = [
                irregularity.sample(spectrum, args.length, args.seed, i, band=band, dx=args.dx)
                for i in range(args.realisations)
            ]
        sigma_target = irregularity.band_std(spectrum, band)
        n_samples = min(p.values.size for p in profiles)
        nperseg = report_psd.welch_segment(n_samples, band, args.dx)
        omega, estimate, target = irregularity.welch_check(profiles, args.dx, spectrum, band,
                                                           nperseg=nperseg)
    except (ValueError, OSError) as error:
        print(f"railsweep irregularity: error: {error}", file=sys.stderr)
        return 2
    sigma_each = np.array([np.std(p.values) for p in profiles])
    sigma_sampled = float(np.sqrt(np.mean(sigma_each**2)))
    band_ratio = float(np.mean(estimate) / np.mean(target)) if omega.size else float("nan")
    print(f"psd {spectrum.name}: {spectrum.source}")
    print(f"band {band[0]:g} - {band[1]:g} m, {args.realisations} profile(s) of {args.length:g} m, "
          f"dx {args.dx:g} m, seed {args.seed}")
    print(f"sigma sampled (rms over profiles) = {sigma_sampled * 1e3:.4f} mm "
          f"(min {sigma_each.min() * 1e3:.4f}, max {sigma_each.max() * 1e3:.4f})")
    print(f"sigma target sqrt(int S dOmega)   = {sigma_target * 1e3:.4f} mm "
          f"(ratio {sigma_sampled / sigma_target:.4f})")
    print(f"band-averaged Welch / target S    = {band_ratio:.4f} over {omega.size} bins"
          + _expected(target, nperseg, n_samples, len(profiles)))
    if cross is not None:
        c_omega, c_estimate, c_target = cross_check
        c_each = np.array([np.std(right.values - left.values) for left, right in pairs])
        c_sampled = float(np.sqrt(np.mean(c_each**2)))
        c_sigma = irregularity.band_std(cross, band)
        print("(two rails: the lines above are the mean profile (left + right) / 2)")
        print(f"cross-level {cross.name}: {cross.source}")
        print(f"cross-level sigma sampled = {c_sampled * 1e3:.4f} mm, target "
              f"{c_sigma * 1e3:.4f} mm (ratio {c_sampled / c_sigma:.4f})")
        print(f"cross-level band-averaged Welch / target S = "
              f"{float(np.mean(c_estimate) / np.mean(c_target)):.4f} over {c_omega.size} bins"
              + _expected(c_target, nperseg, n_samples, len(pairs)))
    if args.plot:
        try:
            _plot(args.plot, spectrum, band, omega, estimate, target, len(profiles))
            if cross is not None:
                root, ext = os.path.splitext(args.plot)
                _plot_cross_level(f"{root}_cross_level{ext or '.png'}", cross, band,
                                  *cross_check, len(pairs))
        except OSError as error:
            print(f"railsweep irregularity: error: cannot write {args.plot!r}: {error}",
                  file=sys.stderr)
            return 2
        print(f"figure written to {args.plot}")
    return 0
