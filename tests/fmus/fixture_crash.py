"""Test fixture: ends its own process once t >= crash_time inside doStep (or, with
in_terminate = true, inside fmi2Terminate after a complete run).

mode 0: os._exit(exit_code); 1: SIGKILL to itself; 2: a segmentation fault (NULL read)."""
import os
import signal

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class FixtureCrash(Fmi2Slave):
    description = "test fixture: kills its process"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.crash_time = 0.5
        self.mode = 0
        self.exit_code = 3
        self.in_terminate = False
        self.y = 0.0
        self.register_variable(Real("crash_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Integer("mode", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.tunable))
        self.register_variable(Integer("exit_code", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.tunable))
        self.register_variable(Boolean("in_terminate", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.tunable))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def _die(self):
        if self.mode == 1:
            os.kill(os.getpid(), signal.SIGKILL)
        elif self.mode == 2:
            import ctypes

            ctypes.string_at(0)
        os._exit(int(self.exit_code))

    def do_step(self, current_time, step_size):
        if not self.in_terminate and current_time >= self.crash_time - 1e-12:
            self._die()
        self.y = current_time + step_size
        return True

    def terminate(self):
        if self.in_terminate:
            self._die()
