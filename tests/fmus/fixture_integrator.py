"""Test fixture: explicit-Euler integrator x' = u (x[k+1] = x[k] + h*u[k])."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FixtureIntegrator(Fmi2Slave):
    description = "test fixture: x' = u"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.x0 = 1.0
        self._x = 1.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("x0", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("x", causality=Fmi2Causality.output,
                                    getter=lambda: self._x))

    def enter_initialization_mode(self):
        self._x = self.x0

    def do_step(self, current_time, step_size):
        self._x = self._x + step_size * self.u
        return True
