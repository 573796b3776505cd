"""Heights by laser-sheet triangulation (the paper's Fig. 1 profiles).

A laser sheet meets the plane at angle ``phi`` along a line across the slope (along
``y``). A surface raised by ``dh`` moves the line along ``x`` (down-slope) by
``dh / tan(phi)``, so heights follow from the line's position::

    dh = shift_x [m] * tan(phi)

The stages:

1. :func:`line_centres` -- the line's centre ``x_line(t, y)`` [m] in every frame and
   column (one image column per ``y``), to a fraction of a pixel: each column's profile
   along ``x`` minus its median (the off-line level) is smoothed by a Gaussian matched to
   the line's own width (:func:`line_width`: from its half-maximum width, which neither
   speckle spikes nor a saturated, flat top fool), and the centre is the Gaussian three-point (log-parabola) vertex
   at the smoothed profile's maximum -- exact for a Gaussian line, whatever the
   smoothing, since a Gaussian smoothed by a Gaussian is a Gaussian. Columns whose peak is
   below ``k_sigma`` robust noise sigmas (MAD of the frame's off-line residuals) are lost
   (NaN). That peak is blended with the centroid of the raw profile over +-3 line sigmas
   (less a straight-line local background), by the weight with the least variance given
   the two estimators' scatter measured along the line on the same footage
   (:func:`_blend_weight`): speckle on the line makes the peak jitter and favours the
   centroid, texture or noise beside it makes the centroid jitter and favours the peak.
   Speckle outliers, centres off the line's local course by more than ``k_sigma``
   robust sigmas of the frame's column-to-column scatter, are rejected (NaN). Gaps are
   marked, never filled. A line on translucent grains has a one-sided tail (sub-surface
   scattering) that pulls every centre toward it: its offset from the incident centre
   is measured once per input from the phase of the columns' aligned spectrum and taken
   out (:func:`_tail_offset`; none for a symmetric line).
2. :func:`measure` -- the static-layer baseline, the sign of the shift, heights
   ``h_line(t, y)``, ``h_s``, ``h_m``, and the frozen-profile map ``h(x, y)``.

Sign of the shift
-----------------
Whether a raised surface moves the line to +x or -x depends on the side the sheet comes
from; it is never assumed. With a bare-plane reference the static layer (above the bare
plane) fixes it: ``sign = sign(median shift of the static layer from the reference)``.
Without one, the avalanche does: its deviations from the static baseline are one-signed
(an avalanche raises the surface), so ``sign`` is the sign of the mean deviation of the
points that deviate by more than ``k_sigma`` noise sigmas. Heights are
``sign * shift * tan(phi)``; the sign found is ``attrs["shift_sign"]``.

Static baseline
---------------
The static layer is the densest *sharp* plateau of line positions (it only moves by the
noise), whereas the avalanche spreads its points over many positions. The baseline is
found by mode-seeking: a robust (Tukey biweight) fit whose scale shrinks to a few noise
sigmas, of a constant offset from the reference (with one) or of a quadratic in ``y``
(without). With a reference it starts at the densest cluster of positions (5 % of the
points), at a scale from the noise measured again on the columns at that cluster (the
avalanche's flanks, stepping from column to column, overstate the noise of the whole
line); without one, at the median of all points, at a scale from their spread. The
points within ``k_sigma`` sigmas of it are the quiet points; ``h_s`` is from their
median shift from the reference. This works when the avalanche covers the line during
the whole video, as long as some of the line's length stays on the static layer.

Shake
-----
Camera shake or a wobbling sheet moves the whole line from frame to frame. On the static
layer that common shift is all there is, so it is measured there in each frame (the
lowest tight cluster of the frame's raised positions, less each column's own static
position, which static speckle sets: :func:`_frame_offsets`) and taken out before the
heights; a frame with too little of the line on the static layer takes it
from the frames around. A shake is zero-mean, so the shifts are taken about their mean
over the frames: the static layer's unshaken position is its mean position in time (not
the densest window of all frames' points pooled, which sits at the shake's mode). The
shifts are ``line_offset(t)`` [m], their robust sd ``attrs["line_jitter_m"]``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import xarray as xr
from scipy import ndimage, special

from granimg._chunks import time_chunks
from granimg._robust import MAD_TO_SIGMA, mad_sigma
from granimg._robust import median as _median
from granimg.calibration import LaserSetup
from granimg.errors import MeasurementError, NoLaserLineError

__all__ = ["line_centres", "line_width", "measure", "subpixel_peak"]



# ---------------------------------------------------------------------------- line centres
def line_centres(
    frames: xr.DataArray,
    *,
    k_sigma: float = 5.0,
    smooth_px: float | None = None,
    smooth_y_px: float = 1.0,
    centroid_weight: float | None = None,
    tail: bool = True,
    name: str = "laser_frames",
) -> xr.DataArray:
    """Sub-pixel centre of the laser line in every frame and column.

    Parameters
    ----------
    frames : DataArray, dims ("t", "y", "x")
        CALIBRATED laser-view frames; the line runs along ``y`` at a down-slope position
        ``x`` [m]. Numpy- or dask-backed (computed chunk by chunk).
    k_sigma : float, default: 5.0
        Detection and outlier threshold in robust noise standard deviations (5 sigma: a
        false peak in ~1 column in 3 million for Gaussian noise).
    smooth_px : float, optional
        Gaussian smoothing along ``x`` [px]; default: the line's own Gaussian sigma
        (:func:`line_width`), the matched filter of the line.
    smooth_y_px : float, default: 1.0
        Gaussian smoothing across columns (along ``y``) [px]: averages the speckle of
        neighbouring columns (about 20 % less centre scatter under strong speckle). It is
        not used where the line is steep (more than 0.5 px per column: an avalanche's
        flank), where it would bias the centre.
    centroid_weight : float, optional
        Weight [0-1] of the centroid in each column's centre, ``peak + w (centroid -
        peak)``; default: measured on these frames (:func:`_blend_weight`). :func:`measure`
        gives the reference the frames' weight.
    tail : bool, default: True
        Take out the offset of a one-sided (sub-surface scattering) tail: every centre is
        moved by the same amount, from where the estimator lands on the line's measured
        shape to its incident centre (:func:`_tail_offset`); a symmetric line is left
        unchanged.
    name : str
        Name of the input in error messages.

    Returns
    -------
    DataArray, dims ("t", "y")
        ``x_line`` [m]: the line centre, NaN where the line is lost or an outlier. Attrs:
        ``line_sigma_px`` (the line's Gaussian sigma), ``smooth_px``,
        ``centroid_weight`` (the weight used; 0 without smoothing), ``line_tail_offset_px``
        (the tail's offset added to every centre [px]; 0 when none is found or `tail` is
        False) and ``line_tail_sd_px`` (the standard error of the tail's part of it [px],
        NaN when not measured).

    Raises
    ------
    NoLaserLineError
        No frame holds a line (no column has a peak above the noise threshold).
    MeasurementError
        Frames not calibrated.
    """
    mpp = _check(frames, name)
    if not (np.isfinite(k_sigma) and k_sigma > 0):
        raise MeasurementError(f"laser: k_sigma = {k_sigma!r} must be a finite number > 0")
    first = np.asarray(frames.isel(t=slice(0, min(8, frames.sizes["t"]))).values, dtype=np.float32)
    sigma_line = line_width(first, k_sigma=k_sigma)
    if sigma_line is None:
        sigma_line = 1.0  # no line in the first frames; the detection below decides
    s = float(sigma_line if smooth_px is None else smooth_px)
    if not (np.isfinite(s) and s >= 0):
        raise MeasurementError(f"laser: smooth_px = {smooth_px!r} must be a finite number >= 0")
    if centroid_weight is not None and not (np.isfinite(centroid_weight)
                                            and 0 <= centroid_weight <= 1):
        raise MeasurementError(
            f"laser: centroid_weight = {centroid_weight!r} must be a number in [0, 1]")
    # the frames the line's shape is measured on (:func:`_tail_offset`), spread over the
    # input and kept as the blocks stream by (computing them again would read the whole
    # of a lazy video a second time)
    n_all = int(frames.sizes["t"])
    idx = (np.unique(np.linspace(0, n_all - 1, min(_TAIL_FRAMES, n_all)).round().astype(int))
           if tail and n_all else np.empty(0, dtype=int))
    blocks, shape_frames, start = [], [], 0
    for b in time_chunks(frames):
        b = np.asarray(b)
        here = idx[(idx >= start) & (idx < start + len(b))] - start
        if here.size:
            shape_frames.append(b[here].copy())
        start += len(b)
        blocks.append(_centres_block(b, s, float(smooth_y_px), k_sigma))
    pos = np.concatenate([p for p, _ in blocks])
    w = 0.0
    if all(c is not None for _, c in blocks):
        cen = np.concatenate([c for _, c in blocks])
        w = _blend_weight(pos, cen) if centroid_weight is None else float(centroid_weight)
        pos = np.where(np.isfinite(cen), pos + w * (cen - pos), pos)
    pos = _reject_outliers(pos, k_sigma)
    n_t = pos.shape[0]
    lost = ~np.isfinite(pos).any(axis=1)
    if n_t and lost.all():
        raise NoLaserLineError(
            f"{name}: no laser line found in any of the {n_t} frames (no column has a "
            f"peak above {k_sigma:g} x the noise); check the laser view and its calibration"
        )
    tail_off, tail_sd = 0.0, math.nan
    if tail and n_t:
        # the line's shape, once per input, from frames spread over it
        tail_off, info = _tail_offset(np.concatenate(shape_frames), pos[idx],
                                      float(sigma_line))
        tail_sd = info["sd"]
        pos = pos + tail_off
    x = np.asarray(frames["x"].values, dtype=float)
    da = xr.DataArray(
        x[0] + pos * mpp,
        dims=("t", "y"),
        coords={"t": frames["t"], "y": frames["y"]},
        name="x_line",
        attrs={"units": "m", "long_name": "laser line centre (down-slope position)",
               "line_sigma_px": float(sigma_line), "smooth_px": s,
               "frames_without_line": int(lost.sum()), "centroid_weight": float(w),
               "line_tail_offset_px": float(tail_off), "line_tail_sd_px": float(tail_sd)},
    )
    return da


def line_width(frames: np.ndarray, *, k_sigma: float = 5.0) -> float | None:
    """Gaussian-equivalent sigma [px] of the line: its median column profile's full width
    at half maximum / 2.355.

    Each column's profile (less its median, the off-line level) is aligned at the maximum
    of its lightly smoothed copy (1 px), divided by that smoothed peak, and the profiles'
    median is taken over the columns that hold a line. The half-maximum width is read on
    that median by linear interpolation. Neither a speckle spike (a single bright sample:
    the profile's curvature at its maximum made a 3 px line under fine speckle of
    contrast 0.65 read 1.5 px) nor a flat or clipped top (a saturated line: no curvature
    at all) decides the width; for a Gaussian it is the sigma (widened by the pixels'
    integration and the alignment to whole pixels).

    Parameters
    ----------
    frames : array, dims (t, y, x)
        A few laser frames.
    k_sigma : float, default: 5.0
        A column holds a line when its smoothed peak stands above `k_sigma` robust noise
        sigmas (of the smoothed residuals).

    Returns
    -------
    float or None
        The sigma [px], within 0.3-20 px; None when no line stands above the noise.
    """
    f = np.asarray(frames, dtype=np.float32)
    r = f - _median(f, axis=-1)[..., None]
    r2 = r.reshape(-1, r.shape[-1])
    rs = ndimage.gaussian_filter1d(r2, 1.0, axis=1, mode="nearest", truncate=3.0)
    noise = MAD_TO_SIGMA * float(_median(np.abs(rs))) + 1e-12
    nx = r2.shape[1]
    half = min(_WIDTH_HALF, (nx - 1) // 2)
    i = np.argmax(rs, axis=1)
    peak = rs[np.arange(len(i)), i]
    ok = (peak > k_sigma * noise) & (i >= half) & (i < nx - half)
    if half < 2 or not ok.any():
        return None
    ii = i[ok]
    win = np.arange(-half, half + 1)
    prof = _median(r2[np.flatnonzero(ok)[:, None], ii[:, None] + win] / peak[ok][:, None], axis=0)
    k = int(np.argmax(prof))
    top = prof[k]
    if not top > 0:
        return None
    below = prof < 0.5 * top
    left = np.flatnonzero(below[:k])
    right = np.flatnonzero(below[k:])
    if left.size == 0 or right.size == 0:
        return 20.0  # wider than the window
    a, b = left[-1], k + right[0]
    xl = a + (prof[a] - 0.5 * top) / (prof[a] - prof[a + 1])
    xr = b - (prof[b] - 0.5 * top) / (prof[b] - prof[b - 1])
    return float(np.clip((xr - xl) / (2.0 * math.sqrt(2.0 * math.log(2.0))), 0.3, 20.0))


#: half-width [px] of the window of the median line profile read by :func:`line_width`
#: (a line of 8 px sigma still falls to half its peak within it)
_WIDTH_HALF = 24


def subpixel_peak(left: np.ndarray, centre: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Offset [px] of a peak's vertex from its maximum sample, Gaussian three-point.

    ``delta = (ln l - ln r) / (2 (ln l - 2 ln c + ln r))``, exact for a sampled Gaussian;
    the parabola through the raw values where a sample is not positive. Clipped to
    [-0.5, 0.5] (the maximum sample is within half a pixel of the vertex).
    """
    l, c, r = (np.asarray(a, dtype=np.float64) for a in (left, centre, right))
    pos = (l > 0) & (c > 0) & (r > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ll, lc, lr = (np.log(np.where(pos, a, 1.0)) for a in (l, c, r))
        g = (ll - lr) / (2 * (ll - 2 * lc + lr))
        p = (l - r) / (2 * (l - 2 * c + r))
    d = np.where(pos, g, p)
    return np.clip(np.nan_to_num(d, nan=0.0, posinf=0.0, neginf=0.0), -0.5, 0.5)


def _nanmedian(a: np.ndarray, axis: int | None = None) -> np.ndarray:
    """``np.nanmedian(a, axis)`` of a float array, the same values, by one sort.

    numpy's takes the median of fewer than 600 values along `axis` through a masked
    array, and of more one 1-D median at a time in a Python loop; both give the mean of
    the two middle finite values (the middle one twice for an odd count), as here. NaN
    where a slice has no finite value (without numpy's warning).

    Parameters
    ----------
    a : array of float
        Not modified.
    axis : int, optional
        Reduce along this axis; by default over all values.

    Returns
    -------
    array or numpy float
        The medians, float of `a`'s dtype, `axis` removed.
    """
    a = np.asarray(a)
    if axis is None:
        a, axis = a.reshape(-1), 0
    s = np.sort(np.moveaxis(a, axis, -1), axis=-1)       # NaN sort last
    if s.shape[-1] == 0:
        return np.full(s.shape[:-1], np.nan, s.dtype)[()]
    cnt = np.count_nonzero(~np.isnan(s), axis=-1)[..., None]
    h = cnt // 2
    lo = np.take_along_axis(s, np.where(cnt % 2 == 1, h, h - 1), axis=-1)[..., 0]
    hi = np.take_along_axis(s, np.minimum(h, s.shape[-1] - 1), axis=-1)[..., 0]
    med = (lo + hi) / 2
    med = np.where(cnt[..., 0] > 0, med, np.nan).astype(s.dtype, copy=False)
    return med[()] if med.ndim == 0 else med


def _centres_block(block: np.ndarray, smooth: float, smooth_y: float,
                   k_sigma: float) -> tuple[np.ndarray, np.ndarray | None]:
    """Matched-filter peaks and centroids [px from the first column] of a block (n, ny,
    nx), each (n, ny), NaN where lost; the centroids None without smoothing (or
    :data:`_BLEND` off). Outliers are not yet rejected.

    Only a band of columns around the line is filtered: the rows' maxima (robust 2-98 %
    range over the block) plus a margin of the smoothing; the noise comes from a strip of
    the same width away from the line, filtered the same way.

    Apart from the band's bounds, every step is frame by frame, so the frames are taken
    :func:`_sub_blocks` at a time (the same numbers as the whole block at once; each
    part's float32 temporaries stay in cache: on 300 x 512 x 1024 sand frames about 25 %
    less CPU), in two passes around :func:`_tracked_peaks`, which runs on the whole
    block (its Python loop over the columns runs once).
    """
    f = np.asarray(block)
    n, ny, nx = f.shape
    margin = math.ceil(4 * max(smooth, 1.0)) + 4
    i0 = np.argmax(f, axis=2)
    lo = max(0, int(np.percentile(i0, 2)) - margin)
    hi = min(nx, int(np.percentile(i0, 98)) + margin + 1)
    del i0
    step = max(1, nx // 128)
    w = hi - lo
    if hi + margin + w <= nx:
        strips = [(hi + margin, hi + margin + w)]
    elif lo - margin - w >= 0:
        strips = [(lo - margin - w, lo - margin)]
    elif (nx - hi) + lo >= _MIN_SIDE:
        # a wide line (a saturated, flat-topped one: its smoothing is wide too) leaves no
        # strip as wide as the band on either side: the columns off the band on both
        # sides (the band's own margins keep them off the line)
        strips = [(a, b) for a, b in ((0, lo), (hi, nx)) if b > a]
    else:  # the band is most of the frame: its own majority is off the line
        strips = None
    parts = _sub_blocks(n, ny * nx)
    base = np.empty((n, ny, 1), np.float32)
    band = np.empty((n, ny, w), np.float32)
    side = band if strips is None else np.empty((n, ny, sum(b - a for a, b in strips)),
                                                np.float32)
    noise = np.empty(n, np.float32)
    seeds = np.empty((n, ny))
    for s in parts:
        fs = f[s]
        base[s] = _median(fs[:, :, ::step], axis=2)[..., None]
        band[s] = _filtered(fs[:, :, lo:hi], base[s], smooth)
        if strips is not None:
            side[s] = np.concatenate([_filtered(fs[:, :, a:b], base[s], smooth)
                                      for a, b in strips], axis=2)
        noise[s] = _column_noise(band[s], side[s])
        seeds[s] = _peaks(band[s], side[s], k_sigma, noise=noise[s])
    pos = _tracked_peaks(band, seeds, noise, half=math.ceil(2 * max(smooth, 1.0)) + 1) + lo
    blend = _BLEND and smooth > 0
    cen = np.empty((n, ny)) if blend else None
    if blend:
        # the centroid's window and background strips reach past the band: their columns too
        reach = math.ceil(_CEN_W * smooth * (1.0 + _CEN_B / _CEN_W)) + 4
        c0, c1 = max(0, lo - reach), min(nx, hi + reach)
    across = smooth_y > 0 and ny > 2
    if not (blend or across):
        return pos, cen
    for s in parts:
        p = pos[s]
        if blend:
            raw = f[s, :, c0:c1].astype(np.float32)
            raw -= base[s]
            start = p
        if across:
            # across columns too (speckle of neighbouring columns averages out), but not
            # where the line is steep (an avalanche's flank): there smoothing across y
            # would bias it
            ys = lambda a: ndimage.gaussian_filter1d(a, smooth_y, axis=1, mode="nearest",
                                                     truncate=3.0)
            pos_y = _peaks(ys(band[s]), ys(side[s]), k_sigma) + lo
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                slope = np.abs(np.gradient(pos_y, axis=1))
            steep = ~(slope <= 0.5)  # NaN neighbours count as steep
            steep = ndimage.binary_dilation(steep, structure=np.ones((1, 3), bool))
            # ... and only where the column's own profile holds the line (gaps stay gaps)
            keep = steep | ~np.isfinite(pos_y) | ~np.isfinite(p)
            if blend:  # the centroid of the same profiles as the peak
                raw_y = ys(raw)
                np.copyto(raw_y, raw, where=keep[..., None])
                raw = raw_y
                start = np.where(keep, p, pos_y)
            pos[s] = np.where(keep, p, pos_y)
        if blend:
            cen[s] = _centroid(raw, start - c0, half=_CEN_W * smooth) + c0
    return pos, cen


#: values [count] of a block's frames taken at a time by :func:`_centres_block` (a part
#: of 2**24 bytes of uint8 frames: 32 frames of 512 x 1024, whose float32 band and strip
#: temporaries fit the 2 MiB L2 cache of this machine's cores; 8-100 frames were tried)
_SUB_VALUES = 2**24


def _sub_blocks(n: int, frame_size: int) -> list[slice]:
    """Slices of ``n`` frames of `frame_size` values each, about :data:`_SUB_VALUES`
    values per slice (at least one frame)."""
    k = max(1, _SUB_VALUES // max(frame_size, 1))
    return [slice(a, min(a + k, n)) for a in range(0, n, k)]


#: combine each column's matched-filter peak with :func:`_centroid` of its raw profile,
#: weighted by their measured scatter (:func:`_blend_weight`); False: the peak alone
_BLEND = True

#: half-width of the centroid's window [line sigmas]: +-3 sigma holds 99.7 % of a
#: Gaussian line's light
_CEN_W = 3.0

#: width of the background strips just outside the centroid's window, on each side
#: [line sigmas] (at least 2 px)
_CEN_B = 4.0

#: iterations of the centroid on its own centre (at most)
_CEN_IT = 3


def _centroid(r: np.ndarray, start: np.ndarray, *, half: float) -> np.ndarray:
    """Iterated centroid [px] of each column's profile about its peak, less a local
    linear background.

    Under speckle the matched-filter peak follows the brightest speckle grains near the
    line's top; the centroid of the whole line averages all of them (on altlaser's
    speckled cases about 20-35 % less centre scatter). The ambient light's gradient
    inside a wide window would pull a bare centroid toward the brighter side, so a
    straight line is fitted (least squares) to the profile in strips of
    ``max(2, _CEN_B half / _CEN_W)`` px just outside the window on both sides and taken
    out first; what is left is clipped at 0. The window is ``c +- half`` px with
    fractional edge pixels, ``c`` the previous centre (starting at `start`); a centre
    that moves more than `half` from `start` is not taken. Texture or noise beside the
    line weighs in its outer pixels, where the matched filter gives them little weight:
    there it scatters more than the peak (a 1.4 px line beside a grain texture of 15 %
    of its peak: 0.36-0.41 px rms against 0.25-0.28), hence :func:`_blend_weight`.

    Only the columns with a peak are gathered, on a stencil of ``2 ceil(half + bw + 1)
    + 1`` samples (all that the window and its strips can reach), the sums as float32
    dot products.

    Parameters
    ----------
    r : array (n, ny, nx)
        Profiles along x less the row's off-line level (counts).
    start : array (n, ny)
        Start centres [px]: the peaks; NaN where lost.
    half : float
        Half-width of the window [px].

    Returns
    -------
    array (n, ny)
        Centres [px], NaN where `start` is NaN.
    """
    nx = r.shape[2]
    bw = max(2.0, _CEN_B * half / _CEN_W)
    K = math.ceil(half + bw + 1.0)  # |j - c| <= |k| + 1/2 must reach half + 1/2 + bw
    k = np.arange(-K, K + 1, dtype=np.float32)
    # the profiles padded with their edge samples (the stencil's samples past the ends,
    # clipped to the edge; a centre is at most `half` from its start, inside the
    # profile), so that each column's stencil is one contiguous window of them
    pad = K + math.ceil(half) + 2
    rows = np.flatnonzero(np.isfinite(start))
    if rows.size == 0:
        return np.full(start.shape, np.nan)
    rr = r.reshape(-1, nx)
    padded = np.empty((rr.shape[0], nx + 2 * pad), rr.dtype)  # np.pad's "edge", faster
    padded[:, pad : pad + nx] = rr
    padded[:, :pad] = rr[:, :1]
    padded[:, pad + nx :] = rr[:, -1:]
    win = np.lib.stride_tricks.sliding_window_view(padded, 2 * K + 1, axis=1)
    c0 = start.ravel()[rows].astype(np.float32)
    out = np.full(start.size, np.nan)
    for i in range(0, rows.size, _CEN_CHUNK):  # chunks of columns: temporaries in cache
        sl = slice(i, i + _CEN_CHUNK)
        out[rows[sl]] = _centroid_rows(win, rows[sl], c0[sl], k, nx=nx, first=pad - K,
                                       half=half, bw=bw)
    return out.reshape(start.shape)


#: columns per chunk of :func:`_centroid` (its (chunk, stencil) float32 temporaries stay
#: in cache: ~0.4 MB each; 16384: 4 % slower, all at once: 40 %)
_CEN_CHUNK = 4096


def _centroid_rows(win: np.ndarray, rows: np.ndarray, c0: np.ndarray, k: np.ndarray, *,
                   nx: int, first: int, half: float, bw: float) -> np.ndarray:
    """:func:`_centroid` of the profiles ``rows`` (counts, nx samples each) from the start
    centres `c0` [px] (float32, finite), on the stencil offsets `k` [px]; `win` (m, ., k.size)
    holds each profile's windows of ``k.size`` samples, the window at ``i + first`` the
    stencil about sample i (the samples past the profile's ends: its edge samples)."""
    c = c0
    for _ in range(_CEN_IT):
        j0 = np.floor(c + 0.5)
        j = j0[:, None] + k
        # (the stencils inside the profiles, as nearly always: no mask to apply)
        reach = int(k[-1])
        inside = (True if j0.min() - reach >= 0 and j0.max() + reach <= nx - 1
                  else (j >= 0) & (j <= nx - 1))
        # the stencil about sample j0, one window per column (rr[rows, clip(j)])
        v = win[rows, j0.astype(np.intp) + first]
        d = j - c[:, None]
        ad = np.abs(d)
        strip = (ad > half + 0.5) & (ad <= half + 0.5 + bw)
        db = np.where(strip if inside is True else strip & inside, d, np.float32(0))
        bg = (db != 0).astype(np.float32)    # d = 0 only at the centre, never a strip
        s0 = np.einsum("ij->i", bg)          # a count (exact in any order)
        s1 = db.sum(-1)
        s2 = np.einsum("ij,ij->i", db, d)
        t0 = np.einsum("ij,ij->i", bg, v)
        t1 = np.einsum("ij,ij->i", db, v)
        det = s0 * s2 - s1 * s1
        good = det > 1e-6
        b = np.where(good, (s0 * t1 - s1 * t0) / np.where(good, det, 1.0), 0.0)
        a = np.where(s0 > 0, (t0 - b * s1) / np.where(s0 > 0, s0, 1.0), 0.0)
        w = np.clip(np.minimum(j + 0.5, c[:, None] + half)
                    - np.maximum(j - 0.5, c[:, None] - half), 0, 1)
        if inside is not True:
            w *= inside
        val = np.clip(v - (a[:, None] + b[:, None] * d), 0, None) * w
        tot = val.sum(-1)
        new = np.where(tot > 0, np.einsum("ij,ij->i", val, j) / np.where(tot > 0, tot, 1), c)
        c = np.where(np.abs(new - c0) <= half, new, c)
    return c


def _blend_weight(peak: np.ndarray, cen: np.ndarray) -> float:
    """Weight [0-1] of the centroid in ``peak + w (cen - peak)``, from the two
    estimators' own scatter along the line.

    The line is smooth along ``y``; each estimator's error is not: speckle on the line
    makes the matched filter's peak jitter from column to column (it follows the
    brightest grains near the line's top), texture or noise beside the line makes the
    centroid's outer pixels do so. The second difference along ``y`` keeps these errors
    and takes out the line's course up to its curvature. With ``a``, ``b`` and ``d`` the
    robust variances (squared median absolute second differences, over all frames and
    columns) of the peak, of the centroid and of their difference, the weight of two
    correlated estimators with the least variance is ``w = (a - cov) / (a + b - 2 cov)
    = (a - b + d) / (2 d)``, clipped to [0, 1]. Nothing of a renderer's look enters: the
    variances are measured on the footage itself. One weight for the whole video: the
    look (speckle, texture, noise) is the set-up's, and a weight that changed from frame
    to frame or along the line would carry the two estimators' different responses to
    the line's shape (a sub-surface tail moves the centroid, not the peak) into the
    heights.

    Parameters
    ----------
    peak, cen : array (n, ny)
        The two estimators' centres [px]; NaN where lost.

    Returns
    -------
    float
        The centroid's weight; 0.5 when they agree everywhere, 0 without three
        neighbouring columns holding both.
    """
    if peak.shape[1] < 3:
        return 0.0
    d2 = lambda v: (v[:, :-2] - 2.0 * v[:, 1:-1] + v[:, 2:]).ravel()
    dp, dc = d2(peak), d2(cen)
    ok = np.isfinite(dp) & np.isfinite(dc)
    if not ok.any():
        return 0.0
    mad2 = lambda v: float(np.median(np.abs(v[ok]))) ** 2
    a, b, d = mad2(dp), mad2(dc), mad2(dc - dp)
    if not d > 0:
        return 0.5
    return float(np.clip((a - b + d) / (2.0 * d), 0.0, 1.0))


#: fewest columns [px] off the line's band from which the noise is measured, when no
#: strip as wide as the band fits on one side (:func:`_centres_block`)
_MIN_SIDE = 16


def _peaks(band: np.ndarray, side: np.ndarray, k_sigma: float, *,
           noise: np.ndarray | None = None) -> np.ndarray:
    """Sub-pixel peak column [px in the band] per row; NaN below k_sigma x the noise (the
    robust sigma of `side`, the same filtering away from the line), or where the maximum
    is not a peak: at the band's first or last column, a ramp (ambient light rising to
    the frame's edge in a column where the line is shadowed), not a line. `noise` is
    ``_column_noise(band, side)`` when the caller has it already."""
    w = band.shape[2]
    if noise is None:
        noise = _column_noise(band, side)
    i = np.clip(np.argmax(band, axis=2), 1, w - 2)
    take = lambda k: np.take_along_axis(band, (i + k)[..., None], axis=2)[..., 0]
    left, centre, right = take(-1), take(0), take(1)
    pos = i + subpixel_peak(left, centre, right)
    peak = (centre > k_sigma * noise[:, None]) & (centre >= left) & (centre >= right)
    return np.where(peak, pos, np.nan)


#: threshold [robust noise sigmas] of a column's peak found by following the line from a
#: neighbouring column (:func:`_tracked_peaks`): the line is known to be near, so this
#: only decides whether the column's own profile still holds it (~1 % of line-free 9-px
#: windows of Gaussian noise exceed 3 sigma)
_K_TRACKED = 3.0

#: fewest columns [fraction] of a frame where the line must be found on its own before it
#: is followed into the others: the chance peaks of a strongly textured frame without a
#: line (texture rms 30 % of a line's peak: ~8 % of its columns) must not grow into an
#: invented line; a frame whose line is mostly seen gets its gaps filled
_MIN_SEEDED = 0.25


def _tracked_peaks(band: np.ndarray, seeds: np.ndarray, noise: np.ndarray, *,
                   half: int) -> np.ndarray:
    """Follow the line from its detected columns into the columns where it was missed.

    A textured surface beside the line (grains lit by ambient light) can stand nearly as
    high as a faint line somewhere in a column, so the search over the whole band misses
    the line there. The line is continuous along ``y`` and the texture is not: from each
    column with a centre, the next column's peak is looked for within +-`half` px of it,
    and accepted at :data:`_K_TRACKED` noise sigmas; one pass in each direction along y.
    Only frames where the line was found in at least :data:`_MIN_SEEDED` of the columns
    are followed.

    Parameters
    ----------
    band : array (n, ny, w)
        Filtered profiles.
    seeds : array (n, ny)
        Centres [px in the band] found column by column, NaN where missed.
    noise : array (n,)
        Robust noise sigma of each frame's profiles.
    half : int
        Half-width [px] of the search window: the largest step of the line between
        neighbouring columns that is followed.

    Returns
    -------
    array (n, ny)
        The seeds, with the followed centres filled in (NaN where still missed).
    """
    n, ny, w = band.shape
    out = seeds.copy()
    missed = ~np.isfinite(seeds)
    if not missed.any() or missed.all() or w < 3:
        return out
    offsets = np.arange(-half, half + 1)
    rows = np.arange(n)
    thr = np.where(np.isfinite(seeds).mean(axis=1) >= _MIN_SEEDED,
                   np.fmax(_K_TRACKED * noise, _line_free_level(band, seeds, half=half)),
                   np.inf)
    for step, order in ((1, range(1, ny)), (-1, range(ny - 2, -1, -1))):
        for y in order:
            prev = out[:, y - step]
            todo = missed[:, y] & ~np.isfinite(out[:, y]) & np.isfinite(prev) & np.isfinite(thr)
            if not todo.any():
                continue
            r = rows[todo]
            win = np.clip(np.rint(prev[todo]).astype(np.intp)[:, None] + offsets, 1, w - 2)
            vals = band[r[:, None], y, win]
            i = win[np.arange(len(r)), np.argmax(vals, axis=1)]
            left, centre, right = band[r, y, i - 1], band[r, y, i], band[r, y, i + 1]
            ok = (centre > thr[r]) & (centre >= left) & (centre >= right)
            out[r[ok], y] = i[ok] + subpixel_peak(left[ok], centre[ok], right[ok])
    return out


#: share [1] of the line-free search windows of a frame whose maximum the threshold of a
#: followed peak must exceed (:func:`_line_free_level`): ~1 % of the windows of a column
#: without the line give it a centre
_FREE_QUANTILE = 0.99


def _line_free_level(band: np.ndarray, seeds: np.ndarray, *, half: int) -> np.ndarray:
    """Per frame (n,), the level that :data:`_FREE_QUANTILE` of the maxima of line-free
    windows of ``2 half + 1`` px stay below: the windows of the band's columns whose line
    was found on its own (`seeds`), centred farther than ``3 half`` from it.

    The noise sigma of the side strip says how often a window of white Gaussian noise
    peaks at 3 sigmas (~1 %), but not how often the band's own texture does: grains lit
    by ambient light, correlated over several px and heavy-tailed, with the ambient
    light's gradient. In the shadowed columns of altlaser cases 74 and 91 the window's
    maximum was above 3 side-strip sigmas in 18 % and 2 % of them (a gap filled with
    texture); measured on the band off the line, the level holds the same share of
    line-free windows whatever the texture is. NaN (no bound) where a frame has no such
    window."""
    n, ny, w = band.shape
    if w < 2 * half + 1:
        return np.full(n, np.nan)
    mx = ndimage.maximum_filter1d(band, size=2 * half + 1, axis=2, mode="nearest")
    x = np.arange(w, dtype=float)
    # frame by frame (np.nanquantile over the frames' rows loops over them too, and
    # selects with the generic introselect): the frame's mask in cache, one selection
    level = np.full(n, np.nan, dtype=mx.dtype)         # NaN: no free window
    with np.errstate(invalid="ignore"):
        for i in range(n):
            free = np.abs(x[None, :] - seeds[i][:, None]) > 3 * half   # NaN seeds: False
            level[i] = _quantile(mx[i][free], _FREE_QUANTILE)
    return level


def _quantile(v: np.ndarray, q: float) -> float:
    """``np.quantile(v, q)`` (the default, linear method), the same value bit for bit, by
    one single-``kth`` selection (the vectorised one; see :func:`_median`).

    Parameters
    ----------
    v : array, 1-D
        Real numbers, no NaN (float32 or float64); not modified.
    q : float
        The quantile, in [0, 1].

    Returns
    -------
    numpy float of `v`'s dtype
        NaN when `v` is empty (``np.nanquantile``'s value, without its warning).
    """
    n = v.size
    if n == 0:
        return v.dtype.type(np.nan)
    virt = (n - 1) * q                     # numpy's virtual index, gamma and lerp below
    if virt >= n - 1:
        a = b = v.max()
        t = virt + 1.0
    else:
        k = math.floor(virt) + 1
        part = np.partition(v, k)
        a, b = part[:k].max(), part[k]
        t = virt - (k - 1)
    d = b - a
    return b - d * (1 - t) if t >= 0.5 else a + d * t


def _column_noise(band: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Robust noise sigma per frame (n,) of the filtered side strip (floored above 0)."""
    n = band.shape[0]
    a = side.reshape(n, -1)
    noise = mad_sigma(a, axis=1)
    return np.maximum(noise, 1e-6 * (np.abs(band).reshape(n, -1).max(axis=1) + 1e-12))


def _filtered(cols: np.ndarray, base: np.ndarray, smooth: float) -> np.ndarray:
    """Columns less the row baseline, Gaussian-smoothed along x (float32)."""
    r = cols.astype(np.float32) - base
    if smooth > 0 and r.shape[2] > 1:
        r = ndimage.gaussian_filter1d(r, smooth, axis=2, mode="nearest", truncate=3.0)
    return r


def _reject_outliers(pos: np.ndarray, k_sigma: float, half: int = 4) -> np.ndarray:
    """NaN where a centre leaves the line's local course (running median along y).

    The threshold is `k_sigma` robust sigmas of the frame's column-to-column differences
    (the centre noise), at least a pixel: an edge-preserving test, since a running median
    follows a monotone ramp (an avalanche's flank) exactly.
    """
    ny = pos.shape[1]
    if ny < 3:
        return pos
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # frames with no line: all-NaN
        fill = np.nan_to_num(_nanmedian(pos, axis=1)[:, None], nan=0.0)
        step = _nanmedian(np.abs(np.diff(pos, axis=1)), axis=1) * MAD_TO_SIGMA / math.sqrt(2)
    filled = np.where(np.isfinite(pos), pos, fill)
    med = ndimage.median_filter(filled, size=(1, 2 * half + 1), mode="nearest")
    tol = np.maximum(k_sigma * np.nan_to_num(step, nan=1.0), 1.0)
    bad = np.abs(pos - med) > tol[:, None]
    return np.where(bad, np.nan, pos)


# ---------------------------------------------------------------------------- tail offset
#: frames [count], evenly spaced over the input, whose columns give the line's spectrum
#: (:func:`_tail_offset`): 16 x a line of 120-240 columns is 2000-4000 profiles (48 frames
#: measured the same offsets on 6 altlaser cases, within 0.05 px, at 2-3 x the time)
_TAIL_FRAMES = 16

#: most column profiles [count] that give the spectrum (:func:`_line_spectra`): the
#: medians over them cost most of :func:`_tail_offset` (12800 profiles of 300 frames x
#: 800 columns: 1.0 of its 3.6 s CPU)
_TAIL_PROFILES = 4096

#: contiguous blocks of columns of the delete-one-block jackknife that gives the
#: uncertainty of the tail's offset (:func:`_tail_offset`): blocks along y, since
#: speckle and the smoothing across columns correlate neighbouring columns
_TAIL_GROUPS = 16

#: a tail is taken out when its offset from the symmetric centre exceeds this many
#: standard errors (its jackknife sd): the Gaussian 3-sigma false-alarm rate (0.27 %,
#: two-sided) with the jackknife's ``_TAIL_GROUPS - 1`` degrees of freedom (Student's t:
#: 3.63 for 15)
_TAIL_P = 0.0027

#: how near 1 the fitted share ``k`` counts as on its bound: the bounded least squares
#: (trust-region reflective) approaches a bound without reaching it (0.99996 on a
#: speckled altlaser reference)
_TAIL_K_BOUND = 1e-3

#: upper bound of the share ``k`` in the fits that give the uncertainty of a fit on the
#: bound ``k = 1`` (:func:`_tail_offset`): above 1 the model ``(1 - k) + k / (1 + i w
#: tau)`` subtracts an incident line, which no grain does, but its phase ``atan((1 - k)
#: w tau) - atan(w tau)`` stays smooth, so there ``k = 1`` (all the light scattered) is
#: inside the range and the jackknife holds
_TAIL_K_MAX = 2.0

#: the phase is read where the line's normalised spectrum stays above this fraction of
#: its zero-frequency value (up to the first frequency below it): beyond, the phase of a
#: Gaussian core is noise and a top-hat's spectrum nears its first zero
_TAIL_BAND = 0.05


def _tail_offset(frames: np.ndarray, pos: np.ndarray, sigma: float) -> tuple[float, dict]:
    """Offset [px] from where the centre estimator lands to the incident centre of a
    line with a one-sided (sub-surface scattering) tail; 0 for a symmetric line.

    Light that enters translucent grains leaves them displaced along the sheet's
    direction of travel: the imaged line is its incident profile ``S`` (symmetric about
    the incident centre, of any shape: Gaussian, flat-topped, saturated, Lorentzian
    wings) convolved with the grains' response ``R = (1 - k) delta + k E``, a share
    ``k`` of the light scattered by a one-sided kernel ``E`` (an exponential of decay
    ``tau`` [px], signed by its side). Every estimator that weighs the light moves
    toward the tail. The line's shape is measured once per input: each column's profile
    (less the row's median, less a straight background from its outer quarter-strips,
    over +-(8 sigma + 4) px) aligned at the column's own centre `pos` and normalised to
    unit light, its Fourier transform at 0.02-3 / sigma [rad px-1], and the median over
    the columns of its real and imaginary parts. The incident profile's transform is
    real about its centre, so the phase is ``-omega mu + arg R(omega)``, ``mu`` the
    incident centre in the aligned frame, whatever ``S`` is: a symmetric line (Gaussian,
    top-hat, saturated, pseudo-Voigt) has a linear phase, ``mu`` its slope. The
    parameters ``mu``, ``k`` in [0, 1] and ``tau`` are fitted to the phase (weighted by
    the inverse of the columns' own phase scatter, :func:`_phase_weights`, over the
    band above :data:`_TAIL_BAND`), with ``|tau| >=
    1 / omega_max``: a tail shorter than the core's resolution only translates the line
    (any ``k tau`` fits a linear phase) and cannot be told from a shift. ``mu`` is also
    read from a purely linear phase (``mu0``, the symmetric centre); the tail's part
    ``mu - mu0`` gets a standard error from a delete-one-block jackknife over
    :data:`_TAIL_GROUPS` blocks of columns, and ``mu`` is applied only when the tail's
    part exceeds the Student-t quantile of :data:`_TAIL_P` (two-sided) times that
    standard error, and only when the curved phase itself is significant out of sample:
    each left-out block's own phase is projected on the tail fitted without it
    (:func:`_tail_share`), and the mean of those shares must exceed the same quantile
    times its standard error (:func:`_held_out_t`). A fit on the bound ``k = 1`` (all
    the light displaced, no incident line left: an exponentially modified Gaussian,
    which glass beads could draw) needs both changes: there the replicates stay on the
    bound and ``mu - mu0`` goes as the cube root of the phase's curvature, so a
    curvature that is only noise gave a large offset with a small jackknife sd
    (speckled bare-plane references of tests/altlaser.py with no tail: 1.4-2.1 px at
    7-10 sd, 1.7-3.3 held out; speckled tailed frames whose ``k`` is 0.26: 1.4-2.7 px
    at 17 sd, 4.1-4.5 held out). Its replicates are fitted with ``k`` up to
    :data:`_TAIL_K_MAX`, where ``k = 1`` is inside the range and their spread holds the
    trade between ``k`` and ``tau`` (those frames: 1.2-2.8 px sd); the offset applied
    is the bounded fit's. The share is linear in the phase at any ``k``, and held out it
    is not the fit's own choice. A symmetric line, or speckle whose own asymmetry from
    column to column is as large as the fitted tail's, is left unchanged.

    Parameters
    ----------
    frames : array (n, ny, nx)
        A few frames of the input (counts).
    pos : array (n, ny)
        The centres [px from the first column] of those frames; NaN where lost.
    sigma : float
        The line's Gaussian-equivalent sigma [px] (:func:`line_width`).

    Returns
    -------
    offset : float
        The offset [px] to add to every centre of the input (0 when no tail is found).
    info : dict
        ``mu`` [px] (the fitted incident centre, applied or not), ``mu0`` [px] (the
        symmetric centre), ``sd`` [px] (standard error of ``mu - mu0``), ``k`` [1],
        ``tau`` [px] (signed: + toward +x), ``t_held`` (the held-out blocks' t statistic of
        the tail's curvature, :func:`_held_out_t`), ``detected`` (bool).
    """
    none = {"mu": 0.0, "mu0": 0.0, "sd": math.nan, "k": 0.0, "tau": 0.0, "t_held": math.nan,
            "detected": False}
    spec, col, w = _line_spectra(frames, pos, sigma)
    if spec.shape[0] < 4 * _TAIL_GROUPS:
        return 0.0, none
    med = _median_spectrum(spec)
    low = np.flatnonzero(np.abs(med) < _TAIL_BAND)
    nb = low[0] if low.size else med.size
    if nb < 6:
        return 0.0, none
    w, med, spec = w[:nb], med[:nb], spec[:, :nb]
    tau_min = 1.0 / float(w[-1])
    wt = _phase_weights(spec, med)
    q, mu0 = _tail_fit(w, med, wt, tau_min=tau_min)
    # on the bound k = 1 the spread of the replicates is not the offset's uncertainty
    # (they stay on it): they are fitted where k = 1 is inside the range
    on_bound = bool(q[1] > 1.0 - _TAIL_K_BOUND)
    k_max = _TAIL_K_MAX if on_bound else 1.0
    qj = _tail_fit(w, med, wt, tau_min=tau_min, start=q, k_max=k_max)[0] if on_bound else q
    grp = np.minimum(((col - col.min()) * _TAIL_GROUPS) // (np.ptp(col) + 1), _TAIL_GROUPS - 1)
    part, held = [], []
    for g in range(_TAIL_GROUPS):
        sel = grp != g
        if sel.sum() < 4 or sel.all():
            continue
        # each replicate from the whole fit (the jackknife's local spread)
        qg, m0g = _tail_fit(w, _median_spectrum(spec[sel]), wt, tau_min=tau_min, start=qj,
                            k_max=k_max)
        part.append(qg[0] - m0g)
        # the left-out block's own phase on the tail fitted without it (out of sample)
        held.append(_tail_share(w, _median_spectrum(spec[~sel]), wt, qg))
    if len(part) < 3:
        return 0.0, none
    part = np.asarray(part)
    m = part.size
    sd = math.sqrt((m - 1) / m * float(np.sum((part - part.mean()) ** 2)))
    z = float(special.stdtrit(m - 1, 1.0 - 0.5 * _TAIL_P))   # Student's t quantile
    t_held = _held_out_t(np.asarray(held))
    detected = bool(abs(q[0] - mu0) > z * sd and t_held > z)
    info = {"mu": float(q[0]), "mu0": float(mu0), "sd": sd, "k": float(q[1]),
            "tau": float(q[2]), "t_held": t_held, "detected": detected}
    return (float(q[0]) if detected else 0.0), info


def _line_spectra(frames: np.ndarray, pos: np.ndarray,
                  sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each column's line profile aligned at its centre, as a spectrum: (m, n_w) complex,
    normalised to 1 at zero frequency, the column index of each (m,), and the angular
    frequencies [rad px-1] (n_w,); see :func:`_tail_offset`. Profiles whose window
    leaves the frame, or with no light above their background, are left out."""
    f = np.asarray(frames, dtype=np.float32)
    _, ny, nx = f.shape
    half = min(math.ceil(8.0 * sigma) + 4, (nx - 1) // 2)
    w = np.linspace(0.02, 3.0, 60) / sigma
    w = w[w < 0.9 * math.pi]              # below the pixels' Nyquist frequency
    ok = np.isfinite(pos)
    if half < 4 or w.size < 6 or not ok.any():
        return np.zeros((0, w.size), complex), np.zeros(0, np.intp), w
    r = (f - _median(f, axis=-1)[..., None]).reshape(-1, nx)
    flat = np.flatnonzero(ok.ravel())
    if flat.size > _TAIL_PROFILES:     # evenly over the frames and columns
        flat = flat[np.linspace(0, flat.size - 1, _TAIL_PROFILES).astype(np.intp)]
    c = pos.ravel()[flat]
    i0 = np.rint(c).astype(np.intp)
    inside = (i0 - half >= 0) & (i0 + half < nx)
    flat, c, i0 = flat[inside], c[inside], i0[inside]
    k = np.arange(-half, half + 1)
    v = r[flat[:, None], i0[:, None] + k].astype(np.float64)
    outer = np.abs(k) > half - max(2, half // 4)
    ko = k[outer] - k[outer].mean()
    vo = v[:, outer]
    slope = (vo - vo.mean(axis=1, keepdims=True)) @ ko / float(ko @ ko)
    v -= vo.mean(axis=1, keepdims=True) + slope[:, None] * (k - k[outer].mean())[None, :]
    # d = k + (i0 - c): the integer offsets' transform, then each column's sub-pixel shift
    spec = (v @ np.exp(-1j * np.outer(k, w))) * np.exp(-1j * np.outer(i0 - c, w))
    tot = v.sum(axis=1)
    good = tot > 0
    return spec[good] / tot[good, None], (flat[good] % ny), w


def _median_spectrum(spec: np.ndarray) -> np.ndarray:
    """Median over the columns of the real and the imaginary parts (robust to a minority
    of columns on an avalanche's flank or a glint)."""
    return _median(spec.real, axis=0) + 1j * _median(spec.imag, axis=0)


def _phase_weights(spec: np.ndarray, med: np.ndarray) -> np.ndarray:
    """Weights (n_w,) of the median spectrum's phase at each frequency: the inverse of
    the columns' robust scatter about it in phase (the component of each column's
    spectrum across the median's direction, over its magnitude). Speckle and noise
    scatter the columns' phases most where the line's spectrum is faint."""
    mag = np.abs(med)
    across = (spec * np.conj(med)[None, :]).imag / np.where(mag > 0, mag, 1.0) ** 2
    sd = mad_sigma(across, axis=0)
    return 1.0 / np.maximum(sd, 1e-9 + 1e-6 * float(np.max(sd)))


def _tail_fit(w: np.ndarray, spec: np.ndarray, wt: np.ndarray, *, tau_min: float,
              start: np.ndarray | None = None, k_max: float = 1.0) -> tuple[np.ndarray, float]:
    """Fit of the phase of `spec` at `w` [rad px-1], weighted by `wt` (the inverse of
    the phase's scatter, :func:`_phase_weights`): ``(mu, k, tau)`` of
    ``-w mu + arg((1 - k) + k / (1 + i w tau))`` (``k`` in [0, `k_max`], ``|tau|`` in
    [`tau_min`, 20 `tau_min`] px, either sign tried unless `start` is given) and ``mu0``, the slope of a
    purely linear phase."""
    from scipy.optimize import least_squares

    mag = wt
    ph = np.unwrap(np.angle(spec))
    mu0 = -float(np.sum(mag**2 * w * ph) / np.sum(mag**2 * w**2))

    def resid(q):
        mu, k, tau = q
        return mag * (ph + w * mu - _tail_phase(w, k, tau))

    def jac(q):
        # d arg(z) / dq = Im(dz/dq / z), z = (1 - k) + k / (1 + i w tau)
        _, k, tau = q
        e = 1.0 / (1.0 + 1j * w * tau)
        z = (1.0 - k) + k * e
        return np.column_stack([mag * w, -mag * (((e - 1.0) / z).imag),
                                mag * ((1j * k * w * e * e / z).imag)])

    top = 20.0 * tau_min
    starts = ([(mu0, 0.2, s * a * tau_min) for s in (1.0, -1.0) for a in (1.0, 3.0)]
              if start is None else [tuple(start)])
    best = None
    for q0 in starts:
        sgn = 1.0 if q0[2] > 0 else -1.0
        lo = [-np.inf, 0.0, tau_min if sgn > 0 else -top]
        hi = [np.inf, k_max, top if sgn > 0 else -tau_min]
        q0 = np.clip(np.asarray(q0, float), np.add(lo, 1e-9 * top), np.subtract(hi, 1e-9 * top))
        fit = least_squares(resid, q0, jac=jac, bounds=(lo, hi))
        if best is None or fit.cost < best.cost:
            best = fit
    return best.x, mu0


def _tail_phase(w: np.ndarray, k: float, tau: float) -> np.ndarray:
    """Phase [rad] at `w` [rad px-1] of the grains' response ``(1 - k) + k / (1 + i w
    tau)`` (`tau` [px]): it is ``(1 + i (1 - k) w tau) / (1 + i w tau)``, whose numerator
    and denominator both have a real part of 1, so ``atan((1 - k) w tau) - atan(w tau)``
    with no wrapping, for ``k`` above 1 too."""
    x = w * tau
    return np.arctan((1.0 - k) * x) - np.arctan(x)


def _curvature(w: np.ndarray, ph: np.ndarray, wt2: np.ndarray) -> np.ndarray:
    """`ph` [rad] at `w` [rad px-1] less its weighted (`wt2`) least-squares line through
    the origin: the part of a phase that no shift makes."""
    return ph - w * (np.sum(wt2 * w * ph) / np.sum(wt2 * w * w))


def _tail_share(w: np.ndarray, spec: np.ndarray, wt: np.ndarray, q: np.ndarray) -> float:
    """How much of the tail ``q = (mu, k, tau)``'s curved phase `spec`'s phase holds [1]:
    the weighted least-squares coefficient of the model's curvature (its phase
    ``arg((1 - k) + k / (1 + i w tau))`` less its own line, :func:`_curvature`) in
    `spec`'s curvature, weights ``wt**2`` (:func:`_phase_weights`); 1 for a phase that is
    the model's, 0 in the mean for a symmetric line. Linear in the phase, so its scatter
    over blocks of columns is its uncertainty, whatever ``k`` is (the offset ``mu`` is
    not: at ``k = 1`` it goes as the cube root of the curvature)."""
    wt2 = wt * wt
    g = _curvature(w, _tail_phase(w, q[1], q[2]), wt2)
    gg = float(np.sum(wt2 * g * g))
    if not gg > 0:
        return 0.0
    return float(np.sum(wt2 * _curvature(w, np.unwrap(np.angle(spec)), wt2) * g)) / gg


def _held_out_t(share: np.ndarray) -> float:
    """Student's t [1] of the mean of the held-out blocks' tail shares `share`
    (:func:`_tail_share`, in the blocks' order along the line), its standard error
    inflated by ``sqrt(1 + 2 rho)`` for a positive lag-one correlation ``rho`` between
    neighbouring blocks (speckle grains and the smoothing across columns span block
    edges: the effective number of independent blocks is smaller); 0 when they do not
    scatter."""
    m = share.size
    d = share - share.mean()
    ss = float(np.sum(d * d))
    if m < 3 or not ss > 0:
        return 0.0
    rho = max(float(np.sum(d[1:] * d[:-1])) / ss, 0.0)
    se = math.sqrt(ss / (m - 1) / m * (1.0 + 2.0 * rho))
    return float(share.mean()) / se


# ---------------------------------------------------------------------------- heights
def measure(
    laser_frames: xr.DataArray,
    cal: LaserSetup,
    *,
    reference: xr.DataArray | None = None,
    h_s: float | None = None,
    u_f: float | None = None,
    k_sigma: float = 5.0,
) -> xr.Dataset:
    """Heights of the surface along the laser line, h_s, h_m, and the map h(x, y).

    Parameters
    ----------
    laser_frames : DataArray, dims ("t", "y", "x")
        CALIBRATED laser-view frames (``x`` [m] down-slope, ``y`` [m], ``t`` [s]).
    cal : LaserSetup
        The laser's set-up: ``phi_deg`` (sheet-plane angle), ``h_s`` (used when neither a
        reference nor `h_s` is given). ``line_row`` is not needed: the line is searched for
        in every frame.
    reference : DataArray, dims ("t", "y", "x"), optional
        CALIBRATED frames of the line on the bare plane (same view); gives absolute
        heights and the measured ``h_s``.
    h_s : float, optional
        Static-layer thickness [m]; overrides the measured one. Without a reference,
        heights are ``h_s`` plus the rise over the static baseline.
    u_f : float, optional
        Front speed [m s-1]; adds the frozen-profile map ``h(x, y)``.
    k_sigma : float, default: 5.0
        Noise threshold (robust sigmas) of line detection, outliers and the quiet points.

    Returns
    -------
    Dataset
        ``x_line(t, y)`` [m] line centres; ``h_line(t, y)`` [m] surface height above the
        bare plane (NaN in gaps); ``x_static(y)`` [m] baseline of the static layer;
        ``x_reference(y)`` [m] (with a reference: the bare-plane line, a robust quadratic
        through its columns, :func:`_reference_line`); scalars ``h_s`` [m], ``h_m`` [m]
        (maximum of the smoothed ``h_line``, see Notes), ``h_m_over_h_s`` [1], ``t0`` [s]
        (the front's arrival at the line); with `u_f`, ``h(y, x_h)`` [m] on the frozen-
        profile grid ``x_h = x_line + u_f (t0 - t)`` [m] (its own down-slope
        coordinate, see :func:`_frozen_map`). Attrs: ``shift_sign``, ``phi_deg``,
        ``h_s_source`` ("reference", "given" or "setup"), ``frames_without_line``,
        ``line_tail_offset_px`` and, with a reference, ``reference_tail_offset_px`` (the
        sub-surface tail's offset taken out of each input's centres [px], each measured
        on its own input: an opaque bare plane has no tail, translucent grains do;
        :func:`_tail_offset`).

    Raises
    ------
    NoLaserLineError
        No laser line in any of the laser frames (or of the reference frames). A frame
        without the line (the laser off for a frame) is a row of NaN, counted in
        ``attrs["frames_without_line"]``.
    MeasurementError
        No way to get h_s (no reference, `h_s` nor ``cal.h_s``); bad arguments.

    Notes
    -----
    ``h_m`` is the maximum of ``h_line`` after a median filter over 5 frames x 3 columns
    (gaps count as the static level): single outliers cannot set it, and a smooth
    avalanche crest is lowered by much less than the noise it removes.
    """
    if not isinstance(cal, LaserSetup):
        raise MeasurementError(f"laser.measure: cal must be a granimg.calibration.LaserSetup, got {type(cal).__name__}")
    phi = float(cal.phi_deg)
    if not (0 < phi < 90):
        raise MeasurementError(f"laser.measure: phi_deg = {cal.phi_deg!r} is outside 0-90 degrees")
    for nm, v in (("h_s", h_s), ("u_f", u_f)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise MeasurementError(f"laser.measure: {nm} = {v!r} must be a finite number > 0")
    tan_phi = math.tan(math.radians(phi))
    xl = line_centres(laser_frames, k_sigma=k_sigma, name="laser_frames")
    y = np.asarray(xl["y"].values, dtype=float)
    pos = np.asarray(xl.values, dtype=float)

    x_ref = None
    if reference is not None:
        # the frames' weight of the centroid: the heights are differences from the
        # reference, so a line shape that moves the two estimators apart cancels
        ref = line_centres(reference, k_sigma=k_sigma, name="reference",
                           centroid_weight=xl.attrs["centroid_weight"])
        if ref.sizes["y"] != xl.sizes["y"] or not np.allclose(ref["y"].values, y):
            raise MeasurementError(
                "laser.measure: reference and laser_frames have different y coordinates; "
                "calibrate both with the laser view's calibration")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            x_ref = np.nanmedian(ref.values, axis=0)
        if not np.isfinite(x_ref).any():
            raise NoLaserLineError("reference: no laser line found in any column")
        x_ref = _reference_line(x_ref, y)

    noise = _centre_noise(pos)
    base_rel = pos - x_ref[None, :] if x_ref is not None else pos
    degree = 0 if x_ref is not None else 2
    # (against a reference the noise is measured again on the static layer: see
    # _static_baseline; it is used from here on)
    baseline, _, noise = _static_baseline(base_rel, y, noise=noise, k_sigma=k_sigma, degree=degree)
    dev = base_rel - baseline[None, :]
    sign, h_s_source = _shift_sign(dev, baseline if x_ref is not None else None,
                                   noise=noise, k_sigma=k_sigma)
    # the line's common shift in each frame (camera shake, a wobbling sheet), measured on
    # its static part, is taken out before the heights (see _frame_offsets)
    offset = _frame_offsets(dev, sign=sign, noise=noise, k_sigma=k_sigma)
    # ... about their mean over the clip: a shake is zero-mean, so the static layer's
    # unshaken position is its mean position over time. The shifts are measured from the
    # first baseline, the densest window of all frames' points pooled, which sits at the
    # shake's mode and moves with the centres' noise (sand heavy seed 100: 0.05 px off
    # the frames' mean, h_s +1.44 %, +1.57 % with the centroid blend)
    offset = offset - offset.mean()
    base_rel = base_rel - offset[:, None]
    baseline, quiet, _ = _static_baseline(base_rel, y, noise=noise, k_sigma=k_sigma, degree=degree)
    dev = base_rel - baseline[None, :]
    mpp_h = tan_phi  # x in metres already: dh = dx [m] * tan(phi)
    if x_ref is not None:
        h_s_meas = abs(float(np.median(baseline))) * mpp_h
    else:
        h_s_meas = None
    if h_s is not None:
        hs, source = float(h_s), "given"
    elif h_s_meas is not None:
        hs, source = h_s_meas, "reference"
    elif cal.h_s is not None:
        hs, source = float(cal.h_s), "setup"
    else:
        raise MeasurementError(
            "laser.measure: h_s unknown; give a bare-plane reference, h_s=..., or [laser] h_s "
            "in experiment.toml")
    if x_ref is not None and h_s is None:
        h_line = sign * base_rel * mpp_h
    else:
        h_line = hs + sign * dev * mpp_h

    h_smooth = _smoothed(h_line, hs)
    h_m = float(np.nanmax(h_smooth)) if np.isfinite(h_smooth).any() else math.nan
    t = np.asarray(xl["t"].values, dtype=float)
    noise_h = noise * mpp_h
    t0, _ = _arrival(h_smooth, hs, t, thr=k_sigma * noise_h)

    coords = {"t": xl["t"], "y": xl["y"]}
    ds = xr.Dataset(coords=coords)
    ds["x_line"] = xl
    ds["h_line"] = (("t", "y"), h_line, {"units": "m", "long_name": "surface height above the bare plane at the laser line"})
    ds["x_static"] = ("y", (baseline + (x_ref if x_ref is not None else 0.0)),
                      {"units": "m", "long_name": "laser line on the static layer"})
    if x_ref is not None:
        ds["x_reference"] = ("y", x_ref, {"units": "m", "long_name": "laser line on the bare plane"})
    ds["quiet"] = (("t", "y"), quiet, {"units": "1", "long_name": "line on the static layer"})
    ds["line_offset"] = ("t", offset, {"units": "m", "long_name": "the line's common shift "
                                       "along x on the static layer (about its mean over "
                                       "the frames), taken out"})
    ds["h_s"] = ((), hs, {"units": "m", "long_name": "static-layer thickness"})
    ds["h_m"] = ((), h_m, {"units": "m", "long_name": "maximum avalanche height (smoothed, total)"})
    ds["h_m_over_h_s"] = ((), h_m / hs, {"units": "1", "long_name": "h_m / h_s"})
    ds["t0"] = ((), t0, {"units": "s", "long_name": "front arrival at the laser line"})
    if u_f is not None and np.isfinite(t0):
        ds["h"] = _frozen_map(h_line, t, y, t0=t0, u_f=float(u_f),
                              x_line=float(np.nanmean(ds["x_static"].values)))
    ds.attrs.update(shift_sign=int(sign), phi_deg=phi, h_s_source=source,
                    frames_without_line=int(xl.attrs["frames_without_line"]),
                    line_sigma_px=xl.attrs["line_sigma_px"],
                    centre_noise_m=float(noise), sign_source=h_s_source,
                    line_jitter_m=float(mad_sigma(offset)),
                    line_tail_offset_px=float(xl.attrs["line_tail_offset_px"]))
    if x_ref is not None:
        ds.attrs["reference_tail_offset_px"] = float(ref.attrs["line_tail_offset_px"])
    if h_s_meas is not None:
        ds.attrs["h_s_measured"] = h_s_meas
    return ds


# ---------------------------------------------------------------------------- helpers
def _check(frames: xr.DataArray, name: str) -> float:
    if not isinstance(frames, xr.DataArray):
        raise MeasurementError(f"{name}: must be an xarray.DataArray, got {type(frames).__name__}")
    if tuple(frames.dims) != ("t", "y", "x"):
        raise MeasurementError(f"{name}: must have dims ('t', 'y', 'x'), got {frames.dims}")
    for c in ("t", "y", "x"):
        if c not in frames.coords:
            raise MeasurementError(f"{name}: no {c!r} coordinate; calibrate the frames first (Calibration.apply)")
    if frames.sizes["t"] == 0:
        raise NoLaserLineError(f"{name}: no frames, so no laser line")
    if frames.sizes["x"] < 5:
        raise MeasurementError(f"{name}: {frames.sizes['x']} px along x is too few to find a line")
    x = np.asarray(frames["x"].values, dtype=float)
    dx = np.diff(x)
    if frames["x"].attrs.get("units") != "m" and not frames.attrs.get("calibrated"):
        raise MeasurementError(f"{name}: x is not in metres; calibrate the frames first (Calibration.apply)")
    if not np.allclose(dx, dx[0], rtol=1e-6) or dx[0] <= 0:
        raise MeasurementError(f"{name}: x must be uniform and increasing (calibrated frames)")
    return float(dx[0])


def _fill_along(v: np.ndarray, y: np.ndarray) -> np.ndarray:
    ok = np.isfinite(v)
    return v if ok.all() else np.interp(y, y[ok], v[ok])


#: polynomial degree in y of the bare-plane line (:func:`_reference_line`): a flat plane
#: and a flat sheet meet in a straight line; the quadratic term takes up what is left of
#: a lens's distortion after calibration (the static layer's baseline without a reference
#: is a quadratic too)
_REF_DEGREE = 2


def _unit_y(y: np.ndarray) -> np.ndarray:
    """The cross-slope coordinate of each column, centred and scaled to a unit range:
    ``(y - mean) / ptp`` [1], the variable of every polynomial in y of this module (the
    bare-plane line, the static baseline and its straight start from the still columns,
    whose coefficients pass between them)."""
    return (y - y.mean()) / (np.ptp(y) or 1.0)


def _reference_line(x_cols: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The bare-plane line x_ref(y) [m]: a robust (Tukey biweight) quadratic in y through
    the reference's per-column centres `x_cols` [m] (their median over the reference
    frames; NaN where lost).

    A bare plane and a plane sheet meet in a smooth line, and only its smooth course is
    the zero of the heights: the per-column detail of the reference's centres is its own
    static speckle, which the median over its frames does not take out (on altlaser's
    speckled cases, contrast >= 0.55, 1.5 px sd per column). Taken per column, that error
    went into every height of the column, and h_m, the maximum over columns, picked the
    columns where it raises the surface most. The biweight's scale is 4.685 robust sigmas
    of the residuals (95 % efficiency for Gaussian errors), so a column whose line is
    shadowed or caught on a glint does not bend the fit.

    Parameters
    ----------
    x_cols : array (n_y,)
        The reference's centre per column [m], NaN where lost (at least one finite).
    y : array (n_y,)
        Cross-slope coordinate [m].

    Returns
    -------
    array (n_y,)
        The fitted line [m] at every column; the per-column centres themselves (gaps
        filled along y) when fewer than ``3 (degree + 1)`` columns hold a centre.
    """
    ok = np.isfinite(x_cols)
    if ok.sum() < 3 * (_REF_DEGREE + 1):
        return _fill_along(x_cols, y)
    u = _unit_y(y)
    A = np.vander(u[ok], _REF_DEGREE + 1)
    v = x_cols[ok]
    coef = np.linalg.lstsq(A, v, rcond=None)[0]
    for _ in range(20):
        r = v - A @ coef
        s = 4.685 * float(mad_sigma(r))
        if not s > 0:
            break
        sw = np.clip(1.0 - (r / s) ** 2, 0.0, None)
        if (sw > 0).sum() < _REF_DEGREE + 1:
            break
        new = np.linalg.lstsq(A * sw[:, None], v * sw, rcond=None)[0]   # sqrt of (1 - r^2)^2
        done = np.allclose(new, coef, rtol=0.0, atol=1e-6 * (s or 1.0))
        coef = new
        if done:
            break
    return np.vander(u, _REF_DEGREE + 1) @ coef


def _centre_noise(pos: np.ndarray) -> float:
    """Robust sigma [m] of a line centre, from column-to-column differences."""
    d = np.diff(pos, axis=1).ravel()
    d = d[np.isfinite(d)]
    if d.size == 0:
        return math.nan
    return float(mad_sigma(d) / math.sqrt(2)) or 1e-12


def _static_baseline(rel: np.ndarray, y: np.ndarray, *, noise: float, k_sigma: float,
                     degree: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Mode-seeking robust fit of the static plateau.

    Parameters
    ----------
    rel : array (n_t, n_y)
        Line centres [m] (less the reference's, with one), NaN in gaps.
    y : array (n_y,)
        Cross-slope coordinate [m].
    noise : float
        Robust sigma [m] of a centre (:func:`_centre_noise`).
    k_sigma : float
        Threshold of the quiet points [noise sigmas].
    degree : int
        0 (a constant offset from a reference) or 2 (a quadratic in y, without one).

    Returns
    -------
    baseline : array (n_y,)
        The static layer's position [m].
    quiet : array (n_t, n_y) of bool
        The points within `k_sigma` noise sigmas of it.
    noise : float
        The noise [m] used: with ``degree == 0``, the smaller of `noise` and the one
        measured on the columns at the static layer's cluster.
    """
    ok = np.isfinite(rel)
    _, yy = np.nonzero(ok)
    v = rel[ok]
    uu = _unit_y(y)
    A = np.vander(uu[yy], degree + 1)
    coef = np.zeros(degree + 1)
    if degree == 0 and v.size >= 20:
        # against a reference the static layer is one sharp cluster of positions: the
        # search starts there, at the densest of them (started from the median of all
        # points, it stopped at a local mode of the avalanche when the avalanche held
        # most of the points: h_s read +72 % on a clean altlaser case, 30 % static points)
        coef[-1] = _densest(v, _DENSE_SHARE)
        r = v - coef[-1]
        # the centres' noise (column-to-column differences) is overstated where the
        # avalanche's flanks hold most of the columns (0.185 px on a clean case whose
        # centres err by 0.01 px): measured again on the columns next to each other at
        # the cluster, it is the static layer's own
        near = np.zeros(rel.shape, bool)
        near[ok] = np.abs(r) <= 2.0 * k_sigma * noise
        d = np.diff(np.where(near, rel, np.nan), axis=1)
        d = d[np.isfinite(d)]
        if d.size >= 20:
            noise = min(noise, float(mad_sigma(d) / math.sqrt(2)) or noise)
        scale = 4.0 * k_sigma * noise
    else:
        coef[-1] = np.median(v)
        r = v - A @ coef
        scale = max(4.0 * MAD_TO_SIGMA * float(np.median(np.abs(r))), 4.0 * k_sigma * noise)
    floor = k_sigma * noise
    coef = _biweight_fit(A, v, coef, scale=scale, floor=floor, degree=degree)
    if degree > 0 and v.size >= 20:
        # without a reference the median of all points lands on the avalanche when it
        # holds most of them (sign wrong, h_m -20..-31 % on wide altlaser avalanches):
        # the search starts again from the columns where the line stays still in time,
        # along the straight line through them that holds most of them (already within
        # the noise of the layer: one pass at the final scale, as the median start's fit
        # ends; wider scales, or passes repeated at this one, bend the quadratic toward
        # the avalanche: case 133 +3.5 px, 74 and 93 h_m -4.5 %), and the fit that is
        # more like a static layer wins: more points on it, fewer on its wrong side
        # (_layer_score)
        start = _still_line(rel, y, width=2.0 * floor, degree=degree)
        if start is not None:
            alt = _biweight_fit(A, v, start, scale=floor, floor=floor, degree=degree)
            # only when the two fits are on different layers (otherwise they differ by
            # a fraction of the noise, and the median start's fit stands)
            if (np.median(np.abs(A @ (alt - coef))) > floor
                    and _layer_score(v - A @ alt, floor) > _layer_score(v - A @ coef, floor)):
                coef = alt
    base = np.vander(uu, degree + 1) @ coef
    quiet = np.zeros(rel.shape, bool)
    quiet[ok] = np.abs(rel[ok] - base[yy]) <= k_sigma * noise
    return base, quiet, noise


def _biweight_fit(A: np.ndarray, v: np.ndarray, coef: np.ndarray, *, scale: float,
                  floor: float, degree: int) -> np.ndarray:
    """Tukey-biweight least squares of ``v ~ A @ coef`` from `coef`, its scale shrinking
    by 0.7 per pass from `scale` to `floor` (the units of `v`): mode-seeking, it stays
    on the cluster of points nearest the start."""
    r = v - A @ coef
    for _ in range(40):
        w = np.clip(1 - (r / scale) ** 2, 0, None) ** 2
        if w.sum() < degree + 1:
            break
        sw = np.sqrt(w)
        coef = np.linalg.lstsq(A * sw[:, None], v * sw, rcond=None)[0]
        r = v - A @ coef
        if scale <= floor:
            break
        scale = max(floor, 0.7 * scale)
    return coef


def _layer_score(r: np.ndarray, floor: float) -> int:
    """How much a baseline looks like the static layer, from the points' residuals `r`
    from it: the points on it (within `floor`) less those on the side it has fewer of.
    An avalanche only raises the surface, so off the static layer the points lie on one
    side (a baseline through the avalanche has the static layer on one side and the
    crest on the other: on altlaser cases 7, 71, 133 the minority side held 1241-5907
    points of 8000-14000 through the avalanche, 14-230 on the static layer)."""
    above = int((r > floor).sum())
    below = int((r < -floor).sum())
    return int((np.abs(r) <= floor).sum()) - min(above, below)


#: columns [count] at quantile-spaced positions along y whose pairs are tried as the
#: static layer's straight start without a reference (:func:`_still_line`): 24 give 276
#: pairs
_N_STILL = 24


def _still_line(rel: np.ndarray, y: np.ndarray, *, width: float,
                degree: int) -> np.ndarray | None:
    """Start of the static baseline without a reference: polynomial coefficients (of
    ``(y - mean) / ptp``, highest first) of the straight line through the still columns'
    positions that holds the largest share of the frames.

    The static layer does not move: in each column its points sit in one window of
    `width` [m] over time (the column's still position: the densest such window of its
    frames; its weight, the share of the frames in it), whereas the avalanche moves the
    line as it passes. Lines through pairs of :data:`_N_STILL` columns' still positions
    are scored by the weights of the columns whose still position lies within `width` /
    2 of the line; None when fewer than 3 columns have a still position.
    """
    nt, ny = rel.shape
    fin = np.isfinite(rel)
    if ny < 3 or not fin.any() or not width > 0:
        return None
    lo = float(np.nanmin(rel))
    span = float(np.nanmax(rel)) - lo
    big = span + 4.0 * width + 1.0
    # each column sorted over time, gaps last; the columns laid end to end on one axis
    x = np.sort(np.where(fin, rel - lo, np.inf), axis=0)
    ok = np.isfinite(x)
    flat = (np.where(ok, x, span + 2.0 * width) + big * np.arange(ny)[None, :]).T.ravel()
    end = np.searchsorted(flat, flat + width, side="right").reshape(ny, nt).T
    cnt = np.where(ok, end - (np.arange(ny) * nt)[None, :] - np.arange(nt)[:, None], 0)
    first = np.argmax(cnt, axis=0)
    n_in = cnt[first, np.arange(ny)]
    has = n_in >= 2
    if has.sum() < 3:
        return None
    k = np.arange(nt)[:, None]
    inside = (k >= first[None, :]) & (k < (first + n_in)[None, :])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mode = np.nanmedian(np.where(inside & ok, x, np.nan), axis=0) + lo
    weight = n_in / nt
    cols = np.flatnonzero(has)
    u = _unit_y(y)
    pick = cols[np.unique(np.linspace(0, cols.size - 1, min(_N_STILL, cols.size)).round().astype(int))]
    i, j = np.triu_indices(pick.size, 1)
    a, b = pick[i], pick[j]
    slope = (mode[b] - mode[a]) / (u[b] - u[a])
    icpt = mode[a] - slope * u[a]
    near = np.abs(mode[cols][None, :] - (icpt[:, None] + slope[:, None] * u[cols][None, :])) <= 0.5 * width
    best = int(np.argmax((near * weight[cols][None, :]).sum(axis=1)))
    coef = np.zeros(degree + 1)
    coef[-2:] = slope[best], icpt[best]
    return coef


#: share of the points in the densest window of positions that starts the search of the
#: static layer against a reference (:func:`_static_baseline`): the layer must hold at
#: least this share of the points
_DENSE_SHARE = 0.05


def _densest(v: np.ndarray, share: float) -> float:
    """Median of the tightest window of ``ceil(share * n)`` (>= 3) sorted values of `v`
    (finite, 1-D): the location of their densest cluster (a half-sample mode)."""
    x = np.sort(v)
    m = min(x.size, max(3, math.ceil(share * x.size)))
    i = int(np.argmin(x[m - 1:] - x[: x.size - m + 1]))
    return float(np.median(x[i : i + m]))


_MIN_STATIC = 0.05
"""Least fraction of a frame's columns (and at least 8) on the static layer for its
common shift to be measured (:func:`_frame_offsets`); other frames take it from their
neighbours in time."""


def _frame_offsets(dev: np.ndarray, *, sign: int, noise: float, k_sigma: float) -> np.ndarray:
    """The line's common shift along x [m] in each frame, (n_t,): the location of the
    frame's static points in `dev` (line centres minus the static baseline, (n_t, n_y)
    [m], NaN in gaps).

    Camera shake or a wobbling sheet moves the whole line from frame to frame; on the
    static layer that shift is all there is, and the maximum over frames of the heights
    (h_m) picks the frame shifted furthest up. On the bead preset under heavy noise,
    flicker and jitter (seed 100) the shift had an sd of 4.8e-5 m (lag-1 correlation
    0.67), 4 x the centres' own noise, and h_m read +4.7 %; taken out, +1.9 %.

    The static points differ only by the centres' noise, and an avalanche only raises
    the surface (`sign` is the direction along x in which a raised surface moves the
    line: :func:`_shift_sign`): they are the frame's lowest tight cluster of raised
    positions ``sign * dev``, the first run of m sorted ones within ``2 k_sigma`` noise
    sigmas (m = :data:`_MIN_STATIC` of the columns, at least 8; a flat crest is a tight
    cluster too, but above them), refined by a Tukey biweight location at ``k_sigma``
    noise sigmas (all frames at once). Static speckle moves each column's static position
    by its own fixed amount (0.5-2 px sd per column on tests/altlaser.py), and a frame's
    location then depends on which columns the avalanche leaves static: so each column's
    static position (its median over the frames where it is within ``k_sigma`` sigmas of
    the frame's location, about the columns' median; 3 frames at least) is taken out
    and the locations found again, three times (a shake is common to the columns, the
    speckle fixed in time: the two separate). On altlaser, which has no shake, the
    shifts' rms (truth 0) went median / p90 0.022 / 0.177 -> 0.008 / 0.023 px over 74
    cases; the project generator's heavy shake is measured as before (rms error 0.046 ->
    0.045 px sand, 0.042 -> 0.041 px beads, seed 100). A frame without such a run, or whose location
    leaves its course in time (:func:`_off_course`), takes the shift interpolated from
    the frames around it (0 when no frame has one). `noise` is the centres' robust sigma
    [m] (:func:`_centre_noise`).
    """
    nt, ny = dev.shape
    m = max(8, math.ceil(_MIN_STATIC * ny))
    if ny < m:
        return np.zeros(nt)
    scale = k_sigma * noise
    raised = sign * dev
    v = np.sort(np.where(np.isfinite(raised), raised, np.inf), axis=1)   # gaps sort last
    with np.errstate(invalid="ignore"):
        tight = (v[:, m - 1:] - v[:, : ny - m + 1]) <= 2.0 * scale       # inf - inf: False
    has = tight.any(axis=1)
    start = np.argmax(tight, axis=1)                                     # the first run
    loc = np.where(has, v[np.arange(nt), start + m // 2], 0.0)
    fin = np.isfinite(raised)
    loc = _row_biweight(raised, fin, loc, scale)
    col = np.zeros(ny)
    for _ in range(_COLUMN_PASSES):
        r = raised - loc[:, None]
        # static: within the scale of the frame's location, each column's position out
        st = fin & (np.abs(np.where(fin, r - np.nan_to_num(col)[None, :], np.inf)) <= scale)
        n_st = st.sum(axis=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)          # never-static columns
            col = _nanmedian(np.where(st, r, np.nan), axis=0)
        col = np.where(n_st >= 3, col, np.nan)
        if not np.isfinite(col).any():
            break
        col -= _nanmedian(col)            # about the columns' median: the level stays in loc
        x = raised - col[None, :]
        loc = _row_biweight(x, np.isfinite(x), loc, scale)
    has &= ~_off_course(loc, has, floor=2.0 * scale)
    if not has.any():
        return np.zeros(nt)
    t = np.arange(nt, dtype=float)
    return sign * np.interp(t, t[has], loc[has])


#: passes of :func:`_frame_offsets` that take each column's static position out (on 7
#: altlaser cases the shifts' rms, truth 0, is settled by the second or third: 0.06-0.59
#: -> 0.007-0.55 px; later passes move them by 1e-5-9e-2 px, and on case 124 drift them
#: 0.064 -> 0.087 px by the sixth)
_COLUMN_PASSES = 3


def _row_biweight(x: np.ndarray, ok: np.ndarray, loc: np.ndarray, scale: float) -> np.ndarray:
    """Tukey-biweight location of each row of `x` (n_t, n_y) [m] over its `ok` entries,
    from `loc` (n_t,) [m] at the fixed `scale` [m] (at most 10 passes; a row with no
    point within `scale` keeps its start)."""
    xx = np.where(ok, x, 0.0)
    for _ in range(10):
        r = (xx - loc[:, None]) / scale
        w = np.where(ok, np.clip(1.0 - r * r, 0.0, None) ** 2, 0.0)
        sw = w.sum(axis=1)
        new = np.where(sw > 0, (w * xx).sum(axis=1) / np.where(sw > 0, sw, 1.0), loc)
        done = np.allclose(new, loc, rtol=0.0, atol=1e-3 * scale)
        loc = new
        if done:
            break
    return loc


def _off_course(loc: np.ndarray, has: np.ndarray, *, floor: float,
                window: int = 31) -> np.ndarray:
    """Frames whose static location `loc` [m] (valid where `has`) leaves its course in
    time: farther from the running median over `window` valid frames than 6 robust
    sigmas of those departures (and `floor` [m]). A frame where the avalanche covers
    nearly the whole line leaves no run of static points, and the crest's own tight
    cluster would be taken for the static layer."""
    out = np.zeros(loc.size, bool)
    idx = np.flatnonzero(has)
    if idx.size < 8:
        return out
    size = min(window, idx.size - (1 - idx.size % 2))          # odd, <= the valid frames
    dep = loc[idx] - ndimage.median_filter(loc[idx], size=size, mode="nearest")
    out[idx] = np.abs(dep) > max(6.0 * mad_sigma(dep), floor)
    return out


def _shift_sign(dev: np.ndarray, baseline: np.ndarray | None, *, noise: float,
                k_sigma: float) -> tuple[int, str]:
    """+1 or -1: the direction along x in which a raised surface moves the line."""
    if baseline is not None:
        b = float(np.median(baseline))
        if abs(b) > k_sigma * noise:
            return (1 if b > 0 else -1), "reference"
    big = dev[np.isfinite(dev) & (np.abs(np.nan_to_num(dev)) > k_sigma * noise)]
    if big.size:
        return (1 if big.mean() > 0 else -1), "avalanche"
    return 1, "none (no deviation above the noise)"


def _smoothed(h: np.ndarray, fill: float) -> np.ndarray:
    """Median filter over 5 frames x 3 columns, gaps at the static level."""
    if not np.isfinite(h).any():
        return h
    size = (min(5, h.shape[0]), min(3, h.shape[1]))
    return ndimage.median_filter(np.where(np.isfinite(h), h, fill), size=size, mode="nearest")


def _arrival(hsm: np.ndarray, hs: float, t: np.ndarray, *, thr: float) -> tuple[float, int]:
    """Arrival time of the event holding the maximum: its first frame above ``h_s + thr``."""
    top = np.nanmax(hsm, axis=1) if hsm.size else np.zeros(0)
    if not np.isfinite(top).any():
        return math.nan, -1
    i_max = int(np.nanargmax(top))
    above = top > hs + thr
    if not above[i_max]:
        return math.nan, i_max
    i = i_max
    while i > 0 and above[i - 1]:
        i -= 1
    return float(t[i]), i_max


def _frozen_map(h_line: np.ndarray, t: np.ndarray, y: np.ndarray, *, t0: float, u_f: float,
                x_line: float) -> xr.DataArray:
    """h(y, x_h) of the frozen profile: the point at ``x_h = x_line + u_f (t0 - t)`` passes
    the line at time t (the avalanche moves down-slope at u_f without changing shape).

    The down-slope coordinate is ``x_h`` (not ``x``), so that the map sits beside frames
    and kymographs in one Dataset without a clash of coordinates.
    """
    x = x_line + u_f * (t0 - t)
    order = np.argsort(x)
    da = xr.DataArray(
        h_line[order].T, dims=("y", "x_h"),
        coords={"y": ("y", y, {"units": "m", "long_name": "cross-slope distance"}),
                "x_h": ("x_h", x[order], {"units": "m",
                                          "long_name": "down-slope distance (frozen profile at t0)"})},
        attrs={"units": "m", "long_name": "surface height above the bare plane (frozen profile)",
               "u_f": u_f, "t0": t0},
    )
    return da
