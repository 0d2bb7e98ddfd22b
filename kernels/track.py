"""Track models: a rail finite-element beam on discrete supports or a continuous foundation.

The rail is a 2D beam along x with nodes every ``h`` metres; each node carries the vertical
displacement w [m] (positive downward) and the cross-section rotation theta [rad].
Two beam theories share one element routine:

* Euler-Bernoulli: cubic Hermite elements (phi = 0, no shear energy, no rotary inertia).
* Timoshenko: the shear-locking-free interdependent interpolation element (IIE) [1, 2], whose
  displacement and rotation interpolations depend on phi = 12 E I / (kappa G A h^2) and reduce to
  Hermite when phi -> 0.

``rotary_inertia`` adds the rotary inertia rho I of the cross-section to the mass matrix: on by
default for Timoshenko (the full Timoshenko beam), off by default for Euler-Bernoulli (so
``beam="euler_bernoulli"`` is Euler's beam; with ``rotary_inertia=True`` it is Rayleigh's).

Point load inside an element. Both elements interpolate the homogeneous beam exactly (the IIE
solves the load-free Timoshenko equations, Hermite the Euler-Bernoulli ones), so with the
consistent load N^T P the nodal values are exact and the deflection under the load is
N(xi) u_nodes + g(xi) P, where g is the static flexibility of the element clamped at both nodes
at the load point (:func:`element_point_flexibility`, bending plus shear). Interpolation alone
misses g: the shear kink and part of the bending under the load.

Element matrices are integrated from the shape functions by Gauss quadrature (exact for the
polynomial degrees involved), so the consistent mass, bending, shear and foundation matrices all
come from one set of interpolation functions.

Foundations:

* ``discrete``: a support every ``sleeper_spacing`` a [m]; each is a chain of layers
  rail -(pad k, c)- sleeper mass -(ballast k, c)- [ballast mass -(subgrade k, c)-] ground.
  Every layer property is an array along the track (one value per support), so stiffness
  ratios, transitions and hanging sleepers are data.
* ``winkler``: a continuous viscoelastic foundation k [N/m^2], c [N s/m^2], uniform (scalars)
  or one value per rail element (arrays: stiffness transitions and hanging zones are data, as
  on discrete supports; :meth:`Track.layer` gives the per-element values). The rail element
  is then the exact static element of the beam on the foundation (:func:`winkler_transfer_table`:
  transfer matrix of the Timoshenko / Euler-Bernoulli beam on the foundation, its stiffness
  :func:`winkler_element_stiffness`, shape functions :func:`winkler_shape_into`, clamped-element
  Green's function :func:`winkler_element_response`), so nodal values and the deflection and
  moment under a point load anywhere in an element are the continuous beam's for any mesh;
  foundation damping c int N^T N dx with its shape functions, consistent mass of the IIE /
  Hermite element. With k varying along the track each element is the exact element of its own
  k (one transfer table per distinct k, :attr:`TrackModel.winkler_tables`), so a step change of
  k at a node is exact too; a ramp is a staircase of constant-k elements.
* ``none``: a bare beam; with ``end_condition="pinned"`` a simply supported span.

DOFs are numbered node by node (w, theta, then that node's support masses) so K, M and C are
banded with a half-bandwidth of a few entries. Fixed DOFs (end conditions) are eliminated.

References
----------
[1] Z. Friedman, J.B. Kosmatka, "An improved two-node Timoshenko beam finite element",
    Computers & Structures 47 (1993) 473-481.
[2] J.N. Reddy, "On locking-free shear deformable beam finite elements", Comput. Methods Appl.
    Mech. Engrg. 149 (1997) 113-132.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numba import njit

GRAVITY = 9.81  # [m/s^2]

from .names import BEAMS, END_CONDITIONS, FOUNDATIONS  # noqa: E402,F401  (one source)

WINKLER_LAYERS = ("winkler_stiffness", "winkler_damping")   # one value per rail element
SUPPORT_LAYERS = (
    "pad_stiffness",
    "pad_damping",
    "sleeper_mass",
    "ballast_stiffness",
    "ballast_damping",
    "ballast_mass",
    "subgrade_stiffness",
    "subgrade_damping",
)


def _number(name: str, value) -> float:
    """value as a float; strings, booleans and other non-numbers are refused."""
    if isinstance(value, (bool, np.bool_, str, bytes)) or not np.isscalar(value) \
            and not (isinstance(value, np.ndarray) and value.ndim == 0):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None


def positive_number(name: str, value: float, unit: str, allow_zero: bool = False) -> float:
    """``value`` as a float if finite and > 0 (>= 0 with allow_zero), else a ValueError
    naming ``name``, the bound and the ``unit``."""
    value = _number(name, value)
    ok = value >= 0 if allow_zero else value > 0
    if not np.isfinite(value) or not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {bound} {unit}, got {value:g}")
    return value


def _validate_two_rails(track) -> None:
    """Checks of a two-rail track (see :mod:`railsweep.kernels.tworail`)."""
    from .tworail import validate_two_rail_track
    validate_two_rail_track(track)


def _two_rail_layer(track, name, values):
    from .tworail import two_rail_layer
    return two_rail_layer(track, name, values)


def _layer_values(name: str, value) -> np.ndarray:
    """A support layer property as a 1-D float array (scalar or one value per support)."""
    if isinstance(value, (list, tuple, np.ndarray)):
        values = np.atleast_1d(np.asarray(value))
        if values.dtype.kind not in "iuf":
            raise ValueError(f"track.{name} must be numbers, got {value!r}")
        values = values.astype(float)
    else:
        values = np.atleast_1d(_number(f"track.{name}", value))
    if values.ndim != 1:
        raise ValueError(f"track.{name} must be a scalar or a 1-D array")
    return values


@dataclass(frozen=True)
class RailSection:
    """Rail cross-section and material.

    youngs_modulus E [Pa], second_moment I [m^4], area A [m^2], mass_per_length [kg/m],
    shear_modulus G [Pa], shear_coefficient kappa [-] (Timoshenko), head_radius: transverse
    radius of the rail head crown [m] (for the Hertz constant), poisson_ratio [-],
    foot_section_modulus W_foot = I / (distance from the neutral axis to the foot) [m^3] for the
    rail-foot bending stress sigma = M / W_foot (None: stresses are not computed).
    """

    name: str
    youngs_modulus: float
    second_moment: float
    area: float
    mass_per_length: float
    shear_modulus: float
    shear_coefficient: float
    head_radius: float = 0.3
    poisson_ratio: float = 0.3
    foot_section_modulus: float | None = None

    def __post_init__(self):
        for fld, unit in (
            ("youngs_modulus", "Pa"),
            ("second_moment", "m^4"),
            ("area", "m^2"),
            ("mass_per_length", "kg/m"),
            ("shear_modulus", "Pa"),
            ("shear_coefficient", "(-)"),
            ("head_radius", "m"),
        ):
            positive_number(f"rail.{fld}", getattr(self, fld), unit)
        if self.foot_section_modulus is not None:
            positive_number("rail.foot_section_modulus", self.foot_section_modulus, "m^3")
        if not 0.0 <= self.poisson_ratio < 0.5:
            raise ValueError(f"rail.poisson_ratio must be in [0, 0.5), got {self.poisson_ratio!r}")

    @property
    def bending_stiffness(self) -> float:
        """E I [N m^2]."""
        return self.youngs_modulus * self.second_moment

    @property
    def shear_stiffness(self) -> float:
        """kappa G A [N]."""
        return self.shear_coefficient * self.shear_modulus * self.area

    @property
    def rotary_inertia_per_length(self) -> float:
        """rho I = (mass per length) I / A [kg m]."""
        return self.mass_per_length * self.second_moment / self.area


@dataclass(frozen=True)
class Track:
    """A track: rail, beam theory, foundation, supports and ends.

    Support layer properties (``pad_stiffness`` [N/m], ``pad_damping`` [N s/m], ``sleeper_mass``
    [kg], ``ballast_stiffness`` [N/m], ``ballast_damping`` [N s/m], ``ballast_mass`` [kg],
    ``subgrade_stiffness`` [N/m], ``subgrade_damping`` [N s/m]) are scalars (uniform) or arrays
    with one value per support. ``ballast_mass = 0`` means a two-layer support (no ballast mass
    and no subgrade layer). ``self_weight=False`` drops the gravity load of the track masses
    (for checks against closed forms of the vehicle load alone). ``rotary_inertia`` includes the
