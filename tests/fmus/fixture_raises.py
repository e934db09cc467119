"""Test fixture: raises a Python exception inside doStep at t >= fail_time."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FixtureRaises(Fmi2Slave):
    description = "test fixture: raises in doStep"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.fail_time = 0.5
        self.y = 0.0
        self.register_variable(Real("fail_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_time - 1e-12:
            raise RuntimeError("fixture failure on purpose")
        self.y = current_time + step_size
        return True
