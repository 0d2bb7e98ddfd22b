"""The track on its own: static deflection, receptance and natural frequencies.

What a track engineer checks against hammer tests and loading tests before trusting a model:

* :func:`static_deflection`: rail deflection along the track and under each of a set of static
  point loads, and the force in every support layer (pad, ballast, subgrade);
* :func:`receptance`: direct and cross receptance H(f) = w(x_r) / F(x_0) [m/N] (complex) for a
  harmonic point force at ``position``, from (K + i w C - w^2 M) u = f on the assembled track,
  with the viscous damping of the time domain or hysteretic loss factors per layer;
  :func:`peak_frequencies` finds its resonances (track on ballast, rail on pads, pinned-pinned);
* :func:`modes`: the lowest undamped natural frequencies and mode shapes of the track, or of a
  vehicle standing on it (each wheel on a linearised Hertz spring at its static load).

All three work on :func:`railsweep.kernels.track.assemble` (the time domain's K, M, C).

Positions. On a sized track (``n_supports`` or ``length`` given) a position is x [m] from the
left end of the rail. An unsized track (a preset) is sized here with ``margin`` metres of track
beyond the outermost position on each side, and x is measured from a support (discrete) or a node
(continuous) of that model track, so ``0`` is at a sleeper and ``a / 2`` at mid-span; the
Datasets say so in ``attrs["x_origin"]``.

A point inside an element. The element's interpolation N(xi) is exact at the nodes but misses
the kink of the rail under a point load between them, so a load or response point inside an
element adds the element's own flexibility: the deflection of the element clamped at its two
nodes under the unit load, :func:`railsweep.kernels.elements.clamped_element_response` (exact in
statics for both beam types, because the Hermite and the interdependent Timoshenko
interpolations are exact static solutions between point loads; quasi-static in the frequency
domain, which is accurate far below the first clamped-element frequency, > 10 kHz for a UIC60
rail and h = 0.15 m). Loads at nodes (supports, and mid-span with an even ``elements_per_bay``)
need no correction. On a Winkler foundation the element is the exact element of the beam on the
foundation and its clamped response the Green's function of that element
(:meth:`railsweep.kernels.track.TrackModel.element_response`), each element with its own
foundation k when k varies along the track (``foundation_pressure`` is k of the element at x
times the deflection).

References
----------
[1] D.J. Thompson, "Railway Noise and Vibration: Mechanisms, Modelling and Means of Control",
    Elsevier 2009, ch. 3 (track receptance, pinned-pinned resonance, two-layer support).
[2] K.L. Knothe, S.L. Grassie, "Modelling of railway track and vehicle/track interaction at high
    frequencies", Vehicle System Dynamics 22 (1993) 209-262.
[3] M. Hetenyi, "Beams on Elastic Foundation", University of Michigan Press 1946 (static Winkler
    solution w = P beta / (2 k) exp(-beta x) (cos beta x + sin beta x)).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import xarray as xr
from scipy.signal import find_peaks

from . import contact as _contact
from .track import Track, TrackModel, assemble
from .vehicle import Vehicle

DEFAULT_MARGIN = 30.0      # [m] of track beyond the outermost position on an unsized track
RECEPTANCE_MARGIN = 90.0   # [m] the same for receptance (waves must decay before the ends)
from .names import LOSS_FACTOR_LAYERS  # noqa: E402  (one source of the names)
DENSE_EIGEN_DOFS = 400     # below this many DOFs modes() uses a dense eigensolver


def _attrs(units: str, long_name: str) -> dict:
    return {"units": units, "long_name": long_name}


# --- geometry -------------------------------------------------------------------------------------

def _positions(name: str, values) -> np.ndarray:
    array = np.atleast_1d(np.asarray(values, dtype=float))
    if array.ndim != 1 or array.size == 0 or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite positions [m], got {values!r}")
    return array


def _sized(track: Track, positions: np.ndarray, margin: float) -> tuple[Track, float]:
    """(sized track, x_origin [m]): model x = position + x_origin."""
    if not isinstance(track, Track):
        raise ValueError(f"track must be a railsweep Track, got {type(track).__name__}")
    if track.rails != 1:
        raise ValueError(f"track.rails = {track.rails}: static_deflection, receptance and modes "
                         f"take one-rail tracks only (two rails: use simulate)")
    if track.is_sized:
        length = track.total_length
        bad = (positions < -1e-9) | (positions > length + 1e-9)
        if np.any(bad):
            raise ValueError(f"positions must lie on the {length:g} m track [0, {length:g}] m, "
                             f"got {positions[bad][0]:g} m")
        return track, 0.0
    if not (np.isfinite(margin) and margin > 0):
        raise ValueError(f"margin must be > 0 m, got {margin!r}")
    if track.foundation == "none":
        raise ValueError("track.length must be given for a bare beam (foundation 'none')")
    step = track.sleeper_spacing if track.foundation == "discrete" else track.element_length
    left = int(np.ceil((margin - min(positions.min(), 0.0)) / step - 1e-9))
    right = int(np.ceil((margin + max(positions.max(), 0.0)) / step - 1e-9))
    if track.foundation == "discrete":
        return track.replace(n_supports=left + right + 1), left * step
    return track.replace(length=(left + right) * step), left * step


def _element_flexibility(model: TrackModel, x_load: float, x_response: float) -> float:
    """Deflection [m/N] at x_response of the element clamped at its nodes under a unit load at
    x_load (model x; :meth:`railsweep.kernels.track.TrackModel.element_response`, exact for both
    beam types); zero unless both lie strictly inside the same element."""
    (e_load, e_resp), (xi_load, xi_resp) = model.element_at(np.array([x_load, x_response]))
    tolerance = 1e-9
    if e_load != e_resp or min(xi_load, 1 - xi_load, xi_resp, 1 - xi_resp) <= tolerance:
        return 0.0
    return model.element_response(float(xi_resp), float(xi_load), int(e_load))[0]


def _foundation_stiffness_at(model: TrackModel, x: np.ndarray) -> np.ndarray:
    """Winkler k [N/m^2] at positions x [model x]: the element's own k (at a node between
    two elements of different k, the element to its right; at the right end, the last)."""
    return model.element_winkler_stiffness[model.element_at(np.asarray(x, float))[0]]


def _point_matrix(model: TrackModel, x: np.ndarray) -> sp.csr_matrix:
    """(len(x), n_dof): row i gives the interpolated rail deflection at x[i] [model x]."""
    rows, cols, vals = [], [], []
    for i, xi in enumerate(x):
        dofs, weights = model.point_vector(float(xi))
        rows += [i] * dofs.size
        cols += list(dofs)
        vals += list(weights)
    return sp.csr_matrix((vals, (rows, cols)), shape=(x.size, model.n_dof))


# --- layer matrices -------------------------------------------------------------------------------

def _springs(n: int, top: np.ndarray, bottom: np.ndarray, values: np.ndarray) -> sp.csr_matrix:
    """Sum of springs values[j] between DOFs top[j] and bottom[j] (-1: fixed / ground)."""
    top, bottom = np.asarray(top, np.int64), np.asarray(bottom, np.int64)
    values = np.broadcast_to(np.asarray(values, float), top.shape)
    pairs = ((top, top, values), (bottom, bottom, values), (top, bottom, -values),
             (bottom, top, -values))
    rows = np.concatenate([r for r, _, _ in pairs])
    cols = np.concatenate([c for _, c, _ in pairs])
    vals = np.concatenate([v for _, _, v in pairs])
    keep = (rows >= 0) & (cols >= 0)
    return sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(n, n))


def layer_matrices(model: TrackModel) -> dict:
    """Stiffness and damping matrices of each track layer: {layer: (K_layer, C_layer)}.

    Layers: ``pad``, ``ballast`` and ``subgrade`` (discrete supports), ``winkler`` (continuous
    foundation) and ``rail`` (the beam: K minus the other layers). They sum to the assembled K
    and C, so a loss factor per layer turns K into sum (1 + i eta_layer) K_layer.
    """
    track, n = model.track, model.n_dof
    layers = {}
    if track.foundation == "discrete":
        ground = -np.ones(model.sleeper_dof.size, np.int64)
        rail, sleeper, ballast = model.support_rail_dof, model.sleeper_dof, model.ballast_dof
        layers["pad"] = (_springs(n, rail, sleeper, model.pad_stiffness),
                         _springs(n, rail, sleeper, model.pad_damping))
        if np.all(ballast >= 0) and ballast.size:
            layers["ballast"] = (_springs(n, sleeper, ballast, model.ballast_stiffness),
                                 _springs(n, sleeper, ballast, model.ballast_damping))
            layers["subgrade"] = (_springs(n, ballast, ground, track.layer("subgrade_stiffness")),
                                  _springs(n, ballast, ground, track.layer("subgrade_damping")))
        else:
            layers["ballast"] = (_springs(n, sleeper, ground, model.ballast_stiffness),
                                 _springs(n, sleeper, ground, model.ballast_damping))
    elif np.any(model.element_winkler_stiffness > 0) or np.any(model.element_winkler_damping > 0):
        element = np.arange(model.n_elements)
        dofs = np.stack([model.node_w_dof[element], model.node_theta_dof[element],
                         model.node_w_dof[element + 1], model.node_theta_dof[element + 1]], 1)
        rows = np.repeat(dofs, 4, axis=1).ravel()
        cols = np.tile(dofs, (1, 4)).ravel()
        keep = (rows >= 0) & (cols >= 0)

        def foundation(per_element):
            """sum_e value_e int N_e^T N_e dx (each element's own shape functions)."""
            vals = (per_element[:, None, None] * model.unit_foundation).ravel()
            return sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(n, n))

        layers["winkler"] = (foundation(model.element_winkler_stiffness),
                             foundation(model.element_winkler_damping))
    stiffness_rest = sum((k for k, _ in layers.values()), sp.csr_matrix((n, n)))
    damping_rest = sum((c for _, c in layers.values()), sp.csr_matrix((n, n)))
    layers["rail"] = ((model.stiffness - stiffness_rest).tocsr(),
                      (model.damping - damping_rest).tocsr())
    return layers


