"""Errors the runtime raises: each names the bad value and what would be valid."""


class MarylandError(Exception):
    """Base class of every error this package raises on purpose."""


class ParameterError(MarylandError, ValueError):
    """A parameter set or parameter file is invalid (names the key and unit)."""


class InputError(MarylandError, ValueError):
    """An array argument has the wrong shape or holds NaN/inf."""


class UnreachableError(MarylandError, ValueError):
    """A platform position is outside the workspace (names the limb and reason).

    Attributes
    ----------
    point : tuple of 3 float or None, m
    limb : int or None
        1, 2 or 3.
    row : int or None
        Index in a batch.
    reason : str
    """

    def __init__(
        self,
        message: str,
        point: tuple[float, ...] | None = None,
        limb: int | None = None,
        row: int | None = None,
        reason: str = "",
    ) -> None:
        super().__init__(message)
        self.point, self.limb, self.row, self.reason = point, limb, row, reason


class ForwardKinematicsError(MarylandError, ValueError):
    """No knee-out platform position was found for the given actuator angles.

    Attributes
    ----------
    detail : str
        What went wrong, without the angles (for callers that quote them in
        their own units).
    """

    def __init__(self, message: str, detail: str = "") -> None:
        super().__init__(message)
        self.detail = detail or message


class MissingDynamicsError(MarylandError, ValueError):
    """A dynamics call on a parameter set whose masses are unknown."""


class StepLimitError(ParameterError):
    """A fixed step beyond RK4's stability limit for the run's loop (names the limit)."""


class DivergenceError(MarylandError, RuntimeError):
    """A simulation's state became non-finite (names the time)."""


class OutputError(MarylandError, OSError):
    """An output folder or file cannot be written or holds something else (names it and why)."""


class ModelBuildError(MarylandError, RuntimeError):
    """The generated model could not be compiled, loaded or verified."""


class InfeasibleError(MarylandError, RuntimeError):
    """No tuning candidate met the design's constraints (names the nearest miss)."""


class IdentificationError(MarylandError, RuntimeError):
    """A fit could not be made: it diverged, or the logs cannot separate the names."""


class FitFailedError(IdentificationError):
    """A fit that ran and gave no answer to use: it did not converge, or at its end the
    logs cannot separate the names (named). ``result`` holds the point it reached, for
    diagnosis only (an `..studies.identification.Identification`, or None).
    """

    def __init__(self, message: str, result: object = None) -> None:
        super().__init__(message)
        self.result = result


class IdentificationWarning(UserWarning):
    """A fit that ran but needs care: names nearly confounded, an estimate at its bound."""
