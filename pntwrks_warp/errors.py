"""Exception family of pntwrks_warp.

Every error the library raises on purpose derives from :class:`PntwrksError` and also from the
standard Python type a caller would expect, so ``except ValueError`` keeps working.
Device-side conditions are raised through :func:`raise_device_flags` from a flags word that
kernels set with ``atomic_or`` (bits in :mod:`pntwrks_warp.kernels.flags`).
"""

from __future__ import annotations

__all__ = [
    "PntwrksError",
    "ConvergenceError",
    "InvalidSceneError",
    "InvalidInputError",
    "NeighborError",
    "NeighborOverflowError",
    "TooFewNeighborsError",
    "NonFiniteError",
    "StabilityError",
    "DeviceError",
    "OutputError",
]


class PntwrksError(Exception):
    """Base class of every error raised on purpose by pntwrks_warp."""


class InvalidSceneError(ValueError, PntwrksError):
    """A scene file or scene dictionary is malformed: unknown key, wrong type, value out of range."""


class InvalidInputError(ValueError, PntwrksError):
    """An argument has the wrong shape, dtype, device or value."""


class NeighborError(RuntimeError, PntwrksError):
    """Base class of neighbour-list failures."""


class NeighborOverflowError(NeighborError):
    """A neighbour buffer could not hold every neighbour found (raised only if a retry is impossible)."""


class TooFewNeighborsError(NeighborError):
    """Some particles have fewer neighbours than an operator needs.

    Attributes:
        particles: original indices of the failing particles (at most the first 20 are listed
            in the message).
        required: neighbours asked for.
        suggested_radius: smallest support radius that gives every particle enough neighbours.
    """

    def __init__(self, message: str, particles=None, required: int = 0, suggested_radius: float = 0.0):
        super().__init__(message)
        self.particles = particles
        self.required = required
        self.suggested_radius = suggested_radius


class NonFiniteError(FloatingPointError, PntwrksError):
    """A NaN or infinity appeared in a field (the message names the field, the step and a cause)."""


class StabilityError(ValueError, PntwrksError):
    """A time step beyond a stability limit was requested."""


class DeviceError(RuntimeError, PntwrksError):
    """The requested device is not available or arrays live on different devices."""


class OutputError(OSError, PntwrksError):
    """A writer or reader failed: missing file, missing frame, incompatible layout."""


class ConvergenceError(RuntimeError, PntwrksError):
    """An iterative solve ended with a true relative residual far above its tolerance.

    Attributes:
        info: the solver's record (``pntwrks_warp.linear.SolveInfo``: iterations, residuals, method).
    """

    def __init__(self, message: str, info=None):
        super().__init__(message)
        self.info = info