def _banded(matrix: sp.spmatrix, bandwidth: int) -> np.ndarray:
    """scipy.linalg.solve_banded storage: ab[bandwidth + i - j, j] = A[i, j]."""
    coo = matrix.tocoo()
    band = np.zeros((2 * bandwidth + 1, matrix.shape[0]), dtype=coo.data.dtype)
    np.add.at(band, (bandwidth + coo.row - coo.col, coo.col), coo.data)
    return band


# --- static deflection ----------------------------------------------------------------------------

def _load_table(loads) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(loads, dict):
        loads = list(loads.items())
    try:
        table = np.asarray(loads, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"loads must be (position [m], force [N]) pairs, got {loads!r}") from None
    if table.ndim == 1 and table.size == 2:
        table = table[None, :]
    if table.ndim != 2 or table.shape[1] != 2 or table.shape[0] == 0:
        raise ValueError(f"loads must be (position [m], force [N]) pairs, got {loads!r}")
    if not np.all(np.isfinite(table)):
        raise ValueError(f"loads must be finite, got {loads!r}")
    return table[:, 0].copy(), table[:, 1].copy()


def static_deflection(track: Track, loads, margin: float = DEFAULT_MARGIN) -> xr.Dataset:
    """Static rail deflection and support forces under point loads.

    Parameters
    ----------
    track : Track
        The track (sized, or sized here: see the module docstring on positions).
    loads : dict or sequence of pairs
        ``{position [m]: force [N]}`` or ``[(position, force), ...]``; forces downward positive.
    margin : float
        Track [m] beyond the outermost load on each side when the track is unsized.

    Returns
    -------
    xarray.Dataset
        ``rail_deflection(x)`` [m] at the rail nodes and the load points (downward positive,
        exact at every point: nodal values plus the clamped-element flexibility of the loaded
        elements), ``deflection_under_load(load)`` [m], ``applied_load(load)`` [N];
        discrete supports: ``sleeper_displacement``, ``pad_force``, ``ballast_force``
        [and ``subgrade_force``] per support [N, compression positive]; continuous foundation:
        ``foundation_pressure(x)`` [N/m]; ``total_ground_reaction`` /
        ``total_foundation_reaction`` [N] (equals the sum of the loads on a track with free ends).
        Only the loads act: the track's own weight is left out
        (the model is linear, so it superposes).
    """
    positions, forces = _load_table(loads)
    sized, origin = _sized(track, positions, margin)
    model = assemble(sized)
    x_loads = positions + origin
    load_matrix = _point_matrix(model, x_loads)
    u = spla.spsolve(model.stiffness.tocsc(), load_matrix.T @ forces)

    x_out = np.unique(np.concatenate([model.node_x, x_loads]))

    loaded = set(model.element_at(x_loads)[0].tolist())

    def exact_deflection(x_points):
        w = _point_matrix(model, x_points) @ u
        for i in np.flatnonzero(np.isin(model.element_at(x_points)[0], list(loaded))):
            w[i] += sum(_element_flexibility(model, xl, x_points[i]) * p
                        for xl, p in zip(x_loads, forces))
        return w

    rail = exact_deflection(x_out)
    under = exact_deflection(x_loads)
    data = {
        "rail_deflection": ("x", rail, _attrs("m", "static rail deflection (downward positive)")),
        "deflection_under_load": ("load", under,
                                  _attrs("m", "static rail deflection under the load")),
        "applied_load": ("load", forces, _attrs("N", "static point load (downward positive)")),
    }
    coords = {
        "x": ("x", x_out - origin, _attrs("m", "position along the rail")),
        "load": ("load", np.arange(forces.size), _attrs("1", "load index")),
        "load_position": ("load", positions, _attrs("m", "load position along the rail")),
    }
    if sized.foundation == "discrete":
        def at(dofs):
            return np.where(dofs >= 0, u[np.maximum(dofs, 0)], 0.0)

        rail_at_support, sleeper = at(model.support_rail_dof), at(model.sleeper_dof)
        data["sleeper_displacement"] = ("support", sleeper, _attrs(
            "m", "static sleeper displacement (downward positive)"))
        data["pad_force"] = ("support", model.pad_stiffness * (rail_at_support - sleeper),
                             _attrs("N", "static rail pad force (compression positive)"))
        if np.all(model.ballast_dof >= 0):
            ballast = at(model.ballast_dof)
            data["ballast_force"] = ("support", model.ballast_stiffness * (sleeper - ballast),
                                     _attrs("N", "static ballast force (compression positive)"))
            data["subgrade_force"] = ("support", sized.layer("subgrade_stiffness") * ballast,
                                      _attrs("N", "static subgrade force (compression positive)"))
            data["ballast_displacement"] = ("support", ballast, _attrs(
                "m", "static vibrating-ballast-mass displacement (downward positive)"))
            ground = data["subgrade_force"][1]
        else:
            data["ballast_force"] = ("support", model.ballast_stiffness * sleeper,
                                     _attrs("N", "static ballast force (compression positive)"))
            ground = data["ballast_force"][1]
        data["total_ground_reaction"] = ((), float(np.sum(ground)), _attrs(
            "N", "sum of the ground reactions under the supports"))
        coords["support"] = ("support", np.arange(model.support_x.size),
                             _attrs("1", "support index from the left end"))
        coords["support_x"] = ("support", model.support_x - origin,
                               _attrs("m", "support position along the rail"))
    elif np.any(model.element_winkler_stiffness > 0):
        data["foundation_pressure"] = ("x", _foundation_stiffness_at(model, x_out) * rail,
                                       _attrs("N/m", "Winkler foundation reaction per metre"))
        data["total_foundation_reaction"] = ((), model.foundation_reaction(u, x_loads, forces),
                                             _attrs("N", "force carried by the Winkler foundation"))
    return xr.Dataset(data, coords=coords, attrs=_track_attrs(sized, origin))


