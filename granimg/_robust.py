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

    The medians are :func:`median`'s (``np.median``'s values, faster).
    """
    a = np.asarray(a)
    if axis is None:  # a Python float, as the stages' scalar noise levels are
        return MAD_TO_SIGMA * float(median(np.abs(a - median(a))))
    med = np.expand_dims(median(a, axis=axis), axis)
    return MAD_TO_SIGMA * median(np.abs(a - med), axis=axis)


def parabola_vertex(left, centre, right) -> np.ndarray:
    """Offsets [samples] of the vertices of parabolas through three equally spaced samples
    each (element-wise), clipped to half a sample; 0 where the samples do not make a
    maximum (the parabola is not concave)."""
    den = np.asarray(left, dtype=float) - 2.0 * centre + right
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.clip(0.5 * (left - right) / den, -0.5, 0.5)
    return np.where(den < 0, off, 0.0)


def median(a: np.ndarray, axis: int | None = None) -> np.ndarray:
    """``np.median(a, axis)``, the same values bit for bit, by one selection.

    numpy's median selects the two middle elements together (and the last, for its NaN
    check): its partition with several ``kth`` runs the generic introselect, whereas one
    ``kth`` in a 16-, 32- or 64-bit dtype runs the vectorised selection (x86-simd-sort;
    on this machine 7x faster for float32 rows of 20 000, 5x for uint16 rows of 128). So
    the upper middle element is selected alone, the lower one is the maximum of the part
    below it (rows of up to :data:`_SORT_BELOW` values are sorted instead: faster still),
    and they are averaged as numpy averages them (in float64 for integers, in
    the input's float type otherwise); a NaN anywhere gives NaN, as numpy's does. 8-bit
    integers are selected as 16-bit ones (same values; 8-bit selection is not
    vectorised).

    Parameters
    ----------
    a : array
        Real numbers (integer or float); not modified.
    axis : int, optional
        Reduce along this axis; by default over all values.

    Returns
    -------
    array or numpy scalar
        The medians, of ``np.median``'s dtype and shape (no axis kept).
    """
    a = np.asarray(a)
    if axis is None:
        a, axis = a.reshape(-1), 0
    a = np.moveaxis(a, axis, -1)
    n = a.shape[-1]
    if n == 0 or a.dtype.kind not in "iuf" or a.dtype == np.float16:
        return np.median(a, axis=-1)
    if a.dtype.itemsize == 1:
        a = a.astype(np.int16 if a.dtype.kind == "i" else np.uint16)
    k = n // 2
    # short rows (the rows' off-line level: 128 samples) sort faster than they select
    part = np.sort(a, axis=-1) if n <= _SORT_BELOW else np.partition(a, k, axis=-1)
    hi = part[..., k]
    if n % 2:
        med = hi.astype(np.float64) if a.dtype.kind in "iu" else hi.copy()
    else:
        lo = part[..., k - 1] if n <= _SORT_BELOW else part[..., :k].max(axis=-1)
        if a.dtype.kind in "iu":
            med = (lo.astype(np.float64) + hi.astype(np.float64)) / 2
        else:
            med = (lo + hi) / 2
    if a.dtype.kind == "f":
        nan = np.isnan(part[..., k:]).any(axis=-1)
        if np.ndim(med):
            med[nan] = np.nan
        elif nan:
            med = np.full_like(med, np.nan)
    return med[()] if med.ndim == 0 else med


#: longest rows [values] whose median :func:`median` takes by a sort (the vectorised
#: sort of up to ~256 values beat the selection and the maximum below it: 128 uint16
#: values, 2.1 against 3.3 + 0.7 ms for 32 x 512 rows)
_SORT_BELOW = 256
