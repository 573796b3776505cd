"""Robust noise scale and sub-sample peak positions shared by the measurement stages."""

from __future__ import annotations

import numpy as np

MAD_TO_SIGMA = 1.4826
"""Standard deviation of a normal distribution per median absolute deviation."""


def mad_sigma(a, *, axis: int | None = None):
    """1.4826 x the median absolute deviation about the median (Gaussian-equivalent sigma).

    Parameters
    ----------
    a : array_like
    axis : int, optional
        Reduce along this axis; by default over all values.
    """
    a = np.asarray(a)
    if axis is None:  # a Python float, as the stages' scalar noise levels are
        return MAD_TO_SIGMA * float(np.median(np.abs(a - np.median(a))))
    med = np.median(a, axis=axis, keepdims=True)
    return MAD_TO_SIGMA * np.median(np.abs(a - med), axis=axis)


def parabola_vertex(left, centre, right) -> np.ndarray:
    """Offsets [samples] of the vertices of parabolas through three equally spaced samples
    each (element-wise), clipped to half a sample; 0 where the samples do not make a
    maximum (the parabola is not concave)."""
    den = np.asarray(left, dtype=float) - 2.0 * centre + right
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.clip(0.5 * (left - right) / den, -0.5, 0.5)
    return np.where(den < 0, off, 0.0)