def _track_attrs(track: Track, origin: float) -> dict:
    return {
        "track": track.name, "beam": track.beam, "foundation": track.foundation,
        "elements_per_bay": int(track.elements_per_bay), "sleeper_spacing": track.sleeper_spacing,
        "model_length": track.total_length, "x_origin": origin,
        "x_origin_note": "x = 0 lies x_origin metres from the left end of the model track",
    }


# --- receptance -----------------------------------------------------------------------------------

def receptance(track: Track, frequencies, position: float, response_positions=None,
               loss_factors: dict | None = None,
               margin: float = RECEPTANCE_MARGIN) -> xr.Dataset:
    """Direct and cross receptance of the track H(f) = w(x_r) / F [m/N].

    A harmonic point force F e^{i w t} on the rail at ``position`` [m]; the steady response
    solves (K + i w C - w^2 M) u = f, w = 2 pi f, on the assembled track (banded LU per
    frequency, scipy.linalg.solve_banded), and the rail deflection is read at each response
    position (plus the clamped-element flexibility when load and response share an element).

    Parameters
    ----------
    track : Track
        The track; unsized tracks are sized here (module docstring). Use a track long enough, and
        damped enough, that waves reflected at its ends have decayed, or they ripple the
        receptance above the pinned-pinned frequency.
    frequencies : array_like
        Frequencies [Hz], >= 0.
    position : float
        Load position [m] (0: a support; sleeper_spacing / 2: mid-span, on an unsized track).
    response_positions : array_like, optional
        Where the deflection is read [m]; default: at the load (direct receptance).
    loss_factors : dict, optional
        Hysteretic damping: ``{layer: eta}`` for layers ``rail``, ``pad``, ``ballast``,
        ``subgrade``, ``winkler``; a named layer's stiffness becomes k (1 + i eta) and its
        viscous dampers are dropped; unnamed layers keep the viscous damping of the time domain
        (default: viscous everywhere, as in the time domain).
    margin : float
        Track [m] beyond the outermost point each side of an unsized track (default 90 m: on
        ``ballasted_uic60`` a 30 m margin leaves reflections of 1 % (Timoshenko) to 10 %
        (Euler-Bernoulli) away from the pinned-pinned peak with the viscous dampers, 7-15 % with
        hysteretic pads; 90 m leaves 0.2 %).

    Notes
    -----
    The pinned-pinned mode hardly moves the sleepers, so its peak height is set by the rail's own
    damping, which the time-domain model does not have: without it the peak grows with the length
    of the model track. To compare peak heights with a hammer test give the rail a loss factor
    (``loss_factors={"rail": 0.02}``, say); the peak frequency does not depend on it.

    Returns
    -------
    xarray.Dataset
        ``receptance(frequency, response)`` [m/N] complex, ``receptance_magnitude`` [m/N],
        ``receptance_phase`` [rad] (displacement relative to the force; -pi/2 is a displacement
        lagging by a quarter period), coordinates ``frequency`` [Hz] and ``response_x`` [m].
    """
    f = np.atleast_1d(np.asarray(frequencies, dtype=float))
    if f.ndim != 1 or f.size == 0 or not np.all(np.isfinite(f)) or np.any(f < 0):
        raise ValueError(f"frequencies must be a 1-D array of finite values >= 0 Hz, "
                         f"got {frequencies!r}")
    load_position = _positions("position", position)
    if load_position.size != 1:
        raise ValueError(f"position must be one load position [m], got {position!r}")
    responses = load_position if response_positions is None else \
        _positions("response_positions", response_positions)
    sized, origin = _sized(track, np.concatenate([load_position, responses]), margin)
    model = assemble(sized)
    x_load = float(load_position[0] + origin)
    x_resp = responses + origin

    stiffness = model.stiffness.astype(complex)
    damping = model.damping.copy()
    damping_model = "viscous, as in the time domain"
    if loss_factors:
        if not isinstance(loss_factors, dict):
            raise ValueError(f"loss_factors must be a dict {{layer: eta}}, got {loss_factors!r}")
        layers = layer_matrices(model)
        for layer, eta in loss_factors.items():
            if layer not in LOSS_FACTOR_LAYERS:
                raise ValueError(f"loss_factors: layer must be one of {LOSS_FACTOR_LAYERS}, "
                                 f"got {layer!r}")
            if layer not in layers:
                raise ValueError(f"loss_factors: track {sized.name!r} ({sized.foundation}) has no "
                                 f"{layer!r} layer; it has {sorted(layers)}")
            if isinstance(eta, bool) or not np.isscalar(eta) or not np.isfinite(eta) or eta < 0:
                raise ValueError(f"loss_factors[{layer!r}] must be a number >= 0, got {eta!r}")
            k_layer, c_layer = layers[layer]
            stiffness = stiffness + 1j * float(eta) * k_layer
            damping = damping - c_layer
        damping_model = ("hysteretic " + ", ".join(f"{k} eta = {v:g}" for k, v in
                                                   loss_factors.items())
                         + "; viscous in the other layers")

    total = (abs(stiffness) + abs(damping) + model.mass).tocoo()
    bandwidth = int(np.abs(total.row - total.col).max())
    k_band = _banded(stiffness.tocsr(), bandwidth)
    c_band = _banded(damping.tocsr(), bandwidth)
    m_band = _banded(model.mass, bandwidth)
    force = np.asarray(_point_matrix(model, np.array([x_load])).todense()).ravel()
    read = _point_matrix(model, x_resp)
    local = np.array([_element_flexibility(model, x_load, xr_) for xr_ in x_resp])

    values = np.empty((f.size, x_resp.size), dtype=complex)
    for i, freq in enumerate(f):
        omega = 2.0 * np.pi * freq
        band = k_band + 1j * omega * c_band - omega * omega * m_band
        u = sla.solve_banded((bandwidth, bandwidth), band, force.astype(complex),
                             check_finite=False)
        values[i] = read @ u + local
    coords = {
        "frequency": ("frequency", f, _attrs("Hz", "frequency")),
        "response": ("response", np.arange(x_resp.size), _attrs("1", "response point index")),
        "response_x": ("response", responses, _attrs("m", "response position along the rail")),
    }
    data = {
        "receptance": (("frequency", "response"), values,
                       _attrs("m/N", "receptance: rail deflection per unit harmonic force")),
        "receptance_magnitude": (("frequency", "response"), np.abs(values),
                                 _attrs("m/N", "receptance magnitude")),
        "receptance_phase": (("frequency", "response"), np.angle(values),
                             _attrs("rad", "receptance phase (displacement relative to force)")),
    }
    attrs = _track_attrs(sized, origin)
    attrs.update(load_x=float(load_position[0]), damping_model=damping_model)
    return xr.Dataset(data, coords=coords, attrs=attrs)


