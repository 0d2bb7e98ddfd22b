"""A store's identity: what its results depend on, and how two identities differ.

The identity of a study (:func:`identity`) is its definition (``StudySpec.definition``), the
resolved model (every value of the nominal track and vehicle as built, and each PSD's density
at a few wavenumbers), the railsweep version and the kernels' numerics version. A store keeps
it; a run refuses a store whose identity differs except by growth (:func:`growth`: more
realisations, or speeds added after the existing ones), which keeps every existing run.
The store reads this module, never the study parser.
"""

from __future__ import annotations

import hashlib
import json
import math

from . import package_version
from .model import build_track, build_vehicle, cross_level_spectrum, profile_geometry
from .spec import NO_PSD, StudySpec, canonical_json

GROWABLE = ("monte_carlo.realisations", "axes.speed_kmh.values")
PSD_PROBE_POINTS = 16   # wavenumbers at which each PSD's density enters the identity


def _plain(value):
    """A JSON-able copy of a kernel object's value: dataclasses by field, arrays as lists,
    numpy scalars as Python numbers; callables (e.g. a PSD's density) are left out, and so are
    fields declared ``metadata={"identity": "omit_none"}`` while None (a field added later, so
    objects without it keep their identity)."""
    import dataclasses

    import numpy as np
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {}
        for f in dataclasses.fields(value):
            item = getattr(value, f.name)
            if callable(item) and not dataclasses.is_dataclass(item):
                continue
            if item is None and f.metadata.get("identity") == "omit_none":
                continue
            out[f.name] = _plain(item)
        return out
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()] if value.ndim else _plain(value.item())
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def kernel_version() -> str:
    """The kernels' numerics version (``railsweep.kernels.numerics.NUMERICS_VERSION``), bumped
    deliberately with every change that moves a result (a docstring edit does not refuse a
    resume); Numba's kernel cache is stamped separately with the sources' hash."""
    from railsweep.kernels.numerics import NUMERICS_VERSION
    return NUMERICS_VERSION


def _spectrum(spectrum) -> dict:
    """A PSD's identity: its valid band, its source and its density at PSD_PROBE_POINTS
    log-spaced wavenumbers of that band."""
    import numpy as np
    low, high = spectrum.valid_band
    omega = np.geomspace(low, high, PSD_PROBE_POINTS)
    return {"valid_band": [low, high], "source": spectrum.source,
            "density_at_probe_points": _plain(np.asarray(spectrum(omega), float))}


def resolved_model(study: StudySpec) -> dict:
    """Every value of the nominal model that reaches the kernel: the track and the vehicle as
    built from their presets (or custom tables) with the overrides (all fields, matrices
    included), and each PSD
    the study samples (its density at PSD_PROBE_POINTS log-spaced wavenumbers of its valid band
    and its source); a ``[model.lateral]`` study also its lateral vehicle as built at the
    table's conicity and its alignment and gauge spectra. Axis and sampled values are in the
    definition itself."""
    from railsweep.kernels import irregularity
    model = study.model
    out = {
        "track": _plain(build_track(model.track)),        # preset or custom
        "vehicle": _plain(build_vehicle(model.vehicle)),
    }
    out["psd"] = {name: _spectrum(irregularity.psd(name)) for name in study.psd_names
                  if name != NO_PSD}
    mc = study.monte_carlo
    if mc.cross_level_psd is not None:   # two rails (absent otherwise: hashes kept)
        out["cross_level_psd"] = _spectrum(cross_level_spectrum(mc.cross_level_psd))
    if model.lateral is not None:        # lateral studies only (absent otherwise: hashes kept)
        from railsweep.kernels import lateral_irregularity
        from railsweep.kernels.lateral_vehicles import lateral_vehicle
        geometry = None if model.lateral.profiles is None else profile_geometry(model.lateral.profiles)
        out["lateral_vehicle"] = _plain(lateral_vehicle(model.lateral.vehicle,
                                                        model.lateral.conicity, geometry))
        if mc.alignment_psd is not None:
            out["alignment_psd"] = _spectrum(lateral_irregularity.alignment_psd(mc.alignment_psd))
        if mc.gauge_psd is not None:
            out["gauge_psd"] = _spectrum(lateral_irregularity.gauge_psd(mc.gauge_psd))
    return out


def identity(study: StudySpec) -> dict:
    """What a store's results depend on: the definition, the resolved model, the railsweep
    version and the kernel version (see :func:`identity_differences`)."""
    return json.loads(canonical_json({
        "definition": study.definition(),
        "resolved": resolved_model(study),
        "railsweep_version": package_version(),
        "kernel_version": kernel_version(),
    }))


def identity_hash(ident: dict) -> str:
    return hashlib.sha256(canonical_json(ident).encode()).hexdigest()


def _flatten(value, prefix: str, out: dict) -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten(item, f"{prefix}.{key}" if prefix else str(key), out)
    elif (isinstance(value, list) and value and all(isinstance(v, dict) for v in value)
          and all("name" in v for v in value)):
        for item in value:   # axes and uncertain parameters: by name
            _flatten({k: v for k, v in item.items() if k != "name"},
                     f"{prefix}.{item['name']}", out)
    else:
        out[prefix] = value


def flat_identity(ident: dict) -> dict:
    """{dotted field: value} of an identity; the definition's fields keep their study-file
    names (``monte_carlo.seed``, ``axes.speed_kmh.values``), the rest are ``resolved.*``,
    ``railsweep_version`` and ``kernel_version``."""
    out = {}
    _flatten(ident.get("definition", {}), "", out)
    rest = {k: v for k, v in ident.items() if k != "definition"}
    _flatten(rest, "", out)
    return out


def _short(value, limit: int = 60) -> str:
    text = "(absent)" if value is _ABSENT else canonical_json(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


_ABSENT = object()


def identity_differences(old: dict, new: dict) -> list:
    """[(field, old value, new value)] of every field that differs, in field order."""
    a, b = flat_identity(old), flat_identity(new)
    return [(key, a.get(key, _ABSENT), b.get(key, _ABSENT)) for key in sorted(set(a) | set(b))
            if a.get(key, _ABSENT) != b.get(key, _ABSENT)]


def describe_differences(differences: list) -> str:
    """One line: ``field old -> new; field old -> new``."""
    return "; ".join(f"{key} {_short(old)} -> {_short(new)}" for key, old, new in differences)


def growth(old: dict, new: dict) -> tuple[list, list]:
    """(growable differences, other differences) between two identities. A difference is
    growable when ``monte_carlo.realisations`` grows or the speed list gains values after its
    existing ones (the old values a prefix of the new); both keep every existing run."""
    grows, others = [], []
    for key, before, after in identity_differences(old, new):
        ok = False
        if key == "monte_carlo.realisations":
            ok = isinstance(before, int) and isinstance(after, int) and after > before
        elif key == "axes.speed_kmh.values":
            ok = (isinstance(before, list) and isinstance(after, list)
                  and len(after) > len(before) and after[:len(before)] == before)
        (grows if ok else others).append((key, before, after))
    return grows, others
