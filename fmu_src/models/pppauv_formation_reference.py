"""FormationReference FMU: desired trajectory of one vehicle's formation slot (FMU-CONTRACT §3, SPEC §2).

Outputs z1d, z2d and z̈1d of the vehicle's slot on the leader's helix path, at the communication
point: after doStep(t, h) they belong to t + h (no inputs, no direct feedthrough).
"""
from __future__ import annotations

import math

from pppauv_fmu_base import PppauvSlave, ModelError, use_this_bundle

use_this_bundle(__file__)   # before the pppmath imports (see pppauv_fmu_base)
from pppmath.reference import HelixPath, slot_offset, formation_reference
from pppmath.interface import CHANNELS as CH, ETA_UNITS, NU_UNITS, ACC_UNITS

OUT_D = tuple(f"{c}_d" for c in CH)
OUT_D_DOT = tuple(f"{c}_d_dot" for c in CH)
OUT_D_DDOT = tuple(f"{c}_d_ddot" for c in CH)
OUT_ALL = OUT_D + OUT_D_DOT + OUT_D_DDOT


class FormationReference(PppauvSlave):
    """Helix leader path and formation slot geometry (SPEC §2)."""

    description = "Desired trajectory of one formation slot on the paper's helix (SPEC §2)"
    feedthrough = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for c, u in zip(CH, ETA_UNITS):
            self._real(f"{c}_d", "output", 0.0, f"desired {c} (z1d, SPEC §2)", u)
        for c, u in zip(CH, NU_UNITS):
            self._real(f"{c}_d_dot", "output", 0.0, f"desired d{c}/dt (z2d, SPEC §2)", u)
        for c, u in zip(CH, ACC_UNITS):
            self._real(f"{c}_d_ddot", "output", 0.0, f"desired d2{c}/dt2 (z1d_ddot, SPEC §2)", u)
        self._real("R0", "parameter", 60.0, "helix radius of the leader path", "m", vmin=0.0)
        self._real("period", "parameter", 1000.0, "helix period (omega = 2 pi / period)", "s", vmin=0.0)
        self._real("climb", "parameter", 0.03, "dz/dt of the leader path (z down: > 0 dives)", "m/s")
        self._real("x_c", "parameter", 0.0, "north coordinate of the helix axis", "m")
        self._real("y_c", "parameter", 0.0, "east coordinate of the helix axis", "m")
        self._real("z_0", "parameter", 0.0, "depth of the path at t = 0", "m")
        self._real("R_f", "parameter", 5.0, "formation radius: distance of the slot from the leader", "m",
                   vmin=0.0)
        self._real("beta_f", "parameter", math.pi / 4, "formation bearing of the slot behind the leader",
                   "rad")
        self._var("Integer", "side", "parameter", 0,
                  "slot side: 0 leader (no offset), +1 starboard (inner), -1 port (outer) (SPEC §2)")
        self._path = None
        self._ab = (0.0, 0.0)

    def _initialize(self):
        if not self.R0 > 0 or not self.period > 0:
            raise ModelError(f"parameters R0 = {self.R0} m and period = {self.period} s must be > 0")
        if self.side not in (-1, 0, 1):
            raise ModelError(f"parameter side = {self.side} must be -1, 0 or +1")
        if self.R_f >= self.R0:
            raise ModelError(f"parameter R_f = {self.R_f} m must be smaller than R0 = {self.R0} m")
        self._path = HelixPath(R0=self.R0, period=self.period, climb=self.climb, x_c=self.x_c,
                               y_c=self.y_c, z_0=self.z_0)
        self._ab = slot_offset(self.R_f, self.beta_f, self.side) if self.side else (0.0, 0.0)
        self._publish(self._start_time)

    def _preview(self):
        try:
            path = HelixPath(R0=self.R0, period=self.period, climb=self.climb, x_c=self.x_c,
                             y_c=self.y_c, z_0=self.z_0)
            ab = slot_offset(self.R_f, self.beta_f, self.side) if self.side else (0.0, 0.0)
            z1d, z2d, zdd = formation_reference(self._start_time, path, *ab)
        except (ValueError, ZeroDivisionError, OverflowError):
            return
        self._set_outputs(z1d, z2d, zdd)

    def _publish(self, t):
        self._set_outputs(*formation_reference(t, self._path, *self._ab))

    def _set_outputs(self, z1d, z2d, zdd):
        self.__dict__.update(zip(OUT_ALL, [*z1d, *z2d, *zdd]))

    def _step(self, t, h):
        self._publish(t + h)

    def _restore_internal_state(self, st):
        if self._phase == "step" and self._path is None:
            self._path = HelixPath(R0=self.R0, period=self.period, climb=self.climb, x_c=self.x_c,
                                   y_c=self.y_c, z_0=self.z_0)
            self._ab = slot_offset(self.R_f, self.beta_f, self.side) if self.side else (0.0, 0.0)
