"""The project's errors: one base class, one subclass per way things go wrong.

Callers catch ``ThermooptError`` for anything thermoopt raises on purpose;
``InvalidScene`` is also a ``ValueError`` so generic input handling works.
"""
from __future__ import annotations


class ThermooptError(Exception):
    """Base class of every error thermoopt raises on purpose."""


class InvalidScene(ThermooptError, ValueError):
    """A scene (or a value meant for one) is malformed or out of range.

    ``key`` is the dotted scene key at fault (e.g. ``"load.strain"``) and
    ``source`` the file it came from, when known.
    """

    def __init__(self, message: str, key: str | None = None, source: str | None = None):
        self.key = key
        self.source = source
        self.detail = message
        prefix = f"{source}: " if source else ""
        super().__init__(prefix + message)


class UsageError(ThermooptError):
    """A bad command-line argument that is not a scene key (e.g. an unwritable output path): exit 2."""


class InvalidCombination(InvalidScene):
    """Every key is in range, but together they are not a scene (e.g. alpha (T - t_ref) too large,
    magnitudes beyond double precision, both walls insulating). A sweep reports such a grid point
    as a failed row instead of refusing the whole grid."""


class InvalidData(ThermooptError, ValueError):
    """Measured data given to a fit are malformed or insufficient."""


class NoEquilibrium(ThermooptError):
    """No equilibrium state was returned; ``reason`` says why."""

    def __init__(self, message: str, **info):
        self.info = info
        super().__init__(message)


class ContactLost(NoEquilibrium):
    """The load path is broken: some contact is open (overlap <= 0).

    ``info`` holds ``contact`` (0-based index, wall-1 contact first) where
    known, and ``shortfall``, the strain missing for contact to exist.
    """


class ConvergenceError(NoEquilibrium):
    """A solver stopped without a verified equilibrium.

    ``info`` holds ``method``, ``iterations``, ``residual`` and ``reason``.
    """
