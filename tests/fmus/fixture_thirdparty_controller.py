"""Test fixture: a "third-party" controller with only the contract's required variables.

Inputs: the measured state ``x .. r`` and the desired ``x_d .. psi_d``, ``x_d_dot .. psi_d_dot``;
outputs: ``tau_X .. tau_N`` only -- none of PPController's optional diagnostics (``e_*``,
``rho_*``, ``Ud_hat_*``, ...). A plain PD law in the body frame, good enough for a few seconds.
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

IN = ("x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r")
REF = ("x_d", "y_d", "z_d", "theta_d", "psi_d",
       "x_d_dot", "y_d_dot", "z_d_dot", "theta_d_dot", "psi_d_dot")


class FixtureThirdPartyController(Fmi2Slave):
    description = "test fixture: PD controller without diagnostic outputs"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for n in IN + REF:
            setattr(self, n, 0.0)
            self.register_variable(Real(n, causality=Fmi2Causality.input))
        self.kp, self.kd = 20.0, 40.0
        for n in ("kp", "kd"):
            self.register_variable(Real(n, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
        self._tau = [0.0] * 5
        for i, n in enumerate(("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N")):
            self.register_variable(Real(n, causality=Fmi2Causality.output,
                                        getter=lambda i=i: self._tau[i]))

    def do_step(self, current_time, step_size):
        c, s = math.cos(self.psi), math.sin(self.psi)
        ex, ey, ez = self.x_d - self.x, self.y_d - self.y, self.z_d - self.z
        epsi = math.atan2(math.sin(self.psi_d - self.psi), math.cos(self.psi_d - self.psi))
        kp, kd = self.kp, self.kd
        self._tau = [kp * (c * ex + s * ey) - kd * self.u, kp * (-s * ex + c * ey) - kd * self.v,
                     kp * ez - kd * self.w, 0.2 * kp * (self.theta_d - self.theta) - kd * self.q,
                     0.2 * kp * epsi - 0.5 * kd * self.r]
        return True