rail's rotary inertia rho I (None: True for Timoshenko, False for Euler-Bernoulli; see
:attr:`has_rotary_inertia`). The track length is ``n_supports`` (discrete) or ``length``
    (continuous / bare beam); when it is None, :func:`simulate` sizes it for the run.

    ``winkler_stiffness`` k [N/m^2] and ``winkler_damping`` c [N s/m^2] are scalars (uniform) or
    arrays with one value per rail element (``n_elements`` of them, element e spanning
    [e h, (e + 1) h]); an array on an unsized track sets ``length = size * element_length``.
    On ``foundation="winkler"`` k >= 0 everywhere and > 0 somewhere (k = 0: a void, the rail
    spans it).
    """

    rail: RailSection
    name: str = "custom"
    beam: str = "timoshenko"
    foundation: str = "discrete"
    sleeper_spacing: float = 0.6
    elements_per_bay: int = 4
    pad_stiffness: float | np.ndarray = 100e6
    pad_damping: float | np.ndarray = 15e3
    sleeper_mass: float | np.ndarray = 160.0
    ballast_stiffness: float | np.ndarray = 100e6
    ballast_damping: float | np.ndarray = 12.3e3
    ballast_mass: float | np.ndarray = 0.0
    subgrade_stiffness: float | np.ndarray = 0.0
    subgrade_damping: float | np.ndarray = 0.0
    winkler_stiffness: float | np.ndarray = 0.0
    winkler_damping: float | np.ndarray = 0.0
    n_supports: int | None = None
    length: float | None = None
    end_condition: str = "free"
    self_weight: bool = True
    rotary_inertia: bool | None = None
    rails: int = 1
    rail_seat_distance: float = 1.5
    sleeper_roll_inertia: float | np.ndarray = 0.0

    def __post_init__(self):
        if self.beam not in BEAMS:
            raise ValueError(f"track.beam must be one of {BEAMS}, got {self.beam!r}")
        if self.rotary_inertia is not None and not isinstance(self.rotary_inertia, (bool, np.bool_)):
            raise ValueError(f"track.rotary_inertia must be True or False, got {self.rotary_inertia!r}")
        if self.foundation not in FOUNDATIONS:
            raise ValueError(f"track.foundation must be one of {FOUNDATIONS}, got {self.foundation!r}")
        if self.end_condition not in END_CONDITIONS:
            raise ValueError(
                f"track.end_condition must be one of {END_CONDITIONS}, got {self.end_condition!r}"
            )
        positive_number("track.sleeper_spacing", self.sleeper_spacing, "m")
        if isinstance(self.elements_per_bay, (bool, str)) or \
                int(self.elements_per_bay) != self.elements_per_bay or self.elements_per_bay < 1:
            raise ValueError(
                f"track.elements_per_bay must be an integer >= 1, got {self.elements_per_bay!r}"
            )
        if isinstance(self.rails, (bool, np.bool_)) or self.rails not in (1, 2):
            raise ValueError(f"track.rails must be 1 or 2, got {self.rails!r}")
        if self.rails == 2:
            _validate_two_rails(self)
            return
        if self.foundation == "discrete":
            sizes = set()
            units = {"pad_stiffness": "N/m", "pad_damping": "N s/m", "sleeper_mass": "kg",
                     "ballast_stiffness": "N/m", "ballast_damping": "N s/m", "ballast_mass": "kg",
                     "subgrade_stiffness": "N/m", "subgrade_damping": "N s/m"}
            must_be_positive = ("pad_stiffness", "sleeper_mass", "ballast_stiffness")
            for layer in SUPPORT_LAYERS:
                values = _layer_values(layer, getattr(self, layer))
                if values.size > 1:
                    sizes.add(values.size)
                positive = layer in must_be_positive
                bad = ~np.isfinite(values) | ((values <= 0) if positive else (values < 0))
                if np.any(bad):
                    bound = "> 0" if positive else ">= 0"
                    raise ValueError(f"track.{layer} must be {bound} {units[layer]} and finite, "
                                     f"got {values[bad][0]:g}")
            has_ballast_mass = np.atleast_1d(self.ballast_mass) > 0
            if np.any(has_ballast_mass) and not np.all(has_ballast_mass):
                raise ValueError("track.ballast_mass must be > 0 at every support or 0 at all")
            if np.all(has_ballast_mass) and np.any(np.atleast_1d(self.subgrade_stiffness) <= 0):
                raise ValueError(
                    "track.subgrade_stiffness must be > 0 N/m when track.ballast_mass > 0"
                )
            if len(sizes) > 1:
                raise ValueError(f"track support arrays have different lengths {sorted(sizes)}")
            if sizes:
                (size,) = sizes
                if self.n_supports is None:
                    object.__setattr__(self, "n_supports", size)
                elif self.n_supports != size:
                    raise ValueError(
                        f"track.n_supports is {self.n_supports} but support arrays have {size} values"
                    )
            if self.n_supports is not None and self.n_supports < 2:
                raise ValueError(f"track.n_supports must be >= 2, got {self.n_supports!r}")
        else:
            if self.length is not None:
                positive_number("track.length", self.length, "m")
            self._check_foundation_values()
            if self.foundation == "none" and self.end_condition == "free":
                raise ValueError("track.end_condition must be 'pinned' or 'clamped' without a foundation")

    def _check_foundation_values(self):
        """Winkler k and c: scalars, or one value per element (sizes the track when unsized)."""
        units = {"winkler_stiffness": "N/m^2", "winkler_damping": "N s/m^2"}
        sizes = set()
        for name in WINKLER_LAYERS:
            value = getattr(self, name)
            if not isinstance(value, (list, tuple, np.ndarray)) or np.ndim(value) == 0:
                allow_zero = name == "winkler_damping" or self.foundation == "none"
                positive_number(f"track.{name}", value, units[name], allow_zero=allow_zero)
                continue
            values = _layer_values(name, value)
            bad = ~np.isfinite(values) | (values < 0)
            if np.any(bad):
                raise ValueError(f"track.{name} must be >= 0 {units[name]} and finite in every "
                                 f"element, got {values[bad][0]:g}")
            if name == "winkler_stiffness" and self.foundation == "winkler" \
                    and not np.any(values > 0):
                raise ValueError("track.winkler_stiffness must be > 0 N/m^2 in at least one "
                                 "element, got 0 everywhere")
            object.__setattr__(self, name, values)
            sizes.add(values.size)
        if len(sizes) > 1:
            raise ValueError(f"track.winkler_stiffness and track.winkler_damping have different "
                             f"lengths {sorted(sizes)} (one value per rail element)")
        if sizes:
            (size,) = sizes
            if self.length is None:
                object.__setattr__(self, "length", size * self.element_length)
            elif size != self.n_elements:
                raise ValueError(
                    f"track.winkler_stiffness / winkler_damping have {size} values but the "
                    f"{self.length:g} m track has {self.n_elements} elements of "
                    f"{self.length / self.n_elements:g} m (one value per rail element)")

    @property
    def has_rotary_inertia(self) -> bool:
        """Whether the rail mass matrix carries rho I (``rotary_inertia``, or the beam's default)."""
        return self.beam == "timoshenko" if self.rotary_inertia is None else bool(self.rotary_inertia)

    @property
    def shear_flexibility(self) -> float:
        """E I / (kappa G A) [m^2] of the beam theory (0 for Euler-Bernoulli)."""
        rail = self.rail
        return rail.bending_stiffness / rail.shear_stiffness if self.beam == "timoshenko" else 0.0

    # -- geometry ---------------------------------------------------------------------------
    @property
    def element_length(self) -> float:
        """Nominal element length h = a / elements_per_bay [m]."""
        return self.sleeper_spacing / self.elements_per_bay

    @property
    def n_elements(self) -> int:
        """Number of rail elements of the sized track."""
        if self.foundation == "discrete":
            if self.n_supports is None:
                raise ValueError("track is not sized: give n_supports or let simulate size it")
            return (self.n_supports - 1) * self.elements_per_bay
        if self.length is None:
            raise ValueError("track is not sized: give length or let simulate size it")
        return max(1, int(round(self.length / self.element_length)))

    def element_positions(self) -> np.ndarray:
        """x of each rail element's centre [m] (sized track)."""
        n = self.n_elements
        return (np.arange(n) + 0.5) * (self.total_length / n)

    @property
    def is_sized(self) -> bool:
        return (self.n_supports if self.foundation == "discrete" else self.length) is not None

    @property
    def total_length(self) -> float:
        """Length of the modelled rail [m] (the track must be sized)."""
        if not self.is_sized:
            raise ValueError("track is not sized: give n_supports / length or let simulate size it")
        if self.foundation == "discrete":
            return (self.n_supports - 1) * self.sleeper_spacing
        return float(self.length)

    def sized_for(self, length: float) -> "Track":
        """A copy long enough for ``length`` metres of rail (no-op when already sized)."""
        if self.is_sized:
            return self
        if self.foundation == "discrete":
            return self.replace(n_supports=int(np.ceil(length / self.sleeper_spacing)) + 1)
        return self.replace(length=float(length))

    def support_positions(self) -> np.ndarray:
        """x of each support [m] (discrete foundation, sized track)."""
        return np.arange(self.n_supports) * self.sleeper_spacing

    def layer(self, name: str) -> np.ndarray:
        """One support layer property as an array with one value per support, or (the
        ``WINKLER_LAYERS`` ``winkler_stiffness`` / ``winkler_damping``) per rail element."""
        values = np.asarray(getattr(self, name), dtype=float)
        if self.rails == 2 and name not in WINKLER_LAYERS:
            return _two_rail_layer(self, name, values)
        size = self.n_elements if name in WINKLER_LAYERS else self.n_supports
        return np.broadcast_to(values, (size,)).copy() if values.ndim == 0 else values.copy()

    def replace(self, **changes) -> "Track":
        """A copy with some fields changed (``rail_*`` names change the rail section)."""
        fields = {f.name for f in dataclasses.fields(self)}
        rail_changes = {k[5:]: changes.pop(k) for k in list(changes)
                        if k.startswith("rail_") and k not in fields}
        unknown = set(changes) - fields
        if unknown:
            raise ValueError(f"unknown track field(s) {sorted(unknown)}; known: {sorted(fields)}")
        rail = dataclasses.replace(self.rail, **rail_changes) if rail_changes else self.rail
        return dataclasses.replace(self, rail=rail, **changes)

    def scale_layers(self, layers, factor) -> "Track":
        """A copy with the named layers multiplied by ``factor`` (scalar, or one value per
        support; per rail element for the ``WINKLER_LAYERS``)."""
        if not self.is_sized:
            raise ValueError("track must be sized before scaling layers per support")
        factor = np.asarray(factor, float)
        if self.rails == 2 and factor.ndim == 1:
            # one factor per support scales both rail seats (the sleeper's own mass and roll
            # inertia are one value per support already)
            return self.replace(**{name: self.layer(name) * (
                factor if name in ("sleeper_mass", "sleeper_roll_inertia") else factor[:, None])
                for name in layers})
        return self.replace(**{name: self.layer(name) * factor for name in layers})


@dataclass
class TrackModel:
    """An assembled track: reduced sparse K, M, C and the maps to physical quantities."""

    track: Track
    node_x: np.ndarray            # [m]
    element_length: float         # h [m]
    phi: float                    # Timoshenko shear parameter of the elements (0 for E-B)
    node_w_dof: np.ndarray        # reduced DOF of w at each node (-1 if fixed)
    node_theta_dof: np.ndarray    # reduced DOF of theta at each node (-1 if fixed)
    stiffness: sp.csr_matrix
    mass: sp.csr_matrix
    damping: sp.csr_matrix
    gravity_load: np.ndarray      # [N]
    support_x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    support_rail_dof: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    sleeper_dof: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    ballast_dof: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    pad_stiffness: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pad_damping: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ballast_stiffness: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ballast_damping: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # exact Winkler elements: one :func:`winkler_transfer_table` per distinct k, stacked
    # (n_tables, n_terms + 2, 4, 4; shorter series padded with zero coefficients), and the table
    # of each element; no tables (1, 0, 4, 4): the IIE / Hermite element (element_table gives
    # the empty (0, 4, 4) table the element routines take for "no foundation element")
    winkler_tables: np.ndarray = field(default_factory=lambda: np.zeros((1, 0, 4, 4)))
    winkler_element_table: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    # per element: unit foundation matrix int N^T N dx (n_elements, 4, 4), unit distributed
    # load int N dx (n_elements, 4), foundation k [N/m^2] and c [N s/m^2] (n_elements,)
    unit_foundation: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    unit_load: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    element_winkler_stiffness: np.ndarray = field(default_factory=lambda: np.zeros(0))
    element_winkler_damping: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # two rails (:mod:`railsweep.kernels.tworail`): node maps are rail-major (left rail's nodes,
    # then the right rail's); per-seat arrays have shape (n_supports, 2)
    n_rails: int = 1
    sleeper_mass: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sleeper_roll_inertia: np.ndarray = field(default_factory=lambda: np.zeros(0))
    half_bandwidth: int = -1

    @property
    def n_dof(self) -> int:
        return self.stiffness.shape[0]

    @property
    def n_elements(self) -> int:
        return self.node_x.size - 1

    @property
    def length(self) -> float:
        return float(self.node_x[-1])

    def element_at(self, x: np.ndarray):
        """Element index and local coordinate xi in [0, 1] of positions x [m]."""
        x = np.asarray(x, float)
        element = np.clip(np.floor(x / self.element_length).astype(np.int64), 0, self.n_elements - 1)
        xi = x / self.element_length - element
        return element, xi

    @property
    def is_winkler_element(self) -> bool:
        """Whether the rail elements are the exact Winkler elements."""
        return self.winkler_tables.shape[1] > 0

    def element_table(self, element: int) -> np.ndarray:
        """The :func:`winkler_transfer_table` of one element (its own k); the empty (0, 4, 4)
        table without a Winkler foundation."""
        if not self.is_winkler_element:
            return self.winkler_tables[0]
        return self.winkler_tables[self.winkler_element_table[int(element)]]

    def element_dofs(self, element: int, rail: int = 0) -> np.ndarray:
        """Reduced DOFs (w1, theta1, w2, theta2) of one element (-1 where fixed) of rail
        ``rail`` (0 = left, 1 = right on a two-rail track)."""
        element = element + rail * self.node_x.size
        return np.array([self.node_w_dof[element], self.node_theta_dof[element],
                         self.node_w_dof[element + 1], self.node_theta_dof[element + 1]])

    def point_vector(self, x: float, rail: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(dofs, weights): deflection of rail ``rail`` at x is sum(weights * u[dofs]); fixed
        DOFs dropped."""
        element, xi = self.element_at(np.array([x]))
        if self.is_winkler_element:
            weights = np.zeros(4)
            winkler_shape_into(float(xi[0]), self.element_table(element[0]), 0, weights)
        else:
            weights = beam_shape(float(xi[0]), self.element_length, self.phi)
        dofs = self.element_dofs(int(element[0]), rail)
        keep = dofs >= 0
        return dofs[keep], weights[keep]

    def point_flexibility(self, x: float) -> float:
        """g [m/N]: the rail deflection at x under a unit load at x beyond the interpolation
        (the element's own clamped-clamped flexibility, :func:`element_point_flexibility`, or
        on a Winkler foundation :func:`winkler_element_response`)."""
        element, xi = self.element_at(np.array([x]))
        if self.is_winkler_element:
            return float(winkler_element_response(float(xi[0]), float(xi[0]),
                                                  self.element_table(element[0]))[0])
        return float(element_point_flexibility(float(xi[0]), self.element_length,
                                               self.track.rail.bending_stiffness,
                                               self.track.shear_flexibility))

    def foundation_reaction(self, u: np.ndarray, positions, forces) -> float:
        """Total continuous-foundation reaction k int w dx [N] of a static state u under point
        loads ``forces`` [N] at ``positions`` [m, model x]: the nodal interpolation's share
        plus, with the exact Winkler element, the share of each loaded clamped element,
        k int G dx = 1 - N_w1(xi) - N_w3(xi) per unit load (its vertical equilibrium; the
        element's own k)."""
        element = np.arange(self.n_elements)
        dofs = np.stack([self.node_w_dof[element], self.node_theta_dof[element],
                         self.node_w_dof[element + 1], self.node_theta_dof[element + 1]], 1)
        values = np.where(dofs >= 0, u[np.maximum(dofs, 0)], 0.0)
        total = float(np.sum(self.element_winkler_stiffness
                             * np.einsum("ij,ij->i", values, self.unit_load)))
        if self.is_winkler_element:
            shape = np.zeros(4)
            for x, p in zip(np.atleast_1d(positions), np.atleast_1d(forces)):
                loaded, xi = self.element_at(np.array([x]))
                winkler_shape_into(float(xi[0]), self.element_table(loaded[0]), 0, shape)
                total += float(p) * (1.0 - shape[0] - shape[2])
        return total

    def element_response(self, xi_eval: float, xi_load: float,
                         element: int | None = None) -> tuple[float, float]:
        """(deflection [m/N], sagging bending moment [N m/N]) at xi_eval of an element clamped
        at its nodes under a unit load at xi_load: the rail response beyond the nodal
        interpolation (:func:`clamped_element_response`, or :func:`winkler_element_response`
        of the element's own k on a Winkler foundation; ``element`` is the element index,
        required when k varies along the track)."""
        if self.is_winkler_element:
            if element is None:
                if self.winkler_tables.shape[0] > 1:
                    raise ValueError("element_response: the Winkler stiffness varies along the "
                                     "track; give the element index")
                element = 0
            w, m = winkler_element_response(float(xi_eval), float(xi_load),
                                            self.element_table(element))
        else:
            w, m = clamped_element_response(float(xi_eval), float(xi_load), self.element_length,
                                            self.track.rail.bending_stiffness,
                                            self.track.shear_flexibility)
        return float(w), float(m)

    def rail_displacement(self, u: np.ndarray) -> np.ndarray:
        """w at every node [m] from a reduced track state vector; (n_nodes, 2) with the left
        and right rail's on a two-rail track."""
        if self.n_rails == 2:
            w = np.zeros(self.node_w_dof.size)
            free = self.node_w_dof >= 0
            w[free] = u[self.node_w_dof[free]]
            return w.reshape(2, -1).T.copy()
        w = np.zeros(self.node_x.size)
        free = self.node_w_dof >= 0
        w[free] = u[self.node_w_dof[free]]
        return w


# -- element routines ------------------------------------------------------------------------

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)
_GAUSS_X = 0.5 * (_GAUSS_X + 1.0)
_GAUSS_W = 0.5 * _GAUSS_W


def beam_shape(xi: float, h: float, phi: float) -> np.ndarray:
    """Deflection shape functions N_w(xi) of the IIE / Hermite element, xi in [0, 1].

    N_w1 = (2xi^3 - 3xi^2 - phi xi + 1 + phi)/(1+phi), N_w2 = h (xi^3 - (2+phi/2) xi^2 +
    (1+phi/2) xi)/(1+phi), N_w3 = -(2xi^3 - 3xi^2 - phi xi)/(1+phi),
    N_w4 = h (xi^3 - (1-phi/2) xi^2 - (phi/2) xi)/(1+phi)   [1, 2]; phi = 0 gives Hermite.
    """
    d = 1.0 + phi
    return np.array([
        (2 * xi**3 - 3 * xi**2 - phi * xi + 1 + phi) / d,
        h * (xi**3 - (2 + phi / 2) * xi**2 + (1 + phi / 2) * xi) / d,
        -(2 * xi**3 - 3 * xi**2 - phi * xi) / d,
        h * (xi**3 - (1 - phi / 2) * xi**2 - (phi / 2) * xi) / d,
    ])


@njit(cache=True)
def element_point_flexibility(xi, h, bending_stiffness, shear_flexibility):
    """Static flexibility g [m/N] under a point load at xi of one element clamped at both nodes.

    With a = xi h, b = (1 - xi) h, q = xi (1 - xi) and phi = 12 E I / (kappa G A h^2) =
    12 shear_flexibility / h^2 (shear_flexibility = E I / (kappa G A) [m^2], 0 for
    Euler-Bernoulli):

        g = h^3 / (E I) * q (4 q^2 + phi (1 + q + phi)) / (12 (1 + phi)),

    the deflection under a unit load of the clamped-clamped Timoshenko beam (bending plus shear;
    it follows from condensing two IIE elements of lengths a and b, which are exact for the
    load-free beam). phi = 0 gives Euler-Bernoulli's a^3 b^3 / (3 E I h^3) [3, case 7 of the
    fixed-fixed beam table]; the pure-shear limit is a b / (kappa G A h).

    [3] W.C. Young, R.G. Budynas, Roark's Formulas for Stress and Strain, 7th ed., Table 8.1.
    """
    q = xi * (1.0 - xi)
    if q <= 0.0:
        return 0.0
    phi = 12.0 * shear_flexibility / (h * h)
    return h**3 / bending_stiffness * q * (4.0 * q * q + phi * (1.0 + q + phi)) / (12.0 * (1.0 + phi))


@njit(cache=True)
def clamped_load_node(a, b, bending_stiffness, shear_flexibility):
    """(phi_a, phi_b, w [m/N], theta [rad/N]) of the load node of an element clamped at both
    nodes and split by a unit downward load into IIE parts of lengths a and b [m] (both > 0):
    the parts' shear parameters and the solution of (K_a[right] + K_b[left]) (w, theta) = (1, 0)."""
    phi_a = 12.0 * shear_flexibility / (a * a)
    phi_b = 12.0 * shear_flexibility / (b * b)
    fa = bending_stiffness / ((1.0 + phi_a) * a**3)
    fb = bending_stiffness / ((1.0 + phi_b) * b**3)
    k11 = 12.0 * fa + 12.0 * fb
    k12 = -6.0 * a * fa + 6.0 * b * fb
    k22 = (4.0 + phi_a) * a * a * fa + (4.0 + phi_b) * b * b * fb
    det = k11 * k22 - k12 * k12
    return phi_a, phi_b, k22 / det, -k12 / det


@njit(cache=True)
def clamped_element_response(xi_eval, xi_load, h, bending_stiffness, shear_flexibility):
    """(deflection [m/N], sagging bending moment [N m/N]) at xi_eval of one element clamped at
    both nodes under a unit downward load at xi_load (Timoshenko, or Euler-Bernoulli when
    shear_flexibility = 0).

    The load point splits the element into two IIE elements of lengths a = xi_load h and
    b = h - a, exact for the load-free beam; the load node's (w, theta) solve
    (K_a[right] + K_b[left]) (w, theta) = (1, 0), and each part is interpolated with its own
    shape functions. The moment is M = -E I theta' (downward w, sagging positive)."""
    a = xi_load * h
    b = h - a
    if a <= 0.0 or b <= 0.0:
        return 0.0, 0.0
    ei = bending_stiffness
    phi_a, phi_b, w, theta = clamped_load_node(a, b, ei, shear_flexibility)
    x = xi_eval * h
    if x <= a:
        z = x / a
        d = 1.0 + phi_a
        n3 = -(2 * z**3 - 3 * z**2 - phi_a * z) / d
        n4 = a * (z**3 - (1 - phi_a / 2) * z**2 - (phi_a / 2) * z) / d
        c3 = -6.0 * (2 * z - 1.0) / (d * a * a)
        c4 = (6.0 * z - (2.0 - phi_a)) / (d * a)
        return n3 * w + n4 * theta, -ei * (c3 * w + c4 * theta)
    z = (x - a) / b
    d = 1.0 + phi_b
    n1 = (2 * z**3 - 3 * z**2 - phi_b * z + 1 + phi_b) / d
    n2 = b * (z**3 - (2 + phi_b / 2) * z**2 + (1 + phi_b / 2) * z) / d
    c1 = 6.0 * (2 * z - 1.0) / (d * b * b)
    c2 = (6.0 * z - (4.0 + phi_b)) / (d * b)
    return n1 * w + n2 * theta, -ei * (c1 * w + c2 * theta)


@njit(cache=True)
def curvature_shape_into(xi, h, phi, out):
    """d N_theta / dx [1/m^2, 1/m] of the IIE / Hermite element at xi: the rail bending moment
    from the nodal values is M = -E I sum(out * u_element) (sagging positive)."""
    d = 1.0 + phi
    out[0] = 6.0 * (2 * xi - 1.0) / (d * h * h)
    out[1] = (6.0 * xi - (4.0 + phi)) / (d * h)
    out[2] = -6.0 * (2 * xi - 1.0) / (d * h * h)
    out[3] = (6.0 * xi - (2.0 - phi)) / (d * h)


def _rotation_shape(xi: float, h: float, phi: float) -> np.ndarray:
    """Rotation shape functions N_theta(xi) of the IIE (the slope of Hermite when phi = 0)."""
    d = 1.0 + phi
    return np.array([
        6 * (xi**2 - xi) / (d * h),
        (3 * xi**2 - (4 + phi) * xi + 1 + phi) / d,
        -6 * (xi**2 - xi) / (d * h),
        (3 * xi**2 - (2 - phi) * xi) / d,
    ])


def _derivative(fn, xi, h, phi, step=1e-6):
    # The shape functions are cubic: a central difference in xi is exact to rounding.
    return (fn(xi + step, h, phi) - fn(xi - step, h, phi)) / (2 * step * h)


def beam_element_matrices(rail: RailSection, h: float, beam: str,
                          rotary_inertia: bool | None = None):
    """Element stiffness, mass and unit-foundation matrices (4x4) and phi.

    K = int EI N_theta'^T N_theta' + kappa G A (N_w' - N_theta)^T (N_w' - N_theta) dx,
    M = int rho A N_w^T N_w + [rho I N_theta^T N_theta] dx, F = int N_w^T N_w dx; the rotary
    inertia term is kept when ``rotary_inertia`` (None: only for Timoshenko).
    """
    if rotary_inertia is None:
        rotary_inertia = beam == "timoshenko"
    rho_i = rail.rotary_inertia_per_length if rotary_inertia else 0.0
    ei = rail.bending_stiffness
    phi = 12.0 * ei / (rail.shear_stiffness * h * h) if beam == "timoshenko" else 0.0
    stiffness = np.zeros((4, 4))
    mass = np.zeros((4, 4))
    foundation = np.zeros((4, 4))
    for xi, weight in zip(_GAUSS_X, _GAUSS_W):
        n_w = beam_shape(xi, h, phi)
        n_t = _rotation_shape(xi, h, phi)
        curvature = _derivative(_rotation_shape, xi, h, phi)
        stiffness += weight * h * ei * np.outer(curvature, curvature)
        if beam == "timoshenko":
            shear = _derivative(beam_shape, xi, h, phi) - n_t
            stiffness += weight * h * rail.shear_stiffness * np.outer(shear, shear)
        mass += weight * h * (rail.mass_per_length * np.outer(n_w, n_w)
                              + rho_i * np.outer(n_t, n_t))
        foundation += weight * h * np.outer(n_w, n_w)
    return stiffness, mass, foundation, phi


# -- exact static element of a beam on a Winkler foundation ----------------------------------

WINKLER_SERIES_TOLERANCE = 1e-18   # Taylor remainder of the transfer matrix (scaled, relative)
_WINKLER_MAX_TERMS = 120


def winkler_transfer_table(rail: RailSection, h: float, beam: str, k: float) -> np.ndarray:
    """Exact static element of a beam on a Winkler foundation k [N/m^2], packed for the kernels.

    The static beam on the foundation is the first-order system y' = A y in
    y = [w, theta, m, Q] (w downward [m], theta [rad], m = E I theta' [N m], the sagging bending
    moment being -m, Q = kappa G A (w' - theta) [N]):

        w' = theta + Q / (kappa G A),  theta' = m / (E I),  m' = -Q,  Q' = k w - q,

    (Timoshenko; Euler-Bernoulli drops Q / (kappa G A)), so E I w'''' + k w = q for
    Euler-Bernoulli. Its transfer matrix Phi(x) = expm(A x) is stored as the Taylor coefficients
    of Phi(xi h) in the element coordinate xi in [0, 1], summed until the remainder is below
    ``WINKLER_SERIES_TOLERANCE`` in the scaled state (w / h, theta, m h / E I, Q h^2 / E I): the
    series is entire, and nothing is interpolated, so the kernels evaluate Phi to round-off.

    Layout of the returned array (n_terms + 2, 4, 4):
    ``[0]`` C, the initial state y(0) = C u of the nodal values u = (w1, theta1, w2, theta2);
    ``[1][:2, :2]`` the inverse of Phi_{(w, theta), (m, Q)}(h) (clamped-element solves);
    ``[2 + n]`` the coefficient of xi^n in Phi(xi h).

    References: M. Hetenyi, "Beams on Elastic Foundation", University of Michigan Press, 1946
    (the Euler-Bernoulli solutions); W.D. Pilkey, "Formulas for Stress, Strain, and Structural
    Matrices", 2nd ed., Wiley 2005 (transfer and stiffness matrices of beams on elastic
    foundations, Timoshenko included).
    """
    ei = rail.bending_stiffness
    shear = 1.0 / rail.shear_stiffness if beam == "timoshenko" else 0.0
    a_mat = np.array([[0.0, 1.0, 0.0, shear], [0.0, 0.0, 1.0 / ei, 0.0],
                      [0.0, 0.0, 0.0, -1.0], [k, 0.0, 0.0, 0.0]]) * h
    scale = np.array([h, 1.0, ei / h, ei / h**2])           # physical = scale * scaled
    scaled = a_mat * scale[None, :] / scale[:, None]
    terms = [np.eye(4)]
    while True:
        n = len(terms)
        terms.append(terms[-1] @ scaled / n)
        tail = max(np.abs(t).max() for t in terms[-4:])
        if n >= 8 and tail < WINKLER_SERIES_TOLERANCE:
            break
        if n >= _WINKLER_MAX_TERMS:
            raise ValueError(f"track element length {h:g} m is too long for the Winkler element "
                             f"(winkler_stiffness {k:g} N/m^2): raise track.elements_per_bay")
    series = np.array(terms) * scale[None, :, None] / scale[None, None, :]
    transfer = series.sum(axis=0)
    clamp = np.linalg.inv(transfer[:2, 2:])
    from_nodes = np.zeros((4, 4))
    from_nodes[0, 0] = from_nodes[1, 1] = 1.0
    from_nodes[2:, :2] = -clamp @ transfer[:2, :2]
    from_nodes[2:, 2:] = clamp
    table = np.zeros((series.shape[0] + 2, 4, 4))
    table[0] = from_nodes
    table[1, :2, :2] = clamp
    table[2:] = series
    return table


def winkler_element_stiffness(table: np.ndarray) -> np.ndarray:
    """4x4 stiffness (beam and foundation together) of the exact Winkler element [N/m, N, N m].

    The nodal forces are (-Q(0), -m(0), Q(h), m(h)) of the homogeneous solution through the
    nodal values (virtual work of the element's end sections); symmetric to round-off (it is
    symmetrised)."""
    transfer = table[2:].sum(axis=0)
    end_state = transfer @ table[0]
    stiffness = np.vstack([-table[0][3], -table[0][2], end_state[3], end_state[2]])
    return 0.5 * (stiffness + stiffness.T)


def winkler_element_integrals(table: np.ndarray, h: float):
    """(int N_w dx [m, m^2], int N_w^T N_w dx) of the exact Winkler element: the consistent
    load of a unit distributed load and the unit foundation matrix (d K / d k, the
    foundation's share of the element energy). 12-point Gauss: the shape functions are entire
    and within 1e-3 of cubics, so the quadrature error is far below round-off."""
    points, weights = np.polynomial.legendre.leggauss(12)
    load = np.zeros(4)
    foundation = np.zeros((4, 4))
    shape = np.zeros(4)
    for xi, weight in zip(0.5 * (points + 1.0), 0.5 * weights):
        winkler_shape_into(xi, table, 0, shape)
        load += weight * h * shape
        foundation += weight * h * np.outer(shape, shape)
    return load, foundation


@njit(cache=True)
def _transfer_entry(table, z, i, j):
    """Phi(z h)[i, j] of a :func:`winkler_transfer_table` (Horner in z)."""
    last = table.shape[0] - 1
    acc = table[last, i, j]
    for t in range(last - 1, 1, -1):
        acc = acc * z + table[t, i, j]
    return acc


@njit(cache=True)
def winkler_shape_into(xi, table, row, out):
    """Row ``row`` of the exact Winkler element's interpolation at xi: out[k] such that
    y_row(xi) = sum_k out[k] u_k (row 0: deflection shape functions N_w [-, m]; row 2:
    m = E I theta' per nodal value, so out / E I is the curvature shape)."""
    for k in range(4):
        out[k] = 0.0
    for j in range(4):
        f = _transfer_entry(table, xi, row, j)
        if f != 0.0:
            for k in range(4):
                out[k] += f * table[0, j, k]


@njit(cache=True)
def winkler_clamped_load_state(table, xi_load):
    """(m0 [N m/N], Q0 [N/N]) at the left end of the exact Winkler element clamped at both nodes
    under a unit downward load at xi_load in (0, 1): the left end's state y(0) = (0, 0, m0, Q0)
    for which the load's shear jump -1 at x0 = xi_load h leaves w(h) = theta(h) = 0, i.e.
    (m0, Q0) = clamp Phi_{(w, theta), Q}(h - x0) (``clamp`` = table[1]). Shared by the
    element's Green's function, its rotation and the field couplings."""
    rest = 1.0 - xi_load
    tail_w = _transfer_entry(table, rest, 0, 3)
    tail_t = _transfer_entry(table, rest, 1, 3)
    return (table[1, 0, 0] * tail_w + table[1, 0, 1] * tail_t,
            table[1, 1, 0] * tail_w + table[1, 1, 1] * tail_t)


@njit(cache=True)
def winkler_element_response(xi_eval, xi_load, table):
    """(deflection [m/N], sagging bending moment [N m/N]) at xi_eval of the exact Winkler
    element clamped at both nodes under a unit downward load at xi_load: the clamped-clamped
    Green's function of the beam on the foundation.

    From the left end y(0) = (0, 0, m0, Q0), the load makes Q jump by -1 at x0 = xi_load h, and
    w(h) = theta(h) = 0 give (m0, Q0) = clamp Phi_{(w, theta), Q}(h - x0)."""
    if xi_load <= 0.0 or xi_load >= 1.0:
        return 0.0, 0.0
    m0, q0 = winkler_clamped_load_state(table, xi_load)
    w = _transfer_entry(table, xi_eval, 0, 2) * m0 + _transfer_entry(table, xi_eval, 0, 3) * q0
    m = _transfer_entry(table, xi_eval, 2, 2) * m0 + _transfer_entry(table, xi_eval, 2, 3) * q0
    if xi_eval > xi_load:
        w -= _transfer_entry(table, xi_eval - xi_load, 0, 3)
        m -= _transfer_entry(table, xi_eval - xi_load, 2, 3)
    return w, -m


@functools.lru_cache(maxsize=4096)
def _winkler_element(rail: RailSection, h: float, beam: str, k: float):
    """(transfer table, stiffness, unit load, unit foundation matrix) of the exact Winkler
    element of foundation k [N/m^2], cached: a study assembles the same elements for every run,
    and a ramp of k has one element per distinct value. The arrays are shared: read only."""
    table = winkler_transfer_table(rail, h, beam, k)
    load, foundation = winkler_element_integrals(table, h)
    arrays = (table, winkler_element_stiffness(table), load, foundation)
    for array in arrays:
        array.flags.writeable = False
    return arrays


def assemble(track: Track) -> TrackModel:
    """Assemble the reduced sparse K, M, C and gravity load of a sized track."""
    if not track.is_sized:
        raise ValueError("track is not sized: give n_supports / length or let simulate size it")
    if track.rails == 2:
        from .tworail import assemble_two_rails
        return assemble_two_rails(track)
    if track.foundation == "discrete":
        n_elements = (track.n_supports - 1) * track.elements_per_bay
        h = track.sleeper_spacing / track.elements_per_bay
    else:
        n_elements = max(1, int(round(track.length / track.element_length)))
        h = track.length / n_elements
    n_nodes = n_elements + 1
    node_x = np.arange(n_nodes) * h

    # support masses per node (discrete only)
    support_node = np.zeros(0, np.int64)
    has_ballast = False
    if track.foundation == "discrete":
        support_node = np.arange(track.n_supports) * track.elements_per_bay
        has_ballast = bool(np.all(track.layer("ballast_mass") > 0))
    masses_at_node = np.zeros(n_nodes, np.int64)
    masses_at_node[support_node] = 2 if has_ballast else 1

    # full numbering node by node: w, theta, [sleeper, [ballast]]
    first = np.concatenate([[0], np.cumsum(2 + masses_at_node)[:-1]])
    n_full = int(first[-1] + 2 + masses_at_node[-1])
    fixed = np.zeros(n_full, bool)
    ends = {"free": (), "pinned": (0,), "clamped": (0, 1)}[track.end_condition]
    for node in (0, n_nodes - 1):
        for offset in ends:
            fixed[first[node] + offset] = True
    reduced = -np.ones(n_full, np.int64)
    reduced[~fixed] = np.arange(int((~fixed).sum()))

    k_beam, m_el, f_beam, phi = beam_element_matrices(track.rail, h, track.beam,
                                                      track.has_rotary_inertia)
    rows, cols, k_vals, m_vals, c_vals = [], [], [], [], []

    def add(dofs, k_blocks, m_blocks, c_blocks):
        """Scatter a stack of element blocks: dofs (n, d), blocks (n, d, d) or broadcastable."""
        dofs = np.asarray(dofs)
        d = dofs.shape[1]
        rows.append(np.repeat(dofs, d, axis=1).ravel())
        cols.append(np.tile(dofs, (1, d)).ravel())
        shape = (dofs.shape[0], d, d)
        for out, block in ((k_vals, k_blocks), (m_vals, m_blocks), (c_vals, c_blocks)):
            out.append(np.broadcast_to(np.asarray(block, float), shape).ravel())

    element = np.arange(n_elements)
    element_dofs = np.stack([first[element], first[element] + 1, first[element + 1],
                             first[element + 1] + 1], axis=1)
    kw = np.broadcast_to(np.asarray(track.winkler_stiffness, float), (n_elements,)).copy()
    cw = np.broadcast_to(np.asarray(track.winkler_damping, float), (n_elements,)).copy()
    winkler_tables = np.zeros((1, 0, 4, 4))
    table_of_element = np.zeros(n_elements, np.int64)
    if track.foundation == "winkler":
        # exact static element of the beam on the foundation (beam and foundation stiffness
        # together), one per distinct k; its shape functions give the foundation damping and
        # the consistent load, the mass stays the IIE / Hermite element's consistent mass
        distinct_k, table_of_element = np.unique(kw, return_inverse=True)
        table_of_element = table_of_element.astype(np.int64).ravel()
        elements = [_winkler_element(track.rail, float(h), track.beam, float(k))
                    for k in distinct_k]
        winkler_tables = np.zeros((len(elements), max(e[0].shape[0] for e in elements), 4, 4))
        k_tables = np.empty((len(elements), 4, 4))
        f_tables = np.empty((len(elements), 4, 4))
        load_tables = np.empty((len(elements), 4))
        for i, (table, stiffness, load, foundation) in enumerate(elements):
            winkler_tables[i, :table.shape[0]] = table
            k_tables[i], load_tables[i], f_tables[i] = stiffness, load, foundation
        k_el = k_tables[table_of_element]
        f_el = f_tables[table_of_element]
        unit_load = load_tables[table_of_element]
    else:
        # consistent load vector int N_w dx per unit distributed load (Hermite / IIE)
        f_el = np.broadcast_to(f_beam, (n_elements, 4, 4)).copy()
        k_el = k_beam[None] + kw[:, None, None] * f_el
        unit_load = np.broadcast_to(np.array([h / 2, h * h / 12, h / 2, -h * h / 12]),
                                    (n_elements, 4)).copy()
    add(element_dofs, k_el, m_el, cw[:, None, None] * f_el)

    gravity_full = np.zeros(n_full)
    if track.self_weight:
        load_el = unit_load * track.rail.mass_per_length * GRAVITY
        gravity_full += np.bincount(element_dofs.ravel(), minlength=n_full,
                                    weights=load_el.ravel())

    spring = np.array([[1.0, -1.0], [-1.0, 1.0]])
    extra = {}
    if track.foundation == "discrete":
        kp, cp = track.layer("pad_stiffness"), track.layer("pad_damping")
        ms = track.layer("sleeper_mass")
        kb, cb = track.layer("ballast_stiffness"), track.layer("ballast_damping")
        mb = track.layer("ballast_mass")
        kf, cf = track.layer("subgrade_stiffness"), track.layer("subgrade_damping")
        sleeper_full = first[support_node] + 2
        ballast_full = first[support_node] + 3 if has_ballast else -np.ones(track.n_supports, np.int64)
        weight = GRAVITY * track.self_weight
        rail_full = first[support_node]
        zero = np.zeros((1, 1))

        def per_support(values):
            return np.asarray(values, float)[:, None, None]

        add(np.stack([rail_full, sleeper_full], 1), per_support(kp) * spring, 0.0,
            per_support(cp) * spring)
        add(sleeper_full[:, None], zero, per_support(ms), zero)
        gravity_full[sleeper_full] += ms * weight
        if has_ballast:
            add(np.stack([sleeper_full, ballast_full], 1), per_support(kb) * spring, 0.0,
                per_support(cb) * spring)
            add(ballast_full[:, None], per_support(kf), per_support(mb), per_support(cf))
            gravity_full[ballast_full] += mb * weight
        else:
            add(sleeper_full[:, None], per_support(kb), zero, per_support(cb))
        extra = dict(
            support_x=node_x[support_node],
            support_rail_dof=reduced[first[support_node]],
            sleeper_dof=reduced[sleeper_full],
            ballast_dof=np.where(ballast_full >= 0, reduced[np.maximum(ballast_full, 0)], -1),
            pad_stiffness=kp, pad_damping=cp, ballast_stiffness=kb, ballast_damping=cb,
        )

    rows = np.concatenate(rows); cols = np.concatenate(cols)
    keep = ~(fixed[rows] | fixed[cols])
    r, c = reduced[rows[keep]], reduced[cols[keep]]
    n = int((~fixed).sum())

    def build(values):
        return sp.csr_matrix((np.concatenate(values)[keep], (r, c)), shape=(n, n))

    return TrackModel(
        track=track,
        node_x=node_x,
        element_length=h,
        phi=phi,
        node_w_dof=reduced[first],
        node_theta_dof=reduced[first + 1],
        stiffness=build(k_vals),
        mass=build(m_vals),
        damping=build(c_vals),
        gravity_load=gravity_full[~fixed],
        winkler_tables=winkler_tables,
        winkler_element_table=table_of_element,
        unit_foundation=f_el,
        unit_load=unit_load,
        element_winkler_stiffness=kw,
        element_winkler_damping=cw,
        **extra,
    )


def lower_band(matrix: sp.spmatrix, bandwidth: int | None = None) -> np.ndarray:
    """Symmetric sparse matrix -> lower band rows: band[j, k] = A[j + k, j] (C order).

    Row j holds column j of the lower triangle, contiguous, which is the access pattern of the
    banded substitutions and products in :mod:`railsweep.kernels.integrate`.
    """
    coo = sp.tril(matrix).tocoo()
    if bandwidth is None:
        bandwidth = int((coo.row - coo.col).max()) if coo.nnz else 0
    band = np.zeros((matrix.shape[0], bandwidth + 1))
    np.add.at(band, (coo.col, coo.row - coo.col), coo.data)
    return band


def half_bandwidth(matrix: sp.spmatrix) -> int:
    coo = matrix.tocoo()
    return int(np.abs(coo.row - coo.col).max()) if coo.nnz else 0


# -- inertia of the clamped-element field under a point load ---------------------------------

_COUPLING_X, _COUPLING_W = np.polynomial.legendre.leggauss(5)
_COUPLING_X = 0.5 * (_COUPLING_X + 1.0)
_COUPLING_W = 0.5 * _COUPLING_W


@njit(cache=True)
def clamped_element_rotation(xi_eval, xi_load, h, bending_stiffness, shear_flexibility):
    """Cross-section rotation theta [rad/N] at xi_eval of one element clamped at both nodes under
    a unit downward load at xi_load: the rotation field that goes with the deflection of
    :func:`clamped_element_response` (the same two IIE parts, rotation shape functions
    N_theta of each part)."""
    a = xi_load * h
    b = h - a
    if a <= 0.0 or b <= 0.0:
        return 0.0
    phi_a, phi_b, w, theta = clamped_load_node(a, b, bending_stiffness, shear_flexibility)
    x = xi_eval * h
    if x <= a:
        z = x / a
        d = 1.0 + phi_a
        return -6.0 * (z * z - z) / (d * a) * w + (3.0 * z * z - (2.0 - phi_a) * z) / d * theta
    z = (x - a) / b
    d = 1.0 + phi_b
    return (6.0 * (z * z - z) / (d * b) * w
            + (3.0 * z * z - (4.0 + phi_b) * z + 1.0 + phi_b) / d * theta)


@njit(cache=True)
def winkler_element_rotation(xi_eval, xi_load, table):
    """Cross-section rotation theta [rad/N] at xi_eval of the exact Winkler element clamped at
    both nodes under a unit downward load at xi_load (the rotation of
    :func:`winkler_element_response`)."""
    if xi_load <= 0.0 or xi_load >= 1.0:
        return 0.0
    m0, q0 = winkler_clamped_load_state(table, xi_load)
    theta = _transfer_entry(table, xi_eval, 1, 2) * m0 + _transfer_entry(table, xi_eval, 1, 3) * q0
    if xi_eval > xi_load:
        theta -= _transfer_entry(table, xi_eval - xi_load, 1, 3)
    return theta


@njit(cache=True)
def element_inertia_coupling(xi_load, h, phi, mass_per_length, rotary_mass, bending_stiffness,
                             shear_flexibility, table, out):
    """Kinetic coupling of the clamped-element field of a unit point load with the element's
    nodal DOFs: out[k] = int_0^h (rho A N_w,k G_w + rho I N_theta,k G_theta) dx [kg m/N, kg m^2/N]
    with N_w, N_theta the IIE / Hermite shape functions of the consistent mass matrix (phi its
    shear parameter, 0 for Euler-Bernoulli) and (G_w, G_theta)(x) the deflection and rotation of
    the element clamped at both nodes under a unit load at xi_load
    (:func:`clamped_element_response`, :func:`clamped_element_rotation`; on a Winkler
    foundation, a non-empty ``table``, the clamped element of the beam on the foundation). rotary_mass is rho I [kg m] (0 without rotary
    inertia).

    The rail field under a wheel force p is N u + G p, so the nodal equations carry the inertia
    d^2/dt^2 (out(xi(t)) p) of the field G p that moves with the wheel (the Galerkin projection
    of rho A d^2(G p)/dt^2 and rho I d^2(G_theta p)/dt^2 on the nodal shape functions). The
    integrand is smooth on each side of the load: 5-point Gauss on [0, xi_load] and
    [xi_load, 1], exact for the IIE element (degree 6)."""
    for k in range(4):
        out[k] = 0.0
    if xi_load <= 0.0 or xi_load >= 1.0:
        return
    winkler = table.shape[0] > 0
    rotary = rotary_mass > 0.0
    d = 1.0 + phi
    # the load point's state, computed once: (m0, Q0) at the left end of the Winkler element,
    # or (w, theta) at the load node of the two IIE parts (as in clamped_element_response)
    a = xi_load * h
    b = h - a
    m0 = q0 = w_load = t_load = phi_a = phi_b = 0.0
    if winkler:
        m0, q0 = winkler_clamped_load_state(table, xi_load)
    else:
        phi_a, phi_b, w_load, t_load = clamped_load_node(a, b, bending_stiffness,
                                                         shear_flexibility)
    for part in range(2):
        lo = 0.0 if part == 0 else xi_load
        span = xi_load if part == 0 else 1.0 - xi_load
        for g in range(_COUPLING_X.size):
            xi = lo + span * _COUPLING_X[g]
            weight = span * h * _COUPLING_W[g]
            g_t = 0.0
            if winkler:
                g_w = _transfer_entry(table, xi, 0, 2) * m0 + _transfer_entry(table, xi, 0, 3) * q0
                if rotary:
                    g_t = (_transfer_entry(table, xi, 1, 2) * m0
                           + _transfer_entry(table, xi, 1, 3) * q0)
                if part == 1:
                    g_w -= _transfer_entry(table, xi - xi_load, 0, 3)
                    if rotary:
                        g_t -= _transfer_entry(table, xi - xi_load, 1, 3)
            elif part == 0:
                z = xi * h / a
                da = 1.0 + phi_a
                g_w = (-(2 * z**3 - 3 * z**2 - phi_a * z) / da * w_load
                       + a * (z**3 - (1 - phi_a / 2) * z**2 - (phi_a / 2) * z) / da * t_load)
                if rotary:
                    g_t = (-6.0 * (z * z - z) / (da * a) * w_load
                           + (3.0 * z * z - (2.0 - phi_a) * z) / da * t_load)
            else:
                z = (xi * h - a) / b
                db = 1.0 + phi_b
                g_w = ((2 * z**3 - 3 * z**2 - phi_b * z + 1 + phi_b) / db * w_load
                       + b * (z**3 - (2 + phi_b / 2) * z**2 + (1 + phi_b / 2) * z) / db * t_load)
                if rotary:
                    g_t = (6.0 * (z * z - z) / (db * b) * w_load
                           + (3.0 * z * z - (4.0 + phi_b) * z + 1.0 + phi_b) / db * t_load)
            xi2 = xi * xi
            xi3 = xi2 * xi
            fw = weight * mass_per_length * g_w
            out[0] += fw * (2 * xi3 - 3 * xi2 - phi * xi + 1 + phi) / d
            out[1] += fw * h * (xi3 - (2 + phi / 2) * xi2 + (1 + phi / 2) * xi) / d
            out[2] -= fw * (2 * xi3 - 3 * xi2 - phi * xi) / d
            out[3] += fw * h * (xi3 - (1 - phi / 2) * xi2 - (phi / 2) * xi) / d
            if rotary:
                ft = weight * rotary_mass * g_t
                out[0] += ft * 6 * (xi2 - xi) / (d * h)
                out[1] += ft * (3 * xi2 - (4 + phi) * xi + 1 + phi) / d
                out[2] -= ft * 6 * (xi2 - xi) / (d * h)
                out[3] += ft * (3 * xi2 - (2 - phi) * xi) / d


@njit(cache=True)
def element_damping_coupling(xi_load, h, phi, bending_stiffness, shear_flexibility, table, out):
    """out[k] = int_0^h N_k G_w dx [m^2/N, m^3/N]: the clamped-element field of a unit point load
    at xi_load weighted by the element's deflection shape functions N (the exact Winkler
    element's when ``table`` is not empty, else the IIE / Hermite ones with shear parameter phi)
    - times the foundation damping c [N s/m^2] it is the coupling of the distributed damping
    with the field G p moving with a wheel, as the damping matrix c int N^T N dx couples the
    nodes (5-point Gauss each side of the load)."""
    for k in range(4):
        out[k] = 0.0
    if xi_load <= 0.0 or xi_load >= 1.0:
        return
    winkler = table.shape[0] > 0
    d = 1.0 + phi
    shape = np.zeros(4)
    for part in range(2):
        lo = 0.0 if part == 0 else xi_load
        span = xi_load if part == 0 else 1.0 - xi_load
        for g in range(_COUPLING_X.size):
            xi = lo + span * _COUPLING_X[g]
            weight = span * h * _COUPLING_W[g]
            if winkler:
                g_w = winkler_element_response(xi, xi_load, table)[0]
                winkler_shape_into(xi, table, 0, shape)
            else:
                g_w = clamped_element_response(xi, xi_load, h, bending_stiffness,
                                               shear_flexibility)[0]
                xi2 = xi * xi
                xi3 = xi2 * xi
                shape[0] = (2 * xi3 - 3 * xi2 - phi * xi + 1 + phi) / d
                shape[1] = h * (xi3 - (2 + phi / 2) * xi2 + (1 + phi / 2) * xi) / d
                shape[2] = -(2 * xi3 - 3 * xi2 - phi * xi) / d
                shape[3] = h * (xi3 - (1 - phi / 2) * xi2 - (phi / 2) * xi) / d
            for k in range(4):
                out[k] += weight * g_w * shape[k]


# -- the couplings as Chebyshev series in the load position ---------------------------------

FIELD_SERIES_NODES = 32          # Chebyshev nodes of one element's coupling series
FIELD_SERIES_TAIL = 1e-14        # coefficients below this share of the largest are dropped
FIELD_SERIES_RESOLVED = 1e-13    # the series must have decayed below this by its last terms


@njit(cache=True)
def field_coupling_series(h, phi, mass_per_length, rotary_mass, bending_stiffness,
                          shear_flexibility, table, coefficients):
    """Chebyshev series in the load position xi of one element's field couplings:
    coefficients[n, k] (k < 4) of :func:`element_inertia_coupling` and coefficients[n, 4 + k]
    of :func:`element_damping_coupling` (unit foundation damping), on xi in [0, 1] with
    t = 2 xi - 1, f(xi) = sum_n coefficients[n] T_n(t). Returns the number of terms kept, or -1
    when the series has not decayed to round-off over ``coefficients.shape[0]`` terms (then the
    caller evaluates the quadratures directly).

    The couplings are integrals of the clamped element's Green's function against the shape
    functions. For the IIE / Hermite element (no ``table``) the Green's function is piecewise
    cubic in x with coefficients cubic in the load position, so each coupling is a polynomial
    in xi (of degree 7) and its Chebyshev interpolant at ``FIELD_SERIES_NODES`` nodes is exact
    to round-off; on a Winkler foundation the couplings are entire functions of xi and the
    series converges geometrically (to round-off within ~20 terms for elements well inside the
    Winkler element's limit). Interpolation at the Chebyshev nodes of the first kind,
    coefficients by the discrete cosine sums [4, section 3.4.2]; trailing coefficients below
    ``FIELD_SERIES_TAIL`` of the largest are dropped.

    [4] J.C. Mason, D.C. Handscomb, Chebyshev Polynomials, Chapman & Hall/CRC 2003.
    """
    n_nodes = coefficients.shape[0]
    values = np.zeros((n_nodes, 8))
    inertia = np.zeros(4)
    damping = np.zeros(4)
    for j in range(n_nodes):
        xi = 0.5 * (1.0 + np.cos(np.pi * (j + 0.5) / n_nodes))
        element_inertia_coupling(xi, h, phi, mass_per_length, rotary_mass, bending_stiffness,
                                 shear_flexibility, table, inertia)
        element_damping_coupling(xi, h, phi, bending_stiffness, shear_flexibility, table,
                                 damping)
        for k in range(4):
            values[j, k] = inertia[k]
            values[j, 4 + k] = damping[k]
    for n in range(n_nodes):
        for k in range(8):
            acc = 0.0
            for j in range(n_nodes):
                acc += values[j, k] * np.cos(np.pi * n * (j + 0.5) / n_nodes)
            coefficients[n, k] = (1.0 if n == 0 else 2.0) * acc / n_nodes
    terms = 1
    for k in range(8):
        peak = 0.0
        for n in range(n_nodes):
            peak = max(peak, abs(coefficients[n, k]))
        if peak == 0.0:
            continue
        tail = 0.0
        for n in range(n_nodes - 4, n_nodes):
            tail = max(tail, abs(coefficients[n, k]))
        if tail > FIELD_SERIES_RESOLVED * peak:
            return -1
        last = 0
        for n in range(n_nodes):
            if abs(coefficients[n, k]) > FIELD_SERIES_TAIL * peak:
                last = n
        terms = max(terms, last + 1)
    return terms


@njit(cache=True)
def field_coupling_from_series(coefficients, terms, xi, inertia, damping):
    """inertia[k], damping[k] <- the field couplings at xi of a :func:`field_coupling_series`
    (its first ``terms`` coefficients; Clenshaw's recurrence); zero for xi outside (0, 1), as
    the quadratures give."""
    for k in range(4):
        inertia[k] = 0.0
        damping[k] = 0.0
    if xi <= 0.0 or xi >= 1.0:
        return
    t = 2.0 * xi - 1.0
    two_t = 2.0 * t
    for k in range(8):
        b1 = 0.0
        b2 = 0.0
        for n in range(terms - 1, 0, -1):
            b0 = coefficients[n, k] + two_t * b1 - b2
            b2 = b1
            b1 = b0
        value = coefficients[0, k] + t * b1 - b2
        if k < 4:
            inertia[k] = value
        else:
            damping[k - 4] = value


def dof_positions(model: TrackModel) -> np.ndarray:
    """x [m] of every track DOF (rail and support masses take their node's position)."""
    x = np.zeros(model.n_dof)
    node_x = np.tile(model.node_x, model.n_rails)
    for dof_map in (model.node_w_dof, model.node_theta_dof):
        ok = dof_map >= 0
        x[dof_map[ok]] = node_x[ok]
    if model.support_x.size:
        support_x = np.broadcast_to(model.support_x.reshape(-1, *([1] * (model.sleeper_dof.ndim - 1))),
                                    model.sleeper_dof.shape)
        x[model.sleeper_dof] = support_x
        has = model.ballast_dof >= 0
        x[model.ballast_dof[has]] = support_x[has]
    return x
