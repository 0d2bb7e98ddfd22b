"""railsweep.kernels: vehicle-track interaction physics and numerics.

    from railsweep.kernels import presets, simulate
    res = simulate(presets.track("ballasted_uic60"), presets.vehicle("full_car_hs"), speed=83.3)
    ds = res.to_xarray()
"""

from . import contact, irregularity, presets, track, vehicle
from .irregularity import RailProfile, WheelDefect
from .simulation import SimulationResult, prepare, simulate
from .track import RailSection, Track
from .vehicle import Vehicle

__all__ = [
    "RailProfile", "RailSection", "SimulationResult", "Track", "Vehicle", "WheelDefect",
    "contact", "irregularity", "prepare", "presets", "simulate", "track", "vehicle",
]
from . import response  # noqa: E402  the track on its own: statics, receptance, modes
from .response import modes, receptance, static_deflection  # noqa: E402
__all__ += ["modes", "receptance", "response", "static_deflection"]
