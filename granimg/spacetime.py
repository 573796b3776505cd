"""Velocities from space-time plots: centreline → kymograph → front speed u_f, particle speed u_p.

The paper (Börzsönyi, Halsey & Ecke, PRL 2005, Fig. 3) measures the avalanche front speed
``u_f`` and the surface particle speed ``u_p`` "right behind the front" from the image
intensity along the avalanche's centreline plotted against time. This module does the same
on calibrated footage (dims ``t``, ``y``, ``x``; ``x`` [m] down-slope, ``t`` [s]):

1. :func:`centreline` places each avalanche's centreline (cross-slope ``y`` [m]) and its
   time span, from the tracks of :func:`granimg.lateral.measure` or a small footprint
   search of its own;
2. :func:`kymograph` averages a band of rows around the centreline, streaming the frames
   chunk by chunk, into a space-time plot ``(t, x)``;
3. :func:`front_speed` finds the line between static and moving material (the dense edge
   of a motion indicator thresholded against its own noise level, measured by the median
   absolute deviation) and measures its slope by Radon or Hough transform, with a robust
   line fit as cross-check;
4. :func:`particle_speed` follows the front, cuts the region just behind it into windows
   (shorter ones, in time blocks ending at the last frame, where the front is only a
   little way into the view) and finds the dominant slope of the grain streaks in each
   (the coherence of the window sheared along each candidate slope: a slope-parametrised
   Radon transform of the high-passed window), takes the fastest part of the resulting
   speed profile (the plateau right behind the front) and bootstraps over time blocks
   for its 95 % interval.

:func:`measure` chains them for every avalanche in a video.

All internal work is done in kymograph pixels (rows = frames, columns = x pixels) and
converted to [m s-1] once at the end with the kymograph's uniform spacings.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Literal, NamedTuple

import numpy as np
import xarray as xr
from scipy import ndimage, special

from granimg._robust import MAD_TO_SIGMA, mad_sigma, parabola_vertex
from granimg.errors import MeasurementError

__all__ = ["centreline", "front_speed", "kymograph", "measure", "particle_speed"]

FrontMethod = Literal["radon", "hough", "fit"]

_THREADS = min(2, os.cpu_count() or 1)
"""Avalanches of one video measured at once (:func:`measure`)."""

_Z_THRESHOLD = 5.0
"""Motion threshold in robust standard deviations (1.4826 MAD) of the log temporal variance
of the static background: 5 keeps the false-alarm rate of a Gaussian tail below 1e-6."""

_VAR_WINDOWS = (4, 16, 64, 256)
"""Window lengths [frames] of the temporal-variance motion score: from fast to very slow
motion (a grain moving 0.02 px per frame still shifts 5 px in 256 frames)."""

_U_RATIO_RANGE = (0.15, 3.0)
"""Range of u / u_f searched for streaks: twice as wide as the paper's (0.7-1.4) on either
side; u = 0 (the static layer) is excluded."""


# ----------------------------------------------------------------------------- helpers
def _spacing(da: xr.DataArray, dim: str, name: str) -> float:
    """Uniform spacing of a coordinate (error when not uniform or missing)."""
    if dim not in da.coords:
        raise MeasurementError(f"{name}: coordinate {dim!r} is missing")
    c = np.asarray(da[dim].values, dtype=float)
    if c.size < 2:
        raise MeasurementError(f"{name}: needs at least 2 samples along {dim!r}, got {c.size}")
    d = np.diff(c)
    step = float(np.median(d))
    if not step > 0 or np.max(np.abs(d - step)) > 1e-3 * step:
        raise MeasurementError(f"{name}: coordinate {dim!r} must be uniform and increasing")
    return step


def _check_kymo(kymo: xr.DataArray, name: str = "kymograph") -> tuple[float, float]:
    if not isinstance(kymo, xr.DataArray) or tuple(kymo.dims) != ("t", "x"):
        dims = getattr(kymo, "dims", type(kymo).__name__)
        raise MeasurementError(f"{name}: expected a DataArray with dims ('t', 'x'), got {dims}")
    if kymo.sizes["t"] < 16 or kymo.sizes["x"] < 16:
        raise MeasurementError(
            f"{name}: too small for a space-time measurement ({kymo.sizes['t']} x "
            f"{kymo.sizes['x']}); needs >= 16 frames and >= 16 pixels"
        )
    return _spacing(kymo, "t", name), _spacing(kymo, "x", name)


def _check_frames(frames: xr.DataArray) -> None:
    if not isinstance(frames, xr.DataArray) or tuple(frames.dims) != ("t", "y", "x"):
        dims = getattr(frames, "dims", type(frames).__name__)
        raise MeasurementError(f"frames: expected a DataArray with dims ('t', 'y', 'x'), got {dims}")
    if not frames.attrs.get("calibrated"):
        raise MeasurementError(
            "frames: not calibrated; pass Calibration.apply(frames) (x [m] down-slope, t [s])"
        )


def _median(a: np.ndarray, axis: int | None = None):
    """The median (as :func:`numpy.median`, bit for bit, on finite values): along an axis
    by a single partition at n // 2 (the lower middle value of an even count is then the
    largest of the values before it; numpy's two-element partition is ~5x slower), of a
    1-D array by sorting."""
    a = np.asarray(a)
    if axis is None:
        a = a.ravel()
        axis = 0
    a = np.moveaxis(a, axis, -1)
    n = a.shape[-1]
    h = n // 2
    if a.ndim == 1:
        # numpy's 1-D partition slows down 20x on many equal values (a still scene of
        # integer counts: half the motion energies are exactly 0); its sort does not
        part = np.sort(a)
        return part[h] if n % 2 else 0.5 * (part[h] + part[h - 1])
    part = np.partition(a, h, axis=-1)
    if n % 2:
        return part[..., h]
    return 0.5 * (part[..., h] + part[..., :h].max(axis=-1))


_LAG_PX = 3.0
"""Front travel [px] over the motion indicator's frame pairs (:func:`_lag_frames`)."""


def _lag_frames(lag_px: float, speed: float) -> int:
    """Frames over which something moving `speed` px/frame travels `lag_px` px, >= 1: the
    motion indicator's lag (:func:`_ridge`, :func:`_plot_strips`, :func:`_smoothing_tau`,
    :func:`_slow_body_lag`)."""
    return max(1, int(round(lag_px / abs(speed))))


def _median_select(a: np.ndarray):
    """The median of a 1-D array (:func:`_median`, bit for bit) by a single partition at
    n // 2 instead of a sort (~4x faster on the indicator's 10^5 strongly moving
    energies). Only for values without a large mass of exact ties (numpy's 1-D partition
    slows down many times on those, see :func:`_median`): the energies above a positive
    threshold, which leaves the still scene's exact zeros out."""
    return _median(np.ravel(a)[None, :], axis=1)[0]   # _median's partition, on one row


def _nonneg_robust_sigma(a: np.ndarray, srt: np.ndarray | None = None
                         ) -> tuple[float, float]:
    """:func:`_robust_sigma` of values >= 0 (and NaN), bit for bit: (0, 0) without a sort
    when more than half of the (subsampled) values are exactly 0 (the sorted middle
    value(s) are then 0, and so are those of the absolute deviations from 0, which are
    the values themselves): a still scene of integer counts, whose frame differences are
    mostly exactly 0. `srt`, when given, is ``np.sort(_subsample(a))`` (not sorted again:
    :func:`_robust_sigma`)."""
    a = _subsample(a)
    if a.size - np.count_nonzero(a) > a.size // 2:
        return 0.0, 0.0
    return _robust_sigma(a, srt)


def _still_level_sigma(a: np.ndarray, srt: np.ndarray | None = None
                       ) -> tuple[float, float]:
    """Level and sigma of the still background of motion energies `a` (values >= 0:
    motion only raises them): the half-sample mode (:func:`_half_sample_mode`, the
    densest point: the still background's peak) and 1.4826 x the median distance to it
    of the values below it (that side of the peak holds still values only, however much
    of the plot moves); :func:`_robust_sigma` when fewer than 16 values lie below the
    mode; (0, 0) without a sort when more than half of the (subsampled) values are
    exactly 0 (:func:`_nonneg_robust_sigma`'s still scene of integer counts).

    The plot's median and MAD (:func:`_nonneg_robust_sigma`) take the still background
    for the majority, far below the moving energies. On a short or late clip the body
    is 30-40 % of the plot, and a blurred, low-contrast or noisy body's energies lie
    just above the still ones: they pull the median up and the MAD out (1.9-3.2 times
    the still pixels' own MAD on four clips of benchmarks/sweep.py whose u_f read u_p),
    the body's z-scores fall under 5 and the indicator sees only its strongest streaks.
    Against the peak, 57-100 % of those bodies' pixels exceed 5 sigmas (0-88 % before;
    the still pixels' false alarms rise from 0-0.06 % to 0.04-1.2 %). The peak's level
    scatters by ~0.1-0.3 sigma and its sigma by ~10-17 % over 60000 values (a mode is a
    noisier estimate than a median), and the still energies are skewed (|dK| of noise,
    brighter columns noisier): their lower side is narrower than the MAD, by 1.2-1.8
    times on this package's generator. Hence only the centre band's front search uses
    it (:func:`_ridge`). `srt`, when given, is ``np.sort(_subsample(a))`` (not sorted
    again)."""
    a = _subsample(a)
    if a.size - np.count_nonzero(a) > a.size // 2:
        return 0.0, 0.0
    srt = np.sort(a) if srt is None else srt
    if np.isnan(srt[-1]):
        return _robust_sigma(a, srt)
    peak = _peak_below(srt)
    return _robust_sigma(a, srt) if peak is None else peak


def _peak_below(srt: np.ndarray) -> tuple[float, float] | None:
    """The densest peak of sorted finite values and the spread of the values below it:
    the half-sample mode (:func:`_half_sample_mode`) and 1.4826 x the median distance to
    it of the values below it; None when fewer than 16 lie below (for
    :func:`_still_level_sigma` and :func:`_background_sigma`)."""
    mode = _half_sample_mode(srt)
    j = int(np.searchsorted(srt, mode, side="left"))
    if j < 16:
        return None
    dev = mode - srt[:j][::-1]                  # ascending: the median by index
    h = j // 2
    mad = float(dev[h]) if j % 2 else 0.5 * (float(dev[h]) + float(dev[h - 1]))
    return float(mode), MAD_TO_SIGMA * mad


def _half_sample_mode(srt: np.ndarray) -> float:
    """The half-sample mode of sorted finite values (Bickel & Fruhwirth 2006): the
    shortest interval holding half of them, again and again, down to <= 3 values,
    whose mean it is. The densest point of the distribution, however small a share of
    the values its peak holds against a broad remainder."""
    x = srt
    while x.size > 3:
        h = (x.size + 1) // 2
        i = int(np.argmin(x[h - 1:] - x[:x.size - h + 1]))
        x = x[i:i + h]
    return float(np.mean(x))


def _background_sigma(a: np.ndarray) -> tuple[float, float]:
    """Level and sigma of the static background of motion statistics `a` (a plot's
    motion energies or log variances: motion only raises them): :func:`_robust_sigma`,
    unless the moving body is most of the plot. Then the median lies inside the body's
    values, and the background is the densest peak below it: its half-sample mode
    (:func:`_half_sample_mode`) and the 1.4826 x median distance to it of the values
    below it (that side of the peak holds static values only). Taken when the median
    lies more than :data:`_Z_THRESHOLD` of that sigma above the mode, i.e. when the
    median itself would count as moving against the peak (else bit for bit
    :func:`_robust_sigma`).

    A short clip, or one cut to a large avalanche, can be mostly body: its medians
    were the body's, the z-scores of the body near 0, and no front was found (u_f
    NaN on 9 clips of benchmarks/sweep.py, the independent renderer tests/altgen.py).
    Pass 1 uses it only for a second try when the first finds no front
    (:func:`_front_edge`): on the default altgen clips of every look (body ~40 % of the
    plot) it fires too, and as the first try it moved u_f by up to 0.2 % and put the
    defocused sand's front on a streak (+40 %)."""
    med, sig = _robust_sigma(a)
    srt = np.sort(_subsample(a))
    srt = srt[np.isfinite(srt)]
    if srt.size < 64:
        return med, sig
    peak = _peak_below(srt)
    if peak is None:
        return med, sig
    mode, sig_lo = peak
    if sig_lo > 0 and med - mode > _Z_THRESHOLD * sig_lo:
        return mode, sig_lo
    return med, sig


