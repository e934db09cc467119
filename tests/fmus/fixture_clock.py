"""Test fixture: reports how it was stepped (multi-rate, time grid)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class FixtureClock(Fmi2Slave):
    description = "test fixture: step bookkeeping"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.calls = 0
        self.t_end = 0.0
        self.h = 0.0
        self.u_seen = 0.0
        self.n_in = 0
        self.n_seen = 0
        self.w = 0.0
        self.register_variable(Real("w", causality=Fmi2Causality.input))
        self.register_variable(Real("u", causality=Fmi2Causality.output, getter=lambda: self.t_end))
        self.register_variable(Integer("calls", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Real("t_end", causality=Fmi2Causality.output))
        self.register_variable(Real("h", causality=Fmi2Causality.output))
        self.register_variable(Real("u_seen", causality=Fmi2Causality.output))
        self.register_variable(Integer("n_in", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Integer("n_seen", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.t_end = start_time

    def do_step(self, current_time, step_size):
        self.calls += 1
        self.t_end = current_time + step_size
        self.h = step_size
        self.u_seen = self.w
        self.n_seen = self.n_in
        return True