def peak_frequencies(frequencies, magnitude, min_prominence: float = 0.05):
    """Resonance peaks of a receptance magnitude curve: (frequency [Hz], magnitude) arrays.

    Local maxima of log10 |H| whose prominence exceeds ``min_prominence`` decades (0.05: about
    1 dB, so the ripple of reflections on a finite track is not reported), each refined by the
    parabola through the sample and its two neighbours (in f and log10 |H|).
    """
    f = np.asarray(frequencies, float)
    level = np.log10(np.maximum(np.asarray(magnitude, float), np.finfo(float).tiny))
    if f.ndim != 1 or f.shape != level.shape:
        raise ValueError("frequencies and magnitude must be 1-D arrays of the same length")
    if np.any(np.diff(f) <= 0):
        raise ValueError("frequencies must be strictly increasing to find peaks")
    index, _ = find_peaks(level, prominence=min_prominence)
    peak_f, peak_level = [], []
    for i in index:
        x0, x1, x2 = f[i - 1:i + 2]
        y0, y1, y2 = level[i - 1:i + 2]
        denom = (x0 - x1) * (x0 - x2) * (x1 - x2)
        a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / denom
        b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / denom
        if a < 0:
            vertex = float(np.clip(-b / (2 * a), x0, x2))
            c = y1 - a * x1 * x1 - b * x1
            peak_f.append(vertex)
            peak_level.append(a * vertex * vertex + b * vertex + c)
        else:
            peak_f.append(x1)
            peak_level.append(y1)
    return np.array(peak_f), 10.0 ** np.array(peak_level)


