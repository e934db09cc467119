"""AcousticLink FMU: the leader's state broadcast over an acoustic modem to one follower
(FMU-CONTRACT §7, SPEC §13.1).

Every ``period`` the leader sends its state (the plant outputs it reads at the communication
point); the packet reaches this receiver ``latency`` s later (plus range / sound speed with
``range_delay``) unless it is lost (probability ``loss``, splitmix64 draws seeded with ``seed``,
one per packet).  The outputs hold the newest packet received; after doStep(t, h) they are those
delivered by t + h.  No direct feedthrough.
"""
from __future__ import annotations

from pppauv_fmu_base import PppauvSlave, ModelError, use_this_bundle

use_this_bundle(__file__)   # before the pppmath imports (see pppauv_fmu_base)
from pppmath.acoustic import AcousticLinkCore
from pppmath.interface import CHANNELS as CH, ETA_UNITS, NU_UNITS

STATE_IN = tuple(CH) + tuple(f"{c}_dot" for c in CH)
STATE_UNITS = tuple(ETA_UNITS) + tuple(NU_UNITS)
RX_IN = ("rx_x", "rx_y", "rx_z")
OUT = tuple(f"L_{n}" for n in STATE_IN)
COUNTS = ("packets_sent", "packets_received", "packets_lost")
PARAMS = ("period", "latency", "range_delay", "sound_speed", "loss", "seed", "first_send",
          "quantize_position", "quantize_angle")


class AcousticLink(PppauvSlave):
    """One receiver's acoustic link from the leader (SPEC §13.1)."""

    description = "Leader state over an acoustic modem to one follower: period, latency, range delay, loss (SPEC §13.1)"
    feedthrough = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for n, u in zip(STATE_IN, STATE_UNITS):
            self._real(n, "input", 0.0, f"leader {n} (plant output, SPEC §13.1)", u)
        for n in RX_IN:
            self._real(n, "input", 0.0, f"receiving follower's {n[3:]} position (range delay)", "m")
        for n, u in zip(OUT, STATE_UNITS):
            self._real(n, "output", 0.0, f"leader {n[2:]} in the newest packet received", u)
        self._real("L_time", "output", -1.0, "send time of the newest packet received (-1 before "
                   "the first)", "s")
        for n, d in zip(COUNTS, ("sent by the leader", "received (not lost)", "lost")):
            self._var("Integer", n, "output", 0, f"packets {d} so far")
        self._real("period", "parameter", 2.0, "broadcast period T", "s")
        self._real("latency", "parameter", 0.5, "latency L (packet duration + processing)", "s")
        self._var("Boolean", "range_delay", "parameter", True,
                  "add the travel time range / sound_speed to the latency")
        self._real("sound_speed", "parameter", 1500.0, "speed of sound c", "m/s")
        self._real("loss", "parameter", 0.2, "probability that a packet is lost", "1")
        self._var("Integer", "seed", "parameter", 1, "seed of this receiver's loss draws "
                  "(splitmix64)")
        self._real("first_send", "parameter", 0.0, "send time of the first packet", "s")
        self._real("quantize_position", "parameter", 0.0, "position quantum q_p (0: none)", "m")
        self._real("quantize_angle", "parameter", 0.0, "angle quantum q_a (0: none)", "rad")
        self._core = None

    def _make(self):
        return AcousticLinkCore(**{p: getattr(self, p) for p in PARAMS})

    def _initialize(self):
        problems = AcousticLinkCore.check(self.period, self.latency, self.sound_speed, self.loss,
                                          self.quantize_position, self.quantize_angle)
        if problems:
            raise ModelError("; ".join(problems))
        self._core = self._make()

    def _step(self, t, h):
        g = self.__dict__
        core = self._core
        try:
            core.step(t, h, [g[n] for n in STATE_IN], [g[n] for n in RX_IN])
        except ValueError as exc:
            raise ModelError(str(exc)) from None
        if core.held is not None:
            g.update(zip(OUT, core.held[1]))
            g["L_time"] = core.held[0]
        g["packets_sent"], g["packets_received"], g["packets_lost"] = (
            core.sent, core.received, core.lost)

    def _internal_state(self):
        return None if self._core is None else self._core.state()

    def _restore_internal_state(self, st):
        if st is None:
            self._core = None
            return
        self._core = self._make()
        self._core.restore(st)
