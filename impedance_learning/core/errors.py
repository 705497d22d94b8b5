"""The project's one exception hierarchy: every error the core raises derives from :class:`ImpedanceError`."""

import math


class ImpedanceError(Exception):
    """Root of all errors raised by impedance_learning."""


class ConfigError(ImpedanceError, ValueError):
    """A configuration value is missing, of the wrong type or out of range.

    ``field`` names the offending key (dotted path) so a user can fix the file or parameter.
    """

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field


class ModelError(ImpedanceError):
    """The robot model could not be loaded or is unsuitable (wrong joint count, missing frame)."""


class SingularityError(ImpedanceError):
    """The arm is at (or numerically near) a kinematic singularity where M_x cannot be formed."""


class InputError(ImpedanceError, ValueError):
    """A state or measurement passed to the core is not finite or has the wrong shape."""


class CheckpointError(ImpedanceError):
    """A network checkpoint could not be read or does not match the network's structure."""


class SimulationError(ImpedanceError):
    """A simulation step would leave the state non-finite (a diverged loop); the state is left unchanged."""


class EstimationError(ImpedanceError):
    """The crank's centre and radius could not be estimated (eqs. 36-43): no estimate within the push."""


class RunStopped(ImpedanceError):
    """A run that stopped before its end. ``summary`` is the run's summary up to there (its ``status`` says
    why, ``where`` it stopped: phase, step, sim time, trials done), what run.json then holds."""

    def __init__(self, message: str, summary: dict):
        super().__init__(message)
        self.summary = summary


class RunDiverged(RunStopped, SimulationError):
    """A run stopped by a diverged loop (status ``diverged``)."""


def all_finite(*arrays) -> bool:
    """False if an element of the (small) arrays is NaN or infinite, or their sum overflows: the per-step
    guard of the controller and the simulator. Summed as Python floats (a sixth of the time of three
    numpy reductions; the guard's arithmetic reaches no result)."""
    return math.isfinite(sum(sum(a.tolist()) for a in arrays))
