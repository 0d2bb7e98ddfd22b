"""``railsweep track``: the track on its own, as a hammer or loading test sees it.

Prints the static deflection and support forces under a point load at a support and at mid-span,
and optionally the direct receptance at both points (its peaks: track on ballast, rail on pads,
pinned-pinned) and the lowest natural frequencies of the track or of a vehicle standing on it;
draws receptance magnitude and phase to a PNG:

    railsweep track --track ballasted_uic60 [--beam euler_bernoulli --elements-per-bay 8] \
        [--load-kn 100] [--receptance --fmin 20 --fmax 3000 --points 600 --loss-factor pad=0.25] \
        [--modes 10 --vehicle full_car_hs] [--plot out.png] [--csv out.csv]

``--plot`` and ``--csv`` (frequency [Hz], magnitude [m/N] and phase [rad] at the support and at
mid-span) imply ``--receptance``. See :mod:`railsweep.kernels.response`.

``--rails 2`` checks the two-rail track (``presets.track(name, rails=2)``: left and right rails
on common rigid sleepers) under a load on the left rail: the deflection of each rail under the
load and the pad / ballast force maxima of each rail (:func:`two_rail_static`), and the direct
(left) and cross (right) receptance at the load (:func:`two_rail_receptance`), both on the time
domain's assembled matrices (``kernels.track.assemble``). The springs act per rail seat, so
statically the unloaded rail does not move (the sleeper pivots about its seat); dynamically the
rails couple through the sleepers' heave and roll inertia. ``--modes`` is one-rail only.
"""

from __future__ import annotations

import argparse
import os
import sys

