"""FollowerReference FMU: a follower's formation slot from the leader's state received over an
acoustic link (FMU-CONTRACT §7, SPEC §13.1).

Inputs: an AcousticLink's outputs (the newest packet and its send time).  Between packets the
leader is predicted at constant speed and turn rate; a new packet is blended in over
``blend_time`` (C²); before the first packet the slot is §2's on the helix.  The outputs are
FormationReference's (z1d, z2d, z̈1d of the slot (a, b) in the leader's course frame) and the age
of the packet in use.  After doStep(t, h) they belong to t + h (no direct feedthrough).
"""
from __future__ import annotations

import math

from pppauv_fmu_base import PppauvSlave, ModelError, use_this_bundle

use_this_bundle(__file__)   # before the pppmath imports (see pppauv_fmu_base)
from pppmath.acoustic import FollowerCore
from pppmath.reference import HelixPath, slot_offset
from pppmath.interface import CHANNELS as CH, ETA_UNITS, NU_UNITS, ACC_UNITS

L_IN = tuple(f"L_{c}" for c in CH) + tuple(f"L_{c}_dot" for c in CH)
L_UNITS = tuple(ETA_UNITS) + tuple(NU_UNITS)
OUT_ALL = (tuple(f"{c}_d" for c in CH) + tuple(f"{c}_d_dot" for c in CH)
           + tuple(f"{c}_d_ddot" for c in CH))
HELIX = ("R0", "period", "climb", "x_c", "y_c", "z_0")
A0, B0 = slot_offset(5.0, math.pi / 4, 1)


class FollowerReference(PppauvSlave):
    """The slot of one follower around the leader state it receives (SPEC §13.1)."""

    description = "Desired trajectory of a follower's slot from the leader state received over an acoustic link (SPEC §13.1)"
    feedthrough = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for n, u in zip(L_IN, L_UNITS):
            self._real(n, "input", 0.0, f"leader {n[2:]} in the newest packet (AcousticLink)", u)
        self._real("L_time", "input", -1.0, "send time of that packet (-1: none yet)", "s")
        for c, u in zip(CH, ETA_UNITS):
            self._real(f"{c}_d", "output", 0.0, f"desired {c} (z1d, SPEC §13.1)", u)
        for c, u in zip(CH, NU_UNITS):
            self._real(f"{c}_d_dot", "output", 0.0, f"desired d{c}/dt (z2d, SPEC §13.1)", u)
        for c, u in zip(CH, ACC_UNITS):
            self._real(f"{c}_d_ddot", "output", 0.0, f"desired d2{c}/dt2 (z1d_ddot, SPEC §13.1)", u)
        self._real("age", "output", -1.0, "age t - L_time of the packet in use (-1 before the "
                   "first)", "s")
        self._real("a", "parameter", A0, "slot offset along the leader's course (+ ahead)", "m")
        self._real("b", "parameter", B0, "slot offset across the leader's course (+ starboard)", "m")
        self._real("blend_time", "parameter", 1.0, "blend T_b from the old prediction to a new "
                   "packet's (0: switch at once; at most the link period)", "s", vmin=0.0)
        self._real("R0", "parameter", 60.0, "helix radius of the virtual leader (before the "
                   "first packet)", "m", vmin=0.0)
        self._real("period", "parameter", 1000.0, "helix period (omega = 2 pi / period)", "s",
                   vmin=0.0)
        self._real("climb", "parameter", 0.03, "dz/dt of the helix (z down: > 0 dives)", "m/s")
        self._real("x_c", "parameter", 0.0, "north coordinate of the helix axis", "m")
        self._real("y_c", "parameter", 0.0, "east coordinate of the helix axis", "m")
        self._real("z_0", "parameter", 0.0, "depth of the helix at t = 0", "m")
        self._core = None

    def _make(self):
        path = HelixPath(**{p: getattr(self, p) for p in HELIX})
        return FollowerCore(path, self.a, self.b, self.blend_time)

    def _initialize(self):
        if not self.R0 > 0 or not self.period > 0:
            raise ModelError(f"parameters R0 = {self.R0} m and period = {self.period} s must be > 0")
        if not self.blend_time >= 0:
            raise ModelError(f"parameter blend_time = {self.blend_time} s must be >= 0")
        self._core = self._make()
        self._set_outputs(*self._core.initial(self._start_time))

    def _preview(self):
        try:
            out = self._make().initial(self._start_time)
        except (ValueError, ZeroDivisionError, OverflowError):
            return
        self._set_outputs(*out)

    def _set_outputs(self, z1d, z2d, zdd, age):
        g = self.__dict__
        g.update(zip(OUT_ALL, [*z1d, *z2d, *zdd]))
        g["age"] = age

    def _step(self, t, h):
        g = self.__dict__
        try:
            out = self._core.step(t, h, g["L_time"], [g[n] for n in L_IN])
        except ZeroDivisionError:
            raise ModelError("division by zero in the slot reference (the predicted path "
                             "velocity vanishes)") from None
        self._set_outputs(*out)

    def _internal_state(self):
        return None if self._core is None else self._core.state()

    def _restore_internal_state(self, st):
        if st is None:
            self._core = None
            return
        self._core = self._make()
        self._core.restore(st)
