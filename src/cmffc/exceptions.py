"""The one exception hierarchy of cmffc.

Every error cmffc raises on purpose is a :class:`CmffcError`. Each subclass also
derives from the built-in exception a Python user would expect for that kind of
fault, so ``except ValueError`` keeps working for callers that do not know cmffc.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = [
    "CmffcError",
    "ConfigError",
    "ModelError",
    "SensorFault",
    "SingularityError",
]


class CmffcError(Exception):
    """Base class of every error raised by cmffc."""


class ConfigError(CmffcError, ValueError):
    """A parameter, argument or scenario value is not allowed.

    The message names the value, where it came from and what is allowed.
    """


class ModelError(CmffcError, ValueError):
    """A robot model cannot be built or queried as asked (bad URDF, unknown frame, ...)."""


class SingularityError(CmffcError, ArithmeticError):
    """The arm is at or too near a singular pose for the requested quantity.

    Attributes:
        q: joint angles of the pose [rad].
        measure: the singularity measure that fell below its threshold
            (smallest singular value of the tool Jacobian).
        threshold: the threshold it was compared with.
    """

    def __init__(self, message: str, q: npt.ArrayLike, measure: float, threshold: float) -> None:
        super().__init__(message)
        self.q = np.array(q, dtype=float)
        self.measure = float(measure)
        self.threshold = float(threshold)


class SensorFault(CmffcError, RuntimeError):
    """A sensor reading is missing, non-finite or outside its plausible range."""
