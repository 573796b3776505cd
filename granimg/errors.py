"""granimg's exceptions.

Every error a user can cause with bad input is one of these, with a one-line message
that names the file (or setting) and the problem.
"""

from __future__ import annotations

__all__ = [
    "CalibrationError",
    "ExperimentError",
    "FootageError",
    "FootageWarning",
    "GranimgError",
    "MeasurementError",
    "NoLaserLineError",
    "OutputError",
    "SolverError",
    "UnknownFormatError",
]


class GranimgError(Exception):
    """Base class of every error granimg raises on purpose."""


class FootageError(GranimgError, OSError):
    """A footage file or folder is missing, unreadable, truncated or inconsistent."""


class UnknownFormatError(FootageError, ValueError):
    """No registered reader can open the path."""


class CalibrationError(GranimgError, ValueError):
    """A calibration value is missing or non-physical."""


class ExperimentError(CalibrationError):
    """An experiment.toml (or campaign.toml) is missing a value or holds a bad one."""


class MeasurementError(GranimgError, ValueError):
    """A measurement cannot be made on the data given (not: 'there is no avalanche')."""


class NoLaserLineError(MeasurementError):
    """Laser frames in which no laser line can be found."""


class OutputError(GranimgError, OSError):
    """An output folder that cannot be written: a file stands at its path, it is read-only,
    or the disk is full."""


class SolverError(GranimgError, ValueError):
    """Bad solver parameters, or a run that left the domain of validity."""


class FootageWarning(UserWarning):
    """Footage that can be measured, but less well than it should (the message says why
    and by how much)."""