from railsweep.kernels.names import (BEAMS, LOSS_FACTOR_LAYERS, TRACK_PRESETS,
                                     VEHICLE_PRESETS)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``track`` subcommand on an argparse subparsers object."""
    parser = subparsers.add_parser(
        "track",
        help="static deflection, receptance and natural frequencies of a track on its own",
        description=__doc__.split("\n\n")[1],
    )
    parser.add_argument("--track", default="ballasted_uic60",
                        help=f"track preset {TRACK_PRESETS} (default ballasted_uic60)")
    parser.add_argument("--beam", default=None, help=f"rail beam theory {BEAMS} (default: preset)")
    parser.add_argument("--elements-per-bay", type=int, default=None,
                        help="rail elements per sleeper bay (default: preset, 4)")
    parser.add_argument("--rails", type=int, default=1,
                        help="1 (default) or 2: the two-rail track, load on the left rail")
    parser.add_argument("--load-kn", type=float, default=100.0,
                        help="static point load [kN] (default 100)")
    parser.add_argument("--receptance", action="store_true",
                        help="compute the direct receptance at a support and at mid-span")
    parser.add_argument("--fmin", type=float, default=20.0, help="lowest frequency [Hz] (20)")
    parser.add_argument("--fmax", type=float, default=3000.0, help="highest frequency [Hz] (3000)")
    parser.add_argument("--points", type=int, default=600,
                        help="frequencies, log-spaced (default 600)")
    parser.add_argument("--loss-factor", action="append", default=[], metavar="LAYER=ETA",
                        help="hysteretic loss factor replacing a layer's viscous damping in the "
                             f"receptance, e.g. pad=0.25 (layers {LOSS_FACTOR_LAYERS}; "
                             "repeatable)")
    parser.add_argument("--modes", type=int, default=0,
                        help="print this many lowest natural frequencies (default 0: none)")
    parser.add_argument("--vehicle", default=None,
                        help=f"with --modes: a vehicle preset standing on the track "
                             f"{VEHICLE_PRESETS}")
    parser.add_argument("--plot", default=None, help="write receptance magnitude/phase to this PNG")
    parser.add_argument("--csv", default=None, help="write the receptance table to this CSV")
    parser.set_defaults(func=run)
    return parser


def _check_output(option: str, path: str | None, suffix: str) -> None:
    if path is None:
        return
    if not path.lower().endswith(suffix):
        raise ValueError(f"{option} must end in {suffix}, got {path!r}")
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise ValueError(f"{option}: directory {directory} does not exist")


def _loss_factors(items) -> dict | None:
    factors = {}
    for item in items:
        layer, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            factors[layer.strip()] = float(value)
        except ValueError:
            raise ValueError(f"track.loss_factor must be LAYER=ETA (e.g. pad=0.25), "
                             f"got {item!r}") from None
    return factors or None


def _validate(args) -> None:
    import numpy as np
    if not np.isfinite(args.load_kn) or not 0 < args.load_kn <= 10_000:
        raise ValueError(f"track.load_kn must be in (0, 10000] kN, got {args.load_kn:g}")
    if args.elements_per_bay is not None and not 1 <= args.elements_per_bay <= 64:
        raise ValueError(f"track.elements_per_bay must be in [1, 64], got {args.elements_per_bay}")
    if args.beam is not None and args.beam not in BEAMS:
        raise ValueError(f"track.beam must be one of {BEAMS}, got {args.beam!r}")
    if not (np.isfinite(args.fmin) and np.isfinite(args.fmax) and 0 < args.fmin < args.fmax
            <= 20_000):
        raise ValueError(f"track.fmin, fmax must satisfy 0 < fmin < fmax <= 20000 Hz, got "
                         f"{args.fmin:g}, {args.fmax:g}")
    if not 3 <= args.points <= 20_000:
        raise ValueError(f"track.points must be in [3, 20000], got {args.points}")
    if not 0 <= args.modes <= 500:
        raise ValueError(f"track.modes must be in [0, 500], got {args.modes}")
    rails = getattr(args, "rails", 1)
    if rails not in (1, 2):
        raise ValueError(f"track.rails must be 1 or 2, got {rails}")
    if rails == 2 and args.modes:
        raise ValueError(f"track.modes: --modes {args.modes} takes one-rail tracks only; "
                         f"accepted with --rails 2: --modes 0")
    if rails == 2 and args.loss_factor:
        raise ValueError("track.loss_factor: hysteretic loss factors take one-rail tracks only; "
                         "accepted with --rails 2: none (viscous damping)")
    if args.vehicle is not None and args.modes == 0:
        raise ValueError("track.vehicle needs --modes N (the vehicle is used for modes only)")
    _check_output("--plot", args.plot, ".png")
    _check_output("--csv", args.csv, ".csv")


def _describe(track) -> str:
    import numpy as np
    if track.foundation != "discrete":
        k, c = np.atleast_1d(track.winkler_stiffness), np.atleast_1d(track.winkler_damping)
        along = " (mean along the track)" if k.size > 1 or c.size > 1 else ""
        return (f"{track.foundation} foundation {np.mean(k) / 1e6:g} MN/m^2, "
                f"{np.mean(c) / 1e3:g} kN s/m^2{along}")
    parts = [f"pad {np.mean(track.pad_stiffness) / 1e6:g} MN/m",
             f"sleeper {np.mean(track.sleeper_mass):g} kg",
             f"ballast {np.mean(track.ballast_stiffness) / 1e6:g} MN/m"]
    if np.all(np.atleast_1d(track.ballast_mass) > 0):
        parts += [f"ballast mass {np.mean(track.ballast_mass):g} kg",
                  f"subgrade {np.mean(track.subgrade_stiffness) / 1e6:g} MN/m"]
    return f"supports every {track.sleeper_spacing:g} m: " + ", ".join(parts)


def _pinned_pinned(frequencies, support, mid):
    """The mid-span peak where mid-span / support magnitude is largest (the support is a node
    of the pinned-pinned mode); None if the mid-span curve has no peak."""
    import numpy as np
    from railsweep.kernels import response
    peaks, _ = response.peak_frequencies(frequencies, mid)
    if peaks.size == 0:
        return None
    ratio = np.interp(peaks, frequencies, mid) / np.interp(peaks, frequencies, support)
    return float(peaks[np.argmax(ratio)])


def _plot(path, frequencies, support, mid, title, f_pp) -> None:
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(7.5, 6.0))
    FigureCanvasAgg(figure)
    magnitude, phase = figure.subplots(2, 1, sharex=True)
    for values, label, colour in ((support, "at a support", "C0"), (mid, "at mid-span", "C3")):
        magnitude.loglog(frequencies, np.abs(values), color=colour, lw=1.2, label=label)
        phase.semilogx(frequencies, np.degrees(np.angle(values)), color=colour, lw=1.2)
    if f_pp is not None:
        for axes in (magnitude, phase):
            axes.axvline(f_pp, color="0.4", lw=0.8, ls="--")
        magnitude.annotate(f"pinned-pinned {f_pp:.0f} Hz", (f_pp, magnitude.get_ylim()[1]),
                           xytext=(-4, -12), textcoords="offset points", ha="right", fontsize=8)
    magnitude.set_ylabel("receptance magnitude [m/N]")
    phase.set_ylabel("phase [deg]")
    phase.set_xlabel("frequency [Hz]")
    phase.set_ylim(-185, 5)
    magnitude.set_title(title, fontsize=10)
    for axes in (magnitude, phase):
        axes.grid(True, which="both", lw=0.3)
    magnitude.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)


TWO_RAIL_STATIC_MARGIN = 30.0       # [m] of track each side of the load (response's default)
TWO_RAIL_RECEPTANCE_MARGIN = 90.0   # [m] the same for receptance (waves decay before the ends)


def _two_rail_sized(track, x: float, margin: float):
    """(sized two-rail track, model x of the load [m]): ``margin`` metres of whole sleeper bays
    beyond the load each side, the load ``x`` [m] from a support."""
    import math
    if track.rails != 2 or track.foundation != "discrete":
        raise ValueError(f"track {track.name!r}: the two-rail check needs a discrete-support "
                         f"track with rails = 2, got rails = {track.rails}, foundation "
                         f"{track.foundation!r}")
    step = track.sleeper_spacing
    left = int(math.ceil((margin - min(x, 0.0)) / step - 1e-9))
    right = int(math.ceil((margin + max(x, 0.0)) / step - 1e-9))
    return track.replace(n_supports=left + right + 1), left * step + x


def _left_rail_node(model, x: float) -> int:
    """The left-rail node at x [m] (loads at a support or at mid-span lie on nodes)."""
    import numpy as np
    node = int(np.argmin(np.abs(model.node_x - x)))
    if abs(model.node_x[node] - x) > 1e-9 * max(1.0, abs(x)):
        raise ValueError(f"track: the load at {x:g} m is not on a rail node (elements of "
                         f"{model.element_length:g} m); use an even elements_per_bay")
    return node


def two_rail_static(track, x: float, load: float, margin: float = TWO_RAIL_STATIC_MARGIN) -> dict:
    """Static response of a two-rail track to a point load [N] on the left rail at ``x`` [m]
    from a support (on a rail node): K u = f on the assembled track, track weight excluded.

    Returns {"deflection" (left, right) under the load [m], "pad_force_max" and
    "ballast_force_max" (left, right) [N]}: pad force k_p (w_seat_rail - w_seat), ballast force
    k_b (w_seat - w_ballast) at every rail seat, compression positive."""
    import numpy as np
    import scipy.sparse.linalg as spla
    from railsweep.kernels.track import assemble
    sized, x_model = _two_rail_sized(track, x, margin)
    model = assemble(sized)
    node = _left_rail_node(model, x_model)
    force = np.zeros(model.stiffness.shape[0])
    force[model.node_w_dof[node]] = load
    u = spla.spsolve(model.stiffness.tocsc(), force)
    w = model.rail_displacement(u)
    seat = u[model.sleeper_dof]
    pad = model.pad_stiffness * (u[model.support_rail_dof] - seat)
    below = np.where(model.ballast_dof >= 0, u[np.maximum(model.ballast_dof, 0)], 0.0)
    ballast = model.ballast_stiffness * (seat - below)
    return {"deflection": w[node], "pad_force_max": pad.max(axis=0),
            "ballast_force_max": ballast.max(axis=0)}


def two_rail_receptance(track, frequencies, x: float,
                        margin: float = TWO_RAIL_RECEPTANCE_MARGIN):
    """(frequencies, 2) complex receptance [m/N] of a two-rail track to a harmonic unit force on
    the left rail at ``x`` [m] from a support (on a rail node): column 0 the left rail (direct),
    column 1 the right rail (cross) at the same x; (K + i omega C - omega^2 M) u = f with the
    time domain's viscous damping, one sparse LU per frequency."""
    import numpy as np
    import scipy.sparse.linalg as spla
    from railsweep.kernels.track import assemble
    sized, x_model = _two_rail_sized(track, x, margin)
    model = assemble(sized)
    node = _left_rail_node(model, x_model)
    n_nodes = model.node_x.size
    force = np.zeros(model.stiffness.shape[0], complex)
    force[model.node_w_dof[node]] = 1.0
    read = [model.node_w_dof[node], model.node_w_dof[node + n_nodes]]
    stiffness, damping, mass = (m.tocsc().astype(complex) for m in
                                (model.stiffness, model.damping, model.mass))
    out = np.empty((np.size(frequencies), 2), complex)
    for i, frequency in enumerate(np.asarray(frequencies, float)):
        omega = 2.0 * np.pi * frequency
        u = spla.splu(stiffness + 1j * omega * damping - omega * omega * mass).solve(force)
        out[i] = u[read]
    return out


