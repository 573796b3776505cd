"""The randomized sweep's cases (``benchmarks/sweep.py``, on the independent renderer
``tests/altgen.py``) for the tests that pin one of them: the sweep's ``draw`` and
``render`` rebuild a case, its clip and its truth, from its id alone."""

from __future__ import annotations

import sys
from pathlib import Path


def sweep_module():
    """benchmarks/sweep.py as a module."""
    path = str(Path(__file__).resolve().parents[1] / "benchmarks")
    if path not in sys.path:
        sys.path.insert(0, path)
    import sweep

    return sweep


def sweep_clip(case_id: int):
    """The calibrated clip (DataArray) and truth (dict) of sweep case `case_id`, as the
    sweep draws them."""
    sweep = sweep_module()
    return sweep.render(sweep.draw(case_id))