def _subsample(a: np.ndarray, n: int = 65536) -> np.ndarray:
    """An evenly strided subsample of <= ~`n` values of `a` (all of them when fewer)."""
    a = np.ravel(a)
    return a[:: a.size // n] if a.size > n else a


def _robust_sigma(a: np.ndarray, srt: np.ndarray | None = None) -> tuple[float, float]:
    """Median and 1.4826 x median absolute deviation (the Gaussian-equivalent sigma);
    from an evenly strided subsample of <= 65536 values when `a` is larger (the
    median's standard error is then < 0.5 % of sigma, far below the 5-sigma margins of
    the thresholds that use it). Equals :func:`granimg._robust.mad_sigma` exactly.
    `srt`, when given, is ``np.sort(_subsample(a))``, already made (by a caller that
    needs the same sorted values twice: :func:`_indicator`); not sorted again."""
    a = _subsample(a)
    if srt is None:
        srt = np.sort(a)                    # as _median sorts a 1-D array
    n = srt.size
    h = n // 2
    med = srt[h] if n % 2 else 0.5 * (srt[h] + srt[h - 1])
    if np.isnan(srt[-1]):                   # NaN sorts last: the general median
        return float(med), MAD_TO_SIGMA * float(_median(np.abs(a - med)))
    # the absolute deviations of the sorted values are two sorted runs (falling up to
    # the median, rising from it): their middle one(s) are picked from the two runs
    # (:func:`_kth_of_two`) instead of sorting the deviations again
    dev = np.abs(srt - med)
    j = int(np.searchsorted(srt, med, side="left"))
    below, above = dev[:j][::-1], dev[j:]
    mad = (_kth_of_two(below, above, h) if n % 2
           else 0.5 * (_kth_of_two(below, above, h) + _kth_of_two(below, above, h - 1)))
    return float(med), MAD_TO_SIGMA * float(mad)


def _kth_of_two(lo_run: np.ndarray, hi_run: np.ndarray, k: int):
    """The `k`-th smallest value (from 0) of the union of two ascending arrays, by
    bisection on how many of the k + 1 smallest come from the first (O(log n) reads):
    the value a sort of the union would put at k."""
    n1, n2 = lo_run.size, hi_run.size
    lo, hi = max(0, k + 1 - n2), min(k + 1, n1)
    while lo < hi:
        i = (lo + hi) // 2
        # the first run's next value below the second's last taken: take more of it
        if lo_run[i] < hi_run[k - i]:
            lo = i + 1
        else:
            hi = i
    i, j = lo, k + 1 - lo
    if i == 0:
        return hi_run[j - 1]
    if j == 0:
        return lo_run[i - 1]
    return max(lo_run[i - 1], hi_run[j - 1])


def _box(a: np.ndarray, size_t: int, size_x: int) -> np.ndarray:
    """Mean over a centred box of `size_t` rows x `size_x` columns of a 2-D float array,
    the edges extended by their nearest values: ``scipy.ndimage.uniform_filter(a,
    (size_t, size_x), mode="nearest")`` to round-off, by OpenCV's running sums (~15x
    faster here). Same float type as `a`."""
    import cv2

    a = np.ascontiguousarray(a)
    return cv2.boxFilter(a, -1, (max(1, int(size_x)), max(1, int(size_t))),
                         borderType=cv2.BORDER_REPLICATE)


def _rng(rng: int | np.random.Generator | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _attrs(units: str, long_name: str) -> dict[str, str]:
    return {"units": units, "long_name": long_name}


# ----------------------------------------------------------------------------- kymograph
def kymograph(frames: xr.DataArray, *, y: float, band: float | None = None) -> xr.DataArray:
    """Space-time plot along a centreline: the mean intensity of a band of rows.

    Parameters
    ----------
    frames : DataArray, dims ("t", "y", "x")
        Calibrated footage (``x`` [m] down-slope, ``y`` [m] across, ``t`` [s]); numpy or
        dask-backed. Dask frames are reduced chunk by chunk: only one chunk of frames is
        in memory at a time.
    y : float
        Cross-slope position of the centreline [m].
    band : float, optional
        Full width [m] of the band averaged across ``y``; by default 5 pixels. At least one
        row (the nearest) is always used.

    Returns
    -------
    DataArray, dims ("t", "x")
        Mean intensity [counts] (float32), coords ``t`` [s], ``x`` [m]; attrs
        ``centreline_y`` [m], ``band`` [m], ``m_per_px``, ``fps``.

    Raises
    ------
    MeasurementError
        Frames not calibrated, or `y` outside the frame.

    Examples
    --------
    >>> kymo = kymograph(frames, y=0.03)       # doctest: +SKIP
    >>> kymo.dims
    ('t', 'x')
    """
    _check_frames(frames)
    return _kymographs(frames, [y], band=band)[0]


def _band_rows(frames: xr.DataArray, y: float, band: float | None) -> tuple[np.ndarray, float]:
    yc = np.asarray(frames["y"].values, dtype=float)
    dy = abs(float(yc[1] - yc[0])) if yc.size > 1 else float(frames.attrs.get("m_per_px", 1.0))
    if band is None:
        band = 5 * dy
    if not (np.isfinite(band) and band > 0):
        raise MeasurementError(f"band = {band!r} must be a width > 0 [m]")
    lo, hi = float(yc.min()) - 0.5 * dy, float(yc.max()) + 0.5 * dy
    if not (np.isfinite(y) and lo <= y <= hi):
        raise MeasurementError(
            f"centreline y = {y!r} m is outside the frame ({lo:.4g} to {hi:.4g} m)"
        )
    rows = np.flatnonzero(np.abs(yc - y) <= 0.5 * band + 1e-9 * dy)
    if rows.size == 0:
        rows = np.array([int(np.argmin(np.abs(yc - y)))])
    return rows, float(band)


def _kymographs(frames: xr.DataArray, ys: list[float], *, band: float | list | None,
                slabs: bool = False, windows: list[tuple[int, int]] | None = None):
    """Several band means in one streaming pass (a chunk is read once for all bands).

    With `slabs`, also the band's rows themselves, (t, y, x) in the frames' dtype. With
    `windows`, only frames [i0, i1) of each band are read (an avalanche's own time), so
    memory follows the avalanches' durations, not the video's length."""
    import dask
    import dask.array as da

    bands = band if isinstance(band, (list, tuple)) else [band] * len(ys)
    picks = [_band_rows(frames, float(y), bw) for y, bw in zip(ys, bands)]
    spans = windows or [(0, frames.sizes["t"])] * len(ys)
    data = frames.data
    lazy = isinstance(data, da.Array)
    subs = [data[i0:i1, rows[0]:rows[-1] + 1, :] for (rows, _), (i0, i1) in zip(picks, spans)]
    t_all = frames["t"].values
    if lazy and not slabs:
        means = list(dask.compute(*[sub.astype(np.float32).mean(axis=1, dtype=np.float32)
                                    for sub in subs]))
    else:
        if lazy:
            subs = list(dask.compute(*subs))
        # the mean of the rows read (in float32, as dask's per-chunk mean gives it)
        means = [_rows_mean(sub) for sub in subs]
    kymos, rows_out = [], []
    for (rows, width), y, m, sub, (i0, i1) in zip(picks, ys, means, subs, spans):
        k = xr.DataArray(
            np.asarray(m, dtype=np.float32),
            dims=("t", "x"),
            coords={"t": t_all[i0:i1], "x": frames["x"].values},
            attrs={
                **_attrs(str(frames.attrs.get("units", "counts")), "band-mean intensity"),
                "centreline_y": float(y),
                "band": width,
                "n_rows": int(rows.size),
                "m_per_px": float(frames.attrs.get("m_per_px", np.nan)),
                "fps": float(frames.attrs.get("fps", np.nan)),
            },
        )
        k["t"].attrs.update(_attrs("s", "time"))
        k["x"].attrs.update(_attrs("m", "down-slope distance"))
        kymos.append(k)
        if slabs:
            rows_out.append(xr.DataArray(
                np.asarray(sub), dims=("t", "y", "x"),
                coords={"t": t_all[i0:i1], "y": frames["y"].values[rows[0]:rows[-1] + 1],
                        "x": frames["x"].values},
            ))
    return (kymos, rows_out) if slabs else kymos


# ----------------------------------------------------------------------------- motion
def _rows_mean(sub: np.ndarray) -> np.ndarray:
    """Mean over the rows (axis 1) of a band (t, y, x) in float32: the float32 sum of
    the rows divided by their number. Integer counts whose float32 partial sums are all
    exact integers (rows x the dtype's largest magnitude < 2^24: any number of uint8
    rows, up to 256 of uint16) are summed as int32 instead, ~2.5x faster than casting
    every value to float32, to the same sums."""
    n = sub.shape[1]
    if np.issubdtype(sub.dtype, np.integer):
        info = np.iinfo(sub.dtype)
        if n * max(abs(int(info.min)), int(info.max)) < 2 ** 24:
            return np.divide(np.sum(sub, axis=1, dtype=np.int32), n, dtype=np.float32)
    return np.divide(np.sum(sub, axis=1, dtype=np.float32), n, dtype=np.float32)


def _ref_row(k: np.ndarray) -> np.ndarray:
    """Temporal-median row (the static scene) from <= 256 evenly spaced frames."""
    return _median(k[:: max(1, k.shape[0] // 256)], axis=0)


def _shorth(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """Location of the densest half of the values along `axis`: the median of the
    shortest interval holding n // 2 + 1 of the n values (the "shorth", Andrews et al.
    1972). Like the median it is robust to up to half of the values being outliers; unlike
    the median it stays on the largest cluster of equal values (up to noise) when the
    others are spread on one side of it or around it, even if that cluster holds fewer
    than half of them; of several shortest intervals, the middle one. NaN where the
    values along `axis` hold a NaN."""
    s = np.sort(np.moveaxis(np.asarray(a, dtype=float), axis, -1), axis=-1)
    n = s.shape[-1]
    h = n // 2 + 1
    width = s[..., h - 1:] - s[..., : n - h + 1]
    # of several shortest intervals the middle one (evenly spread values: the median)
    c = np.cumsum(width == width.min(axis=-1, keepdims=True), axis=-1)
    i0 = np.argmax(c >= (c[..., -1:] + 1) // 2, axis=-1)[..., None]
    lo = np.take_along_axis(s, i0 + (h - 1) // 2, axis=-1)[..., 0]
    hi = np.take_along_axis(s, i0 + h // 2, axis=-1)[..., 0]
    out = 0.5 * (lo + hi)
    return np.where(np.isnan(s[..., -1]), np.nan, out)


def _gain(k: np.ndarray) -> np.ndarray:
    """Global gain of each frame (flicker): the ratio of its row to the temporal-median
    row (:func:`_ref_row`) at the densest half of the row's ratios (:func:`_shorth`).

    A passing avalanche redeposits the bed: a column's static value before the front and
    after the tail differ, and its temporal median is one of them. Early in a passage the
    columns whose median is the later state, together with the moving material, can be
    more than half of a row; their ratios are spread (texture over other texture, a
    brighter body), and the median of the row's ratios was pulled off the ratio of the
    columns that match their reference (by 1.6 % on a clean sand passage without any
    flicker, a spurious change of the whole static field for :func:`_change_z`). The
    matching columns are the densest cluster of ratios, on which the shorth stays. With
    the whole row static it agrees with the median to the noise, scattering about twice as
    much (0.12 % against 0.05 % rms at 1 % pixel noise: a tenth of a pixel's). The
    columns' reference stays their median: the shorth of a column's history under flicker
    would lie at one end of the flicker's U-shaped distribution of values."""
    ref = _ref_row(k)
    ref = np.where(np.abs(ref) > 1e-12, ref, 1e-12)
    gain = _shorth(k / ref, axis=1)
    return np.where(np.isfinite(gain) & (np.abs(gain) > 1e-12), gain, 1.0)


def _deflicker(k: np.ndarray) -> np.ndarray:
    """The plot with each frame divided by its gain (:func:`_gain`)."""
    return k / _gain(k)[:, None]


def _jitter(k: np.ndarray) -> np.ndarray:
    """Whole-scene down-slope shift of each frame [px], (nt,): camera shake.

    Each row is compared with the temporal-median row R (the static scene, the majority
    of a plot) by iterated least squares on k(t, x + d) - R(x) ~ (d - shift) R'(x), over
    the pixels that agree with R to 3 robust sigmas (moving material is left out). Zero
    when the first estimate's rms is below 0.02 px or 3 standard errors of a frame's
    shift (no shake to correct; resampling would only add the estimate's noise)."""
    nt = k.shape[0]
    ref = _ref_row(k)
    dref = np.gradient(ref)
    d = np.zeros(nt)
    for it in range(3):
        kc = k if it == 0 else _shift_rows(k, d, order=1)
        r = kc - ref[None, :]
        _, sig = _robust_sigma(r)
        w = (np.abs(r) <= 3.0 * max(sig, 1e-12)).astype(float)
        w[:, :2] = w[:, -2:] = 0.0
        den = w @ (dref * dref)                    # per frame: sums over x (matrix-vector)
        w *= r
        step = np.where(den > 0, (w @ dref) / np.maximum(den, 1e-300), 0.0)
        d = d - np.clip(step, -2.0, 2.0)
        # standard error of each frame's shift from the residual noise [px]
        se = float(_median(max(sig, 1e-12) / np.sqrt(np.maximum(den, 1e-300))))
        if it == 0 and np.sqrt(np.mean((d - _median(d)) ** 2)) < max(0.02, 3.0 * se):
            return np.zeros(nt)  # no shake above the estimate's own noise (see _steady)
    return d - _median(d)


def _shift_rows(a: np.ndarray, d: np.ndarray, *, order: int = 3,
                phase: np.ndarray | None = None) -> np.ndarray:
    """a(t, ..., x + d(t)) along the last axis: linear interpolation (order 1, for the
    iterations of :func:`_jitter`) or an exact Fourier shift of the mean-removed rows
    (order 3; the few pixels at either end wrap round and are never used), by the
    factors `phase` (:func:`_shift_phase`) when they are given."""
    nx = a.shape[-1]
    shape = (a.shape[0],) + (1,) * (a.ndim - 1)
    if order == 1:
        x = np.arange(nx, dtype=float)
        xx = np.clip(x + d.reshape(shape), 0, nx - 1)
        i0 = np.minimum(np.floor(xx).astype(int), nx - 2)
        f = xx - i0
        return (np.take_along_axis(a, i0, axis=-1) * (1 - f)
                + np.take_along_axis(a, i0 + 1, axis=-1) * f)
    mean = a.mean(axis=-1, keepdims=True)
    spec = np.fft.rfft(a - mean, axis=-1)
    if phase is None:
        phase = _shift_phase(d, nx)
    spec *= phase.reshape(shape[:-1] + phase.shape[-1:]) if a.ndim > 2 else phase
    return np.fft.irfft(spec, n=nx, axis=-1) + mean


def _shift_phase(d: np.ndarray, nx: int) -> np.ndarray:
    """Fourier factors (nt, nx // 2 + 1) of the shifts `d` [px] of :func:`_shift_rows`."""
    return np.exp(2j * np.pi * np.fft.rfftfreq(nx) * d[:, None])


class _Rows(NamedTuple):
    """The band's rows as read, (nt, n_rows, nx) in any dtype, with the per-frame gain
    (nt,) and shake shift [px] (nt,) or None of their plot (:func:`_steady`). A steady
    row is made when it is needed (:func:`_steady_row`, or a few neighbouring ones at a
    time, :func:`_steady_rows`): the band is never held as floats, only up to
    :data:`_ROW_CHUNK` rows of it at a time."""

    raw: np.ndarray
    gain: np.ndarray
    shift: np.ndarray | None
    phase: np.ndarray | None = None     # Fourier factors of `shift` (:func:`_shift_phase`)


def _steady(k: np.ndarray):
    """Flicker and camera shake removed from a plot (nt, nx): the gain of :func:`_gain`,
    then the shift of :func:`_jitter` when its rms exceeds 0.02 px (below, resampling
    would blur more than it corrects). Returns the steady plot, the gain (nt,) and the
    shift (nt,) [px] or None (not applied)."""
    gain = _gain(k)
    k = k / gain[:, None]
    d = _jitter(k)
    if np.sqrt(np.mean(d * d)) > 0.02:
        return _shift_rows(k, d), gain, d
    return k, gain, None


def _steady_band(raw: np.ndarray, gain: np.ndarray, shift: np.ndarray | None) -> _Rows:
    """:class:`_Rows` of the band's rows `raw` (nt, n_rows, nx) with their plot's gain and
    shift (:func:`_steady`); the shift's Fourier factors computed once for all rows."""
    phase = None if shift is None else _shift_phase(shift, raw.shape[-1])
    return _Rows(raw, gain, shift, phase)


def _steady_row(rows: _Rows, r: int, t: slice = slice(None)) -> np.ndarray:
    """Row `r` of the band over frames `t`, deflickered and shake-corrected with its
    plot's gain and shift (:func:`_steady`): (nt, nx) float32, contiguous."""
    raw = rows.raw[t, r, :]
    out = np.empty(raw.shape, dtype=np.float32)
    np.divide(raw, rows.gain[t, None].astype(np.float32), out=out)
    if rows.shift is not None:
        phase = None if rows.phase is None else rows.phase[t]
        out = _shift_rows(out, rows.shift[t], phase=phase).astype(np.float32, copy=False)
    return out


_ROW_CHUNK = 4
"""Band rows made steady together (:func:`_steady_rows`): a frame of a single row is a
run of nx values in the band as read, of 4 rows a run 4x as long, which halves the
time of the conversion (a run of 16 no longer stays in the cache)."""


def _steady_rows(rows: _Rows, r0: int, r1: int) -> np.ndarray:
    """Rows r0 to r1 - 1 of the band, steady (each one :func:`_steady_row`'s, bit for
    bit: the same float32 division, then the same shift of each row on its own):
    (r1 - r0, nt, nx) float32, each row contiguous."""
    raw = rows.raw[:, r0:r1, :]
    out = np.empty((raw.shape[1], raw.shape[0], raw.shape[2]), dtype=np.float32)
    gain = rows.gain.astype(np.float32)[None, :, None]
    if np.result_type(raw.dtype, np.float32) == np.float32:
        # the division's own loop is float32 (counts of <= 16 bits, float32 frames): the
        # values cast first, then divided in place, are its very values, without its
        # buffered casts of the transposed rows
        out[...] = raw.transpose(1, 0, 2)
        np.divide(out, gain, out=out)
    else:
        np.divide(raw.transpose(1, 0, 2), gain, out=out)
    if rows.shift is not None:
        for j in range(out.shape[0]):
            out[j] = _shift_rows(out[j], rows.shift, phase=rows.phase)
    return out


def _streak_rows(n_rows: int) -> np.ndarray:
    """The band rows whose streaks are measured: all of them up to 6, else 6 spread over
    the band (neighbouring rows share grains of 2-6 px)."""
    if n_rows <= 6:
        return np.arange(n_rows)
    return np.unique(np.linspace(0, n_rows - 1, 6).round().astype(int))


def _slab_array(slab: xr.DataArray | None, kymo: xr.DataArray, name: str):
    """The band's rows as (nt, n_rows, nx), in their own dtype (checked against the plot)."""
    if slab is None:
        return None
    if not isinstance(slab, xr.DataArray) or tuple(slab.dims) != ("t", "y", "x"):
        raise MeasurementError(f"{name}: slab must be a DataArray with dims ('t', 'y', 'x')")
    if slab.sizes["t"] != kymo.sizes["t"] or slab.sizes["x"] != kymo.sizes["x"]:
        raise MeasurementError(
            f"{name}: slab is {slab.sizes['t']} x {slab.sizes['x']} (t x x), the plot "
            f"{kymo.sizes['t']} x {kymo.sizes['x']}; they must match"
        )
    return np.asarray(slab.values)


def _cumsums(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative sums of k and k^2 along t, (nt + 1, nx), starting from a row of 0."""
    c1 = np.zeros((k.shape[0] + 1, k.shape[1]))
    c2 = np.zeros_like(c1)
    np.cumsum(k, axis=0, out=c1[1:])
    np.cumsum(k * k, axis=0, out=c2[1:])
    return c1, c2


def _windowed_var(k: np.ndarray, w: int, cums: tuple | None = None) -> np.ndarray:
    """Variance over a centred window of `w` frames (cumulative sums, :func:`_cumsums`,
    computed when not given); NaN within w/2 of either end, where the window would not
    be centred."""
    nt = k.shape[0]
    out = np.full(k.shape, np.nan)
    if nt < w:
        return out
    c1, c2 = _cumsums(k) if cums is None else cums
    m1 = (c1[w:] - c1[:-w]) / w
    m2 = (c2[w:] - c2[:-w]) / w
    out[w // 2: w // 2 + m1.shape[0]] = np.maximum(m2 - m1 * m1, 0.0)
    return out


def _motion_z(k: np.ndarray, w: int, cums: tuple | None = None, *,
              background: bool = False) -> np.ndarray:
    """Robust z-score of motion, (nt, nx): the log temporal variance over `w` frames,
    smoothed over w/2 frames and 9 pixels, against the median and 1.4826 MAD of the whole plot
    (the static background is the majority of a space-time plot; with `background`,
    against :func:`_background_sigma`'s level and sigma). -inf where undefined."""
    v = _windowed_var(k, w, cums)
    ok = np.isfinite(v)
    v = np.where(ok, v, 0.0)
    v = _box(v, max(1, w // 2), 9)
    ok = ndimage.minimum_filter1d(ok, max(1, w // 2), axis=0, mode="nearest")
    lv = np.log(v + 1e-12 * (1.0 + float(np.max(v))))
    if not ok.any():
        return np.full(k.shape, -np.inf)
    med, sig = (_background_sigma if background else _robust_sigma)(lv[ok])
    if not sig > 0:
        return np.full(k.shape, -np.inf)
    return np.where(ok, (lv - med) / sig, -np.inf)


def _change_z(k: np.ndarray, *, background: bool = False) -> np.ndarray:
    """Robust z-score of change, (nt, nx): the largest over lags L = 1, 2, 4, ... (up to a
    quarter of the frames) of |K(t + L) - K(t)|, smoothed over max(2, L) frames and 5
    pixels, against its median and 1.4826 MAD over the whole plot (the static background
    is the majority; with `background`, against :func:`_background_sigma`'s level and
    sigma), at the pair's middle frame; -inf where no pair reaches.

    A complement of the temporal variance (:func:`_motion_z`): a residual camera shake of
    a few hundredths of a pixel spreads the log variance of the static texture by its
    gradients (steep edges vary more), which can hide a moving body whose texture is as
    bright as the static one; the change between two frames is a difference of intensities,
    the shake's part of it small and of narrow spread beside the texture moving by a grain.
    """
    nt = k.shape[0]
    z = np.full(k.shape, -np.inf)
    lag = 1
    while lag <= max(1, nt // 4):
        m = _box(np.abs(k[lag:] - k[:-lag]), max(2, lag), 5)
        # statistics from <= 16384 values: their standard errors (~1 % of sigma) are far
        # below the 5-sigma margin, at a tenth of the cost of the default subsample
        med, sig = (_background_sigma if background else _robust_sigma)(_subsample(m, 16384))
        if sig > 0:
            m -= med
            m /= sig
            inner = z[lag // 2: lag // 2 + m.shape[0]]
            np.maximum(inner, m, out=inner)
        lag *= 2
    return z


def _bin(k: np.ndarray, ft: int, fx: int) -> np.ndarray:
    """Means of ft x fx blocks (the incomplete ones at the ends left out): the sums
    along each row of fx columns, then over ft frames, each left to right, divided by
    ft fx (as numpy's sums over the reshaped axes add them; below 8 columns numpy's sum
    along a row is not pairwise). Summed as fx + ft strided additions instead, ~5x
    faster than numpy's reductions over such short axes."""
    nt, nx = (k.shape[0] // ft) * ft, (k.shape[1] // fx) * fx
    k = k[:nt, :nx]
    if fx >= 8:                                    # numpy's pairwise sum along a row
        a = k.reshape(nt, nx // fx, fx).sum(axis=2)
    else:
        a = k[:, 0::fx].copy()
        for j in range(1, fx):
            a += k[:, j::fx]
    out = a[0::ft].copy()
    for i in range(1, ft):
        out += a[i::ft]
    return out / (ft * fx)


def _front_edge(k: np.ndarray, band_rows: _Rows | None = None,
                front_rows: _Rows | Callable[[Callable], tuple | None] | None = None, *,
                lag_px: float = _LAG_PX, median_level: bool = False):
    """Front points of a deflickered plot, in two passes.

    Pass 1, on the plot binned 4 x 2, thresholds the motion z-score (the largest of the
    temporal variance's over all window lengths, :func:`_motion_z`, and of the frame
    difference's over all lags, :func:`_change_z`) and gives the moving region, its
    length and a rough front line.
    Pass 2 (:func:`_ridge`) finds the front as the ridge of the down-slope decrease of
    the motion energy near that line.

    Returns rows [frames], sub-pixel x [px], the ridge image (nt, nx) masked to the band
    around the front (None when none), the moving region's median length [px] and the
    indicator's means about the edge's line with the band rows' verdict, and the pooled
    sub-bands (:class:`_SubBands`; None when none were pooled) (:func:`_ridge`); empty
    arrays when no avalanche is found; pass 1's rough slope [px/frame] (NaN when
    there is none), from which pass 2's indicator lag follows; and whether pass 1 took
    the background's own peak (:func:`_background_sigma`) to find it.
    """
    k = k - k.mean()
    empty = np.array([], float), np.array([], float), None, math.nan, math.nan, None
    first = None
    # pass 1's statistics take the static background for the plot's majority; when no
    # front is found so, once more against the background's own peak, which differs
    # only when the moving body is most of the plot (a short clip, a large avalanche:
    # :func:`_background_sigma`)
    for background in (False, True):
        tr1, xr1, length = _rough_edge(k, background=background)
        if tr1.size == 0:
            continue
        a1, b1, _ = _robust_line(tr1, xr1)
        if not abs(b1) > 1e-6:
            continue
        out = (*_ridge(k, a1, b1, length, band_rows, front_rows, lag_px=lag_px,
                       median_level=median_level), b1, background)
        if out[0].size:
            return out
        first = out if first is None else first
    return (*empty, math.nan, False) if first is None else first


def _rough_edge(k: np.ndarray, *, background: bool = False
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """Pass 1 of :func:`_front_edge` on a plot `k` (nt, nx): the leading edge of the
    largest region whose motion z-score (temporal variance over several windows, frame
    differences over several lags) exceeds 5 sigmas, on the plot binned 4 x 2. Returns
    rows [frames], x [px] and the region's median length [px]; empty arrays (and NaN)
    when no avalanche is found. `k` has its mean subtracted already. With `background`
    the z-scores are against the static background's peak when the body is most of the
    plot (:func:`_background_sigma`)."""
    nt, nx = k.shape
    ft, fx = (4, 2) if nt >= 256 and nx >= 64 else (1, 1)
    kc = _bin(k, ft, fx)
    z = np.full(kc.shape, -np.inf)
    cums = _cumsums(kc)                      # shared by the window lengths
    for w in _VAR_WINDOWS:
        wc = max(2, w // ft)
        if wc > max(2, kc.shape[0] // 4):
            break
        np.maximum(z, _motion_z(kc, wc, cums, background=background), out=z)
    np.maximum(z, _change_z(kc, background=background), out=z)
    rows, xp, length = _front_points(z, _Z_THRESHOLD)
    if rows.size == 0:
        return np.array([], float), np.array([], float), math.nan
    return rows * float(ft) + 0.5 * (ft - 1), xp * fx + 0.5 * (fx - 1), length * fx


_BLOCK_VALUES = 65536
"""Values per block of frames in which :func:`_indicator` adds a row's indicator to the
band's sum (its steps over a block stay in the cache: 256 kB of float32)."""


def _indicator(k: np.ndarray, lag: int, pairs: slice = slice(None),
               add_to: np.ndarray | None = None, still_peak: bool = False,
               add_plot: np.ndarray | None = None) -> np.ndarray:
    """Motion indicator in [0, 1], (n_pairs, nx) float32, row t for the frame pair
    (t, t + L) (of the pairs `pairs`; all nt - L by default); with `add_to` (n_pairs,
    nx) float64, added to that instead (the same values, block by block of
    :data:`_BLOCK_VALUES`, without making the whole float32 array): the motion energy
    |K(t + L) - K(t)|, smoothed over L frames and 5 px, as a robust z-score against its
    median and 1.4826 MAD over the whole plot (the static background is the majority),
    or with `still_peak` against the still background's own peak and the spread below
    it (:func:`_still_level_sigma`, which the moving body does not reach however much
    of the plot it is), saturated between 5 and 10 sigmas (:func:`_saturate`), and
    capped by the energy over a quarter of its median where the z-score exceeds 10 (see
    the comment in the code). With `still_peak` and `add_plot` (as `add_to`), the
    indicator against the plot's median and MAD is added to `add_plot` as well (the
    energies are computed once).
    A change from each column's earlier static state was tried and left out: grains
    thrown ahead of a sand front land and stay changed. Intensities need no more than
    float32 (counts of <= 16 bits, deflickered).
    """
    import cv2

    k = np.ascontiguousarray(k, dtype=np.float32)
    m = _box(cv2.absdiff(k[lag:], k[:-lag]), max(3, lag), 5)
    # the box's running sums may leave -1e-7 where all is still: 0 for the statistics
    # (below, a negative m only ever gives an indicator of 0, as 0 does)
    sub = np.maximum(_subsample(m), 0.0)
    srt = None
    if still_peak and add_plot is not None and sub.size - np.count_nonzero(sub) <= sub.size // 2:
        srt = np.sort(sub)          # both statistics' sorted values, sorted once
    stats = _still_level_sigma if still_peak else _nonneg_robust_sigma
    k_range = functools.cache(lambda: float(k.max()) - float(k.min()))  # once, if asked
    sets = [_indicator_scale(m, k, stats(sub, srt), k_range)]
    outs = [add_to]
    if still_peak and add_plot is not None:
        sets.append(_indicator_scale(m, k, _nonneg_robust_sigma(sub, srt), k_range))
        outs.append(add_plot)
    m = m[pairs]
    if add_to is None:
        off, scale, cap = sets[0]
        return _saturated(m, off, scale, cap, np.empty(m.shape, np.float32))
    step = max(1, _BLOCK_VALUES // max(1, m.shape[1]))
    buf = np.empty((min(step, m.shape[0]),) + m.shape[1:], np.float32)
    for b0 in range(0, m.shape[0], step):
        b1 = min(m.shape[0], b0 + step)
        for (off, scale, cap), out in zip(sets, outs):
            out[b0:b1] += _saturated(m[b0:b1], off, scale, cap, buf[:b1 - b0])
    return add_to


def _indicator_scale(m: np.ndarray, k: np.ndarray, stats: tuple[float, float],
                     k_range: Callable[[], float] | None = None):
    """(off, scale, cap) of :func:`_saturated` for the energies `m` of the plot `k`
    (float32) against the noise level and sigma `stats` (:func:`_indicator`).
    `k_range`, when given, returns k's max - min (cached by the caller, for a second
    call on the same `k`)."""
    med, sig = stats
    # at least 1e-3 x the texture's sigma (a noise-free plot): that sigma is at most
    # 1.4826 x the range of K, so it is only needed when sig is below 1e-3 of that. When
    # sig is 0 the range need not be computed: a (finite) plot of range 0 has a texture
    # sigma of 0 too, and max(0, 0) leaves sig at 0 as skipping the test would
    if k_range is None:
        def k_range() -> float:
            return float(k.max()) - float(k.min())
    if sig == 0.0 or sig < 1e-3 * MAD_TO_SIGMA * k_range():
        sig = max(sig, 1e-3 * _robust_sigma(k)[1])
    sig = max(sig, 1e-12)
    # ... and relative to how much the texture changes where it surely moves (z > 10):
    # a quarter of that level counts as moving, so that grains barely creeping ahead of
    # a front (the acceleration zone of beads), which start one by one, do not set the
    # edge while the noise-free z-score would already call them certain
    strong = m[m > med + 2 * _Z_THRESHOLD * sig]
    cap = (np.float32(1.0 / (0.25 * float(_median_select(strong)))) if strong.size > 16
           else None)
    return (np.float32(med + _Z_THRESHOLD * sig), np.float32(1.0 / (_Z_THRESHOLD * sig)),
            cap)


def _saturated(m: np.ndarray, off: np.float32, scale: np.float32, cap: np.float32 | None,
               out: np.ndarray) -> np.ndarray:
    """The indicator of motion energies `m` (:func:`_indicator`) into `out` (float32, of
    m's shape): ``_saturate((m - med) / sig)`` as (m - off) x scale (off = med + 5 sig,
    scale = 1 / (5 sig): (z - 5) / 5), capped by m x `cap` (when not None), clipped to
    [0, 1]. Every step in float32, in this order."""
    np.subtract(m, off, out=out)
    out *= scale
    if cap is not None:
        # min(clip(y, 0, 1), m / c) = clip(min(y, m / c), 0, 1) as m / c >= 0
        np.minimum(out, m * cap, out=out)
    np.clip(out, 0.0, 1.0, out=out)
    return out


def _indicator_mean(k: np.ndarray, lag: int, rows: _Rows | None,
                    frames: slice = slice(None), still_peak: bool = False):
    """The indicator (:func:`_indicator`) of the plot, or the mean of those of the
    band's rows (made steady :data:`_ROW_CHUNK` at a time), (nt, nx) float64; frame pair (t, t + L) at frame
    t + L // 2 (its middle), 0 in the L frames at the ends without a pair. Only the
    frames `frames` are filled (0 elsewhere); the noise statistics are the whole plot's.
    With `still_peak`, (the indicator against the still background's peak, the one
    against the plot's statistics) (:func:`_indicator`)."""
    nt, nx = k.shape
    f0, f1, _ = frames.indices(nt)
    p0, p1 = max(0, f0 - lag // 2), max(0, min(nt - lag, f1 - lag // 2))
    ind = np.zeros((nt, nx))
    plot = np.zeros((nt, nx)) if still_peak else None
    if p1 > p0:
        inner = ind[p0 + lag // 2: p1 + lag // 2]
        inner_plot = None if plot is None else plot[p0 + lag // 2: p1 + lag // 2]
        if rows is None:
            _indicator(k, lag, slice(p0, p1), add_to=inner, still_peak=still_peak,
                       add_plot=inner_plot)
        else:
            n = rows.raw.shape[1]
            for r0 in range(0, n, _ROW_CHUNK):          # the rows' sum in their order
                for row in _steady_rows(rows, r0, min(n, r0 + _ROW_CHUNK)):
                    _indicator(row, lag, slice(p0, p1), add_to=inner,
                               still_peak=still_peak, add_plot=inner_plot)
            ind /= n
            if plot is not None:
                plot /= n
    return (ind, plot) if still_peak else ind


def _saturate(z: np.ndarray) -> np.ndarray:
    """Indicator of a robust z-score: 0 below 5 sigmas (noise), 1 above 10 (certain)."""
    return np.clip((z - _Z_THRESHOLD) / _Z_THRESHOLD, 0.0, 1.0)


def _ridge(k: np.ndarray, a1: float, b1: float, length: float, band_rows: _Rows | None = None,
           front_rows: _Rows | Callable[[Callable], tuple | None] | None = None, *,
           lag_px: float = _LAG_PX, median_level: bool = False):
    """Pass 2: the front as the ridge of the down-slope drop of a motion indicator.

    The indicator (:func:`_indicator`) is computed on the plot, or on every row of the
    band (`band_rows`, :class:`_Rows`) and averaged: then it is the fraction of the band
    that moves, which grains thrown ahead of the front barely raise. Smoothed over L
    frames and 3 px, its drop down-slope, G = max(0, -dI/dx), is the ridge image. In a
    band of half the avalanche's length around the rough line (a1, b1), each frame's
    sub-pixel maximum of G is a front point.

    Returns (rows, x [px], G masked to the band, length [px], (the means of the
    indicator just ahead of and behind the edge's line (:func:`_strip_means`), and
    whether the band's rows passed the tests of :func:`_front_kernel`), the sub-bands
    pooled (:class:`_SubBands`: their slopes [px/frame] (:func:`_pooled_edges`) and,
    when their edges are points, their inverse-variance slope (:func:`_weighted_slope`),
    else NaN; None when none were)).
    """
    nt, nx = k.shape
    empty = np.array([], float), np.array([], float), None, math.nan, math.nan, None
    lag = _lag_frames(lag_px, b1)                 # frames over which the front moves lag_px
    if nt <= 4 * lag + 16:
        return empty
    tt = np.arange(nt, dtype=float)
    half = max(12.0, 0.5 * length)
    # the rough line is the leading edge of all that moves, seen through windows up to
    # 256 frames long: ahead of the dense front by the windows' look-ahead and the cloud
    # of thrown grains, by up to ~half the avalanche's length; the band reaches a whole
    # length behind it (half ahead)
    band = _strip_mask(a1 + b1 * tt, 1.0 if b1 > 0 else -1.0, -2.0 * half, half, nx)
    edge = _pair_margin(lag)                               # edges of the lag pairs
    band[:edge] = False
    band[nt - edge:] = False
    on = np.flatnonzero(band.any(axis=1))
    if on.size == 0:
        return empty
    # the indicator is only ever read in the band: its frames, and the box's half-size
    # beyond them (filled there, its values in the band are those of the whole plot)
    box_t = max(3, lag)
    fill = slice(max(0, on[0] - box_t), min(nt, on[-1] + box_t + 1))
    # against the still background's own peak (:func:`_still_level_sigma`): on a short
    # or late clip the body is a third of the plot, and the plot's median and MAD would
    # hide a faint body but for its strongest streaks, whose edge is then the front's.
    # The sub-bands, searched about this edge's line, keep the plot's statistics
    ind, ind_plot = _indicator_mean(k, lag, band_rows, fill, still_peak=True)
    ind, ind_plot = _box(ind, box_t, 3), _box(ind_plot, box_t, 3)
    sgn = 1.0 if b1 > 0 else -1.0
    # frames after the front has left the view hold no front, only the body's streaks:
    # no edge points there
    seen = _front_in_view(ind, band, a1 + b1 * tt, sgn, length)[:, None]
    # the dense edge, twice: in the wide band around the rough line (the body's level
    # from behind that line), then in a narrow band around the line fitted to the first
    # edge points. The edge is where the indicator last stays >= 85 % of the body's
    # level for 6 px running, scanning down-slope: grains thrown ahead of a sand front
    # make a sparse, fluctuating cloud below that level, streak edges inside the body
    # are behind it. The body's level is its median, unless a higher statistic of the
    # body gives a clearly straighter edge (:func:`_straightest_level`): a body whose
    # moving texture is faint behind a dense leading edge (a low median) would otherwise
    # put the edge in the cloud of thrown grains ahead of it
    a, b = a1, b1
    region = band
    stat = None
    for _ in range(2):
        body = region & _strip_mask(a + b * tt, sgn, -max(30.0, 0.5 * length), -5, nx)
        if body.sum() < 16:
            return empty
        if stat is None:
            stat, level, (rows, xp) = _straightest_level(ind, region & seen, body, sgn,
                                                         median_only=median_level)
        else:
            level = 0.85 * _body_levels(ind, body)[stat]
            rows, xp = _dense_edge(ind, region & seen, level, sgn)
        if rows.size < 16:
            return empty
        a, b, _ = _robust_line(rows.astype(float), xp)
        half_w = max(12.0, 0.25 * length)            # |xi| <= half_w
        region = band.any(axis=1)[:, None] & _strip_mask(a + b * tt, sgn, -half_w, half_w, nx)
    if np.ptp(xp) < max(16.0, 0.05 * nx) and np.ptp(xp) < 0.5 * abs(b) * nt:
        return empty
    if not abs(b) * (rows.max() - rows.min()) >= 2.0:
        return empty        # an edge that moves < 2 px while it is seen is no front
    rows = rows.astype(float)
    # the verdicts on the line (_rows_line_ok, _front_kernel) from the indicator against
    # the plot's statistics, on which their thresholds were measured
    ahead, behind = _strip_means(ind_plot, a, b, length, edge)
    # the rows' edge is taken for the front unless it looks like a streak inside the
    # body or the rows do not see the body move (see _front_kernel); only then are the
    # sub-bands, whose rows see no more than the band's, pooled. Where the plot's
    # statistics see no motion behind the line (:func:`_blind`), both verdicts' strips
    # are against the still background's peak
    rows_ok = band_rows is None
    if not rows_ok:
        plot_strips, blind = _seeing_strips(k, a, b, length, lag_px=lag_px)
        rows_strips = _strip_means(ind, a, b, length, edge) if blind else (ahead, behind)
        rows_ok = _rows_line_ok(rows_strips, plot_strips)
    strips = (ahead, behind, rows_ok)
    need = (0 if front_rows is None or not rows_ok
            else min(_sub_bands_needed(rows, xp, b, lag_px=lag_px), _MAX_GROUPS))
    if need:
        verdict: list[tuple[bool | None, bool]] = []  # (outruns, zero-shift speed)

        def outruns() -> bool | None:
            # computed once, and only when there are sub-bands to pool (a speed pass)
            if not verdict:
                verdict.append(_outrun_verdict(band_rows, b, a, length, sgn, nt, nx,
                                               front=max(abs(b), abs(b1))))
            return verdict[0][0]

        def plan() -> tuple[int, float]:
            # (sub-bands, fraction of the front band) to pool
            return (min(need, _INDICATOR_GROUPS), _INDICATOR_WIDTH) if outruns() else (need, 1.0)

        if outruns() is None:
            # the body's speed is aliased (:data:`_SPEED_MEASURED`): its speed edges are
            # no edges, and the indicator's sub-bands, taken for an outrunning body, fail
            # on some such clips (docs/methods.md): the centre band's own edge
            got = None
        elif callable(front_rows):
            got = front_rows(plan)                 # only the sub-bands pooled are read
        elif front_rows.raw.shape[1] >= 2 * _GROUP_ROWS:
            got = front_rows, _pick_groups(front_rows.raw.shape[1], plan()[0])
        else:
            got = None
        if got is not None:
            if outruns():
                # grains faster than the front (sand): thrown ahead of it, they move
                # there too, and the speed's edge can lie among them; the indicator's
                # dense edge (85 % of the body's level) does not
                def edge_of(sub):
                    return _indicator_sub_band_edge(k, sub, lag, fill, band, a, b, stat,
                                                    length, sgn)
            else:
                # the sub-bands' speed pairs frames only ~0.5 px of front travel apart:
                # their edges reach that much nearer the ends of the plot than the
                # indicator's (a longer line: the slope's error falls as its span grows)
                margin = _speed_margin(b1)
                wide = _strip_mask(a1 + b1 * tt, sgn, -2.0 * half, half, nx)
                wide[:margin] = False
                wide[nt - margin:] = False
                on = np.flatnonzero(wide.any(axis=1))
                if on.size == 0:
                    return empty
                fill_s = slice(max(0, on[0] - margin), min(nt, on[-1] + margin + 1))

                def edge_of(sub):
                    return _sub_band_edge(sub, fill_s, wide, a, b, length, sgn,
                                          search=not verdict[0][1])

            pooled = _pooled_edges(k, got[0], got[1], edge_of)
            if pooled is not None:
                p_rows, p_xp, p_ridge, slopes, points = pooled
                # only the frames in which the band's own front is in view: a sub-band
                # whose body's speed is too faint to tell when its front has left
                # (_front_in_view) keeps edge points after the front's exit, at the end
                # of the view, and the pooled means of those frames run at the speed
                # of whatever still moves there (a bead clip of the sweep whose front
                # leaves after 22 frames read u_f -33 % so, the band's own edge +0.6 %)
                in_view = seen[p_rows.astype(np.intp), 0]
                if np.count_nonzero(in_view) >= 16:
                    p_ridge[~seen[:, 0]] = 0.0
                    slope = math.nan if points is None else _weighted_slope(points, seen[:, 0])
                    return (p_rows[in_view], p_xp[in_view], p_ridge, length, strips,
                            _SubBands(slopes, slope))
    return rows, xp, _edge_ridge(ind, level, region, sgn), length, strips, None


_LEFT_VIEW_FRAMES = 3
"""Frames in which the moving body must have reached the down-slope end of the view
before the front is taken to have left it (:func:`_front_in_view`): one or two frames
of noise or of a grain thrown ahead there do not end the front's frames."""


def _front_in_view(ind: np.ndarray, band: np.ndarray, c: np.ndarray, sgn: float,
                   length: float) -> np.ndarray:
    """Frames (nt,) bool in which the front can be in the view: all but those from the
    :data:`_LEFT_VIEW_FRAMES`-th frame on in which the motion indicator `ind` (nt, nx)
    is at the body's level (85 % of its median over 5 .. max(30, length / 2) px behind
    the rough line ``c`` [px], as :func:`_ridge`'s first edge) in all of the 6 px at
    the down-slope end of the view (a run of the dense edge), inside `band`: the moving
    body reaches the end there, so its front has left. On 112 clips of the randomized
    sweep whose front leaves (benchmarks/sweep.py), that frame was the exit's
    to within 5 frames or later in 108, > 10 frames late in 13, never seen in 9; with
    half of the 6 px, > 10 frames late in 6 but the sand clips' points ended earlier
    (three read u_f 1-4.5 points worse). In the frames after that, the dense edge
    (:func:`_dense_edge`) finds only the drops at streaks inside the body that still
    passes (a bead body whose texture shows streaks, a clip that ends after its front
    has left: the line fitted through them ran at the grains' speed, -30 %). All True
    when the body's level is 0 or no such frames are seen. `sgn` is +1 (down-slope = +x) or -1."""
    nt, nx = ind.shape
    keep = np.ones(nt, bool)
    body = band & _strip_mask(c, sgn, -max(30.0, 0.5 * length), -5, nx)
    if body.sum() < 16 or nx < 6:
        return keep
    level = 0.85 * _body_levels(ind, body)["median"]
    if not level > 0:
        return keep
    end = slice(nx - 6, nx) if sgn > 0 else slice(0, 6)
    at_end = ((ind[:, end] >= level) & band[:, end]).all(axis=1)
    hits = np.flatnonzero(at_end)
    if hits.size >= _LEFT_VIEW_FRAMES:
        keep[hits[_LEFT_VIEW_FRAMES - 1]:] = False
    return keep


_INDICATOR_WIDTH = 0.75
"""Fraction of the track's width (:func:`_front_band`) pooled when the body outruns its
front (:func:`_outrun_verdict`) and the sub-bands' edges are the motion indicator's,
in at most :data:`_INDICATOR_GROUPS` sub-bands: as before the speed edges (over the whole
width, 20 sub-bands, the sand preset's default clip read u_f rms 0.50 % over seeds 0-5
against 0.33 %: grains thrown ahead near the lateral edges)."""

_INDICATOR_GROUPS = 12
"""Most sub-bands pooled with the motion indicator's edges (see :data:`_INDICATOR_WIDTH`)."""

_POOL_ABOVE = 0.0025
"""Relative 95 % half-width of the front's slope that pooling sub-bands aims at
(:func:`_sub_bands_needed`): half the issue's 0.5 % on clean footage. A front that
crosses hundreds of pixels is already known better than that from one band, and every
sub-band pooled costs a pass (all 30 of a 512 px passage video's front band took 3x the
time of the whole space-time stage)."""


_MAX_GROUPS = 20
"""Most sub-bands pooled (100 rows: the whole width of the bead preset's avalanche has
~17): the gain beyond is small (the half-width falls as one over the square root of
their number) while memory and time grow with every one (the rows of all of them are
held at once). On the bead preset's default clip, the whole width (17) instead of three
quarters of it (12-13) took the u_f sd over 32 seeds from 0.79 to 0.68 %."""


def _sub_bands_needed(rows: np.ndarray, xp: np.ndarray, b: float, *,
                      lag_px: float = _LAG_PX) -> int:
    """Sub-bands to pool (:func:`_pooled_edges`) so that the front's slope is known to
    :data:`_POOL_ABOVE` of itself: 0 when the centre band's own 95 % half-width
    (:func:`_correlated_slope_halfwidth`, robust weights) is within that already, else
    (half-width / target)^2 (nearly independent sub-bands: the half-width falls as one
    over the square root of their number), at least 2. Pooling costs a pass per
    sub-band; a front that only just misses the target needs two, a slow bead front all
    there are."""
    _, slope, w = _robust_line(rows, xp)
    keep = w > 0
    if keep.sum() < 8 or not abs(slope) > 0:
        return 1 << 30
    half = _correlated_slope_halfwidth(rows[keep], xp[keep], w[keep],
                                       tau_min=_smoothing_tau(b, lag_px))
    ratio = half / (_POOL_ABOVE * abs(slope))
    return 0 if ratio <= 1.0 else max(2, math.ceil(ratio * ratio))


_GROUP_ROWS = 5
"""Rows of a sub-band whose front edge is found on its own (:func:`_pooled_edges`): the
narrowest default band of :func:`kymograph`, a few grains of 2-6 px across, so that the
fraction of it that moves is not one grain's."""


def _pair_margin(lag: int) -> int:
    """Frames at either end of a plot where the box-smoothed indicator of lag-`lag`
    pairs (:func:`_indicator_mean`, then a box of max(3, lag) frames) reaches the frames
    without a pair: its first and last complete frames are this far from the ends."""
    return lag // 2 + max(3, lag) // 2 + 1


def _strip_mask(c: np.ndarray, sgn: float, lo: float, hi: float, nx: int) -> np.ndarray:
    """(nt, nx) bool: ``lo <= xi <= hi`` for xi = sgn (x - c[t]) at the columns x = 0 ..
    nx - 1, bit for bit as on the float64 array ``sgn * (cols - c[:, None])``, without
    making it (a pass over nt x nx float64 values per test).

    x - c rounds monotonically in x, so each frame's columns form one run; its ends are
    estimated from c + sgn lo and c + sgn hi (right to a column) and settled by the very
    float64 test at the columns about them. A frame whose ends do not settle (non-finite
    c) is tested column by column as before. `sgn` is +1 or -1."""
    c = np.asarray(c, dtype=float)

    def low(j):          # the test bounding the run from below (false, then true)
        xi = sgn * (j - c)
        return (lo <= xi) if sgn > 0 else (xi <= hi)

    def high(j):         # the test bounding it from above (true, then false)
        xi = sgn * (j - c)
        return (xi <= hi) if sgn > 0 else (lo <= xi)

    with np.errstate(invalid="ignore"):
        e_lo, e_hi = (c + lo, c + hi) if sgn > 0 else (c - hi, c - lo)
        fin = np.isfinite(e_lo) & np.isfinite(e_hi)
        first = np.clip(np.ceil(np.where(fin, e_lo, 0.0)), 0, nx).astype(np.intp)
        last = np.clip(np.floor(np.where(fin, e_hi, 0.0)), -1, nx - 1).astype(np.intp)
        for _ in range(3):
            # first: the smallest column in [0, nx] passing `low` (nx: none passes)
            first = np.where((first > 0) & low((first - 1).astype(float)), first - 1, first)
            first = np.where((first < nx) & ~low(first.astype(float)), first + 1, first)
            # last: the largest column in [-1, nx - 1] passing `high` (-1: none passes)
            last = np.where((last < nx - 1) & high((last + 1).astype(float)), last + 1, last)
            last = np.where((last >= 0) & ~high(last.astype(float)), last - 1, last)
        settled = (fin & ((first == nx) | low(first.astype(float)))
                   & ((first == 0) | ~low((first - 1).astype(float)))
                   & ((last == -1) | high(last.astype(float)))
                   & ((last == nx - 1) | ~high((last + 1).astype(float))))
    # the run's ends in [-1, nx]: compared as int16 (4x fewer bytes than int64 per test)
    small = np.int16 if nx < 2 ** 15 - 1 else np.int32
    cols = np.arange(nx, dtype=small)
    mask = cols[None, :] >= first.astype(small)[:, None]
    mask &= cols[None, :] <= last.astype(small)[:, None]
    if not settled.all():
        bad = np.flatnonzero(~settled)
        xi = sgn * (cols[None, :].astype(float) - c[bad, None])
        mask[bad] = (lo <= xi) & (xi <= hi)
    return mask


def _edge_ridge(ind: np.ndarray, level: float, region: np.ndarray, sgn: float) -> np.ndarray:
    """The ridge image for the Radon transform: the down-slope drop of the indicator
    through `level` (ramped over +-0.15 about it), inside `region`. Overwrites `ind`."""
    hard = np.subtract(ind, level, out=ind)
    hard /= 0.3
    hard += 0.5
    np.clip(hard, 0.0, 1.0, out=hard)
    ridge = np.gradient(hard, axis=1)
    ridge *= -sgn
    np.maximum(ridge, 0.0, out=ridge)
    ridge *= region
    return ridge


def _group_edge(spd: np.ndarray, band: np.ndarray, a: float, b: float, length: float,
                sgn: float):
    """Edge of one sub-band's surface speed `spd` (:func:`_surface_speed`): in each
    frame, where it reaches :data:`_SPEED_LEVEL` of the body's median speed behind the
    edge (:func:`_dense_edge`), or the speed's noise ahead of the centre's line (a, b)
    (its median plus 5 robust sigmas, :data:`_Z_THRESHOLD`) when that is higher; first
    in the wide band around the front, which gives the sub-band's offset from the
    centre's line (a curved front: the nose leads the sides), then in the narrow band
    around the offset line. Returns rows, x [px], the offset [px], the level and the
    narrow region; None when fewer than 16 frames have an edge or the level exceeds
    :data:`_SPEED_MAX` of the body's speed (the sub-band's speed does not stand out of
    its noise: a level the noise of the static material reaches would be met anywhere
    ahead of the front; on a heavy-noise solver-driven bead clip such edges lay 60-120
    px ahead and read u_f +32 %)."""
    nt, nx = spd.shape
    tt = np.arange(nt, dtype=float)
    region, off, noise = band, 0.0, None
    on = band.any(axis=1)[:, None]
    for _ in range(2):
        body = region & _strip_mask(a + off + b * tt, sgn, -max(30.0, 0.5 * length), -5, nx)
        if body.sum() < 16:
            return None
        v_body = float(_median(spd[body]))
        if noise is None:
            ahead = region & _strip_mask(a + b * tt, sgn, 5, max(30.0, 0.5 * length), nx)
            if ahead.sum() < 16:
                return None
            med, sig = _robust_sigma(spd[ahead])
            noise = med + _Z_THRESHOLD * sig
        level = max(_SPEED_LEVEL * v_body, noise)
        if not level <= _SPEED_MAX * v_body:
            return None
        rows, xp = _dense_edge(spd, region, level, sgn)
        if rows.size < 16:
            return None
        off, region = _about_edge(rows, xp, a, b, tt, on, sgn, length, nx)
    return rows, xp, off, level, region


def _pick_groups(n: int, max_groups: int) -> list[np.ndarray]:
    """Sub-bands of :data:`_GROUP_ROWS` rows of a band of `n` rows (row indices), at most
    `max_groups` of them (at least 2), spread evenly across it."""
    groups = np.array_split(np.arange(n), max(1, n // _GROUP_ROWS))
    if max_groups < len(groups):
        pick = np.unique(np.linspace(0, len(groups) - 1, max(2, max_groups)).round().astype(int))
        groups = [groups[i] for i in pick]
    return groups


def _pooled_edges(k, front_rows: _Rows, groups: list[np.ndarray],
                  edge_of: Callable[[_Rows], tuple | None]):
    """Front edge pooled over the sub-bands of `front_rows`, each aligned on the centre's
    line.

    The edge of one band wanders with the grains it holds (they start moving one by one,
    each seen when its own contrast lets it): that wander decorrelates over a few grains
    across the slope, so each sub-band of :data:`_GROUP_ROWS` rows gives nearly
    independent edge points. Every sub-band's edge is found on its own
    (:func:`_group_edge`) and shifted by its offset from the centre's line (a curved
    front keeps its shape: every row's edge moves at u_f); the front points are the
    per-frame means of the aligned edges, in the frames where at least half of the
    sub-bands have one, and the ridge image is the sum of the sub-bands' aligned ridge
    images; each sub-band's own slope (robust line of its edge points) is kept for the
    interval (:func:`_sub_band_halfwidth`), and edge points' (the speed's) for the
    pooled slope itself (:func:`_weighted_slope`). A sub-band whose slope is an outlier among
    them (:func:`_outlying_slopes`) is left out. `edge_of` gives a sub-band's edge:
    rows, x [px], offset [px], narrow region and ridge image, or None
    (:func:`_sub_band_edge`, :func:`_indicator_sub_band_edge`).
    `groups` are the sub-bands (row indices into `front_rows.raw`, each a contiguous
    run: :func:`_pick_groups`). Returns (rows, x [px], ridge, the sub-bands' slopes
    [px/frame], the kept sub-bands' edge points (rows, x [px]) each when they are edge
    points (:class:`_PointRidge`), else None) or None when fewer than two sub-bands give
    an edge.

    The sub-bands are independent: :data:`_THREADS` of them are found at a time (the
    pooled avalanche is often the last one still running in :func:`measure`, with the
    other core idle), and added up in their order as one at a time would be."""
    nt, nx = k.shape
    cols = np.arange(nx, dtype=float)
    sums, counts = np.zeros(nt), np.zeros(nt)
    ridge = np.zeros((nt, nx))
    points = False

    def one(g):
        sub = _Rows(front_rows.raw[:, g[0]:g[-1] + 1], front_rows.gain, front_rows.shift,
                    front_rows.phase)      # each group's rows are contiguous
        return edge_of(sub)

    def edges():
        # a few at a time, so that no more than that many ridge images are held at once
        if _THREADS < 2 or len(groups) < 2:
            yield from map(one, groups)
            return
        with ThreadPoolExecutor(max_workers=_THREADS) as pool:
            for i in range(0, len(groups), _THREADS):
                yield from pool.map(one, groups[i:i + _THREADS])

    def add(edge, sign: float) -> None:
        rows, xp, off, region, r = edge
        np.add.at(sums, rows, sign * (xp - off))
        np.add.at(counts, rows, sign)
        # aligned: the ridge at x + off drawn at x (linear interpolation along x)
        on = np.flatnonzero(region.any(axis=1))
        xs = np.clip(cols + off, 0.0, nx - 1.0)
        i0 = np.minimum(np.floor(xs).astype(np.intp), nx - 2)
        f = xs - i0
        r_on = r[on]
        # the same products and sum as r_on[:, i0] * (1 - f) + r_on[:, i0 + 1] * f, the
        # columns gathered by np.take and the temporaries reused (~2x faster)
        lerp = np.take(r_on, i0, axis=1)
        lerp *= 1.0 - f
        right = np.take(r_on, i0 + 1, axis=1)
        right *= f
        lerp += right
        lerp *= sign                            # +-1: exact
        ridge[on] += lerp

    kept = []                        # (group, slope, rows, x) of each sub-band's edge
    for g, edge in zip(groups, edges()):
        if edge is None:
            continue
        points = points or isinstance(edge[4], _PointRidge)
        kept.append((g, _robust_line(edge[0].astype(float), edge[1])[1], edge[0], edge[1]))
        add(edge, 1.0)
    # a sub-band whose slope is far from the others' has an edge that is not the front
    # (grains thrown ahead of it near the track's lateral edges): its points and ridge
    # are taken out again (its edge found anew: the ridge images are not all held)
    slopes = np.array([s for _, s, _, _ in kept])
    out = _outlying_slopes(slopes)
    for (g, _, _, _), bad in zip(kept, out):
        if bad:
            add(one(g), -1.0)
    slopes = slopes[~out]
    found = slopes.size
    if found < 2:
        return None
    rows = np.flatnonzero(counts >= max(1.0, 0.5 * found))
    if rows.size < 16:
        return None
    np.maximum(ridge, 0.0, out=ridge)           # the subtractions' rounding
    edges_kept = [(r, x) for (_, _, r, x), bad in zip(kept, out) if not bad] if points else None
    return (rows.astype(float), sums[rows] / counts[rows],
            ridge.view(_PointRidge) if points else ridge, slopes, edges_kept)


class _SubBands(NamedTuple):
    """The sub-bands pooled into a front line (:func:`_ridge`)."""
    slopes: np.ndarray      # each one's slope [px/frame] (:func:`_pooled_edges`)
    slope: float            # their inverse-variance mean (:func:`_weighted_slope`), or NaN


def _weighted_slope(edges: list[tuple[np.ndarray, np.ndarray]], seen: np.ndarray) -> float:
    """The pooled slope [px/frame] of sub-bands' edge points `edges` (each rows, x [px]),
    in the frames `seen` (nt,) bool only: the mean of their robust lines' slopes, each
    weighted by the inverse of its variance (:func:`_correlated_slope_halfwidth`, which
    counts the residuals' correlation along the front). NaN when fewer than two
    sub-bands have 16 points in those frames.

    Why: the sub-bands' slopes are nearly independent, but not equally precise: on the
    bead preset's clip a sub-band's slope scatters 1.5-2 % in the middle of the track and
    4-5 % at its lateral edges (the front lags 17 px there, the grains slow down across
    the sub-band's rows), and within a position by how its edge wanders. Their Radon line
    weighs them by the scatter of their points about their lines (the width of each
    ridge, :func:`_point_ridge`), which is not their slope's precision: the wander is
    correlated over tens of frames. The u_f sd over seeds 0-31 fell from 0.55 to 0.45 %,
    over seeds 32-63 (held out) from 0.61 to 0.56 % (`python benchmarks/bead_front.py`).

    NaN with fewer than :data:`_MIN_SPREAD_BANDS` sub-bands seen (the Radon line is
    kept): few sub-bands' slopes are not a sample to weigh (no outlier among them is
    found, :func:`_outlying_slopes`), and on short sand clips of the 400-case sweep 2 or
    3 sub-bands of 24-61 points read 2.13 / 2.87 and 7.30 / 5.31 / 5.73 px/frame (cases
    62, 273): weighted, u_f +9.1 and +9.3 %; their Radon line +4.9 and -1.1 %."""
    lines = []
    for rows, xp in edges:
        keep = seen[rows.astype(np.intp)]
        if np.count_nonzero(keep) >= 16:
            t, x = rows[keep].astype(float), xp[keep]
            lines.append((t, x, _robust_line(t, x)[1]))
    if len(lines) < _MIN_SPREAD_BANDS:
        return math.nan
    # one floor of the correlation time for all (the detector's smoothing at their median
    # slope): each one's own would weigh the faster ones more
    tau_min = _smoothing_tau(float(np.median([b for _, _, b in lines])))
    slopes, weights = [], []
    for t, x, b in lines:
        hw = _correlated_slope_halfwidth(t, x, np.ones_like(t), tau_min=tau_min)
        if hw > 0:
            slopes.append(b)
            weights.append(1.0 / (hw * hw))
    if len(slopes) < _MIN_SPREAD_BANDS:
        return math.nan
    return float(np.average(slopes, weights=weights))


_OUTLIER_SIGMAS = 5.0
"""Robust sigmas (1.4826 MAD of the sub-bands' slopes about their median) beyond which a
sub-band's slope is an outlier (:func:`_outlying_slopes`). The MAD of a few slopes is
itself uncertain: of normal draws, 1.1 % (9 sub-bands) and 0.16 % (17) are flagged at
5 sigmas (with the repeats), 1.5 % and 0.4 % at 4 (once); each one flagged only drops a
sub-band."""

_OUTLIER_FLOOR = 0.02
"""Least relative departure [fraction of the median slope] that makes an outlier: the
sub-bands' slopes may agree better than the slope's rounding on a very clean clip."""


def _outlying_slopes(slopes: np.ndarray) -> np.ndarray:
    """Which of the sub-bands' `slopes` [px/frame] are outliers: farther from their
    median than :data:`_OUTLIER_SIGMAS` robust sigmas and :data:`_OUTLIER_FLOOR` of the
    median, repeated on the others until none is left (two strong outliers in nine
    inflate the MAD enough to hide a third, weaker one). With fewer than 6 sub-bands
    none is (their MAD is too uncertain: 2.5 % of 5 normal draws would be flagged).

    On the sand preset's default clip (9 sub-bands) one to three sub-bands near the
    track's lateral edges read 8-20 % off the others (seeds 3, 4), whose slopes agree
    within ~0.5 %: pooled, they moved u_f by Hough -2.8 / +3.4 % and by Radon -0.01 /
    +0.71 %; without them Hough -0.26 / +0.39 %, Radon -0.08 / +0.54 % (+0.12 / +0.32 %
    with :func:`_peak_height`). The bead sub-bands scatter by ~2.5 % each, well inside
    the bound."""
    slopes = np.asarray(slopes, dtype=float)
    out = np.zeros(slopes.size, bool)
    while (~out).sum() >= 6:
        kept = slopes[~out]
        med = float(np.median(kept))
        dev = np.abs(slopes - med)
        bound = max(_OUTLIER_SIGMAS * MAD_TO_SIGMA * float(np.median(dev[~out])),
                    _OUTLIER_FLOOR * abs(med))
        new = ~out & (dev > bound)
        if not new.any():
            break
        out |= new
    return out


def _body_speed(spd: np.ndarray, b: float, a: float, length: float, sgn: float,
                margin: int, *, reach: float | None = None) -> float | None:
    """Median of a surface speed `spd` (nt, nx) [px/frame] over 5 to `reach` px (default
    max(30, length / 2)) behind the line x = a + b t [px], in the frames `margin` from
    either end; None when fewer than 16 pixels lie there."""
    nt, nx = spd.shape
    reach = max(30.0, 0.5 * length) if reach is None else reach
    body = _strip_mask(a + b * np.arange(nt, dtype=float), sgn, -reach, -5, nx)
    body[:margin] = False
    body[nt - margin:] = False
    if body.sum() < 16:
        return None
    return float(_median(spd[body]))


def _outrun_verdict(rows: _Rows, b: float, a: float, length: float, sgn: float,
                    nt: int, nx: int, *, front: float) -> tuple[bool | None, bool]:
    """Do the grains just behind the front line x = a + b t [px] move faster than the
    front, and does the zero-shift speed measure them? The gain-free surface speed
    (:func:`_surface_speed`) of the band's rows `rows`, its median over 5 to
    :data:`_JUST_BEHIND` px behind the line (:func:`_body_speed`), against `front`
    [px/frame]: the faster of the line's slope and pass 1's rough one (an indicator that
    loses a slow body behind its front gives too slow a line: on a heavy-noise
    solver-driven sand clip, u_p/u_f 0.46, the line read 0.125 px/frame, the body 0.128,
    the front 0.244). Returns (verdict, zero_shift): True, False or None (no verdict: no
    sub-bands are pooled), and whether the sub-bands' speed edges are the zero-shift
    speed's (:func:`_sub_band_edge`): where :func:`_zero_shift_speed`'s median over 5 to
    max(30, length / 2) px reads at least :data:`_SPEED_MEASURED` of the front, as
    before (with the gain-free speed's edges there the bead preset's clip scattered
    0.53 % instead of 0.45 %).

    Why this speed and this reach (2026-12-24): the zero-shift speed's gain (1.15-2.0 on
    grains of 2-5 px) read bead bodies (u_p/u_f 0.7) at up to 1.4 x their front, as
    outrunning (sweep cases 93, 197, 385 of `benchmarks/sweep.py`), and it is aliased
    behind fronts of 2-6 px/frame, where it read sand bodies (1.4) at 0.2-0.8 x their
    front (60, 331, 352, 395). On the 252 verdicts of the 400-case sweep of
    tests/altgen.py the gain-free speed's median over the old reach (5 .. max(30, length
    / 2) px) against the line's slope was on the side of the truth's u_p/u_f in all but
    one (37: 0.99 x) and the fast bead bodies that the bound below turns into None.
    But the old reach takes
    in the body's slower rear: on the sand preset's clip (`benchmarks/bead_front.py
    --preset sand`, 32 seeds) the speed reads 1.37-1.42 x the line's slope from 5 to 45 px
    behind it and 0.36-0.39 x from 90 to 130 px, its median over 5 .. 130 px 1.13-1.21 x,
    while pass 1's rough slope reads up to 1.37 x the line's: against the faster of the
    two that median read 5 of 32 seeds as not outrunning, and their sub-bands pooled
    the speed's edges over the whole width (u_f sd 0.30 -> 0.49 %). Over 5 .. 30 px it
    reads 1.39-1.40 x the line's slope on every seed. Comparing with the line's slope
    alone instead of the faster slope gave the right verdict on sweep case 382 (sand, a
    26-frame passage, its line +17 % and its rough slope +99 %: the speed 1.40 x the
    truth's front) but the motion indicator's two sub-bands then read u_f -21.5 %, their
    interval missing the truth (+4.7 % with the speed's edges).

    None where the speed reads under :data:`_SPEED_MEASURED` of the front (a texture it
    cannot follow), and for a body that outruns its front at more than :data:`_LAG_PX`
    px/frame (the motion indicator's pairs, whose sub-band edges are pooled for an
    outrunning body, are then at their shortest, 1 frame): pooling the indicator's edges
    there took the sweep's fast sand fronts from the centre band's edge to worse
    readings (the first 126 of its 400 cases: 61 +0.3 -> +11.1 %, 27 +0.1 -> +8.3 %, 63
    +0.4 -> -1.4 %); the sweep's fast bead bodies whose whole-pixel search locks onto
    the next grain (16, 229, 235, 287, 346: 1.3-1.9 x their front) fall there too."""
    margin = _speed_margin(b)
    fill = slice(margin, max(margin, nt - margin))
    zero = _body_speed(_zero_shift_speed(rows, b, fill, sgn), b, a, length, sgn, margin)
    if zero is None:
        return False, True
    zero_ok = zero >= _SPEED_MEASURED * front
    speed = _body_speed(_surface_speed(rows, b, fill, sgn), b, a, length, sgn, margin,
                        reach=_JUST_BEHIND)
    if speed is None or speed < _SPEED_MEASURED * front:
        return None, zero_ok
    if speed > front and speed > _LAG_PX:
        return None, zero_ok  # an outrunning body faster than the indicator's pairs allow
    return speed > front, zero_ok


_JUST_BEHIND = 30.0
"""Reach [px] behind the front line to which :func:`_outrun_verdict` takes the median of
the body's gain-free speed (from 5 px, the speed's 5 px box off the still bed ahead): the
grains just behind the front, whether they outrun it. The least of :func:`_body_speed`'s
default reach, max(30, length / 2), which on a long avalanche takes in its slower rear
(the sand preset's body: 1.37-1.42 x its front from 5 to 45 px, 0.36-0.39 x from 90 to
130 px)."""

_SPEED_MEASURED = _U_RATIO_RANGE[0]
"""Least median surface speed behind the front [fraction of the front's speed] at which
:func:`_zero_shift_speed` measures the moving body (:func:`_outrun_verdict`): the least
u / u_f that the particle speed searches (:data:`_U_RATIO_RANGE`). The speed pairs frames
at least one frame apart; behind a front faster than ~2 px/frame the grains move several
px per pair, beyond the gradient's linear range for grains of 2-6 px, and the speed of
a body that moves (it is the region behind the front) reads ~0 (the 400-case sweep of
`tests/altgen.py`: 0.00-0.14 of the front's speed on sand fronts of 2-6 px/frame, whose
u_p/u_f is 1.4, and on bead fronts of 3-6 px/frame, 0.7). Neither the speed's sub-band
edges (levels of that speed) nor the indicator's are pooled then: the centre band's own
edge is the front (:func:`_ridge`). Since 2026-12-24 the verdict reads the speed
searched over whole-pixel shifts (:func:`_surface_speed`, 0.98-1.03 x the truth up to 3
u_f on known answers) everywhere, the same bound on it a guard for textures it still
cannot follow; this bound on the zero-shift speed picks the sub-bands' speed edges
(:func:`_sub_band_edge`)."""


def _indicator_sub_band_edge(k, sub: _Rows, lag: int, fill: slice, band: np.ndarray,
                             a: float, b: float, stat: str, length: float, sgn: float):
    """One sub-band's part of :func:`_pooled_edges` from the motion indicator: its rows'
    mean indicator, box-smoothed as the centre band's (:func:`_ridge`), its dense edge at
    85 % of the body statistic `stat` chosen on the centre band (:func:`_group_edge`'s
    two passes) and ridge image (:func:`_edge_ridge`). Returns rows, x [px], the offset
    [px], the narrow region and the ridge image; None when it gives no edge."""
    ind = _box(_indicator_mean(k, lag, sub, fill), max(3, lag), 3)
    nt, nx = ind.shape
    tt = np.arange(nt, dtype=float)
    # the sub-band's own frames with its front in view (off the nose it leaves later)
    band = band & _front_in_view(ind, band, a + b * tt, sgn, length)[:, None]
    region, off = band, 0.0
    on = band.any(axis=1)[:, None]
    for _ in range(2):
        body = region & _strip_mask(a + off + b * tt, sgn, -max(30.0, 0.5 * length), -5, nx)
        if body.sum() < 16:
            return None
        level = 0.85 * _body_levels(ind, body)[stat]
        rows, xp = _dense_edge(ind, region, level, sgn)
        if rows.size < 16:
            return None
        off, region = _about_edge(rows, xp, a, b, tt, on, sgn, length, nx)
    return rows, xp, off, region, _edge_ridge(ind, level, region, sgn)


def _about_edge(rows: np.ndarray, xp: np.ndarray, a: float, b: float, tt: np.ndarray,
                on: np.ndarray, sgn: float, length: float, nx: int) -> tuple[float, np.ndarray]:
    """The edge points' (rows, xp [px]) median offset from the line ``a + b t`` [px], and
    the strip of the frames `on` within ``max(12, length / 4)`` px of the line so moved."""
    off = float(_median(xp - a - b * rows))
    half_w = max(12.0, 0.25 * length)            # |xi| <= half_w
    return off, on & _strip_mask(a + off + b * tt, sgn, -half_w, half_w, nx)


def _sub_band_edge(sub: _Rows, fill: slice, band: np.ndarray, a: float, b: float,
                   length: float, sgn: float, *, search: bool = True):
    """One sub-band's part of :func:`_pooled_edges`: the edge of its grains' down-slope
    speed (:func:`_surface_speed`), where it reaches :data:`_SPEED_LEVEL` of the body's
    median speed just behind (:func:`_group_edge`), and the ridge image of its edge
    points (:func:`_point_ridge`). Returns rows, x [px], the offset [px], the narrow
    region and the ridge image; None when it gives no edge.

    The motion indicator (:func:`_indicator`) is an energy, |K(t + L) - K(t)|: as the
    grains ahead of a slow front start one by one, a grain of strong contrast moving a
    tenth of a pixel raises it as much as a faint one moving a pixel, so its edge jumps
    with the contrast of the grains that happen to be there (on the bead preset's
    default clip a 5-row sub-band's u_f scatters by 4.5 % from sub-band to sub-band,
    sd over 3 seeds x 12 sub-bands). The speed is the displacement itself, independent
    of contrast, and across the acceleration zone it rises smoothly with the distance
    behind the front: its edge scatters about 40 % less (2.7-2.9 %, same seeds). The
    points returned are not the speed's crossing of that level itself but the edge of the
    area under the speed's rise about it (:func:`_area_edge`), which does not lock onto
    the texture's features as the crossing does (2.5 % instead of 2.8 %). `search`: the
    speed is :func:`_surface_speed`'s, else :func:`_zero_shift_speed`'s
    (:func:`_outrun_verdict` chooses)."""
    spd = (_surface_speed if search else _zero_shift_speed)(sub, b, fill, sgn)
    # the sub-band's own frames with its front in view (off the nose it leaves later)
    band = band & _front_in_view(spd, band, a + b * np.arange(spd.shape[0], dtype=float),
                                 sgn, length)[:, None]
    edge = _group_edge(spd, band, a, b, length, sgn)
    if edge is None:
        return None
    rows, xp, off, level, region = edge
    rows, xp = _area_edge(spd, rows, xp, region, a + off, b, length, sgn)
    if rows.size < 16:
        return None
    # the offset of these points (the area's edge lies a sub-band's own distance from
    # its crossing: the rise's shape varies across the width)
    off = float(_median(xp - a - b * rows))
    return rows, xp, off, region, _point_ridge(rows, xp, spd.shape)


_AREA_BEHIND = 5.0
"""Pixels behind a sub-band's speed crossing where :func:`_area_edge`'s sum starts: the
5 px box of :func:`_surface_speed`, beyond which the body's speed is no longer blurred
with the still material's. The edge does not depend on where the sum starts or ends as
long as both lie on the plateaus (the body behind, the still bed ahead); a longer reach
behind only adds the body's speed noise (on the bead preset's clip 2, 3, 5 and 6 px
gave a sub-band's u_f sd of 2.56, 2.52, 2.52 and 2.56 %, 10 px 2.73 %; 8 seeds)."""


def _area_edge(spd: np.ndarray, rows: np.ndarray, xp: np.ndarray, region: np.ndarray,
               a: float, b: float, length: float, sgn: float) -> tuple[np.ndarray, np.ndarray]:
    """A sub-band's front edge from the area under its normalised surface speed, in the
    frames `rows` of its speed crossing `xp` [px] (:func:`_group_edge`).

    Per frame, the distance over which the speed, relative to the body's median just
    behind the line ``a + b t`` [px, px/frame] and clipped to [0, 1], would be 1 if it
    jumped from 0 to 1 at one point: ``c - sgn W_b + sgn sum_j v(c + sgn j)`` over j from
    -W_b (:data:`_AREA_BEHIND`) to max(12, `length` / 4) px ahead (the narrow band of
    :func:`_about_edge`), trapezoid rule, v interpolated linearly; c is the crossings'
    robust line. A front translating at u_f moves this edge at u_f whatever the shape of
    the speed's rise (the sum is the same in every frame), as it moves the crossing.

    Why: the speed is a texture-weighted (Lucas-Kanade) mean over 5 px, so its crossing
    of a level locks onto the texture's features moving with the grains through the
    acceleration zone, and jumps forward when the front has outrun one (a sawtooth of
    2-5 px over 50-250 frames on the bead preset's clip); the area averages the speed
    over the whole rise. On the bead preset's clip a 5-row sub-band's u_f scattered by
    2.52 % instead of 2.76 % (sd about each seed's mean, 8 seeds x 17 sub-bands), and the
    pooled u_f's sd over seeds 0-31 fell from 0.63 to 0.55 %, over seeds 32-63 from 0.70
    to 0.61 % (`python benchmarks/bead_front.py`, 2026-12-24).

    `spd` is (nt, nx) [px/frame], `region` the narrow band (nt, nx) bool, `sgn` +1 or -1.
    Returns rows and x [px] of the frames whose sum lies in the view."""
    nt, nx = spd.shape
    tt = np.arange(nt, dtype=float)
    body = region & _strip_mask(a + b * tt, sgn, -max(30.0, 0.5 * length), -5, nx)
    v_body = float(_median(spd[body])) if body.any() else math.nan
    if not v_body > 0:
        return rows[:0], xp[:0]
    a2, b2, _ = _robust_line(rows.astype(float), xp)
    c = a2 + b2 * rows
    j = np.arange(-_AREA_BEHIND, max(12.0, 0.25 * length) + 0.5, 1.0)
    cols = c[:, None] + sgn * j[None, :]
    ok = (cols.min(axis=1) >= 0) & (cols.max(axis=1) <= nx - 1)
    cols = cols[ok]
    rr = np.broadcast_to(rows[ok, None].astype(float), cols.shape)
    v = ndimage.map_coordinates(spd, [rr.ravel(), cols.ravel()], order=1).reshape(cols.shape)
    np.clip(v / v_body, 0.0, 1.0, out=v)
    area = v.sum(axis=1) - 0.5 * (v[:, 0] + v[:, -1])
    return rows[ok], c[ok] + sgn * (area - _AREA_BEHIND)


class _PointRidge(np.ndarray):
    """A ridge image of edge points (:func:`_point_ridge`, and the sum of such images,
    :func:`_pooled_edges`): its Radon slope tapers the ends square to the line
    (:func:`_slope_radon`, `square_ends`)."""


def _point_ridge(rows: np.ndarray, xp: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A ridge image (nt, nx) of edge points: in each frame with a point, a Gaussian
    about its x [px] as wide as the points' scatter about their robust line (1.4826 MAD
    of the residuals, at least 0.5 px). The Radon transform of such an image scores a
    line by the sum of exp(-r^2 / 2 s^2) over the points' residuals r: a robust line fit
    of the points themselves (Welsch's weights, at the scale of their scatter)."""
    nt, nx = shape
    a, b, _ = _robust_line(rows.astype(float), xp)
    s = max(0.5, mad_sigma(xp - a - b * rows))
    ridge = np.zeros(shape)
    cols = np.arange(nx, dtype=float)
    ridge[rows.astype(np.intp)] = np.exp(-0.5 * ((cols[None, :] - xp[:, None]) / s) ** 2)
    return ridge.view(_PointRidge)


_SPEED_LEVEL = 0.2
"""Fraction of the body's median down-slope speed at which a sub-band's speed edge is
taken (:func:`_sub_band_edge`): the surface just behind it has started to move (the
speed rises from 0 ahead of the front to the body's behind it; at a sharp front, sand's,
it jumps, and any fraction gives the same edge). On the bead preset's default clip a
5-row sub-band's u_f scattered by 3.2 %, 2.5 % and 2.6 % (sd over 8 seeds x 12
sub-bands, a prototype of this edge with the speed smoothed over 13 frames) at 0.12,
0.2 and 0.3, by 4.2 % at 0.5: lower levels come near the speed's noise ahead of the
front, higher ones lie where it levels off towards the body's."""

_SPEED_MAX = 0.85
"""Highest level [fraction of the body's median speed] of a sub-band's speed edge: when
the speed's noise ahead of the front (median + 5 robust sigmas) needs a higher one, the
sub-band has no edge (85 %: the motion indicator's level, :func:`_straightest_level`)."""

_SPEED_PX = 0.5
"""Front travel [px] over the frame pairs of :func:`_surface_speed`: the body moves
about as far (sand's grains 1.4 x, beads' 0.7 x u_f), within the linear range of the
gradient's estimate for grains of 2-6 px."""


def _speed_margin(b: float) -> int:
    """Frames at either end of a plot where :func:`_surface_speed` (pairs l frames
    apart, then a box of max(3, l) frames) reaches the frames without a pair."""
    ell = _lag_frames(_SPEED_PX, b)
    return ell // 2 + max(3, ell) // 2 + 1


_LK_GAIN = (0.5, 2.0)
"""Range of the Lucas-Kanade correction's gain (its reading per px of true shift) that
:func:`_surface_speed` divides by: 1 for an exact gradient, 1.0-2.0 with the central
difference on grains of 2 px and up; outside it (a flat texture or noise, where both
corrections tend to 0) the gain is held at the nearer end."""


def _surface_speed(rows: _Rows, b: float, fill: slice, sgn: float) -> np.ndarray:
    """Down-slope speed [px/frame] of a band's surface, (nt, nx) float64: per pixel, the
    shift of the texture between frames t and t + l along x, the sums taken over the
    band's rows and a box of l frames (at least 3) and 5 px; l is the frames over which
    the front moves :data:`_SPEED_PX`. Positive down-slope (`sgn` the direction of
    travel); the pair (t, t + l) at frame t + l // 2; only the frames `fill` are filled (0
    elsewhere, as in :func:`_indicator_mean`).

    Two steps on the same sums, taken in one pass over the rows for every whole-pixel
    shift s = 0..S down-slope (frame t at x0, frame t + l at x0 + s, both at x0 + s // 2):
    (1) the shift s* whose pair has the least summed squared difference; S covers the
    fastest body the particle speed searches (:data:`_U_RATIO_RANGE`, 3 u_f: 2 px per
    pair behind a slow front, 18 behind one of 6 px/frame, whose pairs are 1 frame
    apart). (2) Lucas and Kanade's correction at s* and at its neighbour on the side it
    points to, c_s = -sum K_x K_t / sum K_x^2 (K_t the pair's difference at shift s, K_x
    the central-difference gradient of its mean): for a shift d they read g (d - s) and
    g (d - s - 1) whatever the gain g of the gradient's estimate, so d = s + c_s / (c_s -
    c_{s+1}), the gain held within :data:`_LK_GAIN`.

    Why: the correction from zero shift alone (:func:`_zero_shift_speed`) is linear
    only over about a grain's radius; behind fronts of 2-6 px/frame, whose grains move
    several px per pair, it read 0.00-0.14 of the front's speed (aliased,
    :data:`_SPEED_MEASURED`). And its gain g on grains of 2-4 px is 1.4-2.0 (tests/altgen.py's
    speckle; 1.15-1.3 on discs of 3-5 px as the project's renderer draws them): the body
    read that much too fast, and bead bodies (u_p / u_f 0.7) as outrunning their front
    (:func:`_outrun_verdict`). On those textures translated by 0.3-6 px per pair
    (known answers, read noise 0.5 count at a contrast of 20)
    the median speed now reads 0.98-1.03 x the truth, 1.00 from 1 px per pair up, where
    the old one read 1.05-1.97 x below 1 px and 0.0-0.7 x from 2-3 px up.

    Read by the outrun verdict (:func:`_outrun_verdict`), and by the sub-bands' speed
    edges (:func:`_sub_band_edge`) where the zero-shift speed is aliased.

    Where the texture is flat (sum K_x^2 below 1e-3 of its median) the correction tends
    to 0 and the speed to s*. Uniform gains (flicker: removed first; PRNU) cancel in the
    ratio."""
    nt, nx = rows.raw.shape[0], rows.raw.shape[-1]
    ell = _lag_frames(_SPEED_PX, b)
    f0, f1, _ = fill.indices(nt)
    p0, p1 = max(0, f0 - ell // 2), max(0, min(nt - ell, f1 - ell // 2))
    if p1 <= p0:
        return np.zeros((nt, nx))
    m = p1 - p0
    # shifts 0 .. n_s - 1 [px per pair]: the search, and one beyond to bracket its last
    n_s = min(math.ceil(_U_RATIO_RANGE[1] * max(_SPEED_PX, abs(b) * ell)), nx // 4) + 2
    n = rows.raw.shape[1]
    box_t = max(3, ell)
    # per shift s, at x = x0 + s // 2 (the pair's middle, x0 the first frame's pixel):
    # sum (K(t + l, x0 + s) - K(t, x0))^2, sum K_x^2 and sum K_x K_t (OpenCV's
    # accumulate: a product added in one pass)
    import cv2

    ssd, kxx, kxt = (np.zeros((n_s, m, nx), np.float32) for _ in range(3))
    d = np.empty((m, nx), np.float32)
    g = np.empty((m, nx), np.float32)
    for r0 in range(0, n, _ROW_CHUNK):
        for row in _steady_rows(rows, r0, min(n, r0 + _ROW_CHUNK)):
            k0, k1 = row[p0:p1], row[p0 + ell:p1 + ell]
            if sgn < 0:
                k0, k1 = k0[:, ::-1], k1[:, ::-1]
            g0, g1 = np.gradient(k0, axis=1), np.gradient(k1, axis=1)
            for s in range(n_s):
                h, w = s // 2, nx - s
                ds, gs = d[:, :w], g[:, :w]
                np.subtract(k1[:, s:], k0[:, :w], out=ds)
                np.add(g0[:, :w], g1[:, s:], out=gs)          # 2 K_x of the pair's mean
                cv2.accumulateProduct(gs, ds, kxt[s, :, h: h + w])
                cv2.accumulateSquare(gs, kxx[s, :, h: h + w])
                cv2.accumulateSquare(ds, ssd[s, :, h: h + w])
    for s in range(n_s):
        for a in (ssd, kxx, kxt):
            a[s] = _box(a[s], box_t, 5)
        if s:                                    # columns whose 5 px lack the pair
            ssd[s, :, : s // 2 + 2] = np.inf
            ssd[s, :, nx - s + s // 2 - 2:] = np.inf
    best = np.argmin(ssd[:-1], axis=0)[None]    # (1, m, nx); the last shift only brackets
    del ssd
    pos = kxx[0][kxx[0] > 0]
    eps = 1e-3 * float(_median(_subsample(pos))) if pos.size else 1.0

    def corr(j):                     # c_s = -sum K_x K_t / sum K_x^2 at s = j (box sums)
        j = np.clip(j, 0, n_s - 1)
        num = np.take_along_axis(kxt, j, axis=0)[0].astype(np.float64)
        return -2.0 * num / (np.take_along_axis(kxx, j, axis=0)[0] + eps)

    c_lo, c_0, c_hi = corr(best - 1), corr(best), corr(best + 1)
    s_bar = best[0].astype(np.float64)
    up = c_0 >= 0                                # the bracket (s, s + 1) or (s - 1, s)
    den = np.where(up, c_0 - c_hi, c_lo - c_0)
    den = np.clip(den, _LK_GAIN[0], _LK_GAIN[1])
    v = (s_bar + np.where(up, c_0, c_lo) / den - np.where(up, 0.0, 1.0)) / ell
    at0 = ~up & (best[0] == 0)                   # no shift below 0: Lucas-Kanade's own
    v[at0] = (c_0 / np.clip(c_0 - c_hi, _LK_GAIN[0], _LK_GAIN[1]))[at0] / ell
    if sgn < 0:
        v = v[:, ::-1]
    out = np.zeros((nt, nx))
    out[p0 + ell // 2: p1 + ell // 2] = v
    return out


def _zero_shift_speed(rows: _Rows, b: float, fill: slice, sgn: float) -> np.ndarray:
    """The surface speed of :func:`_surface_speed` from zero shift alone (its form until
    2026-12-24; the sub-bands' speed edges where it measures the body,
    :func:`_outrun_verdict`), (nt, nx) float64 [px/frame]: per row, the
    least-squares shift of the texture between frames t and t + l (Lucas & Kanade along
    x: -sum K_t K_x / sum K_x^2, K_t = K(t + l) - K(t), K_x the gradient of their mean),
    the sums taken over the band's rows and a box of l frames (at least 3) and 5 px; l
    is the frames over which the front moves :data:`_SPEED_PX`. Positive down-slope
    (`sgn` the direction of travel); the pair (t, t + l) at frame t + l // 2; only the
    frames `fill` are filled (0 elsewhere, as in :func:`_indicator_mean`). Where the
    texture is flat (sum K_x^2 below 1e-3 of its median) the speed tends to 0.

    Uniform gains (flicker: removed first; noise's share of K_x^2, PRNU) scale the speed
    of a row as a whole, so a level relative to the body's speed is unaffected."""
    nt, nx = rows.raw.shape[0], rows.raw.shape[-1]
    ell = _lag_frames(_SPEED_PX, b)
    f0, f1, _ = fill.indices(nt)
    p0, p1 = max(0, f0 - ell // 2), max(0, min(nt - ell, f1 - ell // 2))
    num = np.zeros((nt, nx), np.float32)
    den = np.zeros((nt, nx), np.float32)
    if p1 <= p0:
        return np.zeros((nt, nx))
    out_n, out_d = num[p0 + ell // 2: p1 + ell // 2], den[p0 + ell // 2: p1 + ell // 2]
    n = rows.raw.shape[1]
    for r0 in range(0, n, _ROW_CHUNK):
        for row in _steady_rows(rows, r0, min(n, r0 + _ROW_CHUNK)):
            k0, k1 = row[p0:p1], row[p0 + ell:p1 + ell]
            kx = np.gradient(k0 + k1, axis=1)       # 2 K_x of the pair's mean
            out_d += kx * kx
            kx *= k1 - k0
            out_n += kx
    box_t = max(3, ell)
    num = _box(num, box_t, 5)
    den = _box(den, box_t, 5)
    pos = den[den > 0]
    eps = 1e-3 * float(_median(_subsample(pos))) if pos.size else 1.0
    # -sum K_t K_x / sum K_x^2 per frame of lag: K_x = kx / 2, so -2 num / den / l
    return (-2.0 * sgn / ell) * num.astype(np.float64) / (den.astype(np.float64) + eps)


def _body_levels(ind: np.ndarray, body: np.ndarray) -> dict[str, float]:
    """Statistics of the indicator over the body behind the front (`body`, a mask):
    its median, upper quartile and 90th percentile, and the median over frames of each
    frame's largest value (the level of a dense leading edge however thin)."""
    has = body.any(axis=1)
    # each frame's largest value inside the body, of the frames that have one (a max
    # is exact in any order: the whole plot's, then those frames, without copying them)
    row_max = np.where(body, ind, -np.inf).max(axis=1)[has]
    q50, q75, q90 = np.percentile(ind[body], [50, 75, 90])
    return {"median": float(q50), "q75": float(q75), "q90": float(q90),
            "row_max": float(_median(row_max))}


def _straightest_level(ind: np.ndarray, region: np.ndarray, body: np.ndarray, sgn: float,
                       *, median_only: bool = False):
    """The body statistic (:func:`_body_levels`) whose dense edge (:func:`_dense_edge`,
    at 85 % of it) is the straightest line: the median unless another one's edge
    scatters about its robust line by less than half as much (1.4826 MAD of the
    residuals [px]) in at least half as many frames (a higher level can lose the
    frames where the rough band around the front misses part of the dense edge; the
    second pass, around the line of this edge, finds them again).

    A front moves at one speed over a clip: its edge is a straight line in the plot, to
    the grain-scale wander of a px or two. An edge set below the dense front (in the
    cloud of grains thrown ahead of a sand front, whose arcs land tens of px ahead
    and at random) wanders by tens of px; one set above the level of the body's moving
    texture jumps between streaks inside it. Returns the statistic's name, the level
    and the edge (rows, x [px]). With `median_only` the median's edge, always (a higher
    level's can also follow one streak all along: see :func:`_streak_like`)."""
    levels = _body_levels(ind, body)
    found = {}
    for name, lv in levels.items():
        if name != "median" and (median_only or lv <= levels["median"] * (1.0 + 1e-6)):
            continue                 # the same edge as the median's
        rows, xp = _dense_edge(ind, region, 0.85 * lv, sgn)
        if rows.size < 16:
            found[name] = (math.inf, rows, xp)
            continue
        a, b, _ = _robust_line(rows.astype(float), xp)
        found[name] = (mad_sigma(xp - a - b * rows), rows, xp)
    best = "median"
    n0 = found["median"][1].size
    for name, (s, rows, xp) in found.items():
        if (name != "median" and rows.size >= max(16, 0.5 * n0)
                and s < 0.5 * found[best][0]):
            best = name
    return best, 0.85 * levels[best], found[best][1:]


def _dense_edge(ind: np.ndarray, region: np.ndarray, level: float, sgn: float):
    """Per frame, the most down-slope end of a run of >= 6 px with ind >= level inside
    `region`, refined to where ind crosses the level (linear interpolation).
    Returns rows and x [px]."""
    nx = ind.shape[1]
    above = (ind >= level) & region
    run = above.copy()
    for sh in range(1, 6):
        if sgn > 0:
            run[:, sh:] &= above[:, :-sh]
            run[:, :sh] = False
        else:
            run[:, :-sh] &= above[:, sh:]
            run[:, -sh:] = False
    has = run.any(axis=1)
    last = (nx - 1 - np.argmax(run[:, ::-1], axis=1)) if sgn > 0 else np.argmax(run, axis=1)
    nxt = last + (1 if sgn > 0 else -1)
    ok = has & (nxt >= 0) & (nxt < nx)
    ok[ok] &= region[np.flatnonzero(ok), nxt[ok]]
    rows = np.flatnonzero(ok)
    i0, i1 = ind[rows, last[rows]], ind[rows, nxt[rows]]
    frac = np.clip((i0 - level) / np.maximum(i0 - i1, 1e-12), 0.0, 1.0)
    return rows, last[rows] + sgn * frac


_ROUGH_MIN_FRAMES = 8
"""Fewest frames [1] in which pass 1's leading edge (:func:`_front_points`) must lie
inside the view for a rough line. That line only places pass 2's search band and sets
the indicator's lag (:func:`_ridge`, which has its own minimum of 16 edge points); a
robust line through 8 points (the overlap :func:`_front_leads` asks of two lines) is
enough for that, while the edge's travel (>= 16 px) says whether anything moved.

Pass 1's temporal-variance windows (up to a quarter of the clip, centred) and frame
differences look ahead of the front by up to half a window: the region's lead runs ahead
of the front (by up to ~60 px on a 77-frame sand clip of benchmarks/sweep.py whose front
moves 4.4 px/frame) and reaches the view's end up to 13 frames before it. A clip that
starts with the front in view, for 14-26 frames, kept 8-14 such frames: with 16 asked,
no front was found (u_f NaN) on five clips of the 400-case sweep whose front travels
50-105 px in view; with 8, four of them read u_f +0.1..+6.8 % with the truth inside the
95 % interval (half-widths 1.4-24 %) and one +2.6 % just outside its 1.7 %."""


def _front_points(score: np.ndarray, thr: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Leading edge of the largest moving region, one sub-pixel x per frame.

    Returns rows, x [px] and the region's median length behind the front [px]; empty
    arrays when no region is large enough to be an avalanche (>= 8 frames of edge,
    :data:`_ROUGH_MIN_FRAMES`, spanning >= 16 px, and >= 5 % of the plot's width unless
    the edge is seen in at least half of the frames).
    """
    nx = score.shape[1]
    mask = score > thr
    mask = ndimage.binary_opening(mask, structure=np.ones((3, 3), bool))
    lab, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
    empty = (np.array([], int), np.array([], float), math.nan)
    if n == 0:
        return empty
    sizes = ndimage.sum_labels(mask, lab, index=np.arange(1, n + 1))
    best = int(np.argmax(sizes)) + 1
    region = lab == best
    # the leading (largest-x) pixel of the region in each frame
    has = region.any(axis=1)
    lead = nx - 1 - np.argmax(region[:, ::-1], axis=1)
    tail = np.argmax(region, axis=1)
    margin = 3
    ok = has & (lead < nx - 1 - margin) & (lead > margin)
    rows = np.flatnonzero(ok)
    if rows.size < _ROUGH_MIN_FRAMES:
        return empty
    c = lead[rows]
    z0 = score[rows, c]
    z1 = score[rows, c + 1]
    frac = np.clip((z0 - thr) / np.maximum(z0 - z1, 1e-12), 0.0, 1.0)
    x = c + frac
    length = float(np.median((lead - tail)[has])) + 1.0
    # an edge that moves >= 16 px is an avalanche's if it spans 5 % of the plot's width
    # or is seen in half of its frames (a short clip of a wide view: a 150-frame sand
    # clip's front crosses ~55 px of a 1024 px view)
    if np.ptp(x) < 16.0 or (np.ptp(x) < 0.05 * nx and rows.size < 0.5 * score.shape[0]):
        return empty
    return rows, x, length


# ----------------------------------------------------------------------------- line fits
def _robust_line(t: np.ndarray, x: np.ndarray, *, iters: int = 20) -> tuple[float, float, np.ndarray]:
    """x = a + b t by iteratively reweighted least squares with Tukey's bisquare
    (scale 4.685 x MAD of the residuals). Returns a, b and the final weights."""
    w = np.ones_like(x)
    a = b = 0.0
    for _ in range(iters):
        sw = w.sum()
        tm, xm = (w * t).sum() / sw, (w * x).sum() / sw
        stt = (w * (t - tm) ** 2).sum()
        b = float((w * (t - tm) * (x - xm)).sum() / stt) if stt > 0 else 0.0
        a = float(xm - b * tm)
        r = x - a - b * t
        s = mad_sigma(r)
        s = max(s, 1e-3)
        u = r / (4.685 * s)
        w_new = np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0)
        if w_new.sum() < 4:
            break
        if np.allclose(w_new, w, atol=1e-6):
            w = w_new
            break
        w = w_new
    return a, b, w


def _block_bootstrap_slope(
    t: np.ndarray, x: np.ndarray, w: np.ndarray, *, rng: np.random.Generator, n_boot: int = 400
) -> np.ndarray:
    """Slopes of weighted least-squares refits on moving-block bootstrap resamples of the
    residuals (blocks of ~ 5 % of the points keep their autocorrelation)."""
    n = t.size
    a, b = _wls(t, x, w)
    r = x - a - b * t
    blk = max(4, n // 20)
    nblk = int(math.ceil(n / blk))
    starts = rng.integers(0, n - blk + 1, size=(n_boot, nblk))
    idx = (starts[:, :, None] + np.arange(blk)[None, None, :]).reshape(n_boot, -1)[:, :n]
    xb = a + b * t[None, :] + r[idx]
    wb = w[None, :]
    sw = wb.sum(axis=1)
    tm = (wb * t).sum(axis=1) / sw
    xm = (wb * xb).sum(axis=1) / sw
    return ((wb * (t - tm[:, None]) * (xb - xm[:, None])).sum(axis=1)
            / (wb * (t - tm[:, None]) ** 2).sum(axis=1))


def _smoothing_tau(b: float, lag_px: float = _LAG_PX) -> float:
    """Correlation time [frames] that the edge detector itself gives the front points of
    a front moving `b` px/frame: the indicator pairs frames L apart (L = `lag_px` of front
    travel) and is box-averaged over max(3, L) frames twice and over 5 and 3 px, which the
    front crosses in 5/|b| and 3/|b| frames. For the convolution h of those boxes, white
    edge noise comes out with the integrated autocorrelation time (sum h)^2 / sum h^2."""
    speed = max(abs(b), 1e-3)
    lag = _lag_frames(lag_px, speed)
    h = np.ones(1)
    for n in (lag, max(3, lag), max(3, lag), 5.0 / speed, 3.0 / speed):
        h = np.convolve(h, np.ones(max(1, min(round(n), 4096))))
    return float(h.sum() ** 2 / np.dot(h, h))


def _correlated_slope_halfwidth(t: np.ndarray, x: np.ndarray, w: np.ndarray, *,
                                tau_min: float = 1.0) -> float:
    """Half-width of the 95 % interval of the weighted least-squares slope [px/frame] when
    the residuals are correlated along the front (the edge follows single grains for as
    many frames as the front takes to pass them, and the detector smooths over frames).

    The slope variance of independent residuals, sigma^2 / sum (t - t_m)^2, is scaled by
    the integrated autocorrelation time of the residuals tau = 1 + 2 sum rho_k (the
    initial positive sequence of the autocorrelation, in points), at least `tau_min`
    (the detector's own smoothing, :func:`_smoothing_tau`: on a few dozen points the
    estimated autocorrelation is biased low); the interval is +-1.96 of its square root.
    """
    n = t.size
    a, b = _wls(t, x, w)
    r = (x - a - b * t)[np.argsort(t)]
    r = r - r.mean()
    c0 = float(np.dot(r, r)) / n
    if not (n >= 8 and c0 > 0):
        return 0.0
    tau = 1.0
    for k in range(1, n // 3):
        rho = float(np.dot(r[:-k], r[k:])) / (n * c0)
        if rho <= 0:
            break
        tau += 2.0 * rho
    tau = min(max(tau, tau_min), float(n))
    sw = float(w.sum())
    tm = float((w * t).sum()) / sw
    stt = float((w * (t - tm) ** 2).sum()) / sw * n
    var = c0 * n / max(n - 2, 1) * tau / stt
    return float(1.959964 * math.sqrt(var))


_MIN_SPREAD_BANDS = 6
"""Fewest pooled sub-bands whose slopes' spread sets the u_f interval
(:func:`_sub_band_halfwidth`); with fewer, one outlier (none is taken out:
:func:`_outlying_slopes`) dominates their sd: on the 64-frame sand fixture case's 4
sub-bands (seeds 1-12) the half-width reached 22 %, median 7.0 %, against a u_f sd of
1.7 %; the residuals' autocorrelation time is used instead."""


def _sub_band_halfwidth(slopes: np.ndarray) -> float:
    """Half-width of the 95 % interval [px/frame] of a slope pooled over sub-bands
    whose own slopes are `slopes` (:func:`_pooled_edges`): Student's t (n - 1 degrees of
    freedom) times their standard error sd / sqrt(n).

    The sub-bands' edges wander with the grains each one holds, nearly independently
    (correlation ~0.03 between sub-bands on the bead preset), so their spread measures
    what the pooled edge's residuals cannot: their wander is correlated over the ~35
    frames a grain holds the edge, longer than the block bootstrap's blocks, and the
    detector's own smoothing time (:func:`_smoothing_tau`) overstates it. On the bead
    preset's default clip (32 seeds, u_f sd 0.68 %) this gives ~1.3 %, against 3.1-4.2 %
    from :func:`_correlated_slope_halfwidth`."""
    n = slopes.size
    return float(special.stdtrit(n - 1, 0.975) * np.std(slopes, ddof=1) / math.sqrt(n))


def _wls(t: np.ndarray, x: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    sw = w.sum()
    tm, xm = (w * t).sum() / sw, (w * x).sum() / sw
    b = (w * (t - tm) * (x - xm)).sum() / (w * (t - tm) ** 2).sum()
    return float(xm - b * tm), float(b)


def _parabolic_peak(y: np.ndarray, i: int) -> float:
    """Sub-sample offset of a peak at index i from the parabola through its neighbours."""
    if i <= 0 or i >= y.size - 1:
        return 0.0
    return float(parabola_vertex(y[i - 1], y[i], y[i + 1]))


def _parabolic_peaks(y: np.ndarray, i: np.ndarray) -> np.ndarray:
    """:func:`_parabolic_peak` of each curve y (..., n) at its index i (...)."""
    n = y.shape[-1]
    ic = np.clip(i, 1, max(n - 2, 1))[..., None]
    ym, y0, yp = (np.take_along_axis(y, np.clip(ic + o, 0, n - 1), axis=-1)[..., 0] for o in (-1, 0, 1))
    return np.where((i > 0) & (i < n - 1), parabola_vertex(ym, y0, yp), 0.0)


def _scaled_points(t: np.ndarray, x: np.ndarray, b: float, *, size: int = 384):
    """Edge points in a frame where the front is at 45 degrees: t scaled by |b|, both axes
    scaled so that the bounding box is at most `size` pixels. Returns (row, col) floats,
    the time scale (rows per frame) and the x scale (cols per pixel)."""
    st = abs(b) if abs(b) > 1e-9 else 1.0
    rr, cc = t * st, x.astype(float)
    span = max(np.ptp(rr), np.ptp(cc), 1.0)
    s = min(1.0, (size - 16) / span)
    rr = (rr - rr.min()) * s + 8
    cc = (cc - cc.min()) * s + 8
    return rr, cc, st * s, s


def _line_angle_search(score_fn, centre_deg: float, *, half_deg: float, step_deg: float):
    """Coarse-to-fine search of the angle maximising score_fn(angles_deg) -> scores.

    Three grids: `step_deg` over +-`half_deg`, then a fifth of the step over +-1 step
    around the previous level's (parabolic) peak, twice. The first two grids are
    climbed (:func:`_grid_peak`): only the angles around the peak are scored, the same
    peak as scoring the whole grid when the score has one maximum on it (a single front
    line); the finest grid, where the score's small ripples can make more than one,
    is scored whole."""
    lo, hi = centre_deg - half_deg, centre_deg + half_deg
    best = centre_deg
    for level in range(3):
        ang = np.arange(lo, hi + 0.5 * step_deg, step_deg)
        if level < 2:
            i, sc = _grid_peak(score_fn, ang, int(np.argmin(np.abs(ang - best))))
        else:
            sc = score_fn(ang)
            i = int(np.argmax(sc))
        best = float(ang[i] + _parabolic_peak(sc, i) * step_deg)
        lo, hi = best - step_deg, best + step_deg
        step_deg /= 5.0
    return best


def _grid_peak(score_fn, grid: np.ndarray, start: int) -> tuple[int, np.ndarray]:
    """Index of the maximum of score_fn over `grid`, found by scoring +-2 points around
    `start` and extending the scored range 2 points at a time while the maximum is at
    its edge. Returns the index and the scores (NaN where not scored; the maximum's
    neighbours always are)."""
    n = grid.size
    sc = np.full(n, np.nan)
    lo, hi = max(0, start - 2), min(n, start + 3)
    sc[lo:hi] = score_fn(grid[lo:hi])
    while True:
        i = lo + int(np.argmax(sc[lo:hi]))
        if i == lo and lo > 0:
            new = max(0, lo - 2)
            sc[new:lo] = score_fn(grid[new:lo])
            lo = new
        elif i == hi - 1 and hi < n:
            new = min(n, hi + 2)
            sc[hi:new] = score_fn(grid[hi:new])
            hi = new
        else:
            return i, sc


def _slope_radon(ridge: np.ndarray, rows: np.ndarray, b0: float, *,
                 square_ends: bool = False) -> float:
    """Front slope [px/frame] by a Radon transform of the ridge image.

    The image (rows = frames) is resampled along t by |b0| (after a box average over
    1/|b0| frames), so that the front is at 45 degrees and one angle step means the same
    relative slope step for slow and fast fronts, and cropped to the frames with front
    points; the projection's peak height is maximised over a narrow angle range,
    refined coarse to fine with parabolic interpolation (:func:`_radon_peaks`). With
    `square_ends` (a ridge of edge points some px wide: :class:`_PointRidge`) the image's
    ends are first tapered square to the line (:func:`_square_ends`); the motion
    indicator's ridges are left as they are (tapered, the sand preset's seed-100 clip
    read u_f -1.04 % instead of -0.48 %).
    """
    r0, r1 = int(rows.min()), int(rows.max()) + 1
    img = ridge[r0:r1]
    cols = np.flatnonzero(img.any(axis=0))
    img = img[:, max(0, cols.min() - 4): cols.max() + 5]
    st = abs(b0)
    if st < 1.0:
        img = _box(img, max(1, int(round(1.0 / st))), 1)
    n_out = max(8, int(round(img.shape[0] * st)))
    rr = np.linspace(0, img.shape[0] - 1, n_out)
    st_eff = (n_out - 1) / max(img.shape[0] - 1, 1)
    i0 = np.minimum(np.floor(rr).astype(np.intp), img.shape[0] - 1)
    fr = (rr - i0)[:, None]                     # linear interpolation between frames
    img = img[i0] * (1.0 - fr) + img[np.minimum(i0 + 1, img.shape[0] - 1)] * fr
    # at most 256 px a side (a finer image adds no angle resolution at these steps)
    sr = sc = 1.0
    sx = min(1.0, 256.0 / max(img.shape))
    if sx < 1.0:
        shape0 = np.array(img.shape)
        img = ndimage.zoom(img, sx, order=1)
        # zoom maps corner to corner: each axis is scaled by (n_out - 1) / (n_in - 1),
        # which differs between the axes by up to 0.5 / n_out (the rounding of n_out)
        sr, sc = (np.array(img.shape) - 1) / np.maximum(shape0 - 1, 1)
    img = img / max(float(img.max()), 1e-300)
    # the projection at angle theta integrates along lines col = c + m row with
    # theta = atan(m) (degrees); in the rescaled frame m = b0 sc / (st_eff sr)
    m0 = b0 * sc / (st_eff * sr)
    if square_ends:
        img = _square_ends(img, m0)

    def score(ang: np.ndarray) -> np.ndarray:
        out = np.empty(ang.size)
        for j, y in enumerate(_radon_peaks(img, ang)):   # peak height, sub-bin
            out[j] = _peak_height(y)
        return out

    theta = _line_angle_search(score, math.degrees(math.atan(m0)), half_deg=6.0, step_deg=1.0)
    return math.tan(math.radians(theta)) * st_eff * sr / sc


def _peak_height(y: np.ndarray) -> float:
    """Sub-bin height of the maximum of a projection `y` (n_bins,): the vertex of the
    parabola through the logarithms of its three top bins (exact for a Gaussian peak,
    whatever its phase on the bins), else, where a bin is 0 or the peak is at an end,
    of the parabola through the values.

    A ridge line's projection is a narrow, nearly Gaussian peak; as the angle turns its
    centre slides across the bins, and the plain parabola's height, biased by an amount
    that depends on that sub-bin phase, rippled with the angle. The slope the angle
    search settles on then moved by 0.4-0.8 % with nothing but the width of the image
    cropped around the ridge (one more column: sand preset seed 4 read +0.13 or +0.54 %);
    with the logarithms 0.05-0.07 % on sand, 0.4-0.6 % on the bead preset's wider point
    ridges. Over seeds 0-11 (sand) and 0-15 (beads) the u_f rms error went from 0.38 to
    0.31 % and from 0.49 to 0.48 %."""
    i = int(np.argmax(y))
    if not 0 < i < y.size - 1:
        return float(y[i])
    ym, y0, yp = float(y[i - 1]), float(y[i]), float(y[i + 1])
    if ym > 0 and y0 > 0 and yp > 0:
        lm, l0, lp = math.log(ym), math.log(y0), math.log(yp)
        den = lm - 2.0 * l0 + lp
        if den < 0:
            d = 0.5 * (lm - lp) / den
            return float(math.exp(l0 - 0.25 * (lm - lp) * d))
    d = _parabolic_peak(y, i)
    return y0 - 0.25 * (ym - yp) * d


def _square_ends(img: np.ndarray, m: float) -> np.ndarray:
    """The ridge image `img` (rows = time) with its ends tapered square to the line
    col = c + m row through its centroid: weighted by the position along that line,
    rising linearly from 0 to 1 over 3 x the ridge's rms width (at least 1.5 px) from
    the line's first and last rows (unchanged when the line is shorter than 4 such
    ramps).

    The plot's first and last frames cut a line of ridge (a band some px wide) across
    at a slant to it; the longest chord of such a band runs from one end's leading
    corner to the other end's trailing one, and the projection's peak height, which the
    angle search maximises, leans that way: on a 40 px line of 12 x 346 Gaussian edge
    points (10 draws) the slope read +0.6 % (points 1 px rms about the line) and +3.1 %
    (2 px) too steep; with the ends tapered square, -0.1 % and -0.2 %."""
    w = img.sum()
    if not w > 0:
        return img
    r, c = np.indices(img.shape, dtype=float)
    rm, cm = float((r * img).sum() / w), float((c * img).sum() / w)
    lateral = c - cm - m * (r - rm)
    width = math.sqrt(float((lateral * lateral * img).sum() / w))
    norm = math.sqrt(1.0 + m * m)
    along = ((r - rm) + m * (c - cm)) / norm
    # the line's positions along itself at the first and last rows
    ends = (np.array([0.0, img.shape[0] - 1.0]) - rm) * norm
    ramp = 3.0 * max(width, 0.5)
    lo, hi = float(ends.min()), float(ends.max())
    if not hi - lo > 4.0 * ramp:
        return img
    taper = np.clip((along - lo) / ramp, 0.0, 1.0) * np.clip((hi - along) / ramp, 0.0, 1.0)
    return img * taper


def _radon_peaks(img: np.ndarray, theta_deg: np.ndarray):
    """Projections of `img` at the angles `theta_deg`, as
    ``skimage.transform.radon(img, theta, circle=False, preserve_range=True)`` gives them
    (to round-off): the image is zero-padded to a square of its diagonal, rotated about
    the centre with bilinear interpolation (zero outside), and summed over rows. Only
    the samples that can be non-zero are computed: the rotated grid over the band of
    output columns and rows within 1.5 px of a non-zero pixel (the bilinear footprint),
    a fraction of the padded square when the image is a thin line. Yields one
    projection (n_bins,) per angle."""
    shape = np.array(img.shape)
    n_pad = int(math.ceil(math.sqrt(2.0) * max(img.shape)))
    centre = n_pad // 2
    before = (shape + (np.ceil(math.sqrt(2.0) * max(img.shape) - shape)).astype(int)) // 2 - shape // 2
    pr, pc = np.nonzero(img)
    yp, xp = pr + before[0], pc + before[1]          # non-zero pixels, padded coords
    padded = np.pad(img, 2)                          # zeros around: bilinear taps outside
    flat = padded.ravel()
    w_row = padded.shape[1]
    hi_r, hi_c = padded.shape[0] - 2, padded.shape[1] - 2
    before = before.astype(float)
    for a in np.radians(np.asarray(theta_deg, dtype=float)):
        ca, sa = math.cos(a), math.sin(a)
        o0, o1 = -centre * (ca + sa - 1.0), -centre * (ca - sa - 1.0)
        # input (x, y) = (ca xo + sa yo + o0, -sa xo + ca yo + o1); inverted for the
        # non-zero pixels: the output columns / rows they reach
        xo = ca * (xp - o0) - sa * (yp - o1)
        yo = sa * (xp - o0) + ca * (yp - o1)
        c_lo, c_hi = max(0, int(math.floor(xo.min() - 1.5))), min(n_pad - 1, int(math.ceil(xo.max() + 1.5)))
        r_lo, r_hi = max(0, int(math.floor(yo.min() - 1.5))), min(n_pad - 1, int(math.ceil(yo.max() + 1.5)))
        proj = np.zeros(n_pad)
        if c_hi < c_lo or r_hi < r_lo:
            yield proj
            continue
        xo_g = np.arange(c_lo, c_hi + 1, dtype=float)[None, :]
        yo_g = np.arange(r_lo, r_hi + 1, dtype=float)[:, None]
        x = ca * xo_g + sa * yo_g + o0                   # input coords, as skimage's warp
        y = -sa * xo_g + ca * yo_g + o1
        x0, y0 = np.floor(x), np.floor(y)
        dx, dy = x - x0, y - y0
        # taps (y0, x0) .. (y0 + 1, x0 + 1) of the zero-padded image (2 px more around):
        # clamping a corner that is outside keeps all four taps in that zero border
        # (value 0, as skimage's constant mode gives)
        x0 += 2 - before[1]
        y0 += 2 - before[0]
        np.clip(x0, 0, hi_c, out=x0)
        np.clip(y0, 0, hi_r, out=y0)
        i00 = (y0 * w_row + x0).astype(np.intp)
        v00, v01 = flat[i00], flat[i00 + 1]
        v10, v11 = flat[i00 + w_row], flat[i00 + (w_row + 1)]
        top = (1.0 - dx) * v00 + dx * v01
        bot = (1.0 - dx) * v10 + dx * v11
        proj[c_lo:c_hi + 1] = ((1.0 - dy) * top + dy * bot).sum(axis=0)
        yield proj


def _slope_hough(t: np.ndarray, x: np.ndarray, b0: float) -> float:
    """Front slope [px/frame] by a straight-line Hough transform of the edge points.

    The points are drawn into a binary image in a frame where the front is at 45 degrees,
    magnified so that the line spans ~2000 px (sub-pixel positions survive rounding); the
    accumulator is smoothed along rho by a Gaussian as wide as the points' own scatter and its peak is refined coarse to fine in angle, with parabolic
    interpolation.
    """
    from skimage.transform import hough_line

    st = abs(b0) if abs(b0) > 1e-9 else 1.0
    rr, cc = t * st, x.astype(float)
    span = max(np.ptp(rr), np.ptp(cc), 1.0)
    s = 2000.0 / span
    rr = (rr - rr.min()) * s + 8
    cc = (cc - cc.min()) * s + 8
    shape = (int(math.ceil(rr.max())) + 9, int(math.ceil(cc.max())) + 9)
    img = np.zeros(shape, dtype=bool)
    img[np.rint(rr).astype(int), np.rint(cc).astype(int)] = True
    m0 = b0 * s / (st * s)
    a, b, w = _robust_line(t, x)
    scatter = max(_robust_sigma((x - a - b * t)[w > 0])[1], 0.25)   # [px]
    sigma = scatter * s / math.sqrt(2.0)                              # along rho at 45 deg

    def score(ang_deg: np.ndarray) -> np.ndarray:
        acc, _, _ = hough_line(img, theta=np.radians(ang_deg))
        acc = ndimage.gaussian_filter1d(acc.astype(float), sigma, axis=0, mode="constant")
        return acc.max(axis=0)

    # hough_line's normal angle for col = c + m row is theta = -atan(m)
    theta = _line_angle_search(score, -math.degrees(math.atan(m0)), half_deg=4.0, step_deg=0.25)
    return -math.tan(math.radians(theta)) * st


# ----------------------------------------------------------------------------- front
def front_speed(
    kymo: xr.DataArray,
    *,
    method: FrontMethod = "radon",
    slab: xr.DataArray | None = None,
    rng: int | np.random.Generator | None = 0,
) -> xr.Dataset:
    """Speed of the avalanche front from the slope of its line in a space-time plot.

    The front is the boundary between static and moving material. Flicker (a gain per
    frame) and camera shake (a shift per frame, when above its own noise) are removed
    first. Pass 1 thresholds a motion z-score (log local temporal variance over 4-256
    frames, against the median and 1.4826 MAD of the plot: the static background is the
    majority; and the same z-score of the change |K(t + L) - K(t)| over lags of 1 to
    nt/4 frames, which a residual camera shake does not blur) at 5 sigmas and takes the
    leading edge of the largest moving region: a rough line. Pass 2 builds a motion indicator in [0, 1] (|K(t + L) - K(t)| with a lag
    L of ~3 px of front travel, as a z-score against the still background's peak and
    the spread below it, saturated between 5 and 10 sigmas),
    averaged over the band's rows when `slab` is given (the fraction of the band that
    moves), and takes in every frame the dense edge of the moving body: where the
    indicator last stays >= 85 % of the body's level for 6 px, scanning down-slope
    (the level: the body's median, or a higher statistic of it whose edge is clearly
    straighter, as a front at one speed is; see :func:`_straightest_level`).
    Grains thrown ahead of a sand front, the creeping zone ahead of beads and streak
    edges inside the body do not reach that. The slope of the edge is measured by the
    chosen line detector; the avalanche can move towards +x or -x.

    Parameters
    ----------
    kymo : DataArray, dims ("t", "x")
        Space-time plot (:func:`kymograph`); ``t`` [s] and ``x`` [m] uniform, ``x``
        down-slope.
    method : {"radon", "hough", "fit"}, default: "radon"
        ``"radon"``: the Radon transform of :func:`skimage.transform.radon` (same
        projections, computed only where the image is non-zero) of the indicator's drop
        through that level (the edge image) near the front, resampled in time so that
        the front is at 45 degrees (the same relative angle resolution for slow and fast
        fronts), over a narrow angle range refined coarse to fine with parabolic
        interpolation of the projection's peak; where sub-bands' speed edges are pooled
        (`slab` below), the mean of their own lines' slopes weighted by each one's
        precision instead (:func:`_weighted_slope`). ``"hough"``: :func:`skimage.transform.hough_line` of the
        sub-pixel edge points drawn magnified in the same frame, accumulator smoothed by
        the points' scatter, fine angle grid, parabolic sub-bin refinement. ``"fit"``:
        the robust line fit (Tukey bisquare) of the edge points, always reported as
        ``u_f_fit`` (the cross-check).
    slab : DataArray, dims ("t", "y", "x"), optional
        The rows of the band the plot averages (same ``t`` and ``x``). When given, the
        motion indicator is computed row by row and averaged (the fraction of the band
        that moves), which makes the front edge straighter; with >= 10 rows the edge is
        also found in sub-bands of 5 rows, as the edge of their surface speed (where it
        reaches a fifth of the body's: :func:`_sub_band_edge`), each aligned on the
        centre's edge by its own offset, and pooled (their grain-scale wanders are nearly
        independent: :func:`_pooled_edges`).
    rng : int, Generator or None, default: 0
        Randomness of the bootstrap interval.

    Returns
    -------
    Dataset
        ``u_f`` [m s-1] with ``u_f_low``, ``u_f_high`` (95 % interval, centred on
        ``u_f``: the wider of a moving-block bootstrap of the edge residuals and, when
        sub-bands are pooled, their slopes' standard error (Student's t), else the
        slope error with the residuals' autocorrelation time, at least the detector's
        own smoothing; on a short clip the edge's grain-scale wander dominates),
        ``u_f_fit`` [m s-1] (robust fit), ``front_x0`` [m] (front position at ``t = 0``
        of the plot's time axis), ``front_t_first``/``front_t_last`` [s] (time span of
        the edge seen in the frame),
        ``avalanche_length`` [m] (median extent of the moving region), ``front_x`` (t)
        [m] (the edge points, NaN where not seen). All NaN when no moving region (no
        avalanche) is found; then ``attrs["front_found"] == 0``. Attrs: ``method``;
        ``rough_slope_px`` [px/frame] (the rough first pass's slope, which sets the motion
        indicator's lag of 3 px of front travel); ``front_from`` ("fit", "plot", "rough"
        or "persistent") when the band rows' line was replaced (see
        :func:`_front_kernel`).

    Raises
    ------
    MeasurementError
        Bad dims, non-uniform coords, a plot smaller than 16 x 16, or an unknown method.

    References
    ----------
    Börzsönyi, Halsey & Ecke, Phys. Rev. Lett. 94, 208001 (2005), Fig. 3.
    """
    dt, dx = _check_kymo(kymo)
    if method not in ("radon", "hough", "fit"):
        raise MeasurementError(f"method = {method!r}; expected 'radon', 'hough' or 'fit'")
    k = np.asarray(kymo.values, dtype=np.float64)
    if not np.all(np.isfinite(k)):
        raise MeasurementError("kymograph: contains NaN or inf values")
    raw = _slab_array(slab, kymo, "front_speed")
    k, gain, shift = _steady(k)
    rows = None if raw is None else _steady_band(raw, gain, shift)
    return _front_kernel(kymo, k, dt, dx, method=method, rng=_rng(rng), band_rows=rows,
                         front_rows=rows)


_SLOW_BODY = 0.6
"""Fraction of the indicator's lag (3 px of front travel) that the body's grains must move
over it; a body that moves less is looked at again with a longer lag. At 3 px of front
travel, grains moving at u_p < 0.6 u_f move < 1.8 px over the lag, under a grain, and in
noise the indicator loses the slow body just behind the front: the edge lags it more and
more (-40 % and -23 % on two of 18 solver-driven sand clips of the project's generator,
u_p/u_f 0.46; +12 % and -14 % on two bead clips, 0.2-0.4). Kinematic sand (1.4) and
beads (0.7) are measured once, as before."""

_MAX_LAG_PX = 8.0
"""Longest indicator lag [px of front travel]: a lag is also a smoothing of the edge
over the frames the front takes to cross it."""


_STREAK_SPEED = 0.1
"""A front line whose speed is within this fraction of the body's grains' (u_p of the
streaks behind it) moves with them: a streak (:func:`_streak_like`). Streak lines taken
for the front read u_p to 0.2-1.4 % (randomized sweep of the independent renderer,
tests/altgen.py: beads -30 %, sand +40 % on u_f); the paper's fronts move 30 % (beads,
u_p/u_f 0.7) and 29 % (sand, 1.4) off their grains' speed: a third of that gap."""


def _streak_like(front: xr.Dataset | None, part: xr.Dataset | None) -> bool:
    """Does `front`'s line move at the speed of the body's grains (`part`'s u_p) to
    within :data:`_STREAK_SPEED`? A front is the edge between static and moving
    material, which moves relative to the grains (their speed differs from the front's
    in both regimes); a line that moves with them follows one streak, e.g. the edge of
    a bright streak that a level above the body's median picks because, a material
    line, it is straighter than the grain-scale wander of the front
    (:func:`_straightest_level`). When u_p is that close to u_f the front at the median's
    level moves with them too and the line is kept."""
    if front is None or part is None or not front.attrs.get("front_found"):
        return False
    u_f, u_p = abs(float(front["u_f"])), abs(float(part["u_p"]))
    return bool(np.isfinite(u_f) and np.isfinite(u_p) and u_p > 0
                and abs(u_f / u_p - 1.0) < _STREAK_SPEED)


def _slow_body_lag(front: xr.Dataset | None, part: xr.Dataset | None, dt: float, dx: float
                   ) -> float | None:
    """The indicator lag [px of front travel] for a second look at `front`, or None. The
    first look paired frames ``L = 3 / |b1|`` apart, b1 [px/frame] being pass 1's rough
    slope (``front.attrs["rough_slope_px"]``, :func:`_front_edge`; the fitted front speed
    can itself be the casualty); where the body's grains (`part`'s u_p) move less than
    :data:`_SLOW_BODY` x 3 px over L, the lag over which they move 3 px, ``3 / u_p``
    frames, in px of front travel (at most :data:`_MAX_LAG_PX`). Grains at least as fast
    as the fitted front (all sand of the kinematic kind) are not looked at again."""
    if part is None or front is None or not np.isfinite(float(part["u_p"])):
        return None
    u_p = abs(float(part["u_p"])) * dt / dx                 # px/frame
    if not (u_p > 0 and u_p < abs(float(front["u_f"])) * dt / dx):
        return None
    b1 = abs(float(front.attrs.get("rough_slope_px", math.nan)))
    if not b1 > 1e-6:
        return None
    if u_p * _lag_frames(_LAG_PX, b1) >= _SLOW_BODY * _LAG_PX:
        return None
    return float(min(_MAX_LAG_PX, _lag_frames(_LAG_PX, u_p) * b1))


def _front_kernel(kymo, k, dt, dx, *, method, rng, band_rows: _Rows | None = None,
                  front_rows: _Rows | Callable[[Callable], tuple | None] | None = None,
                  lag_px: float = _LAG_PX, median_level: bool = False) -> xr.Dataset:
    """front_speed on a steady plot `k` [counts] (and the band's rows, `band_rows`, and
    the sub-bands to pool, `front_rows`: see :func:`_front_edge`): the line that
    :func:`_chosen_front` chooses, unless that is no leading edge of the moving body in
    some stretch of the clip (:func:`_no_leading_edge`) and the line through the
    columns' persistent arrivals (:func:`_persistent_line`), measured apart from it,
    replaces it (:func:`_persistent_instead`; ``attrs["front_from"] == "persistent"``).
    Without the band's rows, the chosen line as it is."""
    res = _chosen_front(kymo, k, dt, dx, method=method, rng=rng, band_rows=band_rows,
                        front_rows=front_rows, lag_px=lag_px, median_level=median_level)
    if (band_rows is None or not res.attrs.get("front_found")
            or not _no_leading_edge(k, res, kymo, dt, dx, lag_px=lag_px)):
        return res
    pers = _persistent_line(kymo, k, dt, dx, res, rng=_rng(0))
    if _persistent_instead(k, pers, res, kymo, dt, dx, lag_px=lag_px):
        return pers
    return res


def _chosen_front(kymo, k, dt, dx, *, method, rng, band_rows: _Rows | None = None,
                  front_rows: _Rows | Callable[[Callable], tuple | None] | None = None,
                  lag_px: float = _LAG_PX, median_level: bool = False) -> xr.Dataset:
    """The front line of :func:`_front_kernel` from the band rows', the plot's and pass
    1's lines, chosen between by their own tests.

    The band's rows give a straighter edge when each row sees its grains move (the
    fraction of the band that moves; grains thrown ahead of a sand front barely raise
    it). When single rows are too noisy for that (a low-contrast, blurred or shadowed
    moving texture keeps one row's motion z-score near the noise), that fraction wanders
    inside the body and can drop at a streak instead of at the front. So the rows' line
    is dropped when it looks like a streak or the rows do not see the body
    (:func:`_rows_line_ok`), and then the plot's own line is used (``attrs["front_from"]
    == "plot"``) if it has static material ahead (its indicator just ahead below
    :data:`_PLOT_AHEAD` of that just behind, :func:`_strip_means`) and leads the rows'
    line where both were seen (:func:`_front_leads`): the front is the leading edge of
    all that moves, and a line along a streak lies behind it. The plot's line is not the
    first choice because grains thrown ahead of a sand front raise the plot's indicator
    there, and its edge can lie in their cloud (off by 3-19 % on coarse sand passages
    where the rows' is right).
    When neither is a front (a defocused, featureless bead body where both follow
    streaks), the robust line through pass 1's leading edge of all that moves
    (:func:`_rough_edge`) is used if it has static material ahead in every stretch of the
    clip (:func:`_static_ahead`: a line slower than the front crosses it, and can pass on
    average) (``attrs["front_from"] == "rough"``); it is coarse, and ahead of a sand
    front it lies in the cloud of thrown grains, so it is the last resort. Where it has
    static material ahead and the plot's line (the dense edge searched about it) stays
    behind it within that search's narrow band (:func:`_near_behind`), the plot's line
    is used instead, its own verdict failed on grains thrown ahead (a sand clip of the
    sweep: plot's line +1.0 %, ahead / behind 0.67; the rough line +5.8 %).

    A rows' line that passes those tests must also have static material ahead in every
    stretch of the clip (:func:`_static_ahead`), else the robust line through its edge
    points replaces it (``attrs["front_from"] == "fit"``) if that has: the Radon slope
    of the ridge image can follow a streak's drop across the front while the edge
    points lie on it (two sand clips of the sweep read u_f +10.1 and +28.0 % so, the
    plot's indicator ahead / behind of the line 0.83 and 1.3 in its first third; their
    robust lines +2.2 and -0.7 %). The plot's line does not replace it there: on the
    project's sand preset the rows' line (+0.1 %) fails in its first third (0.59, grains
    thrown ahead) and the plot's line (-21.9 %) passes in every third. Only where the
    rows' line (and its robust line) have the moving body ahead in most stretches, and
    the plot's line has static material ahead in every stretch, its ratio ahead / behind
    below :data:`_PLOT_CLEARER` of the rows' line's in each stretch where that has the
    body ahead, is not slower (:func:`_not_slower`), has a narrower interval of u_f
    (:func:`_narrower`) and leads it, is the plot's line taken (``attrs["front_from"] == "plot"``): the
    rows' line then depends on which rows the band holds (a sweep sand clip read -42 to
    -2 % as the centreline moved by 0.01-1 px; the plot's line -1.1 to -1.5 %).
    """
    res, (_, _, rows_ok), fit = _front_line(kymo, k, dt, dx, method=method, rng=rng,
                                            band_rows=band_rows, front_rows=front_rows,
                                            lag_px=lag_px, median_level=median_level,
                                            with_fit=True)
    found = bool(res.attrs.get("front_found"))
    if band_rows is None:
        return res
    if found and rows_ok:
        if _static_ahead(k, res, kymo, dt, dx, lag_px=lag_px):
            return res
        # the rows' line passed its tests but has the moving body ahead in part of the
        # clip (it crosses the front): the robust line through the same edge points
        # replaces it if that has static material ahead in every stretch
        if fit.attrs.get("front_found") and _static_ahead(k, fit, kymo, dt, dx, lag_px=lag_px):
            fit.attrs["front_from"] = "fit"
            return fit
        # neither has: where the rows' line has the moving body ahead in most stretches
        # of the clip (grains thrown ahead of a sand front raise one), the plot's own
        # line replaces it if that has static material ahead in every stretch, clearly
        # less motion ahead than the rows' line in each stretch where that has the body
        # ahead (:data:`_PLOT_CLEARER`), is not slower than it (:func:`_not_slower`), is
        # better determined (:func:`_narrower`) and leads it (the leading edge of all
        # that moves)
        r_ahead, r_behind = _stretch_strips(k, res, kymo, dt, dx, lag_px=lag_px)
        moving = ~(r_ahead < _PLOT_AHEAD * r_behind)
        if np.count_nonzero(moving) > _STRETCHES // 2:
            alt, (ahead, behind, _) = _front_line(kymo, k, dt, dx, method=method, rng=rng,
                                                  lag_px=lag_px, median_level=median_level)
            if alt.attrs.get("front_found") and ahead < _PLOT_AHEAD * behind:
                p_ahead, p_behind = _stretch_strips(k, alt, kymo, dt, dx, lag_px=lag_px)
                if (p_ahead.shape == r_ahead.shape and np.all(p_ahead < _PLOT_AHEAD * p_behind)
                        and np.all((p_ahead * r_behind < _PLOT_CLEARER * r_ahead * p_behind)[moving])
                        and _not_slower(_line_px(kymo, alt, dt, dx)[1], _line_px(kymo, res, dt, dx)[1])
                        and _narrower(alt, res)
                        and _front_leads(kymo, alt, res, dt, dx, k.shape)):
                    alt.attrs["front_from"] = "plot"
                    return alt
        return res
    alt, (ahead, behind, _) = _front_line(kymo, k, dt, dx, method=method, rng=rng,
                                          lag_px=lag_px, median_level=median_level)
    if (alt.attrs.get("front_found") and ahead < _PLOT_AHEAD * behind
            and (not found or _front_leads(kymo, alt, res, dt, dx, k.shape))):
        alt.attrs["front_from"] = "plot"
        return alt
    # neither line is a front: the leading edge of all that moves (pass 1 of
    # _front_edge, coarse but never on a streak behind the front), if it has static
    # material ahead
    rough, _ = _front_line(kymo, k, dt, dx, method="fit", rng=rng, edge=_rough_edge(k - k.mean()))
    if rough.attrs.get("front_found") and _static_ahead(k, rough, kymo, dt, dx, lag_px=lag_px):
        # the plot's line, the dense edge found about this rough line, refines it where
        # it stays within the narrow band of that search behind it (:func:`_near_behind`):
        # its verdict failed on the moving grains ahead, which the rough line, the
        # leading edge of all that moves, has vouched for
        if alt.attrs.get("front_found") and _near_behind(kymo, alt, rough, dt, dx, k.shape):
            alt.attrs["front_from"] = "plot"
            return alt
        rough.attrs["front_from"] = "rough"
        return rough
    return res


_ARRIVAL_REF = 3
"""Frames [1] at the start of the plot whose mean is each column's reference (its still
state) for :func:`_arrival_points`; a column that has changed by the frame after them
was moving from the start, and has no arrival in view."""

_ARRIVAL_WINDOW = 4.0
"""Width [px] of the intercept window in which :func:`_arrival_line`'s vote counts the
arrivals on one line: the 5 px smoothing of the change, less a pixel."""

_ARRIVAL_BAND = 16.0
"""Half-width [px] of the band about the voted line whose arrivals the robust line is
fitted to (four vote windows): it keeps the columns' scatter about the front (grains
thrown ahead of a sand front land a few grain sizes ahead, and change their column
early) and leaves out the arrivals of columns the body covered from the start, which
are scattered over the whole plot."""


def _arrival_points(k: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The front's arrival at each column of a steady plot `k` (nt, nx) [counts]: the
    first frame after the reference frames (:data:`_ARRIVAL_REF`) where the change from
    the column's reference, ``|K(t, x) - mean(K(0 .. 2, x))|`` smoothed over 2 frames and
    5 px, exceeds the still columns' level by 5 sigmas (:func:`_still_level_sigma`:
    the still background's own peak, which the changed columns do not reach however
    much of the plot they are). Returns frames [1] and x [px] (float), one per column
    that arrives in view, and each column's first changed frame (nx,) [1] (inf where
    none; the reference frames' end, 3, where changed from the start).

    A column changes when the body reaches it and stays changed: nothing that moves
    inside the body (its grains' streaks) can make it arrive earlier or later, so the
    arrivals lie on the front's line, not on a streak's, whatever the body's texture,
    contrast or blur (a defocused, shadowed or low-contrast body whose motion indicator
    sees only its strongest streaks changes its columns all the same). Columns that the
    body covered from the start arrive nowhere in particular; noise, scattered anywhere
    ahead: :func:`_arrival_line` votes for the line most arrivals lie on."""
    nt, nx = k.shape
    n0 = _ARRIVAL_REF
    if nt < n0 + 16:
        return np.array([], float), np.array([], float), np.full(nx, np.inf)
    k = np.asarray(k, dtype=np.float32)
    d = _box(np.abs(k - k[:n0].mean(axis=0)), 2, 5)
    level, sigma = _still_level_sigma(np.maximum(_subsample(d), 0.0))
    over = d[n0:] > level + _Z_THRESHOLD * sigma
    ta = np.argmax(over, axis=0)
    seen = over.any(axis=0)
    cols = np.flatnonzero(seen & (ta > 1))
    first = np.where(seen, ta + n0, np.inf)
    return (ta[cols] + n0).astype(float), cols.astype(float), first


def _arrival_vote(t: np.ndarray, x: np.ndarray, nt: int, nx: int) -> tuple[float, float]:
    """Slope b [px/frame] and intercept [px] of the line x = c + b t that the most
    arrivals (t, x) lie on, within :data:`_ARRIVAL_WINDOW` px of intercept: a Hough vote
    over down-slope slopes 0.5 % apart, from one that crosses 16 px in the clip to one
    that crosses the view in 8 frames. Vectorised: per slope, the sorted intercepts and
    a search of each one's window."""
    lo, hi = 16.0 / max(nt, 1), max(nx / 8.0, 32.0 / max(nt, 1))
    bs = np.exp(np.arange(math.log(lo), math.log(hi), 0.005))
    c = np.sort(x[None, :] - bs[:, None] * t[None, :], axis=1)
    span = float(np.ptp(c)) + 2.0 * _ARRIVAL_WINDOW + 1.0
    flat = (c - c.min() + span * np.arange(bs.size)[:, None]).ravel()
    cnt = np.searchsorted(flat, flat + _ARRIVAL_WINDOW, side="right") - np.arange(flat.size)
    i, j = divmod(int(np.argmax(cnt)), c.shape[1])
    return float(bs[i]), float(c[i, j] + 0.5 * _ARRIVAL_WINDOW)


def _arrival_line(kymo, k, dt, dx, *, rng) -> tuple[xr.Dataset, np.ndarray]:
    """The front line through the columns' arrivals (:func:`_arrival_points`): the
    line most of them lie on (:func:`_arrival_vote`), then the robust line through
    those within :data:`_ARRIVAL_BAND` px of it (:func:`_front_line` with
    ``method="fit"``; ``attrs["front_from"] == "arrival"``). Not found with fewer than
    16 arrivals there, or spanning fewer than 16 px. The avalanche's length is pass 1's
    (:func:`_rough_edge`). Also returns each column's first changed frame (nx,) [1]
    (:func:`_arrival_points`), which :func:`_arrival_instead` tests other lines on."""
    nt, nx = k.shape
    t, x, first = _arrival_points(k)
    none = _no_front(kymo)
    if t.size < 16:
        return none, first
    b, c0 = _arrival_vote(t, x, nt, nx)
    sel = np.abs(x - b * t - c0) <= _ARRIVAL_BAND
    if np.count_nonzero(sel) < 16 or np.ptp(x[sel]) < 16.0:
        return none, first
    _, _, length = _rough_edge(k - k.mean())
    if not np.isfinite(length):
        length = float(np.ptp(x[sel]))
    order = np.argsort(t[sel], kind="stable")
    line, _ = _front_line(kymo, k, dt, dx, method="fit", rng=rng,
                          edge=(t[sel][order], x[sel][order], length))
    if not line.attrs.get("front_found"):
        return none, first
    if not _unchanged_ahead(first, kymo, line, dt, dx, nt):
        return none, first
    line.attrs["front_from"] = "arrival"
    return line, first


def _unchanged_ahead(first: np.ndarray, kymo, line: xr.Dataset, dt: float, dx: float,
                     nt: int) -> bool:
    """Has `line` static material ahead and changed material behind in every stretch of
    the clip (:data:`_STRETCHES`), by the columns' change (`first`, each column's first
    changed frame, :func:`_arrival_points`)? The strip just ahead of the line has
    changed in under :data:`_PLOT_AHEAD` of the columns that have just behind it
    (:func:`_strip_means`). A line behind the front, along a streak, has changed
    columns on both sides (ahead / behind ~1); a line ahead of it, unchanged columns on
    both. The bound is the plot indicator's (:data:`_PLOT_AHEAD`), not fitted anew: on
    the 400-case sweep of tests/altgen.py (2026-12-24) the arrivals' lines within 2 % of
    the truth (344 clips) read a largest third's ahead / behind of median 0.09, 90th
    percentile 0.28, 95th 0.41 (grains thrown ahead of sand land and change their
    columns): 2.4 % of the sand's right lines and 4.5 % of the beads' are refused."""
    changed = (first[None, :] <= np.arange(nt, dtype=float)[:, None]).astype(float)
    ahead, behind = _strip_means(changed, *_line_px(kymo, line, dt, dx),
                                 float(line["avalanche_length"]) / dx, _ARRIVAL_REF,
                                 _STRETCHES)
    return bool(np.all(ahead < _PLOT_AHEAD * behind))


def _arrival_instead(kymo, k, arrival: xr.Dataset, first: np.ndarray, front: xr.Dataset,
                     part: xr.Dataset, dt: float, dx: float) -> bool:
    """Does the arrivals' line (:func:`_arrival_line`, with `first`, the columns' first
    changed frames it returned) replace `front`, a line that moves with the body's
    grains (:func:`_streak_like` of `part`)? When it was found, does not
    move with them itself (its static material ahead in every stretch of the clip is
    tested on the columns' change, :func:`_arrival_line`) and either leads `front` where
    both were measured (:func:`_front_leads`) or `front` has not, by the columns' change,
    static material ahead and changed material behind in every stretch of the clip
    (:func:`_unchanged_ahead`): the front is the leading edge of all that moves, in every
    frame; a streak inside the body lies behind it, and a line with no change behind it
    is no front (a bead clip of the sweep whose band rows' line, -23.5 %, led the
    arrivals' line, -0.02 %, with unchanged columns on both sides). The plot's
    motion indicator (:func:`_static_ahead`) is no test here: where the front is taken
    for a streak it sees little more of the body than its strongest streaks, and its
    means just behind the front are as low as those ahead (ahead / behind 0.88-11 in
    some third on five bead and sand clips of the sweep whose arrivals' lines read
    within 0.5 %)."""
    if not arrival.attrs.get("front_found") or _streak_like(arrival, part):
        return False
    if _front_leads(kymo, arrival, front, dt, dx, k.shape):
        return True
    return not _unchanged_ahead(first, kymo, front, dt, dx, k.shape[0])


_PERSIST_LEVEL = 0.5
"""A column of the plot moves in a frame where the motion indicator against the still
background's own peak (:func:`_indicator` with ``still_peak``) is at least this: halfway
through its saturation, 7.5 sigmas (:func:`_persistent_points`)."""

_PERSIST_PX = 16.0
"""Front travel [px] over which :func:`_persistent_points` asks a column to keep moving
(in frames, at least 3, and at most the frames the front takes to travel half the
avalanche's length, so that a short body still keeps its columns moving for the
window): a grain thrown ahead of a sand front crosses a column in the frames it takes
to move its size and the indicator's 5 px smoothing, or lands and stops; the avalanche
body keeps the columns behind the front moving for as long as it takes to pass."""

_PERSIST_FRACTION = 0.5
"""Fraction of the frames of :data:`_PERSIST_PX`'s window in which a column must move
for the front to have reached it (:func:`_persistent_points`)."""


def _persistent_points(k: np.ndarray, b: float, length: float, *, lag_px: float = _LAG_PX
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The front's arrival at each column of a steady plot `k` (nt, nx) [counts] by the
    persistence of its motion: the first frame from which the column moves
    (:data:`_PERSIST_LEVEL`) in at least :data:`_PERSIST_FRACTION` of the next W frames
    (W: the frames of :data:`_PERSIST_PX` of front travel at `b` [px/frame], at least 3,
    at most half the avalanche's `length` [px] of travel, plus the frames the
    indicator smears an instant change over, ``L + max(3, L) - 1`` for its lag L).
    Returns frames [1] and x [px]
    (float), sorted by frame, one per column that arrives after the plot's first two
    frames and at least W frames before its end.

    A grain thrown ahead of the front moves a column for the few frames it takes to
    cross it, and a grain that lands stops: the column goes static again, and does not
    arrive. Unlike the column's change from its first frames (:func:`_arrival_points`,
    which a landed grain changes for good), or the first motion in it (the plot's own
    edge, which a cloud of such grains leads), the arrival is where the body that keeps
    the column moving reaches it. A constant offset of every column's arrival (the
    indicator's lag) leaves the line's slope as it is; the first window that passes
    starts (1 - :data:`_PERSIST_FRACTION`) W frames before the
    onset of a lasting motion, which is returned. Vectorised (cumulative sums along
    time)."""
    nt, nx = k.shape
    none = np.array([], float), np.array([], float)
    if not abs(b) > 1e-6:
        return none
    lag = _lag_frames(lag_px, b)
    if nt <= 4 * lag + 16:
        return none
    travel = _PERSIST_PX if not np.isfinite(length) else min(_PERSIST_PX, 0.5 * length)
    w_travel = int(max(3, math.ceil(travel / abs(b))))
    # an instant change stays in the indicator for the frames of the pairs spanning it
    # and of its smoothing in time (:func:`_indicator`): a grain seen for d frames
    # moves its column for d + smear frames, and passes the test only if d is at least
    # half the travel window less the smear
    smear = lag + max(3, lag) - 1
    w = w_travel + smear
    if nt < w + 16:
        return none
    ind, _ = _indicator_mean(k - k.mean(), lag, None, still_peak=True)
    c = np.zeros((nt + 1, nx))
    np.cumsum(ind >= _PERSIST_LEVEL, axis=0, out=c[1:])
    # (nt - w + 1, nx): frames 0 .. nt - w
    kept = c[w:] - c[:-w] >= _PERSIST_FRACTION * w
    seen = kept.any(axis=0)
    ta = np.argmax(kept, axis=0)
    cols = np.flatnonzero(seen & (ta > 1) & (ta < nt - w))
    order = np.argsort(ta[cols], kind="stable")
    # the window's first frame that passes lies (1 - fraction) W frames before the
    # onset of a lasting motion: the arrival is that onset, where the plot's edge is
    onset = ta[cols][order] + (1.0 - _PERSIST_FRACTION) * w
    return onset.astype(float), cols[order].astype(float)


def _persistent_line(kymo, k, dt, dx, front: xr.Dataset, *, rng) -> xr.Dataset:
    """The robust line through the columns' persistent arrivals
    (:func:`_persistent_points`, with `front`'s slope and avalanche length) (
    :func:`_front_line` with ``method="fit"``; ``attrs["front_from"] ==
    "persistent"``), with `front`'s avalanche length and pass 1's slope
    (``attrs["rough_slope_px"]``). Not found with fewer than 16
    arrivals or spanning fewer than 16 px."""
    length = float(front["avalanche_length"]) / dx
    t, x = _persistent_points(k, _line_px(kymo, front, dt, dx)[1], length)
    if t.size < 16 or np.ptp(x) < 16.0:
        return _no_front(kymo)
    line, _ = _front_line(kymo, k, dt, dx, method="fit", rng=rng, edge=(t, x, length))
    line.attrs["front_from"] = "persistent"
    if "rough_slope_px" in front.attrs:          # pass 1's slope: sets the indicator's lag
        line.attrs["rough_slope_px"] = front.attrs["rough_slope_px"]
    return line


def _no_leading_edge(k: np.ndarray, front: xr.Dataset, kymo, dt: float, dx: float, *,
                     lag_px: float = _LAG_PX) -> bool:
    """Has `front`'s line at least as much motion just ahead of it as just behind it in
    some stretch of the clip (the plot's indicator, :func:`_stretch_strips`)? There it
    is no leading edge of the moving body: it runs inside the body, or crosses it. A
    cloud of grains thrown ahead of a front is sparser than the body behind it, so it
    does not make a right line pass this. A comparison, no fitted bound."""
    ahead, behind = _stretch_strips(k, front, kymo, dt, dx, lag_px=lag_px)
    return bool(np.any(ahead >= behind))


def _persistent_instead(k: np.ndarray, pers: xr.Dataset, front: xr.Dataset, kymo,
                        dt: float, dx: float, *, lag_px: float = _LAG_PX) -> bool:
    """Does the persistent arrivals' line `pers` (:func:`_persistent_line`) replace the
    chosen line `front`? Only where all three hold: (i) their 95 % intervals of u_f
    (``u_f_low`` .. ``u_f_high`` [m s-1]) do not overlap, so that the two lines are not
    the same front measured twice; (ii) `front` is no leading edge of the moving body
    in some stretch of the clip (:func:`_no_leading_edge`: the caller's to test, as
    :func:`_front_kernel` does before it searches the persistent line; not tested
    again here); (iii) `pers` has static
    material ahead in every stretch (:func:`_static_ahead`). Neither bound is fitted:
    (i) and (ii) are comparisons.

    On the randomized sweep of tests/altgen.py (2026-12-24) this takes the persistent
    line on cases 196 (sand: the band rows' line -33.7 %, ahead / behind 0.45, 1.42,
    1.35 in its thirds; the persistent line -0.6 %), 266 (sand: +19.2 %, 3.46 in its first
    third; +3.1 %) and 94 (sand: -24.3 %; +1.6 %). Without (ii) it took the persistent
    line on the project's passage cut by the clip's end (its rows' line right, +0.1 %,
    with thrown grains ahead, below 1; the persistent line +33 %: that renderer's
    thrown grains slow down ahead of the front and keep their columns moving); without
    (iii) on bead case 22 (-1.3 -> -15.8 %)."""
    if not pers.attrs.get("front_found"):
        return False
    lo1, hi1 = float(pers["u_f_low"]), float(pers["u_f_high"])
    lo2, hi2 = float(front["u_f_low"]), float(front["u_f_high"])
    if not all(np.isfinite(v) for v in (lo1, hi1, lo2, hi2)):
        return False
    if not (hi1 < lo2 or hi2 < lo1):
        return False
    return bool(_static_ahead(k, pers, kymo, dt, dx, lag_px=lag_px))


def _near_behind(kymo: xr.DataArray, front: xr.Dataset, rough: xr.Dataset, dt: float,
                 dx: float, shape: tuple[int, int]) -> bool:
    """Does `front`'s line stay behind pass 1's `rough` line, within the half-width of
    :func:`_ridge`'s narrow band (a quarter of the avalanche's length, at least 12 px),
    in every frame where both were measured (at least 8; both inside the plot)? The
    rough line is the leading edge of all that moves: the front lies on or behind it; a
    line along a streak, at another speed, leaves that band. Up to :data:`_LAG_PX` ahead
    of it is allowed (the indicator's lag, over which its frame pairs smear an edge)."""
    nt, nx = shape
    (f1, l1), (f2, l2) = _seen_frames(kymo, front, dt), _seen_frames(kymo, rough, dt)
    lo, hi = max(f1, f2), min(l1, l2)
    tt = np.arange(nt, dtype=float)
    (a1, b1), (a2, b2) = _line_px(kymo, front, dt, dx), _line_px(kymo, rough, dt, dx)
    x1, x2 = a1 + b1 * tt, a2 + b2 * tt
    both = ((tt >= lo) & (tt <= hi) & (x1 >= 0) & (x1 <= nx - 1) & (x2 >= 0)
            & (x2 <= nx - 1))
    if np.count_nonzero(both) < 8 or not b1 * b2 > 0:
        return False
    half_w = max(12.0, 0.25 * float(rough["avalanche_length"]) / dx)
    lag = np.sign(b2) * (x2 - x1)[both]             # px behind the rough line
    return bool(np.all((lag >= -_LAG_PX) & (lag <= half_w)))


def _front_leads(kymo: xr.DataArray, front: xr.Dataset, other: xr.Dataset, dt: float,
                 dx: float, shape: tuple[int, int]) -> bool:
    """Does `front`'s line lead `other`'s (:func:`_leads`) over the frames where both
    lines were measured (between their ``front_t_first`` and ``front_t_last``; where
    those overlap by fewer than 8 frames, the frames where either was)? Two lines of
    different slopes cross; extrapolated beyond its edge points a line is no evidence
    of where the front is (a bead clip of the sweep whose rows' edge, along a streak,
    was seen in the clip's last 30 of 56 frames only, lay ahead of the true front's
    line extrapolated to the first frames and behind it where it was seen)."""
    spans = [_seen_frames(kymo, f, dt) for f in (front, other)]
    lo, hi = max(spans[0][0], spans[1][0]), min(spans[0][1], spans[1][1])
    if not hi - lo >= 8:
        lo, hi = min(spans[0][0], spans[1][0]), max(spans[0][1], spans[1][1])
    return _leads(_line_px(kymo, front, dt, dx), _line_px(kymo, other, dt, dx), shape,
                  frames=(lo, hi))


def _seen_frames(kymo: xr.DataArray, front: xr.Dataset, dt: float) -> tuple[float, float]:
    """The first and last frames [1] of the plot `kymo` in which `front`'s edge points
    were measured (its ``front_t_first`` and ``front_t_last``)."""
    t0 = float(kymo["t"].values[0])
    return ((float(front["front_t_first"]) - t0) / dt,
            (float(front["front_t_last"]) - t0) / dt)


def _leads(line: tuple[float, float], other: tuple[float, float], shape: tuple[int, int],
           *, frames: tuple[float, float] | None = None) -> bool:
    """Is `line` (a [px at row 0], b [px/frame]) down-slope of `other` on average over
    the frames where both are inside a plot of `shape` (nt, nx) (and within `frames`,
    (first, last), when given)? Down-slope is the direction `line` moves in."""
    nt, nx = shape
    tt = np.arange(nt, dtype=float)
    x1, x2 = line[0] + line[1] * tt, other[0] + other[1] * tt
    both = (x1 >= 0) & (x1 <= nx - 1) & (x2 >= 0) & (x2 <= nx - 1)
    if frames is not None and np.all(np.isfinite(frames)):
        both &= (tt >= frames[0]) & (tt <= frames[1])
    if not both.any():
        return False
    return float(np.mean(np.sign(line[1]) * (x1 - x2)[both])) > 0.0


def _rows_line_ok(rows: tuple[float, float], plot: tuple[float, float]) -> bool:
    """Is the band rows' front line a front? `rows` and `plot` are the (ahead, behind)
    strip means (:func:`_strip_means`) of the rows' and of the plot's motion indicators
    about it. Not when (i) the rows' indicator ahead is at least :data:`_ROWS_AHEAD` of
    that behind (a streak inside the body has the body on both sides), (ii) the rows'
    behind is below :data:`_ROWS_SEE` of the plot's (the rows do not see the body move)
    or (iii) the plot's indicator is :data:`_PLOT_REVERSED` times higher ahead than
    behind (the line runs through the body)."""
    (r_ahead, r_behind), (p_ahead, p_behind) = rows, plot
    return (r_ahead < _ROWS_AHEAD * r_behind and r_behind >= _ROWS_SEE * p_behind
            and p_ahead < _PLOT_REVERSED * p_behind)


# The thresholds below separate measured ranges on two renderers: the project's own
# (synthetic/: presets of both materials, clean to heavy noise, and coarse sand passages
# at 0.4 mm/px with grains thrown ahead) and the independent one of tests/altgen.py
# (8 seeds x 6 looks x 2 materials), as of 2026-12-14.
_ROWS_AHEAD = 0.6
"""Rows' indicator ahead / behind of true fronts: 0.05-0.48 (the upper end: sand passages
whose thrown grains reach into the strip ahead); of lines along a streak inside a bead
body: 0.65-0.74 (shadowed) and 0.51-0.52 (defocused, also caught by (ii) or (iii))."""

_ROWS_SEE = 0.1
"""Rows' indicator behind the line / the plot's: >= 0.24 where the rows see the body;
0.02-0.05 on a defocused, featureless bead body."""

_PLOT_REVERSED = 1.5
"""Plot's indicator ahead / behind the rows' line: <= 0.93 for true fronts (thrown
grains ahead of coarse sand); 10 for a line through a defocused bead body."""

_PLOT_AHEAD = 0.45
"""The plot's own line replaces the rows' only with its indicator ahead / behind below
this: 0.02-0.25 where it was the right line (shadowed or defocused beads)."""


def _line_px(kymo: xr.DataArray, front: xr.Dataset, dt: float, dx: float) -> tuple[float, float]:
    """The fitted front line of `front` as (a [px at row 0 of the plot], b [px/frame])."""
    t0, x00 = float(kymo["t"].values[0]), float(kymo["x"].values[0])
    b = float(front["u_f"]) * dt / dx
    return (float(front["front_x0"]) - x00) / dx + b * t0 / dt, b


def _strip_means(ind: np.ndarray, a: float, b: float, length: float, margin: int = 0,
                 stretches: int = 1):
    """Means of a motion indicator (nt, nx) over strips 3 .. 3 + w px ahead of and behind
    the line x = a + b t [px] (w = a tenth of the avalanche's `length` [px], at least 8),
    in the frames where both lie inside the plot, `margin` frames from either end.
    Ahead of a front the indicator is low (static material; grains thrown ahead of sand
    and the slow start of beads ahead of theirs are sparse or weak), behind it high; a
    line along a streak inside the body has the moving body on both sides. Returns
    (ahead, behind); (0, 1) when fewer than 8 frames allow the test (no evidence
    against the line). With `stretches` > 1, (ahead, behind) are arrays of the means over
    that many consecutive stretches of those frames (fewer when a stretch would hold
    fewer than 8 frames): a line that crosses the front, ahead of it early and behind
    it late, has static material ahead on average but not in every stretch."""
    nt, nx = ind.shape
    w = int(max(8.0, 0.1 * length if np.isfinite(length) else 8.0))
    sgn = 1.0 if b > 0 else -1.0
    xf = a + b * np.arange(nt, dtype=float)
    ok = (xf - w - 3 >= 0) & (xf + w + 3 <= nx - 1)
    ok[:margin] = False
    ok[max(0, nt - margin):] = False
    r = np.flatnonzero(ok)
    if r.size < 8:
        return (0.0, 1.0) if stretches <= 1 else (np.zeros(1), np.ones(1))
    offs = np.arange(3, 3 + w + 1, dtype=float)
    ahead = ind[r[:, None], np.rint(xf[r, None] + sgn * offs).astype(np.intp)].mean(axis=1)
    behind = ind[r[:, None], np.rint(xf[r, None] - sgn * offs).astype(np.intp)].mean(axis=1)
    if stretches <= 1:
        return float(ahead.mean()), float(behind.mean())
    parts = np.array_split(np.arange(r.size), max(1, min(stretches, r.size // 8)))
    return (np.array([ahead[i].mean() for i in parts]),
            np.array([behind[i].mean() for i in parts]))


def _plot_strips(k: np.ndarray, a: float, b: float, length: float, *,
                 lag_px: float = _LAG_PX, stretches: int = 1,
                 still_peak: bool = False) -> tuple:
    """:func:`_strip_means` of the plot's own motion indicator (:func:`_indicator`, lag
    of ~`lag_px` of front travel, as in :func:`_ridge`) about the line x = a + b t [px]
    (per stretch of the clip with `stretches` > 1); with `still_peak`, the indicator
    against the still background's own peak (:func:`_still_level_sigma`) instead of the
    plot's median and MAD."""
    nt = k.shape[0]
    none = (0.0, 1.0) if stretches <= 1 else (np.zeros(1), np.ones(1))
    if not abs(b) > 1e-6:
        return none
    lag = _lag_frames(lag_px, b)
    if nt <= 4 * lag + 16:
        return none
    ind = _indicator_mean(k - k.mean(), lag, None, still_peak=still_peak)
    ind = _box(ind[0] if still_peak else ind, max(3, lag), 3)
    return _strip_means(ind, a, b, length, _pair_margin(lag), stretches)


def _seeing_strips(k: np.ndarray, a: float, b: float, length: float, *,
                   lag_px: float = _LAG_PX, stretches: int = 1) -> tuple[tuple, bool]:
    """:func:`_plot_strips` about the line x = a + b t [px], and whether they were taken
    against the still background's peak: they are where the plot's own statistics see
    no motion behind the line (:func:`_blind`: the body fills most of the plot), and a
    verdict comparing them with other strips must then take those against it too."""
    strips = _plot_strips(k, a, b, length, lag_px=lag_px, stretches=stretches)
    if not _blind(strips[1]):
        return strips, False
    return _plot_strips(k, a, b, length, lag_px=lag_px, stretches=stretches,
                        still_peak=True), True


def _blind(behind) -> bool:
    """Does the plot's indicator against its own median and MAD read exactly 0 just
    behind a line in every stretch tested (`behind`, :func:`_plot_strips`)? Then those
    statistics see no motion there: where the moving body fills most of the plot, its
    median and MAD are the body's, and nothing of the body reaches 5 of those sigmas
    (sweep case 213 of tests/altgen.py: 0 ahead and behind both the band rows' line and
    the persistent line in every third). Ahead / behind (0 / 0) then tells nothing of a
    line: its verdicts are taken against the still background's own peak
    (:func:`_still_level_sigma`), which the body does not reach however much of the plot
    it is. An exact 0, no fitted bound."""
    return bool(np.all(np.asarray(behind, float) == 0.0))


_STRETCHES = 3
"""Consecutive stretches of the clip (thirds of the frames the strips are tested in, each
at least 8 frames) in each of which pass 1's rough line must have static material ahead
to replace the band rows' line (:func:`_static_ahead`, :func:`_front_kernel`). A line
slower than the front (along a bead streak) crosses it: static material on both sides
early in the clip, the moving body on both sides late, and its means over the whole clip
can still pass: two bead clips of the randomized sweep of tests/altgen.py (cases 43 and
109) read ahead / behind 0.26 and 0.37 on the whole clip, 0.00-0.04 in the first third
and 0.46-202 in a later one, u_f -39.9 and -32.8 %, where the rows' lines they replaced
were right to 1 %. On the 400 cases of that sweep (2026-12-24) the test in thirds moved
no other case's u_f by more than 1 point (other numbers of stretches were not tried)."""


_PLOT_CLEARER = 0.5
"""The plot's line replaces a rows' line that has the moving body ahead in most stretches
of the clip (:func:`_front_kernel`) only where, in each of those stretches, its own
indicator ahead / behind is below this fraction of the rows' line's. Measured
(2026-12-24): on sweep case 272 of tests/altgen.py (sand, a late start), the rows' line
read u_f -42 to -2 % as the band moved by 0.01-1 px (its ahead / behind 0.55-1.58 in the
failing stretches), the plot's line -1.1 to -1.5 % (0.04-0.06): fractions 0.03-0.08; on
the project's sand preset at 2000 fps the rows' line was right (+0.1 %; 0.59, 0.48) and
the plot's line -13.6 % (0.09, 0.29): fractions 0.15 and 0.61. That separation is not
enough alone: on its 150-frame clips (seeds 1, 8) the wrong plot's lines had fractions
down to 0.03, and only :func:`_not_slower` keeps the right rows' lines there."""


def _static_ahead(k: np.ndarray, front: xr.Dataset, kymo, dt: float, dx: float, *,
                  lag_px: float = _LAG_PX) -> bool:
    """Has `front`'s line static material ahead of it in every stretch of the clip
    (:data:`_STRETCHES`): the plot's motion indicator just ahead below :data:`_PLOT_AHEAD`
    of that just behind, stretch by stretch (:func:`_plot_strips`)? The front is the
    leading edge of all that moves, in every frame it is in view."""
    ahead, behind = _stretch_strips(k, front, kymo, dt, dx, lag_px=lag_px)
    return bool(np.all(ahead < _PLOT_AHEAD * behind))


def _not_slower(b: float, other: float) -> bool:
    """Is the slope `b` [px/frame] at least `other`'s in `other`'s direction? A rows' line
    with the moving body ahead lies behind the front, and falls further behind where it
    is too slow; a line in the cloud of grains thrown ahead of a sand front, clean ahead
    because the cloud thins, is slower than the front. On the project's sand preset
    (150-frame clips, seeds 1 and 8; 2000 fps) the plot's lines that would replace a
    right rows' line read u_f -11.2, -28.1 and -13.6 %, slopes 0.331 / 0.374, 0.268 /
    0.371 and 0.161 / 0.186 px/frame of the rows'; on sweep case 272 the right plot's
    line was 4.47-4.48 against the rows' 2.62-4.44 px/frame (2026-12-24)."""
    return bool(math.copysign(1.0, other) * (b - other) >= 0.0)


def _narrower(front: xr.Dataset, other: xr.Dataset) -> bool:
    """Is `front`'s 95 % interval of u_f (``u_f_high - u_f_low`` [m s-1]) narrower than
    `other`'s? True where either is not finite: no evidence either way. A band rows'
    line with the moving body ahead because it lags the front or follows streaks inside
    the body has edge points that scatter about it, and a wide interval; one with grains
    thrown ahead of a sand front ahead of it can be as tight as the plot's line, and then
    the plot's cleaner ahead is no evidence against it. On the randomized sweep of
    tests/altgen.py (2026-12-24) the rows' lines the plot's line rightly replaced (cases
    272 and 375: u_f -24.1 and -17.8 %, the plot's -1.5 and -1.0 %) had half-widths of
    26.8 and 14.7 %, the plot's 1.9 and 1.5 %; case 125's right rows' line (+0.5 %) 2.1 %,
    the plot's line that replaced it (+2.7 %) 2.5 %."""
    w = [float(d["u_f_high"]) - float(d["u_f_low"]) for d in (front, other)]
    return not w[0] >= w[1]


def _stretch_strips(k: np.ndarray, front: xr.Dataset, kymo, dt: float, dx: float, *,
                    lag_px: float = _LAG_PX) -> tuple[np.ndarray, np.ndarray]:
    """The plot's motion indicator just ahead of and just behind `front`'s line, per
    stretch of the clip (:data:`_STRETCHES`, :func:`_plot_strips`): two arrays, in the
    indicator's units; against the still background's peak where the plot's
    statistics see no motion behind the line in any stretch (:func:`_blind`)."""
    line, length = _line_px(kymo, front, dt, dx), float(front["avalanche_length"]) / dx
    (ahead, behind), _ = _seeing_strips(k, *line, length, lag_px=lag_px, stretches=_STRETCHES)
    return np.atleast_1d(np.asarray(ahead, float)), np.atleast_1d(np.asarray(behind, float))


def _front_line(kymo, k, dt, dx, *, method, rng, band_rows: _Rows | None = None,
                front_rows: _Rows | Callable[[Callable], tuple | None] | None = None,
                edge: tuple | None = None, lag_px: float = _LAG_PX,
                median_level: bool = False, with_fit: bool = False) -> tuple:
    """The front line of :func:`front_speed` from the edge of :func:`_front_edge`, and
    (ahead, behind, rows_ok) of :func:`_ridge`: the means of the motion indicator the
    edge was found on just ahead of and behind it, and the band rows' verdict. With
    `edge` = (rows, x [px], length [px]) that edge is fitted instead (robust line:
    `method` must be "fit"). With `with_fit`, a third item: the line of the same edge
    points and interval with the robust fit's slope (``method == "fit"``), without
    searching the edge again."""
    t0, x00 = float(kymo["t"].values[0]), float(kymo["x"].values[0])
    if edge is None:
        rows, xp, ridge, length, strips, slopes, rough_b, background = _front_edge(
            k, band_rows, front_rows, lag_px=lag_px, median_level=median_level)
    else:
        (rows, xp, length), ridge, strips, rough_b = edge, None, (0.0, 1.0, True), math.nan
        slopes, background = None, False
    front_x = np.full(k.shape[0], np.nan)
    if rows.size == 0:
        none = _front_dataset(kymo, math.nan, math.nan, math.nan, math.nan, math.nan,
                              math.nan, math.nan, math.nan, front_x, found=False)
        return (none, (0.0, 1.0, True)) + ((none,) if with_fit else ())
    _, b, w = _robust_line(rows, xp)
    if edge is not None:
        rough_b = b      # the edge given is pass 1's: its line is pass 1's rough line
    keep = w > 0
    boot = _block_bootstrap_slope(rows[keep], xp[keep], w[keep], rng=rng)
    if method == "radon" and slopes is not None and np.isfinite(slopes.slope):
        # sub-bands' edge points pooled: each one's line, weighted by its precision
        b_m = slopes.slope
    elif method == "radon":
        b_m = _slope_radon(np.asarray(ridge), rows[keep], b,
                           square_ends=isinstance(ridge, _PointRidge))
    elif method == "hough":
        b_m = _slope_hough(rows[keep], xp[keep], b)
    else:
        b_m = b
    # 95 % interval: the width of the bootstrap's, centred on the chosen estimate, at
    # least that of the slope with the residuals' autocorrelation (the block bootstrap's
    # blocks are shorter than the wander of the edge on a short clip)
    q_lo, q_hi = np.percentile(boot, [2.5, 97.5])
    if slopes is not None and slopes.slopes.size >= _MIN_SPREAD_BANDS:
        # pooled sub-bands: their nearly independent slopes' spread is the pooled
        # slope's error (:func:`_sub_band_halfwidth`)
        half = max(0.5 * (q_hi - q_lo), _sub_band_halfwidth(slopes.slopes))
    else:
        half = max(0.5 * (q_hi - q_lo),
                   _correlated_slope_halfwidth(rows[keep], xp[keep], w[keep],
                                               tau_min=_smoothing_tau(b, lag_px)))
    lo, hi = -half, half
    scale = dx / dt
    # intercept of the chosen slope through the weighted centroid of the points
    tm = float(np.average(rows[keep], weights=w[keep]))
    xm = float(np.average(xp[keep], weights=w[keep]))
    front_x[rows.astype(int)] = x00 + xp * dx

    def line(b_m: float, method: str) -> xr.Dataset:
        a_m = xm - b_m * tm                                   # px at row 0
        x0 = x00 + (a_m - b_m * (t0 / dt)) * dx
        ds = _front_dataset(
            kymo, b_m * scale, (b_m + lo) * scale, (b_m + hi) * scale, b * scale, x0,
            t0 + float(rows[keep].min()) * dt, t0 + float(rows[keep].max()) * dt,
            length * dx, front_x.copy(), found=True, method=method,
        )
        ds.attrs["rough_slope_px"] = float(rough_b)  # px/frame: sets the indicator's lag
        if background:
            ds.attrs["background_peak"] = 1     # pass 1 against the background's own peak
        return ds

    return (line(b_m, method), strips) + ((line(b, "fit"),) if with_fit else ())


_SYSTEMATIC = 0.003
"""Relative 95 % half-width [1] of the estimators' systematic error, combined in
quadrature with each resampled interval of u_f and u_p (:func:`_with_systematic`).

The bootstraps measure how the estimate scatters with the footage's grains and noise,
not how far the estimator's definition of a speed (the front's edge at a level of the
motion, the streaks' coherence in windows just behind it) lies from a renderer's. On
clean footage of two independent renderers those offsets reach 0.2-0.3 %: u_p -0.06 to
-0.23 % on this package's generator (13 set-ups, `benchmarks/accuracy.py`) and +0.07 to
+0.27 % on `tests/altgen.py` (sand, 6 looks x 3 seeds), where the streak bootstrap's
half-width was 0.02-0.16 %, so that no interval held the truth; u_f of a centre band
read -0.38 to +0.74 % with half-widths of 0.15-0.37 % (29 of 36 held it). With 0.3 %:
u_p 18 of 18 (sand), u_f 35 of 36. (The bead streaks of altgen read 1-3.4 % off, its
point-sampled bead texture: see tests/test_generalisation.py.)"""


def _with_systematic(u: float, lo: float, hi: float) -> tuple[float, float]:
    """The interval (lo, hi) about `u` [any speed unit] widened on each side by
    :data:`_SYSTEMATIC` of ``|u|`` in quadrature; NaN stays NaN."""
    if not (np.isfinite(u) and np.isfinite(lo) and np.isfinite(hi)):
        return lo, hi
    sys_ = _SYSTEMATIC * abs(u)
    return (u - math.hypot(u - lo, sys_), u + math.hypot(hi - u, sys_))


def _no_front(kymo) -> xr.Dataset:
    """:func:`_front_dataset` of no front found on the plot `kymo`: all NaN."""
    return _front_dataset(kymo, *([math.nan] * 8), np.full(kymo.sizes["t"], np.nan),
                          found=False)


def _front_dataset(kymo, u, lo, hi, u_fit, x0, tf, tl, length, front_x, *, found, method=""):
    ms = "m s-1"
    lo, hi = _with_systematic(u, lo, hi)
    ds = xr.Dataset(
        {
            "u_f": ((), u, _attrs(ms, "front speed")),
            "u_f_low": ((), lo, _attrs(ms, "front speed, 2.5 % bound")),
            "u_f_high": ((), hi, _attrs(ms, "front speed, 97.5 % bound")),
            "u_f_fit": ((), u_fit, _attrs(ms, "front speed by robust line fit")),
            "front_x0": ((), x0, _attrs("m", "front position at t = 0")),
            "front_t_first": ((), tf, _attrs("s", "first time the front is seen")),
            "front_t_last": ((), tl, _attrs("s", "last time the front is seen")),
            "avalanche_length": ((), length, _attrs("m", "median length of the moving region")),
            "front_x": (("t",), front_x, _attrs("m", "detected front position")),
        },
        coords={"t": kymo["t"]},
    )
    ds.attrs.update(front_found=int(found), method=method)
    return ds


# ----------------------------------------------------------------------------- particles
_NO_FRONT = "no front found"
_NO_PASSAGE = "front in view for fewer than 8 steps of 0.5 px"
_NO_BODY = "too little body behind the front for a streak window"
_NO_PEAK = "no streak peak in the speeds searched"
"""Why u_p is NaN (``particle_speed(...).attrs["status"]``, ``measure``'s
``particle_status``); "ok" when it is measured."""


def particle_speed(
    kymo: xr.DataArray,
    *,
    front: xr.Dataset,
    slab: xr.DataArray | None = None,
    depth: float | None = None,
    window_px: int = 16,
    window_steps: int = 32,
    n_boot: int = 400,
    rng: int | np.random.Generator | None = 0,
) -> xr.Dataset:
    """Surface particle speed: the dominant slope of the grain streaks just behind the front.

    The plot (or each of the band's rows, `slab`) is resampled in the frame moving with
    the front (distance behind the front ``xi`` [px] against time binned so that the
    front moves ~0.5 px per step; what moves with the front, e.g. the avalanche's
    brightness profile, is removed: the rows' mean over time, common to the rows, while
    each row's grains are its own) and cut into windows of `window_px` x
    `window_steps` (shorter for fronts faster than 0.5 px/frame), overlapping by half
    along ``xi``, from one window behind the detected edge (the front's own transition:
    thrown grains, the acceleration zone) to `depth`; where the front is too little in
    view for one such window, the windows end at the last frame and are shortened (to
    8 steps at least) until some fit in the body seen (:func:`_streak_grid`). For
    every candidate speed u (u/u_f in 0.15-3) each window is sampled along lines of
    that slope (cubic splines) and its coherence is the energy of the line-aligned mean
    over the window's energy: 1 for streaks of exactly that slope, whatever the window's
    edges (a slope-parametrised Radon transform; the rows' coherences are added). The peaks of the
    summed coherence per ``xi`` give the speed profile behind the front; u_p is the
    dominant slope of its fastest part (the paper's "right behind the front": the
    fastest bin and its neighbours, on either side, while they lie within one standard
    error of their difference from it, so that a surface slowing down behind the front
    or speeding up through a bead front's acceleration zone is not averaged in, see
    :func:`_plateau`), refined on a fine grid with parabolic interpolation on windows of
    up to m consecutive time blocks joined (as long as the fine speeds' samples stay as
    close to a window as the fastest speeds' over one block; :func:`_joined_blocks`):
    short windows of a texture finer than the pixels lock onto whole px/frame; a
    bootstrap over the units (m time blocks, band row) gives its 95 % interval and the
    standard errors, widened for few units (:func:`_few_units`). Where the surface speed
    falls off across the band (the avalanche's margins creep), the band's speed reads
    below the centreline's: with `slab`, each row's own speed is read too, and where
    they fall off towards the band's edges beyond their noise u_p is the centre's, from
    an even fit of the rows' speeds across (:func:`_centre_speed`). Sub-pixel
    throughout; no threshold is tuned to a renderer.

    Parameters
    ----------
    kymo : DataArray, dims ("t", "x")
        Space-time plot (:func:`kymograph`).
    front : Dataset
        Output of :func:`front_speed` on the same plot (``u_f``, ``front_x0``,
        ``front_t_first``, ``front_t_last``, ``avalanche_length``).
    slab : DataArray, dims ("t", "y", "x"), optional
        The rows of the band the plot averages; each row holds its own grains, so their
        coherences are added instead of averaging their intensities (which washes the
        streaks out). Their ``y`` [m] against the plot's ``attrs["centreline_y"]`` (else
        the rows' middle) places each row across the centreline.
    depth : float, optional
        Extent [m] of the region behind the front that is searched; by default half the
        moving region's length (``front.avalanche_length``), at least two windows.
    window_px, window_steps : int
        Window size along ``xi`` [px] and along binned time [steps].
    n_boot : int
        Bootstrap resamples of the units (time block, band row) for the 95 % interval.
    rng : int, Generator or None, default: 0
        Randomness of the bootstrap.

    Returns
    -------
    Dataset
        ``u_p`` [m s-1], ``u_p_low``, ``u_p_high`` (95 % interval), ``u_p_over_u_f`` [1];
        along dim ``window``: ``window_t`` [s], ``window_x`` [m] (centre of each window
        in the lab frame), ``window_xi`` [m] (distance behind the front), ``window_u``
        [m s-1] (the window's own streak speed: the distribution). NaN (and no windows)
        when the front is not found or no window fits, and ``attrs["status"]`` says why
        (``"ok"`` when measured); measured, ``attrs`` also hold ``window_frames``,
        ``window_s`` [s] (the windows' duration), ``window_blocks`` (time blocks with a
        window) and ``window_fallback`` (1 when the front was too little in view for
        the default windows and shorter or later ones were used, see
        :func:`_streak_grid`) and ``centred`` (1 when u_p is the centreline's from the
        rows' fit, :func:`_centre_speed`; 0 when it is the band's).

    Raises
    ------
    MeasurementError
        Bad plot, or `front` missing variables.
    """
    dt, dx = _check_kymo(kymo)
    for v in ("u_f", "front_x0", "front_t_first", "front_t_last", "avalanche_length"):
        if v not in front:
            raise MeasurementError(f"front: variable {v!r} is missing; pass front_speed(kymo)")
    if window_px < 8 or window_steps < 8:
        raise MeasurementError(f"window_px, window_steps = {window_px}, {window_steps}; both must be >= 8")
    u_f = float(front["u_f"])
    if not np.isfinite(u_f) or u_f == 0:
        return _particle_dataset(math.nan, math.nan, math.nan, u_f, np.empty((0, 5)),
                                 status=_NO_FRONT)
    k = np.asarray(kymo.values, dtype=np.float64)
    raw = _slab_array(slab, kymo, "particle_speed")
    k, gain, shift = _steady(k)
    return _particle_from(k if raw is None else _steady_band(raw, gain, shift), kymo, front, dt, dx,
                          depth=depth, window_px=window_px, window_steps=window_steps,
                          n_boot=n_boot, rng=_rng(rng),
                          offsets=None if raw is None else _row_offsets(slab, kymo))


def _row_offsets(slab: xr.DataArray, kymo: xr.DataArray) -> np.ndarray | None:
    """Distance [px] of each of the band's rows from the centreline (the plot's
    ``centreline_y``, else the rows' middle), or None without a ``y`` coordinate."""
    if "y" not in slab.coords or slab.sizes["y"] < 2:
        return None
    y = np.asarray(slab["y"].values, dtype=float)
    dy = abs(float(y[1] - y[0]))
    if not dy > 0:
        return None
    yc = float(kymo.attrs.get("centreline_y", 0.5 * (y[0] + y[-1])))
    return (y - yc) / dy


def _particle_from(k, kymo, front, dt, dx, *, depth, window_px, window_steps, n_boot, rng,
                   offsets=None):
    """particle_speed on a steady plot (nt, nx) or on the band's rows (:class:`_Rows`),
    whose distances from the centreline [px] are `offsets` (n_rows,) when known (then
    u_p is the centre's, :func:`_centre_speed`)."""
    u_f = float(front["u_f"])
    if not np.isfinite(u_f) or u_f == 0:
        return _particle_dataset(math.nan, math.nan, math.nan, u_f, np.empty((0, 5)),
                                 status=_NO_FRONT)
    t0, x00 = float(kymo["t"].values[0]), float(kymo["x"].values[0])
    b = u_f * dt / dx                                       # px / frame
    a = (float(front["front_x0"]) - x00) / dx + b * t0 / dt  # px at row 0
    if depth is None:
        length = float(front["avalanche_length"]) / dx
        depth_px = max(0.5 * length, 3 * window_px)
    else:
        depth_px = float(depth) / dx
    r0 = max(0, int(round((float(front["front_t_first"]) - t0) / dt)))
    r1 = min(kymo.sizes["t"], int(round((float(front["front_t_last"]) - t0) / dt)) + 1)
    if isinstance(k, _Rows):  # the streak rows only, made steady over the front's frames
        pick = _streak_rows(k.raw.shape[1])
        sub = np.stack([_steady_row(k, r, slice(r0, r1)) for r in pick], axis=1)
        if offsets is not None:
            offsets = np.asarray(offsets, dtype=float)[pick]
    else:
        sub, offsets = k[r0:r1], None
    res = _particle_kernel(sub, a + b * r0, b, depth_px=depth_px, wx=window_px,
                           wt=window_steps, n_boot=n_boot, rng=rng, offsets=offsets)
    if isinstance(res, str):
        return _particle_dataset(math.nan, math.nan, math.nan, u_f, np.empty((0, 5)), status=res)
    u, lo, hi, win, geo = res
    s = dx / dt
    win = win.copy()
    win[:, 0] = t0 + (win[:, 0] + r0) * dt
    win[:, 1] = x00 + win[:, 1] * dx
    win[:, 2] = win[:, 2] * dx
    win[:, 3] = win[:, 3] * s
    ds = _particle_dataset(u * s, lo * s, hi * s, u_f, win)
    ds.attrs.update(geo, window_s=geo["window_frames"] * dt)
    return ds


def _particle_kernel(k, a, b, *, depth_px, wx, wt, n_boot, rng, offsets=None):
    """Streak speed in px/frame by sheared-window coherence.

    `k` is (nt, nx), or (nt, n_rows, nx) for the rows of a band (their coherences are
    added: each row holds its own grains, and each (time block, row) is a unit of the
    bootstrap). Returns (u, lo, hi, windows, geometry), with window rows = (t [frames
    from row 0], x [px], xi [px], u [px/frame], used) and geometry a dict of the
    windows' ``window_frames``, ``window_blocks`` (time blocks with a window) and
    ``window_fallback`` (1 where the front was too little in view for the default
    windows, :func:`_streak_grid`) and ``centred`` (1 where u is the centreline's from
    the rows' speeds at `offsets` [px] (n_rows,) from it, :func:`_centre_speed`); or,
    with no measurement, why (a str:
    :data:`_NO_PASSAGE`, :data:`_NO_BODY`, :data:`_NO_PEAK`).
    """
    if k.ndim == 2:
        k = k[:, None, :]
    pick = _streak_rows(k.shape[1])
    k = k[:, pick]  # neighbouring rows share grains (2-6 px)
    if offsets is not None:
        offsets = np.asarray(offsets, dtype=float)[pick]
    nt, nr, nx = k.shape
    sgn = 1.0 if b > 0 else -1.0
    f = max(1, int(round(0.5 / abs(b))))                     # front moves ~0.5 px per step
    # a fast front (> 0.5 px/frame, f = 1) gets shorter windows, so that it still moves
    # <= wt/2 px per window and the shear of the fastest streaks searched stays small
    wt_asked = wt
    wt = wt0 = int(np.clip(round(wt * 0.5 / (abs(b) * f)), 8, wt))
    nb = nt // f
    if nb < 8:
        return _NO_PASSAGE
    kb = k[: nb * f].reshape(nb, f, nr, nx).mean(axis=1)
    tb = np.arange(nb) * f + 0.5 * (f - 1)                   # frame of each step
    xf = a + b * tb                                          # front [px] at each step
    # the strip in the frame of the front: S(j, xi) = kb(j, xf(j) - sgn xi)
    lo_r, hi_r = _U_RATIO_RANGE
    vmax = abs(b) * f * max(abs(1 - lo_r), abs(1 - hi_r))     # |d xi / d step| searched
    n_wx = int(min(depth_px, nx)) // wx + 1
    grid = _streak_grid(xf, nx, sgn, vmax, wx=wx, wt=wt, n_wx=n_wx) if n_wx >= 2 else None
    if grid is None:
        return _NO_BODY
    wt, off, pad, xi, inside, blk_i, j2_i = grid
    cnt = np.maximum(inside.sum(axis=0), 1)
    # each step is one row of the plot: cubic-spline interpolation along x only, at
    # xf - sgn xi (xi = -pad, -pad + 1, ...)
    strips = [np.where(inside, _spline_rows_at(kb[:, r], xf + sgn * pad, xi.size, step=-int(sgn)),
                       0.0) for r in range(nr)]
    # remove what moves with the front (the avalanche's brightness profile, its shading):
    # it is common to the band's rows, so its estimate is the rows' mean time-average.
    # A row's own time-average would also hold its grains, averaged over their travel
    # relative to the front (a few grain sizes on a short plot: 14 px for 400 frames of
    # the slow bead preset); subtracting that leaves a stationary copy of the row's own
    # texture that pulls its streak speed away from u_f (0.6-0.8 % low on such a plot,
    # with every grain at exactly u_p). The rows' mean holds 1/nr of each row's grains
    # (a residual bias ~1/nr of that), and stationary features still cancel exactly
    prof = sum(s.sum(axis=0) for s in strips) / (nr * cnt)
    # the body's samples behind the front, for the rows' texture correlation
    # (_texture_corr): rows closer than a grain share grains
    body = inside & ((xi >= wx // 2) & (xi <= n_wx * wx))[None, :]
    coefs, tex = [], []
    for strip in strips:
        strip = np.where(inside, strip - prof[None, :], 0.0)
        if offsets is not None:
            tex.append(np.where(body, strip, 0.0))
        # float32 coefficients: the coherence is a ratio of sums of squares over a window
        # (<= 512 samples), good to ~1e-6 in float32, where the speeds searched differ by 2 %
        coefs.append(_spline_coefs(strip, mode="mirror").astype(np.float32))
    del strips
    ncoef = coefs[0].shape[1]                                # padded row length
    # windows: wt steps x wx px, non-overlapping in time, every sample inside the frame
    # (_streak_grid). The first wx px behind the detected edge are left out: there the
    # front's own transition (grains thrown ahead of a sand front, the acceleration zone
    # of beads) mixes with the body. Windows overlap by half along xi (a finer profile)
    lo_x = np.arange(1, 2 * n_wx - 1) * (wx // 2)               # j2 = 1 .. 2 n_wx - 2
    jc = off + blk_i * wt + 0.5 * (wt - 1)                     # step of window centres
    xc = lo_x[j2_i] + 0.5 * wx                                 # xi of window centres
    block = blk_i                                              # time block of each window

    def coherence(ratios: np.ndarray, idx: np.ndarray, *, centre: np.ndarray | None = None,
                  steps: int = wt) -> np.ndarray:
        """(n_windows, n_rows, n_ratios) coherences of the windows `idx` in each row for
        speeds u = ratio u_f, each (window, row) normalised to sum 1 over the speeds; the
        windows `steps` long centred at steps `centre` (by default their own)."""
        c = _coherence(coefs, ncoef, jc[idx] if centre is None else centre, xc[idx],
                       v=(b - ratios * b) * f * sgn, pad=pad, wt=steps, wx=wx)
        return c / np.maximum(c.sum(axis=2, keepdims=True), 1e-300)

    ratios = np.exp(np.linspace(math.log(lo_r), math.log(hi_r), 21))
    dlog = math.log(ratios[1] / ratios[0])
    # the coarse speed profile from <= 8 time blocks spread over the plot (it only
    # chooses the plateau); the fine search then uses every window of the plateau
    ublk = np.unique(block)
    coarse_blocks = ublk[np.unique(np.linspace(0, ublk.size - 1, min(8, ublk.size)).round().astype(int))]
    ic = np.flatnonzero(np.isin(block, coarse_blocks))
    c = coherence(ratios, ic)

    def peak(curve: np.ndarray, grid: np.ndarray, dl: float):
        """The speed ratio at the peak of each curve (..., n_grid), sub-bin (parabola)."""
        curve = np.asarray(curve)
        jm = np.argmax(curve, axis=-1)
        return grid[jm] * np.exp(_parabolic_peaks(curve, jm) * dl)

    # the speed profile behind the front: one speed per xi bin (the summed coherence of
    # its windows over the rows), bootstrapped over the units (time block, row): each
    # block of a row holds its own grains; the windows of one block overlap along xi
    bins = np.unique(xc)
    units = _profile_units(c, np.searchsorted(bins, xc[ic]),
                           np.searchsorted(coarse_blocks, block[ic]),
                           bins.size, coarse_blocks.size)    # (bin, unit, ratio)
    prof, boot = _profile_speeds(units, lambda cur: peak(cur, ratios, dlog), rng)
    plateau = bins[_plateau(prof, boot)]
    sel = np.isin(xc, plateau)
    fine = prof[np.isin(bins, plateau)].max() * np.exp(np.linspace(-1.5, 1.5, 13) * dlog)
    dfl = math.log(fine[1] / fine[0])
    isel = np.flatnonzero(sel)
    # the fine search on windows of up to m consecutive time blocks of a bin joined into
    # one (_joined_blocks): a window's streak speed is read from samples interpolated
    # between pixels, and where the texture is fine (grains of ~1 px or finer: aliased)
    # that favours lines through whole pixels, integer px/frame in the lab, by up to
    # ~1/duration px/frame: a fast front's windows, shortened (to 8-16 frames) for the
    # shear of the fastest speeds searched, read u_p 0.95 px/frame +6.7 % and 4.04 -4.7 %
    # on the sweep's bead clips. The fine speeds shear less: their windows get back the
    # `wt_asked` steps asked for (m blocks of the shortened length `wt0`, and no more
    # than keep the fine speeds' samples over m blocks as close to a window as the
    # fastest speeds' over one, `pad`); a longer window averages the interpolation's
    # phase over more of its cycle. Windows not shortened for the shear (fronts slower
    # than 0.5 px/frame; those shortened only to fit the body seen) are not joined
    v_fine = float(np.abs(b - fine * b).max()) * f
    m = max(1, min(int(vmax // v_fine) if v_fine > 0 else 1, -(-wt_asked // wt0)))
    run, first, length = _joined_blocks(block[isel], xc[isel], m)
    one = np.empty(first.size, np.intp)
    one[run] = isel                                            # a window of each run

    def joined(speeds: np.ndarray) -> np.ndarray:
        """(n_sel, nr, n_speeds) coherences of the runs, each window given its run's
        (its n_blk windows weigh what they weighed apart)."""
        cr = np.empty((first.size, nr, speeds.size))
        for n_blk in np.unique(length):
            r_idx = np.flatnonzero(length == n_blk)            # the runs of n_blk blocks
            cr[r_idx] = coherence(speeds, one[r_idx], centre=off + first[r_idx] * wt
                                  + 0.5 * (n_blk * wt - 1), steps=int(n_blk * wt))
        return cr[run]

    cf = joined(fine)                                          # (n_sel, nr, 13)
    ratio = float(peak(cf.sum(axis=(0, 1)), fine, dfl))
    if m > 1 and lo_r * math.exp(dlog) < ratio < hi_r * math.exp(-dlog):
        # a window m times as long has a coherence peak m times as narrow in speed: a
        # parabola through the grid's three highest speeds (3.7 % apart) is then pulled
        # towards the grid's nearest speed (+0.13 % on every joined window alike of a
        # band of 1 px grains at 3 px/frame). Again on a grid m times as fine about it
        fine = ratio * np.exp(np.linspace(-6.0, 6.0, 13) * dfl / m)
        dfl = math.log(fine[1] / fine[0])
        cf = joined(fine)
        ratio = float(peak(cf.sum(axis=(0, 1)), fine, dfl))
    if not lo_r * math.exp(dlog) < ratio < hi_r * math.exp(-dlog):
        # the coherence is largest at an end of the speeds searched: no streak peak (a
        # clip cut before the body's streaks, or a wrong front), not a measurement
        return _NO_PEAK
    # 95 % interval: bootstrap over the plateau's units (time block, row)
    # (a unit is m time blocks: the joined windows' span)
    chunks = np.unique(block[isel] // m)
    uid = (np.searchsorted(chunks, block[isel] // m)[:, None] * nr + np.arange(nr)[None, :]).ravel()
    n_u = chunks.size * nr
    counts = rng.multinomial(n_u, np.full(n_u, 1.0 / n_u), size=n_boot).astype(float)
    rb = peak(counts[:, uid] @ cf.reshape(-1, fine.size), fine, dfl)
    # (with fewer units the percentiles are too narrow: _few_units; with one, nothing
    # to resample, no interval)
    lo, hi = (ratio + _few_units(n_u) * (np.percentile(rb, [2.5, 97.5]) - ratio) if n_u > 1
              else (math.nan, math.nan))
    centred = 0
    if offsets is not None:
        # the band's speed is its rows' mean; the paper's u_p is the centreline's. Where
        # the speed falls off across the band (the margins creep), the centre's value
        # from an even fit of the rows' speeds, when the data tell the fall-off from noise
        grid, cr = fine, cf
        top = np.argmax(cr.sum(axis=0), axis=1)
        if np.any((top == 0) | (top == fine.size - 1)):
            # a row's peak beyond the band's grid (the grid is about the band's speed; a
            # margin slower or a centre faster than that by more than its half-width):
            # the rows again on a grid of the same steps three times as wide
            grid = ratio * np.exp(np.linspace(-18.0, 18.0, 37) * dfl)
            cr = joined(grid)
        cen = _centre_speed(cr, offsets, lambda cur: peak(cur, grid, dfl), ratio, lo, hi,
                            corr=_texture_corr(tex, body))
        if cen is not None:
            ratio, lo, hi = cen
            centred = 1
    # each window's own speed (the distribution): fine where it was searched, else coarse
    rw = np.full(jc.size, np.nan)
    rw[ic] = peak(c.sum(axis=1), ratios, dlog)
    rw[isel] = peak(cf.sum(axis=1), fine, dfl)
    keep = np.isfinite(rw)
    jc, xc, rw, sel = jc[keep], xc[keep], rw[keep], sel[keep]
    tw = np.interp(jc, np.arange(nb), tb)
    xw = a + b * tw - sgn * xc
    win = np.column_stack([tw, xw, xc, rw * b, sel.astype(float)])
    geo = {"window_frames": int(wt * f), "window_blocks": int(np.unique(block).size),
           "window_fallback": int(off > 0 or wt < wt0), "centred": centred}
    return ratio * b, lo * b, hi * b, win, geo


def _texture_corr(tex: list, body: np.ndarray) -> np.ndarray:
    """(n_rows, n_rows) correlation of the band rows' textures `tex` (each (n_steps,
    n_xi), zero outside `body`), each sample about its row's mean over time at its
    distance behind the front and then about its row's mean over that step's body (a
    row's own stationary shading and what a step holds in common are left out)."""
    n_t = np.maximum(body.sum(axis=0), 1)
    n_x = np.maximum(body.sum(axis=1), 1)
    flat = []
    for v in tex:
        v = np.where(body, v - (v.sum(axis=0) / n_t)[None, :], 0.0)
        v = np.where(body, v - (v.sum(axis=1) / n_x)[:, None], 0.0)
        flat.append(v.ravel())
    g = np.stack(flat)
    g = g @ g.T
    dg = np.sqrt(np.maximum(np.diag(g), 1e-300))
    return g / np.outer(dg, dg)


def _centre_speed(cf: np.ndarray, c: np.ndarray, peak, band: float, lo: float, hi: float, *,
                  corr: np.ndarray | None = None):
    """The streak speed on the centreline, from the band rows' own speeds, or None.

    The band's speed (`band`, the peak of the coherence summed over its rows) stands for
    its rows' speeds together; where the surface speed falls off across the avalanche
    (its margins creep: ``u(c) ~ u_0 - k c^2`` near the centre) it reads low, by ``k
    h^2 / 3`` for the mean of a band of half-width ``h`` and more where the rows' narrow
    coherence peaks (long windows) sum to a curve whose highest peak is that of a pair
    of outer rows. Each row's speed ``u_r`` is the peak of its own summed coherence; the
    centre's ``u_0`` is the intercept of the least-squares line of ``u_r`` against
    ``c_r^2`` (an even profile about the centreline; the rows see the same windows, and
    equal weights keep the intercept's weights fixed by the rows' places). The fit's
    difference from the rows' mean, ``d = -k mean(c^2)``, has a standard error ``se``
    from the fit's residuals (an error common to every row, such as the front's or a
    time block's, leaves ``k`` and the residuals alone). ``u_0`` is taken only where
    the centre is faster than the rows' mean by more than ``t se`` (``t`` Student's
    97.5 % point): the speed really falls off towards the margins. A speed uniform
    across keeps the band's speed but on the 2.5 % of plots whose rows' noise alone
    passes that test (the intercept is ~1.5 times as noisy as the mean of six rows
    evenly across the band, so a break-even of the mean squared error, ``d > se``, took
    it on 3 of 12 uniform slow bead bands and their rms error went 0.12 -> 0.28 %).
    One-sided: the surface of a flow between creeping margins is fastest on its
    centreline, and a centre slower than the margins is the rows' noise.

    Rows closer than a grain share grains, and their errors vary smoothly across like a
    profile: on the 400-case sweep of ``tests/altgen.py`` (uniform across) the residuals
    taken as independent passed the fit on 15 of 390 clips (bead case 2 +0.31 -> +0.89
    %). With `corr`, the rows' errors are taken as correlated as their textures are
    (:func:`_texture_corr`, R): the residuals' sum of squares has expectation ``sigma^2
    tr(M R)`` (M the projection on the residuals) and ``d = a' u`` a variance ``sigma^2
    a' R a``, with Satterthwaite's ``tr(M R)^2 / tr((M R)^2)`` degrees of freedom
    (``n_rows - 2`` and the independent rows' ``se`` when R = I); ``se`` is the larger
    of that and the independent rows' (a texture correlation measured near zero is no
    evidence of rows more independent than independent). This replaces a bootstrap over
    the plot's time chunks, which stood in for the shared grains but with the 1-3
    chunks of a short clip (92-157 frames of blind sweep cases 42, 55, 57) could not
    tell a profile from noise (Student's 97.5 % point of 4.3 for three; one chunk, no
    test at all): those kept the band's speed, u_p -3.6, -3.6, -3.2 %.
    Its interval is the band's (`lo`, `hi`: what is common to the rows) about ``u_0``,
    each side widened in quadrature by ``t se``.

    Parameters
    ----------
    cf : ndarray, (n_windows, n_rows, n_speeds)
        Coherences of the fine search's windows in each row, normalised per window.
    c : ndarray, (n_rows,)
        Distance of each row from the centreline [px].
    peak : callable
        Curves (..., n_speeds) -> the speed at their peak [u/u_f].
    band, lo, hi : float
        The band's speed and its 95 % interval [u/u_f].
    corr : ndarray, (n_rows, n_rows), optional
        Correlation of the rows' textures [1]; without it, the rows' errors are taken
        as independent.

    Returns
    -------
    (u_0, low, high) [u/u_f], or None where the band's speed stands: fewer than 4 rows
    (too few residuals to judge the fit by), the peak of some row at an end of the
    speeds searched, or ``d <= t se``.
    """
    nr = cf.shape[1]
    s = np.asarray(c, dtype=float) ** 2
    if nr < 4 or np.ptp(s) <= 0:
        return None
    curves = cf.sum(axis=0)                                    # (n_rows, n_speeds)
    top = np.argmax(curves, axis=1)
    if np.any((top == 0) | (top == curves.shape[1] - 1)):
        return None                                            # beyond the speeds searched
    u_r = peak(curves)
    x = np.column_stack([np.ones(nr), s - s.mean()])
    coef, *_ = np.linalg.lstsq(x, u_r, rcond=None)
    res = u_r - x @ coef
    dof = nr - 2
    var_k = float(res @ res) / dof / float(((s - s.mean()) ** 2).sum())
    d = -coef[1] * s.mean()                                    # intercept - rows' mean
    q = float(special.stdtrit(dof, 0.975)) * math.sqrt(var_k) * s.mean()
    if corr is not None:
        pinv = np.linalg.pinv(x)
        a_d = -s.mean() * pinv[1]                              # d = a_d @ u_r
        mr = (np.eye(nr) - x @ pinv) @ np.asarray(corr, dtype=float)
        tr = float(np.trace(mr))
        if not tr > 0:
            return None                                        # rows all alike
        nu = tr * tr / float(np.trace(mr @ mr))
        q = max(q, float(special.stdtrit(nu, 0.975))
                * math.sqrt(float(res @ res) / tr * float(a_d @ corr @ a_d)))
    if not d > q:
        return None
    u0 = float(coef[0] + d)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return u0, math.nan, math.nan
    return u0, u0 - math.hypot(band - lo, q), u0 + math.hypot(hi - band, q)


def _joined_blocks(blk: np.ndarray, xc: np.ndarray, m: int):
    """Windows joined in time for the fine search: runs of consecutive time blocks `blk`
    (n,) at the same distance behind the front `xc` (n,) within the same span of `m`
    blocks (blocks k m .. k m + m - 1; a span with a block missing at that distance gives
    shorter runs). Returns (run (n,) the run of each window, first (n_runs,) its first
    block, length (n_runs,) its blocks); with ``m = 1`` every window is its own run."""
    order = np.lexsort((blk, blk // m, xc))
    b, x = blk[order], xc[order]
    new = np.ones(b.size, bool)
    new[1:] = (x[1:] != x[:-1]) | (b[1:] // m != b[:-1] // m) | (b[1:] != b[:-1] + 1)
    rid = np.cumsum(new) - 1
    run = np.empty(b.size, np.intp)
    run[order] = rid
    first = b[new]
    length = np.bincount(rid)
    return run, first, length


def _few_units(n: int) -> float:
    """Widening of a percentile bootstrap's 95 % interval over `n` units: Student's t
    with n - 1 degrees of freedom over the normal's 1.96, times sqrt(n / (n - 1)) (the
    bootstrap's variance of a mean is (n - 1) / n of the unbiased one): 1.03 for 48
    units (8 time blocks x 6 band rows), 1.11 for 18, 1.44 for 6 (one block); n >= 2."""
    return float(special.stdtrit(n - 1, 0.975) / 1.959963984540054 * math.sqrt(n / (n - 1)))


def _window_fit(xf: np.ndarray, nx: int, sgn: float, vmax: float, *, wx: int, wt: int,
                n_wx: int, off: int):
    """The streak windows of `wt` steps x `wx` px that fit in the view, in time blocks
    from step `off` on: (pad, xi, inside, blk_i, j2_i).

    `xf` (n_steps,) is the front [px] at each step, `sgn` the down-slope direction and
    `vmax` [px per step] the largest speed relative to the front searched; a window's
    samples along every slope searched reach `pad` px either side of it along ``xi``
    (distance behind the front, ``xi`` (n_xi,) from -pad). ``inside`` (n_steps, n_xi)
    marks the samples in the view; window (block, j2) covers steps off + block wt ..
    off + (block + 1) wt - 1 and ``xi`` from j2 wx / 2, j2 = 1 .. 2 n_wx - 2, and is
    listed (block-major) only if every one of its samples lies in the view.
    """
    pad = int(math.ceil(vmax * wt / 2)) + 2
    xi = np.arange(-pad, n_wx * wx + pad, dtype=float)
    xx = xf[:, None] - sgn * xi[None, :]
    inside = (xx >= 0) & (xx <= nx - 1)
    n_blk = (xf.size - off) // wt
    # (block, xi column): the column in the view over the whole block
    col_in = inside[off:off + n_blk * wt].reshape(n_blk, wt, xi.size).all(axis=1)
    out_cum = np.concatenate([np.zeros((n_blk, 1), int), np.cumsum(~col_in, axis=1)], axis=1)
    lo_x = np.arange(1, 2 * n_wx - 1) * (wx // 2)
    ok = (out_cum[:, lo_x + wx + 2 * pad] - out_cum[:, lo_x]) == 0   # (block, j2)
    blk_i, j2_i = np.nonzero(ok)
    return pad, xi, inside, blk_i, j2_i


def _streak_grid(xf: np.ndarray, nx: int, sgn: float, vmax: float, *, wx: int, wt: int,
                 n_wx: int):
    """The streak windows' geometry: (wt, off, pad, xi, inside, blk_i, j2_i) of
    :func:`_window_fit`, or None when no window fits in the view.

    First the windows of `wt` steps in blocks from the first step (where they fit, as
    before: the results where the front is well into view are unchanged). Where none
    fits (the front only a little way into the view: a window's samples along the
    fastest slopes searched reach ~1.5 wt px of front travel behind its core), the
    blocks end at the last step instead (the front furthest into view; the steps left
    over come first), and then windows of half as many steps (down to 8; the shear of
    the slopes searched, and so `pad`, halves with them), with the depth searched no
    deeper than the body seen: the first such geometry whose windows span at least two
    time blocks (so that the bootstrap resamples the grains' passage in time, not only
    the band's rows), else the first with any window. Fewer and shorter windows give a
    wider bootstrap interval of their own.
    """
    n = xf.size
    fit = _window_fit(xf, nx, sgn, vmax, wx=wx, wt=wt, n_wx=n_wx, off=0)
    if fit[3].size:
        return (wt, 0) + fit
    seen = float(xf.max() if sgn > 0 else nx - 1 - xf.min())    # body in view [px]
    n_wx = min(n_wx, max(2, int(seen) // wx + 1))
    first = None
    w = wt
    while True:
        if w <= n:
            off = n - (n // w) * w
            fit = _window_fit(xf, nx, sgn, vmax, wx=wx, wt=w, n_wx=n_wx, off=off)
            if fit[3].size:
                if np.unique(fit[3]).size >= 2:
                    return (w, off) + fit
                first = first or (w, off) + fit
        if w == 8:
            return first
        w = max(8, w // 2)


def _profile_units(c: np.ndarray, ibin: np.ndarray, iblk: np.ndarray, n_bins: int,
                   n_blocks: int) -> np.ndarray:
    """Coherence curves `c` (n_windows, n_rows, n_speeds) summed per xi bin and unit
    (time block `iblk`, row): (n_bins, n_blocks * n_rows, n_speeds), zero where a bin
    has no window of that block."""
    nr = c.shape[1]
    out = np.zeros((n_bins, n_blocks, nr, c.shape[2]))
    np.add.at(out, (ibin, iblk), c)
    return out.reshape(n_bins, n_blocks * nr, c.shape[2])


def _profile_speeds(units: np.ndarray, peak, rng: np.random.Generator, n_boot: int = 200):
    """Speed of each bin from its units' summed curve (`units` of :func:`_profile_units`,
    `peak` the curve -> speed map), and `n_boot` bootstrap replicates resampling the
    units (the same draw for every bin, so differences between bins are paired):
    (prof (n_bins,), boot (n_boot, n_bins)); -inf / NaN for a bin without windows."""
    n_u = units.shape[1]
    tot = units.sum(axis=1)
    prof = np.where(tot.sum(axis=1) > 0, peak(tot), -np.inf)
    counts = rng.multinomial(n_u, np.full(n_u, 1.0 / n_u), size=n_boot).astype(float)
    cur = np.einsum("bu,iuk->bik", counts, units)              # (n_boot, n_bins, n_speeds)
    boot = np.where(cur.sum(axis=2) > 0, peak(cur), np.nan)
    return prof, boot


def _boot_sd(boot: np.ndarray) -> np.ndarray:
    """Standard deviation over the replicates (axis 0) of the finite values, (n,); NaN
    where fewer than two are finite (also a bin of one unit: every replicate alike)."""
    ok = np.isfinite(boot)
    k = ok.sum(axis=0)
    m = np.where(ok, boot, 0.0).sum(axis=0) / np.maximum(k, 1)
    var = np.where(ok, (boot - m) ** 2, 0.0).sum(axis=0) / np.maximum(k - 1, 1)
    return np.where(k > 1, np.sqrt(var), np.nan)


def _plateau(prof: np.ndarray, boot: np.ndarray) -> np.ndarray:
    """The bins of the fastest part of a speed profile behind the front, (n_bins,) bool.

    The fastest bin is the one whose speed is highest at two standard errors below it (a
    bin of a few disagreeing windows that happens to peak highest would otherwise be
    chosen). The plateau grows from it, bin by bin on either side, while a bin's speed
    is within one standard error of its difference from the fastest bin's (paired: the
    same bootstrap replicates `boot` of :func:`_profile_speeds` for every bin): there
    the bias a bin brings to the average is below the noise it takes out (the break-even
    of the mean squared error). Most of a flat plateau is averaged (each bin of it
    passes with ~84 % probability), while the bins where the surface slows down further
    behind the front (or speeds up through a bead front's acceleration zone) are left
    out as soon as the data can tell them apart. `prof` (n_bins,) is -inf and `boot`
    (n_boot, n_bins) NaN for a bin without windows; such a bin ends the plateau.
    """
    n = prof.size
    have = np.isfinite(prof)
    sd = _boot_sd(boot)
    usable = have & np.isfinite(sd)
    top = (int(np.argmax(np.where(usable, prof - 2.0 * sd, -np.inf))) if usable.any()
           else int(np.argmax(prof)))
    se = _boot_sd(boot[:, [top]] - boot)
    out = np.zeros(n, bool)
    out[top] = True
    for step in (-1, 1):
        i = top + step
        while 0 <= i < n and have[i] and prof[top] - prof[i] <= se[i]:
            out[i] = True
            i += step
    return out


_SPLINE_PAD = 4
"""Edge columns added to spline coefficient rows (:func:`_spline_coefs`): the four taps of
a sample up to 3 px outside the row then read the nearest coefficient, as
:func:`scipy.ndimage.map_coordinates` with ``mode="nearest"`` does."""


def _coherence(coefs: list, ncoef: int, jc: np.ndarray, xc: np.ndarray, *, v: np.ndarray,
               pad: int, wt: int, wx: int) -> np.ndarray:
    """(n_windows, n_rows, n_speeds): energy of the streak-aligned mean over total energy
    of the windows centred at steps `jc`, distances `xc` behind the front [px], for
    streaks moving `v` px per step relative to the front, in each band row (`coefs`,
    padded spline coefficients of the rows' strips, rows of `ncoef`): each row holds its
    own grains, so the rows are the bootstrap's units along with the time blocks."""
    dj = np.arange(wt) - 0.5 * (wt - 1)
    # a window's samples lie on its integer steps (rows) at columns
    # xc + pad + dxi + v dj = col0 + pad + m + g, m = 0 .. wx - 1, g = 0.5 + v dj: the
    # spline's fractional position and weights depend on (speed, step) only
    g = 0.5 + v[:, None] * dj[None, :]                     # (n_speeds, wt)
    gi = np.floor(g)
    w4 = _bspline3_weights(g - gi)[:, None, :, :, None].astype(coefs[0].dtype)  # (4, 1, n_speeds, wt, 1)
    col0 = np.rint(xc - 0.5 * wx).astype(np.intp)          # first xi column of a window
    row0 = np.rint(jc - 0.5 * (wt - 1)).astype(np.intp)
    start = ((row0[:, None, None] + np.arange(wt)[None, None, :]) * ncoef
             + (col0 + pad + _SPLINE_PAD - 1)[:, None, None] + gi.astype(np.intp)[None])
    num = np.zeros((jc.size, len(coefs), v.size))
    den = np.zeros((jc.size, len(coefs), v.size))
    # only material behind the front (xi >= 1 px) counts: the windows nearest the front
    # lose some samples at the fastest and slowest speeds (weights 0), the others none
    part = col0 + float(g.min()) < 1.0
    full = np.flatnonzero(~part)
    ones_x = np.ones(wx, dtype=w4.dtype)
    ones_t = np.ones(wt, dtype=w4.dtype)
    for c0 in range(0, full.size, 32):                     # 32 windows: in cache
        sel = full[c0:c0 + 32]
        for r, run in enumerate(_tap_runs(coefs, start[sel], wx)):
            smp = _taps(run, w4, wx)                       # (n, n_speeds, wt, wx)
            # energy about each step's mean, and of the mean over steps of those
            # deviations: sum (s - mu_k)^2 = sum s^2 - sum_k A_k^2 / wx, and the
            # column mean (T_m - sum_k mu_k) / wt, A_k / T_m the row / column sums
            # (sums by matrix products: numpy's reductions over 16 values are slow)
            rsum = smp @ ones_x                            # (n, n_speeds, wt)
            csum = ones_t @ smp                            # (n, n_speeds, wx)
            den[sel, r] = (np.einsum("nrkm,nrkm->nr", smp, smp)
                           - np.einsum("nrk,nrk->nr", rsum, rsum) / wx)
            csum -= (rsum @ ones_t)[..., None] / wx
            num[sel, r] = np.einsum("nrm,nrm->nr", csum, csum) / wt
    sel = np.flatnonzero(part)
    if sel.size:
        wgt = ((col0[sel, None, None, None] + np.arange(wx)[None, None, None, :])
               + g[None, :, :, None] >= 1.0).astype(float)  # (n, n_speeds, wt, wx)
        nrow = np.maximum(wgt.sum(axis=3, keepdims=True), 1.0)
        ncol = wgt.sum(axis=2)
        for r, run in enumerate(_tap_runs(coefs, start[sel], wx)):
            smp = _taps(run, w4, wx)
            smp -= (smp * wgt).sum(axis=3, keepdims=True) / nrow
            smp *= wgt
            m = smp.sum(axis=2) / np.maximum(ncol, 1.0)
            num[sel, r] = (ncol * m * m).sum(axis=2)
            den[sel, r] = (smp * smp).sum(axis=(2, 3))
    return num / np.maximum(den, 1e-300)


def _tap_runs(coefs: list, start: np.ndarray, wx: int):
    """For each band row's padded coefficients (:func:`_spline_coefs`), the wx + 3
    coefficients from each flat index in `start`: (..., wx + 3) copies."""
    for coef in coefs:
        yield np.lib.stride_tricks.sliding_window_view(coef.ravel(), wx + 3)[start]


def _taps(run: np.ndarray, w4: np.ndarray, wx: int) -> np.ndarray:
    """Cubic-spline values from runs of coefficients (:func:`_tap_runs`): sample m is
    sum_q w4[q] run[..., m + q] (the taps of the 4 coefficients around it)."""
    smp = w4[0] * run[..., 0:wx]
    for q in range(1, 4):
        smp += w4[q] * run[..., q:q + wx]
    return smp


def _bspline3_weights(t: np.ndarray) -> np.ndarray:
    """Weights (4, ...) of the cubic B-spline coefficients i - 1 .. i + 2 at i + t, 0 <= t < 1
    (the basis of :func:`scipy.ndimage.map_coordinates` with ``order=3``)."""
    t2 = t * t
    t3 = t2 * t
    return np.stack([(1.0 - t) ** 3 / 6.0, (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0,
                     (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0, t3 / 6.0])


def _spline_coefs(a: np.ndarray, *, mode: str) -> np.ndarray:
    """Cubic B-spline coefficients of every row of `a` (nr, nx) along x, float64, with
    :data:`_SPLINE_PAD` edge columns either side. Rows are kept apart: samples are only
    ever taken on a row (an integer step), where a 2-D spline reduces to the row's own 1-D
    spline exactly."""
    c = ndimage.spline_filter1d(np.asarray(a, dtype=np.float64), order=3, axis=-1, mode=mode)
    return np.pad(c, ((0, 0), (_SPLINE_PAD, _SPLINE_PAD)), mode="edge")


def _spline_rows_at(a: np.ndarray, x0: np.ndarray, n: int, *, step: int) -> np.ndarray:
    """Row j of `a` (nr, nx) at the sub-pixel columns x0[j] + step i, i = 0 .. n - 1
    (step +-1), by cubic-spline interpolation along the row, as
    :func:`scipy.ndimage.map_coordinates` (``order=3``, ``mode="nearest"``) gives it at
    integer rows: the row extended by 12 edge values and prefiltered. The columns of a
    row share one fractional part, hence one set of tap weights. Values outside
    [0, nx - 1] are finite but not those of map_coordinates (callers mask them)."""
    nr, nx = a.shape
    npad = 12
    p = np.pad(np.asarray(a, dtype=np.float64), ((0, 0), (npad, npad)), mode="edge")
    coef = ndimage.spline_filter1d(p, order=3, axis=-1, mode="nearest")
    lo = np.asarray(x0, dtype=float) - (n - 1 if step < 0 else 0)   # first column, ascending
    c0 = np.floor(lo)
    w4 = _bspline3_weights(lo - c0)[:, :, None]                   # (4, nr, 1)
    ext = n + 4                        # runs that start or end outside still gather
    coef = np.pad(coef, ((0, 0), (ext, ext)), mode="edge")
    i0 = np.clip(c0 + (npad + ext - 1), 0, coef.shape[1] - (n + 3)).astype(np.intp)
    run = np.lib.stride_tricks.sliding_window_view(coef, n + 3, axis=1)[np.arange(nr), i0]
    out = _taps(run, w4, n)
    return out if step > 0 else out[:, ::-1]



def _particle_dataset(u, lo, hi, u_f, win, *, status: str = "ok") -> xr.Dataset:
    ms = "m s-1"
    lo, hi = _with_systematic(u, lo, hi)
    ratio = u / u_f if np.isfinite(u) and np.isfinite(u_f) and u_f != 0 else math.nan
    ds = xr.Dataset(
        {
            "u_p": ((), u, _attrs(ms, "surface particle speed behind the front")),
            "u_p_low": ((), lo, _attrs(ms, "particle speed, 2.5 % bound")),
            "u_p_high": ((), hi, _attrs(ms, "particle speed, 97.5 % bound")),
            "u_p_over_u_f": ((), ratio, _attrs("1", "particle to front speed ratio")),
            "window_t": (("window",), win[:, 0], _attrs("s", "streak window centre time")),
            "window_x": (("window",), win[:, 1], _attrs("m", "streak window centre position")),
            "window_xi": (("window",), win[:, 2], _attrs("m", "streak window distance behind the front")),
            "window_u": (("window",), win[:, 3], _attrs(ms, "streak speed of the window")),
            "window_used": (("window",), win[:, 4].astype(bool),
                            _attrs("1", "window in the fastest part of the profile (gives u_p)")),
        }
    )
    ds.attrs["status"] = status
    return ds


# ----------------------------------------------------------------------------- centreline
def centreline(frames: xr.DataArray, *, tracks: xr.Dataset | None = None) -> xr.Dataset:
    """Centreline and time span of every avalanche.

    Parameters
    ----------
    frames : DataArray, dims ("t", "y", "x")
        Calibrated footage.
    tracks : Dataset, optional
        Output of :func:`granimg.lateral.measure` on the same frames (dims
        ``avalanche``, ``t``; ``area`` [m2], ``centroid_y`` [m], ``width`` [m]). By
        default it is computed; if :mod:`granimg.lateral` cannot be imported, a small
        footprint search of this module's own is used (the motion z-score of
        :func:`front_speed`, on the frames binned to <= 128 px, in 3-D connected regions).

    Returns
    -------
    Dataset, dim ``avalanche``
        ``centreline_y`` [m] (the median of the track's cross-slope centroid, i.e. the
        symmetry axis of its footprint), ``t_start``, ``t_end`` [s] (first and last frame
        with a footprint), ``width`` [m] (its largest width), ``track_ids`` (avalanche,
        piece): the ids of the track pieces joined into it (:func:`_merge_pieces`), -1
        past the last; coord ``avalanche_id``. Length 0 when there is no avalanche.
    """
    _check_frames(frames)
    if tracks is None:
        try:
            from granimg import lateral
        except ImportError:  # pragma: no cover - lateral is part of granimg
            lateral = None
        if lateral is not None and hasattr(lateral, "measure"):
            tracks = lateral.measure(frames)
        else:  # pragma: no cover
            return _footprint_centrelines(frames)
    return _track_centrelines(tracks, frames)


def _track_centrelines(tracks: xr.Dataset, frames: xr.DataArray) -> xr.Dataset:
    for v in ("area", "centroid_y"):
        if v not in tracks:
            raise MeasurementError(f"tracks: variable {v!r} is missing; pass granimg.lateral.measure(frames)")
    n = tracks.sizes.get("avalanche", 0)
    if n == 0:
        return _centreline_dataset([])
    ids = (np.asarray(tracks["avalanche_id"].values, dtype=int) if "avalanche_id" in tracks.coords
           else np.arange(n))
    t = np.asarray(tracks["t"].values if "t" in tracks.coords else frames["t"].values, dtype=float)
    area = np.asarray(tracks["area"].transpose("avalanche", "t").values, dtype=float).reshape(n, -1)
    cy = np.asarray(tracks["centroid_y"].transpose("avalanche", "t").values, dtype=float).reshape(n, -1)
    width = (np.asarray(tracks["width"].transpose("avalanche", "t").values, dtype=float).reshape(n, -1)
             if "width" in tracks else np.full_like(area, np.nan))
    lead = _track_array(tracks, "x_max", n)
    length = _track_array(tracks, "length", n)
    rows, ends, footprints = [], [], []
    for i in range(n):
        on = np.isfinite(area[i]) & (area[i] > 0) & np.isfinite(cy[i])
        if not on.any():
            continue
        footprints.append(float(np.sum(area[i][on])))   # [m2 frame]: its space-time footprint
        rows.append((ids[i], float(np.median(cy[i][on])), float(t[on].min()), float(t[on].max()),
                     float(np.nanmax(width[i][on])) if np.isfinite(width[i][on]).any() else math.nan))
        first, last = np.flatnonzero(on)[[0, -1]]
        ends.append((float(lead[i, first]), float(lead[i, last]),
                     float(np.nanmax(length[i][on])) if np.isfinite(length[i][on]).any() else math.nan))
    return _centreline_dataset(_merge_pieces(rows, float(np.median(np.diff(t))) if t.size > 1 else 0.0,
                                             ends=ends, weights=footprints))


def _track_array(tracks: xr.Dataset, name: str, n: int) -> np.ndarray:
    """A (avalanche, t) variable of the tracks as floats; NaN when the tracks lack it."""
    if name not in tracks:
        return np.full((n, tracks.sizes.get("t", 1)), np.nan)
    return np.asarray(tracks[name].transpose("avalanche", "t").values, dtype=float).reshape(n, -1)


def _merge_pieces(rows: list[tuple], dt: float, *, ends: list[tuple] | None = None,
                  weights: list[float] | None = None) -> list[tuple]:
    """Join track pieces that are one avalanche. Pieces in the same lane (centres across
    the slope closer than half the wider footprint) are joined when they overlap in time
    or are < 10 frames apart, or, whatever the gap, when the later piece continues the
    earlier one's front: its leading (down-slope) end when it appears is no more than
    half the earlier piece's largest length behind where the earlier one's was when it
    was lost (`ends`: per piece the leading end x_max [m] in its first and last frame and
    its largest length [m]). A front only moves down-slope; the next avalanche down the
    same lane enters the view from up-slope, far behind where the previous one left it.
    A tracker that loses an avalanche under heavy noise would otherwise cut it into
    windows too short to measure. The joined avalanche keeps the smallest id of its
    pieces, and its row ends with the ids of all its pieces (ascending): the lateral
    sizes, times and series of the avalanche are those of all of them
    (:func:`granimg.lateral.join`), not of the piece whose id it keeps.

    The joined centre is the pieces' centres weighted by their space-time footprints
    (`weights`: per piece its area summed over its frames [m2 frame]; by default, or
    where not positive, its duration [s]): the centroid of the joined footprint. A few
    grains thrown ahead of the front, tracked on their own inside the avalanche's
    passage, then barely move the centreline (weighted by duration, two such tracks of
    1 % of the area moved a sand avalanche's by 2.7 px, and with it the band its front
    is measured on)."""
    ends = ends if ends is not None else [(math.nan, math.nan, math.nan)] * len(rows)
    spans = [r[3] - r[2] for r in rows]
    weights = [w if w is not None and np.isfinite(w) and w > 0 else math.nan
               for w in (weights if weights is not None else [None] * len(rows))]
    if any(not np.isfinite(w) for w in weights):
        weights = spans     # one rule for all pieces: durations where a footprint is missing
    out: list[list] = []
    for r, (lead0, lead1, ln), w in sorted(zip(rows, ends, weights), key=lambda p: p[0][2]):
        lane = [g for g in out if np.nanmax([g[4], r[4], 0.0]) > 0
                and abs(g[1] - r[1]) < 0.5 * np.nanmax([g[4], r[4], 0.0])]
        # a piece near in time joins that avalanche; otherwise only the lane's latest
        # avalanche can be continued (a later one down the lane supersedes it)
        near = [g for g in lane if r[2] <= g[3] + 10 * dt]
        if not near and lane:
            g = max(lane, key=lambda g: g[3])
            if all(np.isfinite([g[6], lead0, g[7]])) and lead0 >= g[6] - 0.5 * g[7]:
                near = [g]                                 # the same front, further down
        if near:
            g = near[0]
            g[1] = (g[1] * g[8] + r[1] * w) / max(g[8] + w, 1e-300)
            g[8] += w
            if r[3] > g[3] and np.isfinite(lead1):
                g[6] = lead1
            g[7] = float(np.fmax(g[7], ln))     # NaN where neither is known
            g[0], g[3], g[4] = min(g[0], r[0]), max(g[3], r[3]), np.nanmax([g[4], r[4], 0.0])
            g[9].append(int(r[0]))
        else:
            out.append(list(r[:5]) + [lead0, lead1, ln, w, [int(r[0])]])
    return [tuple(g[:5]) + (tuple(sorted(g[9])),) for g in sorted(out, key=lambda g: g[0])]


def _centreline_dataset(rows: list[tuple]) -> xr.Dataset:
    """Rows (id, centre y [m], t_start [s], t_end [s], width [m][, piece ids]) as the
    centreline Dataset; ``track_ids`` (avalanche, piece) are the ids of the track pieces
    joined into each avalanche (:func:`_merge_pieces`), -1 past the last (its own id
    alone when a row does not list them)."""
    arr = np.asarray([r[:5] for r in rows], dtype=float).reshape(-1, 5)
    pieces = [tuple(r[5]) if len(r) > 5 else (int(r[0]),) for r in rows]
    ids = np.full((len(rows), max([len(q) for q in pieces] + [1])), -1, dtype=np.int64)
    for i, q in enumerate(pieces):
        ids[i, :len(q)] = q
    ds = xr.Dataset(
        {
            "centreline_y": ("avalanche", arr[:, 1], _attrs("m", "centreline cross-slope position")),
            "t_start": ("avalanche", arr[:, 2], _attrs("s", "first frame of the avalanche")),
            "t_end": ("avalanche", arr[:, 3], _attrs("s", "last frame of the avalanche")),
            "width": ("avalanche", arr[:, 4], _attrs("m", "largest footprint width")),
            "track_ids": (("avalanche", "piece"), ids,
                          _attrs("1", "ids of the lateral track pieces joined into the "
                                 "avalanche (-1: none)")),
        },
        coords={"avalanche_id": ("avalanche", arr[:, 0].astype(int))},
    )
    ds["avalanche_id"].attrs.update(_attrs("1", "avalanche number"))
    return ds


def _footprint_centrelines(frames: xr.DataArray) -> xr.Dataset:
    """Fallback footprints: 3-D connected regions of the motion z-score (binned frames)."""
    ny, nx = frames.sizes["y"], frames.sizes["x"]
    c = max(1, int(math.ceil(max(ny, nx) / 128)))
    small = frames.astype(np.float32).coarsen(t=2, y=c, x=c, boundary="trim").mean()
    v = np.asarray(small.values, dtype=np.float64)
    nt = v.shape[0]
    w = min(16, max(2, nt // 4))
    flat = v.reshape(nt, -1)
    z = _motion_z(flat - flat.mean(), w).reshape(v.shape)
    mask = ndimage.binary_opening(z > _Z_THRESHOLD, structure=np.ones((3, 3, 3), bool))
    lab, n = ndimage.label(mask)
    rows = []
    if n:
        sizes = ndimage.sum_labels(mask, lab, index=np.arange(1, n + 1))
        yc = np.asarray(small["y"].values, dtype=float)
        tc = np.asarray(small["t"].values, dtype=float)
        for i in np.flatnonzero(sizes >= max(64, 1e-4 * mask.size)):
            tt, yy, _ = np.nonzero(lab == i + 1)
            if np.ptp(tt) < 8:
                continue
            centres = [0.5 * (yc[yy[tt == j]].min() + yc[yy[tt == j]].max()) for j in np.unique(tt)]
            rows.append((len(rows), float(np.median(centres)), float(tc[tt.min()]),
                         float(tc[tt.max()]), float(np.ptp(yc[yy]))))
    return _centreline_dataset(rows)


# ----------------------------------------------------------------------------- measure
def measure(
    frames: xr.DataArray,
    *,
    row: float | None = None,
    tracks: xr.Dataset | None = None,
    method: FrontMethod = "radon",
    band: float | None = None,
) -> xr.Dataset:
    """Front and particle speeds of every avalanche in a video (the paper's Fig. 3).

    Parameters
    ----------
    frames : DataArray, dims ("t", "y", "x")
        Calibrated footage (``x`` [m] down-slope, ``y`` [m] across, ``t`` [s]); dask
        frames are streamed chunk by chunk.
    row : float, optional
        Cross-slope position [m] of the centreline (experiment.toml ``[centreline] row``
        converted to metres). By default each avalanche's own, from its track.
    tracks : Dataset, optional
        :func:`granimg.lateral.measure` of the same frames: places each avalanche's
        centreline (unless `row` is given) and time window. Computed when neither `row`
        nor `tracks` is given. With `row` and no tracks, the whole video is one window.
    method : {"radon", "hough", "fit"}, default: "radon"
        Front line detector (:func:`front_speed`).
    band : float, optional
        Width [m] of the band across the centreline; by default a quarter of the
        avalanche's width from its track (5-41 px), 15 px without tracks. The front edge
        is pooled over sub-bands of the track's whole width (at least the
        band; :func:`_pooled_edges`), each aligned on the centre's edge.

    Returns
    -------
    Dataset, dim ``avalanche`` (coord ``avalanche_id``)
        ``u_f``, ``u_f_low``, ``u_f_high``, ``u_p``, ``u_p_low``, ``u_p_high`` [m s-1]
        (95 % intervals), ``u_p_over_u_f`` [1], ``u_f_fit`` [m s-1], ``centreline_y``
        [m], ``t_start``, ``t_end`` [s], the fitted front line ``front_x0`` [m] (at
        ``t = 0``) with slope ``u_f``; ``track_ids`` (avalanche, piece): the ids of the
        `tracks` pieces joined into each avalanche, -1 past the last (see
        :func:`_merge_pieces`); ``kymograph`` (avalanche, t, x) [counts], NaN
        outside each avalanche's time window; ``front_x`` (avalanche, t) [m], the
        detected front points; ``front_status`` (avalanche): ``"ok"``, or why u_f is
        NaN (``"no front found"``, ``"window shorter than 16 frames"``);
        ``particle_status`` (avalanche): ``"ok"``, or why u_p is NaN (as
        ``front_status``, or the ``attrs["status"]`` of :func:`particle_speed`); the
        streak windows (avalanche, window): ``window_t`` [s],
        ``window_x`` [m], ``window_xi`` [m], ``window_u`` [m s-1], ``window_used``.
        With no avalanche the dim ``avalanche`` has length 0 and
        ``attrs["status"] == "no avalanche"``; no velocity is invented.

    Raises
    ------
    MeasurementError
        Uncalibrated frames, a centreline outside the frame, bad tracks.

    Examples
    --------
    >>> frames = cal.apply(granimg.open_frames("run42.cine"))   # doctest: +SKIP
    >>> res = measure(frames)                                    # doctest: +SKIP
    >>> float(res.u_p_over_u_f[0])                               # doctest: +SKIP
    1.41
    """
    _check_frames(frames)
    if method not in ("radon", "hough", "fit"):
        raise MeasurementError(f"method = {method!r}; expected 'radon', 'hough' or 'fit'")
    t = np.asarray(frames["t"].values, dtype=float)
    if row is not None and tracks is None:
        lines = _centreline_dataset([(0, float(row), float(t[0]), float(t[-1]), math.nan)])
    else:
        lines = centreline(frames, tracks=tracks)
        if row is not None:
            lines["centreline_y"][:] = float(row)
    n = lines.sizes["avalanche"]
    if n == 0:
        return _empty_result(frames)
    ys = [float(y) for y in lines["centreline_y"].values]
    bands = [band if band is not None else _default_band(frames, wd)
             for wd in lines["width"].values]
    windows = _time_windows(lines, t)
    fronts = [_front_band(frames, wd) for wd in lines["width"].values]

    def one(i: int):
        # one avalanche's band over its own window: memory is bounded by the longest
        # avalanche (times the threads), not by how many a long video holds
        (kymo,), (slab,) = _kymographs(frames, [ys[i]], band=[bands[i]], slabs=True,
                                       windows=[windows[i]])
        front = part = None
        if kymo.sizes["t"] >= 16:
            dt, dx = _check_kymo(kymo)
            k, gain, shift = _steady(np.asarray(kymo.values, dtype=np.float64))
            rows = _steady_band(np.asarray(slab.values), gain, shift)  # as read; steady row by row
            offsets = _row_offsets(slab, kymo)

            def front_rows(plan):
                # the rows of the front band's sub-bands to pool, read in one pass only
                # when the centre band's front is too uncertain (a slow or short front:
                # see _sub_bands_needed); plan() gives how many sub-bands and what
                # fraction of the front band (see _ridge): (_Rows, groups) or None
                if not fronts[i] > bands[i]:
                    return None
                max_groups, width = plan()
                if not width * fronts[i] > bands[i]:
                    return None
                idx, _ = _band_rows(frames, ys[i], width * fronts[i])
                if idx.size < 2 * _GROUP_ROWS:
                    return None
                groups = _pick_groups(idx.size, max_groups)
                i0, i1 = windows[i]
                sub = frames.data[i0:i1][:, idx[np.concatenate(groups)], :]
                raw = np.asarray(sub.compute() if hasattr(sub, "compute") else sub)
                ends = np.cumsum([g.size for g in groups])
                local = [np.arange(e - g.size, e) for g, e in zip(groups, ends)]
                return _Rows(raw, gain, shift, rows.phase), local

            front = _front_kernel(kymo, k, dt, dx, method=method, rng=_rng(0), band_rows=rows,
                                  front_rows=front_rows)
            def particles(front: xr.Dataset) -> xr.Dataset:
                return _particle_from(rows, kymo, front, dt, dx, depth=None, window_px=16,
                                      window_steps=32, n_boot=400, rng=_rng(0),
                                      offsets=offsets)

            median_level, arrival = False, None
            if front.attrs.get("front_found"):
                part = particles(front)
                streak = _streak_like(front, part)
                if streak:
                    arrival = _arrival_line(kymo, k, dt, dx, rng=_rng(0))
                if streak and _arrival_instead(kymo, k, *arrival, front, part, dt, dx):
                    # the line moves with the body's grains, and the columns' arrivals
                    # (which no streak inside the body moves) lie on a line that does
                    # not, with static material ahead all along, and leads it: the
                    # front (see _arrival_instead)
                    front = arrival[0]
                    part = particles(front)
                elif streak:
                    # the line moves with the body's grains: a streak, whose edge a level
                    # above the body's median can follow all along; the front again at
                    # the median's level (see _streak_like), taken if it leads the streak
                    # (the front is the leading edge of all that moves)
                    again = _front_kernel(kymo, k, dt, dx, method=method, rng=_rng(0),
                                          band_rows=rows, front_rows=front_rows,
                                          median_level=True)
                    if (again.attrs.get("front_found") and not _streak_like(again, part)
                            and _front_leads(kymo, again, front, dt, dx, k.shape)):
                        front, median_level = again, True
                        front.attrs["median_level"] = 1
                        part = particles(front)
                    elif front.attrs.get("background_peak"):
                        # found only with the body filling most of the plot, and still
                        # moving with the grains: no leading edge in view tells the
                        # front from a streak there; no front rather than a streak's
                        # speed (a bead clip of the sweep read u_f -31 % so)
                        front = _no_front(kymo)
                        part = None
            lag_px = _slow_body_lag(front, part, dt, dx)
            if lag_px is not None:
                # a body much slower than its front: its grains barely move over the
                # indicator's lag of 3 px of front travel, so the front again with a lag
                # over which they move ~3 px (see _slow_body_lag)
                again = _front_kernel(kymo, k, dt, dx, method=method, rng=_rng(0),
                                      band_rows=rows, front_rows=front_rows, lag_px=lag_px,
                                      median_level=median_level)
                if again.attrs.get("front_found") and _front_leads(kymo, again, front, dt, dx,
                                                                   k.shape):
                    front = again
                    front.attrs["lag_px"] = lag_px
                    if median_level:
                        front.attrs["median_level"] = 1
                    part = particles(front)
            if (front.attrs.get("front_found") and front.attrs.get("front_from") != "arrival"
                    and (_streak_like(front, part)
                         or not np.isfinite(float(part["u_p"])))):
                # the front finally taken still moves with the body's grains, or no
                # streak could be measured behind it (the grains' speed along a wrong
                # front is no evidence either way: a bead clip's first line read u_p
                # -25 %): the columns' arrivals once more, against this line
                if arrival is None:
                    arrival = _arrival_line(kymo, k, dt, dx, rng=_rng(0))
                if _arrival_instead(kymo, k, *arrival, front, part, dt, dx):
                    front = arrival[0]
                    part = particles(front)
        return kymo, front, part

    # avalanches are independent (each its own seeded bootstrap): measured two at a time
    # (numpy, OpenCV and the band reads release the GIL), results in their order
    if n > 1 and _THREADS > 1:
        with ThreadPoolExecutor(max_workers=min(_THREADS, n)) as pool:
            per = list(pool.map(one, range(n)))
    else:
        per = [one(i) for i in range(n)]
    kymos = {i: kymo for i, (kymo, _, _) in enumerate(per)}
    if row is not None and tracks is None and not (per[0][1] is not None
                                                    and per[0][1].attrs.get("front_found")):
        return _empty_result(frames)  # a centreline but no front on it: no avalanche
    return _result(frames, lines, kymos, list(range(n)), windows, per)


def _default_band(frames: xr.DataArray, width: float) -> float:
    """Default band [m]: a quarter of the avalanche's width (its centre, where the front
    is straight across and the surface speed uniform), at least 5 and at most 41 pixels;
    15 pixels (3-7 grains of 2-6 px) when the width is unknown."""
    dy = float(frames.attrs.get("m_per_px") or abs(float(frames["y"][1] - frames["y"][0])))
    w = 0.25 * width if np.isfinite(width) and width > 0 else 15 * dy
    return float(np.clip(w, 5 * dy, 41 * dy))


def _front_band(frames: xr.DataArray, width: float) -> float:
    """Band [m] whose rows give the front edge: the avalanche's width, in sub-bands
    aligned on the centre's edge (:func:`_pooled_edges`; the front's curvature across it
    only shifts each sub-band's edge; a sub-band near the lateral edges whose surface
    barely moves gives no edge, :func:`_group_edge`); 0 when the width is unknown (the
    default band alone)."""
    return width if np.isfinite(width) and width > 0 else 0.0


def _time_windows(lines: xr.Dataset, t: np.ndarray) -> list[tuple[int, int]]:
    """Frame ranges [i0, i1) per avalanche: its span padded by half its duration (for the
    static state before the front), never into the span of another avalanche that
    overlaps it across the slope."""
    ys = lines["centreline_y"].values
    ts, te = lines["t_start"].values, lines["t_end"].values
    wd = np.nan_to_num(lines["width"].values, nan=0.0)
    out = []
    for i in range(ys.size):
        pad = 0.5 * (te[i] - ts[i]) + 16 * (t[1] - t[0] if t.size > 1 else 0.0)
        lo, hi = ts[i] - pad, te[i] + pad
        for j in range(ys.size):
            if j == i or abs(ys[j] - ys[i]) >= 0.5 * (wd[i] + wd[j]) and (wd[i] + wd[j]) > 0:
                continue
            if te[j] < ts[i]:
                lo = max(lo, 0.5 * (te[j] + ts[i]))
            elif ts[j] > te[i]:
                hi = min(hi, 0.5 * (te[i] + ts[j]))
        i0 = int(np.searchsorted(t, lo, side="left"))
        i1 = int(np.searchsorted(t, hi, side="right"))
        out.append((max(0, i0), min(t.size, max(i1, i0 + 1))))
    return out


_SCALARS = {
    "u_f": ("m s-1", "front speed"),
    "u_f_low": ("m s-1", "front speed, 2.5 % bound"),
    "u_f_high": ("m s-1", "front speed, 97.5 % bound"),
    "u_f_fit": ("m s-1", "front speed by robust line fit"),
    "u_p": ("m s-1", "surface particle speed behind the front"),
    "u_p_low": ("m s-1", "particle speed, 2.5 % bound"),
    "u_p_high": ("m s-1", "particle speed, 97.5 % bound"),
    "u_p_over_u_f": ("1", "particle to front speed ratio"),
    "front_x0": ("m", "front line position at t = 0"),
}


def _padded(rows: list, n: int, nt: int, nx: int):
    """(avalanche, t, x) space-time plots, NaN outside each avalanche's frames, as a dask
    array whose padding is never stored: memory is that of the avalanches' own frames, not
    n_avalanche x n_frames x n_x (a long video with many avalanches would not fit)."""
    import dask.array as da

    if n == 0:
        return np.full((0, nt, nx), np.nan, dtype=np.float32)
    planes = []
    for i0, i1, block in rows:
        parts = []
        if i0 > 0:
            parts.append(da.full((i0, nx), np.nan, dtype=np.float32, chunks=(i0, nx)))
        parts.append(da.from_array(block, chunks=block.shape))
        if i1 < nt:
            parts.append(da.full((nt - i1, nx), np.nan, dtype=np.float32, chunks=(nt - i1, nx)))
        planes.append(da.concatenate(parts, axis=0))
    return da.stack(planes, axis=0)


def _result(frames, lines, kymos, ys, windows, per) -> xr.Dataset:
    n = len(per)
    t = frames["t"]
    x = frames["x"]
    data = {name: np.full(n, np.nan) for name in _SCALARS}
    kym_rows = []  # per avalanche its own rows; the NaN padding stays lazy (see below)
    front_x = np.full((n, t.size), np.nan)
    nwin = max([p.sizes["window"] for _, _, p in per if p is not None] + [0])
    win = {k: np.full((n, nwin), np.nan) for k in ("window_t", "window_x", "window_xi", "window_u")}
    used = np.zeros((n, nwin), bool)
    status = []
    p_status = []
    for i, (kymo, front, part) in enumerate(per):
        i0, i1 = windows[i]
        kym_rows.append((i0, i1, np.asarray(kymo.values, dtype=np.float32)))
        status.append("window shorter than 16 frames" if front is None else
                      "ok" if front.attrs.get("front_found") else "no front found")
        p_status.append(status[-1] if part is None or status[-1] != "ok"
                        else part.attrs.get("status", "ok"))
        if front is not None and front.attrs.get("front_found"):
            for k in ("u_f", "u_f_low", "u_f_high", "u_f_fit", "front_x0"):
                data[k][i] = float(front[k])
            front_x[i, i0:i1] = front["front_x"].values
        if part is not None:
            for k in ("u_p", "u_p_low", "u_p_high", "u_p_over_u_f"):
                data[k][i] = float(part[k])
            m = part.sizes["window"]
            for k in win:
                win[k][i, :m] = part[k].values
            used[i, :m] = part["window_used"].values
    ds = xr.Dataset(
        {k: ("avalanche", v, _attrs(*_SCALARS[k])) for k, v in data.items()},
        coords={"avalanche_id": ("avalanche", lines["avalanche_id"].values.astype(int)),
                "t": t, "x": x},
    )
    for k in ("centreline_y", "t_start", "t_end"):
        ds[k] = ("avalanche", lines[k].values.astype(float), dict(lines[k].attrs))
    ds["track_ids"] = (("avalanche", "piece"), lines["track_ids"].values,
                       dict(lines["track_ids"].attrs))
    ds["kymograph"] = (("avalanche", "t", "x"), _padded(kym_rows, n, t.size, x.size),
                       _attrs(str(frames.attrs.get("units", "counts")), "space-time plot along the centreline"))
    ds["front_x"] = (("avalanche", "t"), front_x, _attrs("m", "detected front position"))
    ds["front_status"] = ("avalanche", np.array(status, dtype=str).reshape(n),
                          _attrs("1", "why u_f is or is not measured"))
    ds["particle_status"] = ("avalanche", np.array(p_status, dtype=str).reshape(n),
                             _attrs("1", "why u_p is or is not measured"))
    long = {"window_t": ("s", "streak window centre time"), "window_x": ("m", "streak window centre position"),
            "window_xi": ("m", "streak window distance behind the front"),
            "window_u": ("m s-1", "streak speed of the window")}
    for k, v in win.items():
        ds[k] = (("avalanche", "window"), v, _attrs(*long[k]))
    ds["window_used"] = (("avalanche", "window"), used,
                         _attrs("1", "window in the fastest part of the profile (gives u_p)"))
    ds["avalanche_id"].attrs.update(_attrs("1", "avalanche number"))
    ds["t"].attrs.update(_attrs("s", "time"))
    ds["x"].attrs.update(_attrs("m", "down-slope distance"))
    band = [kymos[y].attrs["band"] for y in ys]
    ds.attrs.update(status="ok" if n else "no avalanche", n_avalanches=n,
                    band=float(band[0]) if band else math.nan)
    return ds


def _empty_result(frames: xr.DataArray) -> xr.Dataset:
    lines = _centreline_dataset([])
    ds = _result(frames, lines, {}, [], [], [])
    ds.attrs.update(status="no avalanche", n_avalanches=0, band=math.nan)
    return ds
