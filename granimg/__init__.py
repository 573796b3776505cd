"""granimg: high-speed footage of granular avalanches to physical measurements.

The public API (see DESIGN.md)::

    import granimg as gi
    frames = gi.open_frames("run42.cine")
    cal = gi.Calibration.from_toml("experiment.toml")
    result = gi.analyze(cal.apply(frames), cal)

Names are imported lazily, so ``import granimg`` stays fast and a CLI call pays only for
the stages it uses.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "open_frames": "granimg.io",
    "Calibration": "granimg.calibration",
    "Experiment": "granimg.calibration",
    "read_experiment": "granimg.calibration",
    "analyze": "granimg.pipeline",
    "Rheology": "granimg.theory",
    "simulate": "granimg.solver",
    "GranimgError": "granimg.errors",
    "FootageError": "granimg.errors",
    "CalibrationError": "granimg.errors",
    "ExperimentError": "granimg.errors",
    "MeasurementError": "granimg.errors",
    "FootageWarning": "granimg.errors",
}

__all__ = sorted(_LAZY) + ["__version__"]


def __getattr__(name: str) -> Any:
    try:
        module = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'granimg' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