def pinned_pinned_frequency(track: Track, rotary_inertia: bool | None = None) -> float:
    """First bending frequency [Hz] of a simply supported rail span of one sleeper spacing a.

    Euler-Bernoulli w^2 = E I k^4 / m; with rotary inertia rho I (Rayleigh)
    w^2 = E I k^4 / (m + rho I k^2); Timoshenko: the lower root of
    m rho I w^4 - (m (E I k^2 + kappa G A) + rho I kappa G A k^2) w^2 + kappa G A E I k^4 = 0,
    k = pi / a [1, sec. 3.3]. ``rotary_inertia`` defaults to what the track's beam uses.
    """
    rail = track.rail
    if rotary_inertia is None:
        rotary_inertia = track.has_rotary_inertia
    k = np.pi / track.sleeper_spacing
    m, ei = rail.mass_per_length, rail.bending_stiffness
    j = rail.rotary_inertia_per_length if rotary_inertia else 0.0
    if track.beam == "euler_bernoulli":
        omega2 = ei * k**4 / (m + j * k * k)
    else:
        s = rail.shear_stiffness
        a2, a1, a0 = m * j, -(m * (ei * k * k + s) + j * s * k * k), s * ei * k**4
        omega2 = a0 / -a1 if a2 == 0 else (-a1 - np.sqrt(a1 * a1 - 4 * a2 * a0)) / (2 * a2)
    return float(np.sqrt(omega2) / (2 * np.pi))


