"""OceanDisturbance FMU: the paper's unknown perturbations U_d (FMU-CONTRACT §4, SPEC §8).

After doStep(t, h) the outputs are U_d(t + h). The plant holds them over its next step (ZOH).
"""
from __future__ import annotations

from pppauv_fmu_base import PppauvSlave, ModelError, use_this_bundle

use_this_bundle(__file__)   # before the pppmath imports (see pppauv_fmu_base)
from pppmath.disturbance import Disturbance, PROFILES
from pppmath.interface import CHANNELS as CH, ACC_UNITS, DIST as OUT



class OceanDisturbance(PppauvSlave):
    """Disturbance profiles of paper sec. 6.1 and 6.3 (SPEC §8)."""

    description = "Unknown perturbations U_d of paper sec. 6.1 / 6.3 on eta_ddot (SPEC §8)"
    feedthrough = False
    choices = {"profile": PROFILES}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for c, u in zip(CH, ACC_UNITS):
            self._real(f"dist_{c}", "output", 0.0, f"U_d channel {c} (SPEC §8)", u)
        self._var("String", "profile", "parameter", "paper63",
                  "disturbance profile: none | paper61 (sec 6.1, amplitudes u1..u5) | paper63 (sec 6.3)")
        for i, u in enumerate(ACC_UNITS, 1):
            self._real(f"u{i}", "parameter", 1.0, f"sec 6.1 amplitude u_d{i} (SPEC §8 uses 1)", u)
        self._real("scale", "parameter", 1.0, "factor on every channel", "1")
        self._real("time_offset", "parameter", 0.0, "U_d is evaluated at t + time_offset", "s")
        self._dist = None

    def _make(self):
        return Disturbance(self.profile, amplitudes=[self.u1, self.u2, self.u3, self.u4, self.u5],
                           scale=self.scale, time_offset=self.time_offset)

    def _initialize(self):
        if self.profile not in PROFILES:
            raise ModelError(f"parameter profile = {self.profile!r}: use one of {', '.join(PROFILES)}")
        self._dist = self._make()
        self._publish(self._start_time)

    def _preview(self):
        if self.profile in PROFILES:
            self._dist = self._make()
            self._publish(self._start_time)

    def _publish(self, t):
        self.__dict__.update(zip(OUT, self._dist.value(t)))

    def _step(self, t, h):
        self._publish(t + h)

    def _restore_internal_state(self, st):
        if self._phase == "step" and self._dist is None:
            self._dist = self._make()
