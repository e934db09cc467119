"""Test fixture: a "third-party" REMUS 100 plant that does not follow FMU-CONTRACT §1 names.

The same 5-DOF equations and RK4 sub-steps as AuvPlant (it bundles a copy of pppmath under the
package name ``tp_remus_math``), but written as a plain pythonfmu slave the way another vendor
might: inputs ``Fx Fy Fz Mq Mr`` with **Fz positive up** (the contract's tau_Z is positive
down), disturbance inputs ``Ud_x .. Ud_psi``, no ``x_dot ..`` outputs, no units, no
InitialUnknowns, no state handling. A scenario swaps it in with explicit name maps and
``gain = -1`` on tau_Z -> Fz (tests/test_swapping.py).
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

from tp_remus_math.vehicle import Vehicle

ETA = ("x", "y", "z", "theta", "psi")
NU = ("u", "v", "w", "q", "r")


class FixtureThirdPartyPlant(Fmi2Slave):
    description = "test fixture: REMUS 100 5-DOF with vendor names (Fz positive up)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for n in ("Fx", "Fy", "Fz", "Mq", "Mr", "Ud_x", "Ud_y", "Ud_z", "Ud_theta", "Ud_psi",
                  "current_speed", "current_direction"):
            setattr(self, n, 0.0)
            self.register_variable(Real(n, causality=Fmi2Causality.input))
        for n in ETA + NU:
            setattr(self, n + "0", 0.0)
            self.register_variable(Real(n + "0", causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))
        self._eta, self._nu = [0.0] * 5, [0.0] * 5
        for i, n in enumerate(ETA):
            self.register_variable(Real(n, causality=Fmi2Causality.output,
                                        getter=lambda i=i: self._eta[i]))
        for i, n in enumerate(NU):
            self.register_variable(Real(n, causality=Fmi2Causality.output,
                                        getter=lambda i=i: self._nu[i]))
        self._veh = Vehicle()

    def exit_initialization_mode(self):
        self._eta = [float(getattr(self, n + "0")) for n in ETA]
        self._nu = [float(getattr(self, n + "0")) for n in NU]

    def enter_initialization_mode(self):
        self.exit_initialization_mode()

    def do_step(self, current_time, step_size):
        tau = [self.Fx, self.Fy, -self.Fz, self.Mq, self.Mr]     # Fz is positive up
        dist = [self.Ud_x, self.Ud_y, self.Ud_z, self.Ud_theta, self.Ud_psi]
        nsub = max(1, math.ceil(step_size / 0.01 - 1e-9))
        hs = step_size / nsub
        eta, nu = self._eta, self._nu
        for _ in range(nsub):
            eta, nu = self._veh.rk4_step(eta, nu, tau, dist, self.current_speed,
                                         self.current_direction, hs)
        self._eta, self._nu = eta, nu
        return True