# --- modes ----------------------------------------------------------------------------------------

def modes(track: Track, n: int = 10, vehicle: Vehicle | None = None, position: float = 0.0,
          hertz_constant: float | None = None, margin: float = DEFAULT_MARGIN) -> xr.Dataset:
    """Lowest undamped natural frequencies and mode shapes of the track (and a vehicle on it).

    Solves K phi = w^2 M phi (shift-invert Lanczos, scipy.sparse.linalg.eigsh, or a dense
    solver for small models). With ``vehicle``, its leading wheel stands at ``position`` [m]
    and the others behind it at their offsets; each wheel is coupled to the rail by the
    linearised Hertz spring at its static load, k_H = 3/2 C_H^(2/3) P0^(1/3)
    (:func:`railsweep.kernels.contact.linearised_stiffness`), in series with the clamped-element
    flexibility when the wheel stands inside an element.

    Returns
    -------
    xarray.Dataset
        ``natural_frequency(mode)`` [Hz]; ``rail_mode_shape(mode, x)`` [1] (rail nodes),
        ``sleeper_mode_shape(mode, support)`` [1], ``vehicle_mode_shape(mode, vehicle_dof)``
        (translations [1], pitch [rad per unit]); shapes are scaled so the largest translation
        is +1. ``modal_mass`` [kg] with that scaling, ``modal_damping_ratio`` [1] =
        phi^T C phi / (2 w phi^T M phi) (the viscous dampers projected on the undamped mode),
        and with a vehicle ``vehicle_energy_fraction`` [1] (share of the mode's kinetic energy
        in the vehicle).
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    n = int(n)
    if vehicle is not None and not isinstance(vehicle, Vehicle):
        raise ValueError(f"vehicle must be a railsweep Vehicle, got {type(vehicle).__name__}")
    if vehicle is not None and vehicle.n_dof == 0:
        raise ValueError(f"vehicle {vehicle.name!r} is a moving force without degrees of freedom; "
                         f"its modes are the track's (call modes without a vehicle)")
    lead = _positions("position", position)
    wheel_x = lead[0] - (vehicle.wheel_offsets if vehicle is not None else np.zeros(0))
    sized, origin = _sized(track, np.concatenate([lead, wheel_x]), margin)
    model = assemble(sized)
    n_t = model.n_dof
    stiffness, mass, damping = model.stiffness, model.mass, model.damping
    attrs = _track_attrs(sized, origin)
    if vehicle is not None:
        if hertz_constant is None:
            rail = sized.rail
            hertz_constant = _contact.hertz_constant(vehicle.wheel_radius, rail.head_radius,
                                                     rail.youngs_modulus, rail.poisson_ratio)
        if not (np.isfinite(hertz_constant) and hertz_constant > 0):
            raise ValueError(f"hertz_constant must be > 0 N/m^1.5, got {hertz_constant!r}")
        k_hertz = _contact.linearised_stiffness(hertz_constant, vehicle.wheel_loads)
        n_all = n_t + vehicle.n_dof
        spring = np.empty(vehicle.n_wheels)
        contact = sp.lil_matrix((n_all, vehicle.n_wheels))   # c_i: +1 wheel, -N(xi) rail
        for i, x in enumerate(wheel_x + origin):
            spring[i] = 1.0 / (1.0 / k_hertz[i] + _element_flexibility(model, x, x))
            dofs, weights = model.point_vector(float(x))
            contact[dofs, i] = -weights[:, None]
            contact[n_t + vehicle.wheel_dofs[i], i] = 1.0
        contact = contact.tocsr()
        coupling = contact @ sp.diags(spring) @ contact.T
        stiffness = (sp.block_diag([stiffness, sp.csr_matrix(vehicle.stiffness)])
                     + coupling).tocsc()
        mass = sp.block_diag([mass, sp.csr_matrix(vehicle.mass)]).tocsc()
        damping = sp.block_diag([damping, sp.csr_matrix(vehicle.damping)]).tocsc()
        attrs.update(vehicle=vehicle.name, vehicle_position=float(lead[0]),
                     hertz_constant=float(hertz_constant),
                     contact_stiffness=", ".join(f"{k:.4g}" for k in spring) + " N/m")
    n_dof = stiffness.shape[0]
    if n >= n_dof:
        raise ValueError(f"n must be < the model's {n_dof} degrees of freedom, got {n}")
    if n_dof <= DENSE_EIGEN_DOFS:
        eigenvalues, vectors = sla.eigh(stiffness.toarray(), mass.toarray(),
                                        subset_by_index=(0, n - 1))
    else:
        eigenvalues, vectors = spla.eigsh(stiffness.tocsc(), k=n, M=mass.tocsc(), sigma=0.0,
                                          which="LM")
    order = np.argsort(eigenvalues)
    eigenvalues, vectors = eigenvalues[order], vectors[:, order]
    omega = np.sqrt(np.maximum(eigenvalues, 0.0))

    translation = np.zeros(n_dof, bool)
    translation[model.node_w_dof[model.node_w_dof >= 0]] = True
    translation[model.sleeper_dof] = True
    translation[model.ballast_dof[model.ballast_dof >= 0]] = True
    if vehicle is not None:
        names = vehicle.dof_names or tuple(f"dof{i}" for i in range(vehicle.n_dof))
        translation[n_t:] = ["pitch" not in name for name in names]
    for j in range(n):
        big = np.argmax(np.abs(vectors[:, j]) * translation)
        vectors[:, j] /= vectors[big, j]
    modal_mass = np.einsum("ij,ij->j", vectors, mass @ vectors)
    modal_damping = np.einsum("ij,ij->j", vectors, damping @ vectors)
    with np.errstate(divide="ignore", invalid="ignore"):
        damping_ratio = np.where(omega > 0, modal_damping / (2 * omega * modal_mass), np.nan)

    rail_shape = np.zeros((n, model.node_x.size))
    free = model.node_w_dof >= 0
    rail_shape[:, free] = vectors[model.node_w_dof[free]].T
    data = {
        "natural_frequency": ("mode", omega / (2 * np.pi),
                              _attrs("Hz", "undamped natural frequency")),
        "rail_mode_shape": (("mode", "x"), rail_shape,
                            _attrs("1", "rail deflection mode shape (largest translation = 1)")),
        "modal_mass": ("mode", modal_mass, _attrs("kg", "modal mass of the scaled mode shape")),
        "modal_damping_ratio": ("mode", damping_ratio, _attrs(
            "1", "viscous damping ratio projected on the undamped mode")),
    }
    coords = {
        "mode": ("mode", np.arange(n), _attrs("1", "mode number, lowest frequency first")),
        "x": ("x", model.node_x - origin, _attrs("m", "rail node position along the rail")),
    }
    if sized.foundation == "discrete":
        data["sleeper_mode_shape"] = (("mode", "support"), vectors[model.sleeper_dof].T,
                                      _attrs("1", "sleeper displacement mode shape"))
        coords["support"] = ("support", np.arange(model.support_x.size),
                             _attrs("1", "support index from the left end"))
        coords["support_x"] = ("support", model.support_x - origin,
                               _attrs("m", "support position along the rail"))
    if vehicle is not None:
        shape_v = vectors[n_t:]
        data["vehicle_mode_shape"] = (("mode", "vehicle_dof"), shape_v.T, _attrs(
            "1", "vehicle DOF mode shape (translations; pitch in rad per unit translation)"))
        kinetic_v = np.einsum("ij,ij->j", shape_v, vehicle.mass @ shape_v)
        data["vehicle_energy_fraction"] = ("mode", kinetic_v / modal_mass, _attrs(
            "1", "share of the mode's kinetic energy in the vehicle"))
        coords["vehicle_dof"] = ("vehicle_dof", list(names), _attrs("1", "vehicle DOF name"))
        coords["wheel_x"] = ("wheel", wheel_x, _attrs("m", "wheel position along the rail"))
        coords["wheel"] = ("wheel", np.arange(vehicle.n_wheels), _attrs("1", "wheel index"))
    return xr.Dataset(data, coords=coords, attrs=attrs)