def _run_two_rails(args, track) -> int:
    """``--rails 2``: the per-rail tables (and receptance figure / CSV) of a load on the left
    rail."""
    import numpy as np
    from railsweep.kernels import response
    load = args.load_kn * 1e3
    mid_x = track.sleeper_spacing / 2
    print(f"track {track.name} (two rails, seats {track.rail_seat_distance:g} m apart, sleeper "
          f"{track.sleeper_mass:g} kg, roll inertia {track.sleeper_roll_inertia:g} kg m^2): "
          f"{track.rail.name} rail, {track.beam}, {track.elements_per_bay} elements per bay; "
          f"{_describe(track)} per rail seat")
    print(f"\nstatic point load {args.load_kn:g} kN on the left rail (track weight excluded)")
    print(f"  {'load':14s} {'rail':6s} {'deflection [mm]':>16s} {'max pad [kN]':>13s} "
          f"{'max ballast [kN]':>17s}")
    for label, x in (("at a support", 0.0), ("at mid-span", mid_x)):
        static = two_rail_static(track, x, load)
        for r, rail in enumerate(("left", "right")):
            print(f"  {label if r == 0 else '':14s} {rail:6s} "
                  f"{static['deflection'][r] * 1e3:16.4f} "
                  f"{static['pad_force_max'][r] / 1e3:13.2f} "
                  f"{static['ballast_force_max'][r] / 1e3:17.2f}")
        print(f"  {'':14s} stiffness under the load {load / static['deflection'][0] / 1e6:.2f} "
              f"kN/mm")
    if args.receptance or args.plot or args.csv:
        frequencies = np.geomspace(args.fmin, args.fmax, args.points)
        at_support = two_rail_receptance(track, frequencies, 0.0)
        at_mid = two_rail_receptance(track, frequencies, mid_x)
        print(f"\nreceptance {args.fmin:g} - {args.fmax:g} Hz ({args.points} points; damping: "
              f"viscous, as in the time domain), load on the left rail")
        for label, values in (("at a support", at_support), ("at mid-span", at_mid)):
            for r, kind in enumerate(("direct (left)", "cross (right)")):
                peaks, levels = response.peak_frequencies(frequencies, np.abs(values[:, r]))
                listed = ", ".join(f"{f:.1f} Hz ({m:.3g} m/N)" for f, m in zip(peaks, levels))
                print(f"  peaks {label:14s} {kind:14s} {listed or 'none'}")
        if args.csv:
            columns = [frequencies]
            header = ["frequency_Hz"]
            for name, values in (("support", at_support), ("midspan", at_mid)):
                for r, rail in enumerate(("left", "right")):
                    columns += [np.abs(values[:, r]), np.angle(values[:, r])]
                    header += [f"{name}_{rail}_magnitude_m_per_N", f"{name}_{rail}_phase_rad"]
            np.savetxt(args.csv, np.column_stack(columns), delimiter=",", fmt="%.8g",
                       header=",".join(header), comments="")
            print(f"table written to {args.csv}")
        if args.plot:
            title = (f"{track.name}, two rails, {track.beam}, {track.elements_per_bay} el./bay: "
                     f"direct receptance (left rail)")
            _plot(args.plot, frequencies, at_support[:, 0], at_mid[:, 0], title,
                  _pinned_pinned(frequencies, np.abs(at_support[:, 0]), np.abs(at_mid[:, 0])))
            print(f"figure written to {args.plot}")
    return 0


