"""Test fixture: output y turns NaN once t >= nan_time."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FixtureNan(Fmi2Slave):
    description = "test fixture: NaN output"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.nan_time = 0.5
        self.y = 0.0
        self.register_variable(Real("nan_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        t = current_time + step_size
        self.y = float("nan") if t >= self.nan_time - 1e-12 else t
        return True
