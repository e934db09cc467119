"""AuvPlant FMU: 5-DOF nonlinear REMUS 100 with ocean current (FMU-CONTRACT §1, SPEC §1).

The plant integrates its ODE inside doStep with fixed classical RK4 sub-steps no larger than the
parameter ``max_internal_step``; its inputs (tau, dist, current) are held over the step (ZOH).
"""
from __future__ import annotations

import math
from operator import itemgetter

from pppauv_fmu_base import PppauvSlave, ModelError, use_this_bundle

use_this_bundle(__file__)   # before the pppmath imports (see pppauv_fmu_base)
from pppmath.vehicle import REMUS100, Vehicle, VehicleParams, j_apply, THETA_MAX_DEFAULT

from pppmath.interface import (ETA, NU, TAU, DIST, ETA_UNITS, NU_UNITS, TAU_UNITS, ACC_UNITS,
                               ETA_DESC, NU_DESC)

TAU_MAX = tuple(f"{n}_max" for n in TAU)
ETA_DOT = tuple(f"{n}_dot" for n in ETA)
OUT_ALL = ETA + NU + ETA_DOT
_read_tau = itemgetter(*TAU)
_read_limits = itemgetter(*TAU_MAX)
_read_dist = itemgetter(*DIST)


class AuvPlant(PppauvSlave):
    """REMUS 100 5-DOF plant (FMU-CONTRACT §1)."""

    description = "5-DOF nonlinear AUV (REMUS 100, Prestero 2001) with constant ocean current; SPEC §1"
    feedthrough = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for n, u in zip(TAU, TAU_UNITS):
            self._real(n, "input", 0.0, f"generalized body force/moment {n[-1]} (SPEC §1)", u)
        for n, u in zip(DIST, ACC_UNITS):
            self._real(n, "input", 0.0, f"additive disturbance U_d on eta_ddot, channel {n[5:]} "
                       "(SPEC §1, eq. P26); applied as nu_dot += J^-1 dist", u)
        self._real("current_speed", "input", 0.0, "ocean current speed, constant in NED", "m/s")
        self._real("current_direction", "input", 0.0,
                   "direction the current flows toward, from north", "rad")
        for n, u, d in zip(ETA, ETA_UNITS, ETA_DESC):
            self._real(n, "output", 0.0, f"{d} (eta)", u)
        for n, u, d in zip(NU, NU_UNITS, NU_DESC):
            self._real(n, "output", 0.0, f"{d} (nu, body frame, over ground)", u)
        for n, u in zip(ETA, NU_UNITS):
            self._real(f"{n}_dot", "output", 0.0, f"d{n}/dt, eta_dot = J(eta) nu", u)
        for n, u, d in zip(ETA, ETA_UNITS, ETA_DESC):
            self._real(f"{n}0", "parameter", 0.0, f"initial {d}", u)
        for n, u, d in zip(NU, NU_UNITS, NU_DESC):
            self._real(f"{n}0", "parameter", 0.0, f"initial {d}", u)
        for name, (val, unit, desc) in REMUS100.items():
            self._real(name, "parameter", val, f"{desc} (REMUS 100 default, FMU-CONTRACT §5)", unit)
        for n, u in zip(TAU, TAU_UNITS):
            self._real(f"{n}_max", "parameter", 1.0e9,
                       f"saturation |{n}| <= {n}_max applied by the plant", u, vmin=0.0)
        self._real("max_internal_step", "parameter", 0.01,
                   "largest RK4 sub-step inside doStep", "s", vmin=1e-9)
        self._real("theta_max", "parameter", THETA_MAX_DEFAULT,
                   "|theta| >= theta_max is an error (J singular at pi/2, SPEC §1)", "rad",
                   vmin=0.0, vmax=1.5)
        self._eta = [0.0] * 5
        self._nu = [0.0] * 5
        self._veh = None

    # ------------------------------------------------------------------
    def _initialize(self):
        params = VehicleParams(**{n: getattr(self, n) for n in REMUS100})
        problems = params.problems()
        if problems:
            raise ModelError("invalid vehicle parameters: " + "; ".join(problems))
        if not (0.0 < self.theta_max < math.pi / 2):
            raise ModelError(f"parameter theta_max = {self.theta_max} must lie in (0, pi/2) (SPEC §1)")
        for n in TAU:
            if not getattr(self, f"{n}_max") > 0.0:
                raise ModelError(f"parameter {n}_max = {getattr(self, n + '_max')} must be > 0")
        self._veh = Vehicle(params)
        self._eta = [float(getattr(self, f"{n}0")) for n in ETA]
        self._nu = [float(getattr(self, f"{n}0")) for n in NU]
        for n, v in zip(ETA + NU, self._eta + self._nu):
            if not math.isfinite(v):
                raise ModelError(f"initial state parameter {n}0 = {v!r} is not finite")
        self._check_theta(self._start_time if hasattr(self, "_start_time") else 0.0)
        self._publish()

    def _preview(self):
        try:
            self._eta = [float(getattr(self, f"{n}0")) for n in ETA]
            self._nu = [float(getattr(self, f"{n}0")) for n in NU]
            self._publish()
        except (TypeError, ValueError, ZeroDivisionError, OverflowError):
            pass

    def _check_theta(self, t):
        th = self._eta[3]
        if not abs(th) < self.theta_max:
            raise ModelError(f"|theta| = {abs(th):.6g} rad reached theta_max = {self.theta_max} at "
                             f"t = {t:.6g} s (kinematics singular at pi/2, SPEC §1)")

    def _publish(self):
        eta, nu = self._eta, self._nu
        self.__dict__.update(zip(OUT_ALL, eta + nu + j_apply(eta, nu)))

    def _step(self, t, h):
        d = self.__dict__
        tau = [lim if val > lim else (-lim if val < -lim else val)
               for val, lim in zip(_read_tau(d), _read_limits(d))]
        dist = _read_dist(d)
        cs, cd = d["current_speed"], d["current_direction"]
        nsub = max(1, math.ceil(h / d["max_internal_step"] - 1e-9))
        hs = h / nsub
        eta, nu = self._eta, self._nu
        step = self._veh.rk4_step
        theta_max = d["theta_max"]
        for k in range(nsub):
            eta, nu = step(eta, nu, tau, dist, cs, cd, hs)
            if not abs(eta[3]) < theta_max:
                self._eta, self._nu = eta, nu
                self._check_theta(t + (k + 1) * hs)
        x = sum(eta) + sum(nu)
        if x - x != 0.0:
            for v in eta + nu:
                if not math.isfinite(v):
                    raise ModelError(f"state became non-finite during [{t}, {t + h}] s")
        self._eta, self._nu = eta, nu
        self._publish()

    # ------------------------------------------------------------------ FMU state
    def _internal_state(self):
        return {"eta": list(self._eta), "nu": list(self._nu), "init": self._veh is not None}

    def _restore_internal_state(self, st):
        self._eta = list(st["eta"])
        self._nu = list(st["nu"])
        if st["init"] and self._veh is None:
            self._veh = Vehicle(VehicleParams(**{n: getattr(self, n) for n in REMUS100}))
