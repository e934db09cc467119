"""Setup: the plain-data pieces of a scenario that the formation expansion builds too --
instances, connections, by-name links and vehicles (:mod:`.scenario` re-exports them).

May import: the standard library only.
"""
from __future__ import annotations

from dataclasses import dataclass, field

BUILTIN_PREFIX = "builtin:"
STATE_NAMES = ("x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r")


@dataclass
class InstanceSpec:
    name: str
    fmu: str
    rate: int = 1
    parameters: dict = field(default_factory=dict)
    start: dict = field(default_factory=dict)
    key: str = ""                                    # where it was declared
    param_keys: dict = field(default_factory=dict)   # var -> key of the value's origin
    start_keys: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)      # nominal_from_plant, plant_scale (plant_match)
    option_keys: dict = field(default_factory=dict)


@dataclass
class ConnectionSpec:
    src: str        # "inst.var"
    dst: str
    gain: float = 1.0
    offset: float = 0.0
    has_gain: bool = False
    key: str = ""


@dataclass
class ByNameSpec:
    src: str        # instance
    dst: str
    exclude: tuple = ()
    key: str = ""


@dataclass
class VehicleSpec:
    name: str
    plant: str
    controller: str | None = None
    reference: str | None = None
    disturbance: str | None = None

    def as_dict(self) -> dict:
        return {"name": self.name, "plant": self.plant, "controller": self.controller,
                "reference": self.reference, "disturbance": self.disturbance}