def run(args) -> int:
    """Print the tables, write the figure / CSV. Returns 0, or 2 with a one-line message on
    stderr when an input is invalid."""
    import numpy as np
    from railsweep.kernels import presets, response
    try:
        _validate(args)
        overrides = {}
        if args.beam is not None:
            overrides["beam"] = args.beam
        if args.elements_per_bay is not None:
            overrides["elements_per_bay"] = args.elements_per_bay
        if getattr(args, "rails", 1) == 2:
            overrides["rails"] = 2
        track = presets.track(args.track, **overrides)
        if track.rails == 2:
            _two_rail_sized(track, 0.0, 1.0)   # refuses a track the check cannot take
        vehicle = presets.vehicle(args.vehicle) if args.vehicle else None
        loss_factors = _loss_factors(args.loss_factor)
        if loss_factors:   # the layer names and values are checked by receptance itself
            response.receptance(track, [args.fmin], 0.0, loss_factors=loss_factors)
    except ValueError as error:
        print(f"railsweep track: error: {' '.join(str(error).split())}", file=sys.stderr)
        return 2
    if track.rails == 2:
        return _run_two_rails(args, track)
    load = args.load_kn * 1e3
    mid_x = track.sleeper_spacing / 2
    print(f"track {track.name}: {track.rail.name} rail, {track.beam}, "
          f"{track.elements_per_bay} elements per bay; {_describe(track)}")
    rows = []
    for label, x in (("at a support", 0.0), ("at mid-span", mid_x)):
        ds = response.static_deflection(track, {x: load})
        under = float(ds.deflection_under_load[0])
        row = [label, under * 1e3, load / under / 1e6]
        if "pad_force" in ds:
            row += [float(ds.pad_force.max()) / 1e3, float(ds.ballast_force.max()) / 1e3]
        rows.append(row)
    print(f"\nstatic point load {args.load_kn:g} kN (track weight excluded)")
    header = f"  {'load':14s} {'deflection [mm]':>16s} {'stiffness [kN/mm]':>18s}"
    if len(rows[0]) > 3:
        header += f" {'max pad [kN]':>13s} {'max ballast [kN]':>17s}"
    print(header)
    for row in rows:
        line = f"  {row[0]:14s} {row[1]:16.4f} {row[2]:18.2f}"
        if len(row) > 3:
            line += f" {row[3]:13.2f} {row[4]:17.2f}"
        print(line)

    if args.receptance or args.plot or args.csv:
        frequencies = np.geomspace(args.fmin, args.fmax, args.points)
        at_support = response.receptance(track, frequencies, 0.0, loss_factors=loss_factors)
        support = at_support.receptance.values[:, 0]
        mid = response.receptance(track, frequencies, mid_x,
                                  loss_factors=loss_factors).receptance.values[:, 0]
        closed = response.pinned_pinned_frequency(track)
        f_pp = _pinned_pinned(frequencies, np.abs(support), np.abs(mid))
        print(f"\ndirect receptance {args.fmin:g} - {args.fmax:g} Hz ({args.points} points; "
              f"damping: {at_support.attrs['damping_model']})")
        for label, values in (("at a support", support), ("at mid-span", mid)):
            peaks, levels = response.peak_frequencies(frequencies, np.abs(values))
            listed = ", ".join(f"{f:.1f} Hz ({m:.3g} m/N)" for f, m in zip(peaks, levels))
            print(f"  peaks {label:14s} {listed or 'none'}")
        found = f"{f_pp:.1f} Hz (mid-span peak)" if f_pp is not None else "not in the band"
        print(f"  pinned-pinned  {found}; simply supported span of {track.sleeper_spacing:g} m: "
              f"{closed:.1f} Hz")
        if args.csv:
            table = np.column_stack([frequencies, np.abs(support), np.angle(support), np.abs(mid),
                                     np.angle(mid)])
            np.savetxt(args.csv, table, delimiter=",", fmt="%.8g",
                       header="frequency_Hz,support_magnitude_m_per_N,support_phase_rad,"
                              "midspan_magnitude_m_per_N,midspan_phase_rad", comments="")
            print(f"table written to {args.csv}")
        if args.plot:
            title = (f"{track.name}, {track.beam}, {track.elements_per_bay} el./bay: "
                     f"direct receptance")
            _plot(args.plot, frequencies, support, mid, title, f_pp)
            print(f"figure written to {args.plot}")

    if args.modes:
        ds = response.modes(track, args.modes, vehicle=vehicle)
        on = f" with {vehicle.name} standing at x = 0" if vehicle else ""
        print(f"\nlowest {args.modes} natural frequencies of the track{on} (modes of the "
              f"undamped system; damping ratio = the dampers projected on each mode; "
              f"{ds.attrs['model_length']:.1f} m model track)")
        share = ds.get("vehicle_energy_fraction")
        for j, f in enumerate(ds.natural_frequency.values):
            extra = f"   vehicle share of kinetic energy {float(share[j]):.2f}" \
                if share is not None else ""
            print(f"  {j + 1:4d} {f:10.2f} Hz   damping ratio "
                  f"{float(ds.modal_damping_ratio[j]):.3f}{extra}")
    return 0
