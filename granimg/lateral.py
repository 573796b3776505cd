"""Lateral size of avalanches by image differencing (the paper's Fig. 2 areas).

Calibrated top-view frames ``(t, y, x)`` are differenced between frames (the motion of
the grains) and, optionally, against a rolling static background; the differences are
box-averaged over a grain scale and thresholded at a level set from the measured noise
(``median + k_sigma x 1.4826 x MAD`` of each frame's map without the samples above that
threshold, or above 3 sigma when they spread far more above the median than below it:
its static majority; of its quietest tiles when an avalanche covers most of
the frame, see :func:`_static_median_mad`), cleaned by morphology and split into connected components.
A tracker keeps avalanche identities across frames. The result is one time series per
avalanche of its area, down-slope length, cross-slope width, centroid and bounding box,
and their maxima.

What is measured
----------------
The footprint is the region where the surface grains *move*: the three-frame difference
``min(|F_t - F_{t-lag}|, |F_t - F_{t+lag}|)`` is large only where the texture changes on
both sides of frame t, so it marks the moving region at t itself, with no smear from the
frames before or after. The maps are averaged over ``2 n_integrate + 1`` frames centred
on t (noise / sqrt(2 n_integrate + 1); the smear is symmetric about the position at t).
Slow parts (a tail creeping at a few hundredths of a pixel per frame, slow bead margins)
move their texture too little over ``lag`` to stand above the noise. Optionally
(``lag_factors``, not the default: see that parameter) a second map at a lag 4 x longer
sees them: its noise is that of two frames' difference
at any lag, while the texture's change grows with the lag until it decorrelates. It
compares the frames' gradients as well as their grey levels (``min(|D|, |dx D| + |dy
D|)``, see :func:`_gradient_motion`), so that a still surface whose brightness changes
(the light a thickening layer scatters, which grows with the lag too) is not taken for
motion, after bringing each partner frame to the frame's brightness (lamp flicker); it
is brought to the short map's noise (in noise gaps above the static level) and the two
are combined by their maximum, only in the window where the short map sees motion
somewhere in the block. Its edge is put at half the local contrast of the averaged map
(see :func:`_edge_mask`), which is where the edge of a step lies whatever the averaging
window. With ``cue="both"`` the difference from a rolling static background is added
(it also sees texture that moved long ago and has stopped, and so reaches further into
slow tails and edges; it also keeps deposits, which the motion requirement cuts off).

Streaming
---------
Frames are read once, dask chunk by dask chunk, and binned by ``bin_px`` as they are read
(about a grain radius: the averaging window spans a few grains anyway); positions and
sizes are converted back to pixels of the input. The next chunk is read and binned in a
background thread while the current one is analysed, and the blocks of ``block`` frames
are analysed two at a time on worker threads (OpenCV and large numpy operations release
the GIL); the tracker takes their results in frame order. Each block is analysed from its
own binned frames and the ``lag + n_integrate`` frames on either side (``4 lag`` with
``lag_factors=(4,)``; with
``cue="both"`` the rolling background makes the blocks depend on each other: they are
analysed in order, one at a time), so memory stays bounded by two binned chunks, a few
blocks' work arrays and the open tracks. The whole frames are differenced, box-averaged
and thresholded (in integer arithmetic for 8-bit footage: exact); the edge placement,
morphology and components run only in the window of each block that can hold a
footprint (see ``_Detector._window``), which gives what the whole frames would give at a
fraction of the cost.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import queue
import statistics
import threading
import warnings
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import cv2
import dask
import dask.threaded
import numpy as np
import xarray as xr
from scipy import ndimage
from scipy.special import stdtrit

from granimg import _lossy
from granimg._robust import MAD_TO_SIGMA
from granimg.errors import FootageWarning, MeasurementError

__all__ = ["join", "measure", "robust_threshold", "texture_scale"]

#: threads that analyse blocks (OpenCV and large numpy operations release the GIL)
_WORKERS = min(2, os.cpu_count() or 1)

#: the long lags of the texture-change maps, in multiples of ``lag`` (see ``measure``)
_LAG_FACTORS: tuple[int, ...] = ()

#: frames of the running median whose maximum is ``area_max`` (and length, width)
_MAX_WINDOW = 9


# ---------------------------------------------------------------------------- public
def measure(
    frames: xr.DataArray,
    *,
    h_s: float | None = None,
    cue: Literal["motion", "both"] = "motion",
    k_sigma: float = 6.0,
    lag: int = 8,
    lag_factors: tuple[int, ...] | None = None,
    n_integrate: int = 1,
    bin_px: int | None = None,
    smooth_px: int | None = None,
    min_area_px: int | None = None,
    min_frames: int = 9,
    max_gap: int = 5,
    block: int = 32,
    n_background: int = 15,
) -> xr.Dataset:
    """Area, length and width of every avalanche in every frame.

    Parameters
    ----------
    frames : DataArray, dims ("t", "y", "x")
        CALIBRATED footage (:meth:`granimg.Calibration.apply`): ``t`` [s], ``y`` [m]
        across, ``x`` [m] down-slope, uniform pixel spacing; numpy- or dask-backed
        (streamed chunk by chunk along ``t``).
    h_s : float, optional
        Static-layer thickness [m]; when given, ``A_max = area_max / h_s**2`` is added.
    cue : {"motion", "both"}, default: "motion"
        "motion": three-frame differences only (the moving region); "both": also the
        difference from a rolling static background (see the module notes).
    k_sigma : float, default: 6.0
        Detection threshold in robust noise standard deviations above the map's median:
        a per-pixel false-alarm rate of ~1e-9 for Gaussian noise, so that a 512x512 frame
        has no false detection.
    lag : int, default: 8
        Frame spacing of the three-frame difference: slow flows must move their texture
        by about a grain over it (8 frames at 0.1 px per frame is 0.8 px), and it must be
        short next to an avalanche's passage.
    lag_factors : tuple of int, optional
        Longer lags [multiples of `lag`, each >= 2] of a second motion map that sees the
        slow parts (see the module notes and :meth:`_Detector._add_long`); default ``()``:
        the short lag alone (``()`` always for footage from a lossy inter-frame codec,
        H.264...: ``frames.attrs["codec"]``, or told from the pixels without it:
        :func:`_interframe_lossy`; whose refinements of static blocks
        accumulate over the lag). The avalanches' bodies' level (``attrs["body_level"]``,
        which sets the scale) is the short lag's either way. ``(4,)`` on the project's
        presets (2026-12-24, seeds 0, 1, 100, 101): the same scene at realistic camera
        noise reads area +0.6..+2.5 % (sand) and +1.5..+2.2 % (beads) against clean,
        with ``()`` -6.4..-8.5 % and -8.2..-11.7 %. Not the default, for its cost: ~1.7-1.9
        x the short lag's CPU per frame (``benchmarks/lateral.py``'s 512 x 512 sand, 300
        frames in memory: 706-781 against 421-431 us, 2026-12-24, at load 5), short of its
        0.3 x the raw rate warm; on the randomized sweep of the independent renderer
        (``benchmarks/sweep.py``, 400 cases) it is no worse than the short lag (see
        docs/methods.md, section 2).
    n_integrate : int, default: 1
        Half-width [frames] of the temporal mean of the motion maps: frame t's map is the
        mean of the three-frame differences of frames ``t - n_integrate .. t +
        n_integrate``. Their noise is nearly independent from frame to frame, so its
        robust sigma (and the threshold) falls by ``sqrt(2 n_integrate + 1)`` (x 0.58 at
        the default), which keeps faint or compressed footage (dark, low-contrast flow;
        JPEG) from breaking into fragments. A front moving at u px/frame is smeared over
        ``2 u n_integrate`` px, symmetrically about its position at t; 1 keeps that under
        the averaging window for fronts up to ~3 px/frame. 0 for no temporal mean.
    bin_px : int, optional
        Detection runs on frames binned by this factor; default: the texture's
        correlation radius (``(smooth_px - 1) / 2``), 1 or 2. Binning by 2 runs about 2x
        faster and puts edges to about half a bin; 1 is the most precise.
    smooth_px : int, optional
        Side [px] of the box average of the differences (before binning); default:
        :func:`texture_scale` (twice the texture's correlation length plus one, odd),
        grown while the avalanches' bodies stand less than 2.5 noise thresholds above the
        static level (``attrs["body_level"]``): the video is then measured again at the
        next larger window (and binning), once at most. Faint or compressed footage (JPEG,
        low-contrast flow) would otherwise lose the parts of the body whose map falls
        under the threshold (areas 7-13 % low); a given `smooth_px` is kept.
    min_area_px : int, optional
        Smallest footprint kept [px]; default ``4 * smooth_px**2`` (a few grains thrown
        ahead of a front are not an avalanche).
    min_frames : int, default: 9
        Shortest track kept [frames]: the maxima's running-median window, over which an
        avalanche is measured. What is seen for fewer frames is a transient (a compressed
        video's block refinements last a few frames), not a flow. A video shorter than
        this keeps what is seen in all its frames.
    max_gap : int, default: 5
        Frames a track may go undetected before it is closed.
    block : int, default: 32
        Frames processed together [frames].
    n_background : int, default: 15
        Frames sampled evenly through the video for the initial background (``cue="both"``).

    Returns
    -------
    Dataset
        Dims ``avalanche`` (coord ``avalanche_id``, int) and ``t`` [s]. Per avalanche and
        frame: ``area`` [m2], ``length`` (down-slope extent) [m], ``width`` (cross-slope
        extent) [m] -- all 0 where the avalanche is not seen -- and ``centroid_x``,
        ``centroid_y``, ``x_min``, ``x_max``, ``y_min``, ``y_max`` [m] (NaN where not
        seen; the box spans pixel centres), ``in_view`` (footprint clear of the frame's
        edges). Per avalanche: ``area_max`` [m2], ``length_max``, ``width_max`` [m],
        ``t_start``, ``t_end`` [s] (first and last frame seen), and ``A_max`` [1] when
        `h_s` is given. An avalanche-free video gives ``avalanche`` of length 0. The
        maxima are those of a 9-frame running median of the series (one frame's noise
        cannot set them), over the frames where the footprint is in view when it is for
        at least 9 frames (a footprint cut by the frame's edge is a cut shape);
        ``max_at_clip_end`` (bool) marks an avalanche whose maximum stands within 4 frames
        of the first or last frame with two-sided differences (the clip's second and last
        but one): it may be larger outside the clip (a lower bound). ``attrs``
        hold the options used, ``body_level``: the median detection-map level over the
        footprints' cores, in noise thresholds (inf with no footprint), and
        ``noise_free``: the fraction of frames whose maps show no noise (MAD 0), so that
        the threshold is its floor, and ``codec_floor``: that floor [counts above the
        static level]: half a count, or, for a lossy inter-frame codec (H.264, HEVC,
        MPEG-4, VP9: ``frames.attrs["codec"]``, or the pixels: :func:`_interframe_lossy`),
        ``_PEAK_MIN`` (0.3) of the bodies' level:
        the video is then measured a second time with it, since the codec's residual
        changes around the avalanche are not noise that the MAD sees.

    Raises
    ------
    MeasurementError
        Frames that are not calibrated (dims, coords or spacing), or bad options.

    Warns
    -----
    FootageWarning
        Footage from a lossy inter-frame codec (H.264, ...) whose maps show no noise in
        most frames: the codec removed it, and the threshold comes from the avalanches'
        own level (measured: sizes -0.4 to +8 % at H.264 crf 20-28). Also (from
        :mod:`granimg._lossy`) when no ``attrs["codec"]`` is recorded but the pixels show
        a codec's block copies.

    Notes
    -----
    Length and width are the extents of the footprint along ``x`` and ``y``
    (``(i_max - i_min + 1) * m_per_px``); area is its pixel count times ``m_per_px**2``.
    Parts of a footprint closer than the closing kernel (``smooth_px``) are one avalanche;
    parts narrower than the opening kernel (``2 smooth_px + 1``: grains thrown ahead of a
    front) are not, so a footprint's tips are rounded to a radius of about ``smooth_px``;
    parts that one track claims are summed. Within `lag` frames of the video's ends the
    motion difference spans fewer frames (slow parts may be missed), and in the first and
    last frame it is one-sided (it also holds the region the avalanche covers in the next
    or previous frame); the maxima leave these two frames out. Long lags
    (`lag_factors`) shorten in the same way near the ends.

    Examples
    --------
    >>> res = measure(cal.apply(frames), h_s=1.2e-3)    # doctest: +SKIP
    >>> res.area_max.values                              # doctest: +SKIP
    array([0.0021])
    """
    mpp = _check_frames(frames)
    if cue not in ("motion", "both"):
        raise MeasurementError(f"lateral.measure: cue = {cue!r}; expected 'motion' or 'both'")
    if not (np.isfinite(k_sigma) and k_sigma > 0):
        raise MeasurementError(f"lateral.measure: k_sigma = {k_sigma!r} must be a finite number > 0")
    for name, v in (("lag", lag), ("min_frames", min_frames), ("block", block),
                    ("n_background", n_background)):
        if int(v) != v or v < 1:
            raise MeasurementError(f"lateral.measure: {name} = {v!r} must be an integer >= 1")
    lossy = _interframe_lossy(frames)
    if lag_factors is None:  # see the parameter's notes
        lag_factors = () if lossy else _LAG_FACTORS
    lag_factors = tuple(lag_factors)
    if any(int(f) != f or f < 2 for f in lag_factors):
        raise MeasurementError(
            f"lateral.measure: lag_factors = {lag_factors!r} must be integers >= 2")
    lag_factors = tuple(sorted({int(f) for f in lag_factors}))
    if int(n_integrate) != n_integrate or n_integrate < 0:
        raise MeasurementError(f"lateral.measure: n_integrate = {n_integrate!r} must be an integer >= 0")
    for name, v in (("bin_px", bin_px), ("smooth_px", smooth_px), ("min_area_px", min_area_px)):
        if v is not None and (int(v) != v or v < 1):
            raise MeasurementError(f"lateral.measure: {name} = {v!r} must be an integer >= 1")
    if max_gap < 0:
        raise MeasurementError(f"lateral.measure: max_gap = {max_gap!r} must be >= 0")
    if h_s is not None and not (np.isfinite(h_s) and h_s > 0):
        raise MeasurementError(f"lateral.measure: h_s = {h_s!r} must be a finite thickness > 0 [m]")

    n_t = frames.sizes["t"]
    auto = smooth_px is None
    if auto:
        first = np.asarray(frames.isel(t=0).values, dtype=np.float32) if n_t else None
        smooth_px = texture_scale(first) if first is not None else 5
    smooth_px = int(smooth_px) | 1
    opts = dict(cue=cue, k_sigma=float(k_sigma), lag=int(lag), lag_factors=lag_factors,
                n_integrate=int(n_integrate),
                min_frames=int(min_frames), max_gap=int(max_gap), block=int(block),
                n_background=int(n_background), lossy=lossy)
    for attempt in range(1 + _MORE_SCALES):
        # the texture's scale first; a larger one while the avalanches' bodies stand
        # too little above the noise threshold (see _BODY_MIN): the video is measured
        # again, whole, at the larger scale, so that every frame has the same one
        found = _pass(frames, smooth_px, bin_px, min_area_px, **opts)
        larger = _next_scale(smooth_px, bin_px, ny=frames.sizes["y"], nx=frames.sizes["x"])
        if not (auto and found.body < _BODY_MIN and larger is not None
                and attempt < _MORE_SCALES):
            break
        smooth_px = larger
    noise_free = found.noise_free
    codec_floor = 0.5
    if lossy and math.isfinite(found.body_counts):
        # the codec's residual changes are not noise the MAD can see (see _PEAK_MIN): the
        # video is measured again with nothing fainter than the fraction of the bodies
        codec_floor = max(0.5, _PEAK_MIN * found.body_counts)
        found = _pass(frames, smooth_px, bin_px, min_area_px, min_gap=codec_floor, **opts)
    tracks, b, used, body = found.tracks, found.bin, found.min_area, found.body
    ny, nx = frames.sizes["y"], frames.sizes["x"]
    shape = ((ny // b) * b, (nx // b) * b)
    meta = {"cue": cue, "k_sigma": float(k_sigma), "smooth_px": smooth_px, "bin_px": b,
            "min_area_px": int(used), "lag": int(lag), "lag_factors": list(lag_factors),
            "n_integrate": int(n_integrate),
            "body_level": float(body), "noise_free": float(noise_free),
            "codec_floor": float(codec_floor)}
    if noise_free > 0.5 and codec_floor > 0.5:
        warnings.warn(
            f"{frames.attrs.get('source', 'footage')}: the "
            f"{frames.attrs.get('codec', 'lossy inter-frame')} codec removed "
            f"the sensor noise in {noise_free:.0%} of the frames, so the lateral threshold was "
            f"set from the avalanches' own level ({codec_floor:.3g} counts) instead: sizes may "
            "read up to ~8 % large; record with less compression "
            "(e.g. H.264 crf <= 17 with tune=grain) or an intra-only codec",
            FootageWarning, stacklevel=2)
    return _to_dataset(tracks, frames, mpp, h_s=h_s, shape=shape, meta=meta)


def _interframe_lossy(frames: xr.DataArray) -> bool:
    """Whether `frames` come from a lossy codec that codes frames from other frames (H.264,
    HEVC, MPEG-4, VP9...): ``attrs["codec"]`` (an FFmpeg decoder name, as ``open_frames``
    records it) decides; without it, the pixels (:func:`granimg._lossy.inferred`; a
    FootageWarning says so when they show one)."""
    codec = frames.attrs.get("codec")
    if not codec:
        return _lossy.inferred(frames, stacklevel=3)
    try:
        import av

        c = av.codec.Codec(codec, "r")
    except Exception:  # noqa: BLE001 -- an unknown name: not a codec we can judge
        return False
    return bool(c.lossy and not c.intra_only)


#: the avalanches' bodies must stand at least this many noise thresholds above the static
#: level (the median of the detection map over their cores), else the scale grows. The
#: edge is put at half the local core level (:func:`_edge_mask`): below 2 that half falls
#: under the threshold and the noise, not the contrast, sets the edge; the body's own
#: scatter needs a margin above it. Measured (2026-12-14) on the independent renderer
#: (tests/altgen.py): JPEG q75 bodies stand at 1.8-1.9 at smooth_px 3 (areas -7 to -13 %)
#: and at 3.0-3.7 at 5 (within 1.5 %); shadowed flow at 2.2-2.3 (areas -1 to -3 %) and
#: 2.7-3.4 (within 1.4 %); footage with areas within 2 % at its texture scale reads >= 3.2
#: (defocus), 3.6-4.7 (speckle, flicker, 12-bit) and 6-50 (the project's presets)
_BODY_MIN = 2.5

#: larger scales tried at most (each one more pass over the video, only while the bodies
#: still stand under _BODY_MIN). Each larger window moves the edge out (~0.1 px per px of
#: it): on a low-contrast flow (independent renderer, flow contrast 0.5, 8 cases) areas
#: read -7.3..-2.0 % at 3 px, -0.7..+2.8 % at 5 px, +1.5..+4.9 % at 7 px. But a faint,
#: noisy or motion-blurred body still under _BODY_MIN after one step breaks into
#: fragments: on 200 cases of the randomized sweep (benchmarks/sweep.py, ids 0-199,
#: 2026-12-24) a second step took the cases with more than one track for one avalanche
#: from 23 to 14 (e.g. ids 34, 25, 175: 7, 9, 4 tracks, the largest 68-88 % small; now
#: one each, within 6 %) and those with area / length / width > 10 % off from 32 / 16 / 9
#: to 18 / 8 / 1 (median |area| 2.21 -> 1.92 %; 6 cases went +6 to +15 % large);
#: benchmarks/generalisation.py and codecs.py: worsts unchanged (2 of 96 cases moved)
_MORE_SCALES = 2

#: a footprint is kept only if its peak (the largest value of its detection map) reaches
#: this fraction of the video's body level (:meth:`_Detector.body_level`, the median over
#: the footprints' cores); in footage from a lossy inter-frame codec the maps' threshold
#: is also at least this fraction of the body level in counts (a second pass). Compressed
#: footage breaks the noise model: H.264 leaves static pixels exactly unchanged in most
#: frames (the maps' MAD is 0, the threshold falls to its floor) and refines blocks now and
#: then by a few counts, also in a halo around and behind the avalanche. Measured
#: (2026-12-22, the independent renderer's speckle look through libx264 at crf 23 and 28):
#: those blocks peak at 0.03-0.5 of the body level (median 0.1), 120-140 of them at crf
#: 23, against the avalanche's >= 1; with the threshold at 0.3 of the body the halo goes
#: too (areas +14 to +25 % -> -0.4 to +8 %, see docs/methods.md). The edge is put at half
#: the local core level, above 0.3. A real avalanche's peak is above its own body's
#: median; one whose peak is under 0.3 of the others' typical core level is lost with them.
_PEAK_MIN = 0.3


def _binning(smooth_px: int, bin_px: int | None, ny: int, nx: int) -> tuple[int, int]:
    """Binning factor and averaging window on the binned grid [binned px] of a scale."""
    b = int(bin_px) if bin_px is not None else int(np.clip((smooth_px - 1) // 2, 1, 2))
    b = max(1, min(b, ny // 8, nx // 8))
    return b, max(3, round(smooth_px / b) | 1)


def _next_scale(smooth_px: int, bin_px: int | None, *, ny: int, nx: int,
                hi: int = 15) -> int | None:
    """The next odd `smooth_px` <= `hi` whose averaging window (binned, in input pixels)
    is larger than `smooth_px`'s, or None."""
    b, s_b = _binning(smooth_px, bin_px, ny, nx)
    for s in range(smooth_px + 2, hi + 1, 2):
        b2, s2 = _binning(s, bin_px, ny, nx)
        if b2 * s2 > b * s_b:
            return s
    return None


class _Pass(NamedTuple):
    """What one streaming pass of :func:`measure` found."""

    tracks: list[_Track]
    bin: int            # binning factor
    min_area: int       # smallest footprint [px]
    body: float         # the bodies' level [thresholds] (_Detector.body_level)
    body_counts: float  # the same [counts above the static level]
    noise_free: float   # fraction of frames whose maps show no noise (_Maps.at_floor)


def _pass(frames: xr.DataArray, smooth_px: int, bin_px: int | None, min_area_px: int | None,
          *, cue: str, k_sigma: float, lag: int, lag_factors: tuple[int, ...],
          n_integrate: int, min_frames: int,
          max_gap: int, block: int, n_background: int, min_gap: float = 0.5,
          lossy: bool = False) -> _Pass:
    """One streaming pass of :func:`measure` at one scale, the maps' threshold at least
    `min_gap` [counts] above their static level."""
    n_t = frames.sizes["t"]
    ny, nx = frames.sizes["y"], frames.sizes["x"]
    b, s_b = _binning(smooth_px, bin_px, ny, nx)
    if min_area_px is None:
        min_area_px = 4 * smooth_px**2
    background = None
    if cue == "both" and n_t:
        background = _bin(_initial_background(frames, n_background, span=block,
                                              smooth=smooth_px, k_sigma=k_sigma), b)
    long = tuple(lag * f for f in lag_factors)
    det = _Detector(bin=b, smooth=s_b, k_sigma=k_sigma, lag=lag, n_int=n_integrate, long=long,
                    lossy=lossy, n_frames=n_t,
                    min_area=max(1, round(min_area_px / b**2)), background=background,
                    min_gap=min_gap)
    ctx = max((lag,) + long) + n_integrate  # frames each block's maps need on either side
    # the blocks are independent but for the rolling background: two at a time without it
    workers = 1 if background is not None else _WORKERS
    # the first piece read holds the first blocks' windows: every worker starts at once
    windows = _windows(_binned_pieces(frames, b, head=workers * block + ctx), n_t, block,
                       ctx, ctx)

    def peak_floor() -> float:
        # footprints far fainter than the video's bodies are not avalanches (see
        # _PEAK_MIN); they are dropped before tracking, so that no track claims them
        body = det.body_level()
        return _PEAK_MIN * body if math.isfinite(body) else 0.0

    tracker = _tracks(_ordered_map(det.process, windows, workers), peak_floor,
                      max_gap=max_gap)
    body = det.body_level()
    # a video shorter than min_frames keeps what is seen in every frame
    kept = tracker.finish(min_frames=min(min_frames, n_t))
    return _Pass(kept, b, int(min_area_px), body, det.body_level(counts=True),
                 det.floor_frames() / n_t if n_t else 0.0)


def _tracks(blocks: Iterator[list[np.ndarray]], floor: Callable[[], float], *,
            max_gap: int) -> _Tracker:
    """The tracker (:class:`_Tracker`) of the footprints (component tables, column 7
    their peak) whose peak reaches ``floor()`` once every block is in: `blocks` yields
    each block's tables, frame by frame, in frame order.

    The tracker takes each block's frames as they come in (while the workers analyse the
    next blocks, so that tracking is no serial tail of its own), with the floor as it
    stands then (``floor()`` is called once a block, and once at the end: the bodies'
    level so far); if the final floor keeps or drops another footprint in any frame, the
    frames are tracked again with it. The tracks are those of the final floor either way.
    """
    tables: list[np.ndarray] = []
    kept: list[np.ndarray | None] = []  # each frame's footprints tracked
    tracker = _Tracker(max_gap=max_gap)
    for block in blocks:
        now = floor()
        for stats in block:
            keep = stats[:, 7] >= now if len(stats) else None
            tracker.update(len(tables), stats[keep] if keep is not None else stats)
            tables.append(stats)
            kept.append(keep)
    final = floor()
    if any(keep is not None and not np.array_equal(stats[:, 7] >= final, keep)
           for stats, keep in zip(tables, kept)):
        tracker = _Tracker(max_gap=max_gap)
        for i, stats in enumerate(tables):  # the tracker takes the frames in order
            tracker.update(i, stats[stats[:, 7] >= final] if len(stats) else stats)
    return tracker


def texture_scale(image: np.ndarray, *, lo: int = 3, hi: int = 15) -> int:
    """Averaging window for a grain texture: 2 x its correlation length + 1 [px], odd.

    Parameters
    ----------
    image : array, dims (y, x)
        A frame of the static texture.
    lo, hi : int
        Bounds of the result [px].

    Returns
    -------
    int
        Odd window side [px]. The correlation length is the radius where the image's
        autocorrelation (mean of the x and y directions) falls to 1/2 (about a grain's
        radius).
    """
    img = np.asarray(image, dtype=np.float64)
    img = img - img.mean()
    if not np.any(img):
        return lo | 1
    f = np.fft.rfft2(img)
    acf = np.fft.irfft2(np.abs(f) ** 2, s=img.shape)
    acf = np.fft.fftshift(acf / acf.flat[0])
    cy, cx = np.array(acf.shape) // 2
    r = 1
    while r < min(cy, cx) and 0.5 * (acf[cy, cx + r] + acf[cy + r, cx]) > 0.5:
        r += 1
    return int(np.clip(2 * r + 1, lo, hi)) | 1


def robust_threshold(values: np.ndarray, k_sigma: float) -> float:
    """``median + k_sigma * 1.4826 * MAD`` of `values` (a noise-set threshold).

    The median and the median absolute deviation come from the majority of the values, so
    a minority of signal (an avalanche covering less than half of the frame) does not move
    them. A zero MAD (noise-free or quantised data) falls back to a half count above the
    median.
    """
    return _level_and_threshold(values, k_sigma)[1]


def _level_and_threshold(values: np.ndarray, k_sigma: float) -> tuple[float, float]:
    """Median (the static level) and the noise-set threshold of a difference map."""
    v = np.asarray(values, dtype=np.float32).ravel()
    med = float(np.median(v))
    mad = float(np.median(np.abs(v - med)))
    return med, med + max(k_sigma * MAD_TO_SIGMA * mad, 0.5)


# ---------------------------------------------------------------------------- checks
def _check_frames(frames: xr.DataArray) -> float:
    if not isinstance(frames, xr.DataArray):
        raise MeasurementError(f"lateral.measure: frames must be an xarray.DataArray, got {type(frames).__name__}")
    if tuple(frames.dims) != ("t", "y", "x"):
        raise MeasurementError(f"lateral.measure: frames must have dims ('t', 'y', 'x'), got {frames.dims}")
    for c in ("t", "y", "x"):
        if c not in frames.coords:
            raise MeasurementError(
                f"lateral.measure: frames have no {c!r} coordinate; calibrate them first "
                "(Calibration.apply)")
    if frames.sizes["x"] < 8 or frames.sizes["y"] < 8:
        raise MeasurementError(f"lateral.measure: frames of {frames.sizes['y']}x{frames.sizes['x']} px are too small")
    if frames["x"].attrs.get("units") != "m" and not frames.attrs.get("calibrated"):
        raise MeasurementError(
            "lateral.measure: frames are not calibrated (x is not in metres); "
            "use Calibration.apply first")
    x = np.asarray(frames["x"].values, dtype=float)
    y = np.asarray(frames["y"].values, dtype=float)
    mpp = float(frames.attrs.get("m_per_px", x[1] - x[0]))
    if not (np.allclose(np.diff(x), mpp, rtol=1e-6) and np.allclose(np.diff(y), mpp, rtol=1e-6)):
        raise MeasurementError(
            "lateral.measure: x and y must be uniform with the same spacing m_per_px "
            f"({mpp!r} m); these frames are not calibrated (Calibration.apply)")
    return mpp


# ---------------------------------------------------------------------------- streaming
#: frames of an in-memory (numpy-backed) video binned together
_PIECE = 256


def _binned_pieces(frames: xr.DataArray, b: int, head: int = 0
                   ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The video binned by `b` (:func:`_bin_block`) and its frames' noise samples
    (:func:`_sample`, :func:`_noise_step`), dask chunk by dask chunk (pieces of
    :data:`_PIECE` frames for numpy-backed frames), read one piece ahead in a background
    thread (:func:`_read_ahead`): the chunk is computed and binned while the previous one
    is analysed. The first `head` frames (when fewer than the first piece's) are a piece
    of their own, so that the analysis can start before the whole first chunk is read
    (the frames are binned one by one: the same values in any pieces)."""
    data = frames.data
    chunks = getattr(data, "chunks", None)
    n_t = data.shape[0]
    if chunks is not None:
        bounds = np.cumsum((0,) + tuple(chunks[0]))
    else:
        bounds = np.append(np.arange(0, n_t, _PIECE), n_t)
    if len(bounds) > 1 and 0 < head < bounds[1]:
        bounds = np.insert(bounds, 1, head)

    def load(a: int, c: int) -> tuple[np.ndarray, np.ndarray]:
        x = data[a:c]
        binned = _bin_block(_compute(x) if chunks is not None else x, b)
        return binned, _sample(binned, _noise_step(binned.shape[1:])).copy()

    return _read_ahead(load(int(a), int(c)) for a, c in itertools.pairwise(bounds) if c > a)


def _compute(x) -> np.ndarray:
    """The frames of a dask array; one block is read as a delayed object: no defensive
    copy of the whole block (the frames are only read, never written), and, under dask's
    default threaded scheduler, in the calling thread (one task: the pool's threads would
    only add hand-overs; the read-ahead thread is the parallelism)."""
    if x.npartitions == 1:
        one = x.to_delayed().ravel()[0]
        threaded = dask.base.get_scheduler(collections=[one]) is dask.threaded.get
        return np.asarray(one.compute(scheduler="sync") if threaded else one.compute())
    return np.asarray(x.compute())


def _read_ahead(items: Iterator, depth: int = 1) -> Iterator:
    """`items`, produced up to `depth` ahead of the consumer in a background thread (dask
    computes, memory copies and OpenCV release the GIL). An exception in the producer is
    raised in the consumer; closing the consumer stops the producer."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        outcome = (False, RuntimeError("lateral.measure: the frame reader stopped"))
        try:
            for item in items:
                if not put((True, item)):
                    return
            outcome = (True, done)
        except Exception as e:  # noqa: BLE001 - re-raised in the consumer
            outcome = (False, e)
        finally:
            put(outcome)

    th = threading.Thread(target=produce, name="granimg-lateral-read", daemon=True)
    th.start()
    try:
        while True:
            ok, item = q.get()
            if not ok:
                raise item
            if item is done:
                return
            yield item
    finally:
        stop.set()
        th.join()


def _windows(pieces: Iterator[tuple[np.ndarray, ...]], n_t: int, block: int, before: int,
             after: int) -> Iterator[tuple]:
    """``(*seq, p0, n, g0)`` per block of <= `block` frames: `seq` holds the block's frames
    (``seq[0][p0:p0 + n]``) with up to `before` frames before them and `after` after
    them (fewer at the video's ends; ``seq[0][0]`` is the video's frame `g0`), and the
    same frames of the other arrays of the pieces (their noise samples).

    `pieces` are consecutive runs of the video's frames; a window inside one piece is a
    view of it, one that spans two is a copy of its frames. At most the pieces that hold
    the current window are kept. Pieces are never written to, so the windows can be
    analysed concurrently.
    """
    held: list[tuple[int, tuple[np.ndarray, ...]]] = []  # (first frame, arrays)
    loaded = s = 0
    for arrs in pieces:
        held.append((loaded, arrs))
        loaded += len(arrs[0])
        while s < n_t:
            n = min(block, n_t - s)
            g0, g1 = max(0, s - before), min(n_t, s + n + after)
            if g1 > loaded:
                break
            yield *(_gather(held, g0, g1, k) for k in range(len(arrs))), s - g0, n, g0
            s += n
            nxt = max(0, s - before)
            while held and held[0][0] + len(held[0][1][0]) <= nxt:
                held.pop(0)


def _gather(held: list[tuple[int, tuple[np.ndarray, ...]]], g0: int, g1: int, k: int
            ) -> np.ndarray:
    """Frames ``g0 .. g1 - 1`` of the `k`-th arrays of the held pieces: a view when one
    piece holds them all."""
    parts = [arrs[k][max(g0 - a, 0) : g1 - a] for a, arrs in held
             if a < g1 and a + len(arrs[k]) > g0]
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _ordered_map(fn, items: Iterator[tuple], workers: int) -> Iterator:
    """``fn(*item)`` for each item, in order, on `workers` threads (at most ``2 workers``
    items in flight: bounded memory); sequential for one worker."""
    if workers <= 1:
        for item in items:
            yield fn(*item)
        return
    with (_opencv_serial(),
          ThreadPoolExecutor(max_workers=workers, thread_name_prefix="granimg-lateral") as ex):
        pending: deque = deque()
        try:
            for item in items:
                pending.append(ex.submit(fn, *item))
                if len(pending) >= 2 * workers:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for fut in pending:
                fut.cancel()


_CV_LOCK = threading.Lock()
_cv_users = 0       # _opencv_serial blocks running now, in any thread
_cv_saved = 0       # OpenCV's thread count before the first of them


@contextlib.contextmanager
def _opencv_serial() -> Iterator[None]:
    """OpenCV's own thread pool down to one thread while the stage's workers run.

    The workers already keep both cores busy; OpenCV splitting each of their filters over
    its own pool as well only adds threads that wait for cores (benchmarks/lateral.py's
    warm child, 15 fresh-process pairs on a quiet machine, 2026-12-24: CPU 779 -> 672
    us/frame, rate 2136 -> 2350 frames/s, medians). The results are the same (each
    OpenCV call computes the same values on any number of threads). The count is
    restored when the last block running in the process ends (a counter: blocks may run
    at once in several threads, e.g. dask.distributed tasks).
    """
    global _cv_users, _cv_saved
    with _CV_LOCK:
        if _cv_users == 0:
            _cv_saved = cv2.getNumThreads()
            cv2.setNumThreads(1)
        _cv_users += 1
    try:
        yield
    finally:
        with _CV_LOCK:
            _cv_users -= 1
            if _cv_users == 0:
                cv2.setNumThreads(_cv_saved)


def _bin(frame: np.ndarray, b: int) -> np.ndarray:
    """Mean over b x b pixels (the frame cropped to a multiple of b), float32."""
    f = np.asarray(frame)
    if f.dtype not in (np.uint8, np.uint16, np.float32):
        f = f.astype(np.float32)
    if b == 1:
        return f.astype(np.float32, copy=False)
    ny, nx = (f.shape[0] // b) * b, (f.shape[1] // b) * b
    f = f[:ny, :nx]
    out = cv2.resize(f, (nx // b, ny // b), interpolation=cv2.INTER_AREA)
    return out.astype(np.float32, copy=False)


def _initial_background(frames: xr.DataArray, n: int, *, span: int, smooth: int,
                        k_sigma: float) -> np.ndarray:
    """Per-pixel median of `n` frames spread evenly through the video, each used only
    where it is still (its box-averaged difference to a frame ``min(span, n_t // 10)``
    away is within the noise-set threshold); the plain median where a pixel is never
    still [counts]."""
    n_t = frames.sizes["t"]
    if n_t < 2:
        return np.asarray(frames.isel(t=0).values, dtype=np.float32)
    span = int(np.clip(n_t // 10, 1, span))
    idx = np.unique(np.linspace(0, n_t - 1, min(n, n_t)).round().astype(int))
    partner = np.where(idx + span < n_t, idx + span, idx - span)
    both = np.asarray(frames.isel(t=np.concatenate([idx, partner])).values).astype(np.float32)
    a, b = both[: len(idx)], both[len(idx):]
    change = np.stack([cv2.blur(cv2.absdiff(p, q), (smooth, smooth)) for p, q in zip(a, b)])
    still = change <= robust_threshold(change[:, ::2, ::2], k_sigma)
    plain = np.median(a, axis=0)
    counts = still.sum(axis=0)
    sample = np.where(still, a, np.nan)
    med = np.full(plain.shape, np.nan, np.float32)
    ok = counts > 0
    if ok.any():
        med[ok] = np.nanmedian(sample[:, ok], axis=0)
    return np.where(ok, med, plain).astype(np.float32)


# ---------------------------------------------------------------------------- detection
@dataclass
class _Scratch:
    """Work arrays reused from block to block: a fresh array of several MB costs its page
    faults again on first write, about as much as the arithmetic on it."""

    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    def get(self, name: str, shape: tuple[int, ...], dtype: type = np.float32) -> np.ndarray:
        """A C-contiguous array of `shape` (contents undefined), reusing `name`'s memory."""
        size = math.prod(shape)
        a = self.arrays.get(name)
        if a is None or a.size < size or a.dtype != dtype:
            a = self.arrays[name] = np.empty(size, dtype)
        return a[:size].reshape(shape)


@dataclass
class _Maps:
    """Box sums of a block's difference maps and their noise normalisation.

    `c` is a sum of ``count`` box sums over ``s x s`` pixels (a temporal mean times its
    count, of box averages times their area), ``div = s**2 count`` per frame; ``c / div``
    is the (mean) box-averaged map. ``(c / div - lev) / gap`` is the map in units of its
    noise threshold: 0 at each frame's static level (the median), 1 at ``median +
    k_sigma`` robust sigmas. Integer maps stay integer sums (exact, and several times
    faster than float32); the normalised map is only formed where it is needed
    (:meth:`crop`), and the levels and thresholds when first asked for (the single-frame
    maps need them only in blocks that hold a footprint).
    """

    c: np.ndarray        # (n, ny, nx) uint16 or float32
    div: np.ndarray      # (n,) float64
    st: int              # sampling step of the noise statistics
    k_sigma: float
    min_gap: float = 0.5  # smallest threshold - level [map units: counts]
    quiet: bool = True    # the static level and noise of a covered frame from its quiet tiles
    lossy: bool = False   # a lossy inter-frame codec's: noise-free tiles are no quiet ones
    force: np.ndarray | None = None  # (n,) bool: frames covered whatever their own test
    _noise: tuple[np.ndarray, ...] | None = field(default=None, init=False)

    @classmethod
    def of(cls, c: np.ndarray, div: np.ndarray, st: int, k_sigma: float,
           min_gap: float = 0.5, *, quiet: bool = True, lossy: bool = False) -> _Maps:
        """The maps `c`, their levels and thresholds from every `st`-th pixel; the
        threshold stands at least `min_gap` [counts] above the level. With `quiet`, a
        frame that the avalanche covers mostly takes its quiet tiles' level and noise
        (:func:`_static_median_mad`, `lossy` footage's); else each frame's median and
        MAD."""
        return cls(c, div, st, k_sigma, min_gap, quiet, lossy)

    @property
    def lev(self) -> np.ndarray:
        """(n,) float64: each map's static level (median) [map units]."""
        return self._levels()[0]

    @property
    def gap(self) -> np.ndarray:
        """(n,) float64: threshold - level [map units]."""
        return self._levels()[1]

    @property
    def at_floor(self) -> np.ndarray:
        """(n,) bool: the map shows no noise (its noise-set gap is under half a count)."""
        return self._levels()[2]

    @property
    def covered(self) -> np.ndarray:
        """(n,) bool: the level and noise are the quiet tiles' (an avalanche covers most
        of the map, :func:`_static_median_mad`)."""
        return self._levels()[3]

    def forget(self) -> None:
        """Drop the levels and thresholds (the maps `c` were changed)."""
        self._noise = None

    def _levels(self) -> tuple[np.ndarray, ...]:
        if self._noise is None:
            samp = _sample(self.c, self.st)
            if self.quiet:
                med, mad, covered = _static_median_mad(
                    samp, _grid(self.c.shape[1:], self.st), self.k_sigma, 0.5 * self.div,
                    lossy=self.lossy, force=self.force)
            else:
                (med, mad), covered = _median_mad_rows(samp), np.zeros(len(samp), bool)
            gap = self.k_sigma * MAD_TO_SIGMA * mad / self.div
            self._noise = (med / self.div, np.maximum(gap, self.min_gap), gap < 0.5, covered)
        return self._noise

    def above(self) -> np.ndarray:
        """(n, ny, nx) bool: above the noise threshold (normalised map > 1)."""
        thr = (self.lev + self.gap) * self.div   # in units of c
        if self.c.dtype.kind == "u":  # integer sums: c > thr <=> c > floor(thr)
            thr = np.minimum(np.floor(thr), np.iinfo(self.c.dtype).max).astype(self.c.dtype)
        else:
            thr = thr.astype(self.c.dtype)
        return self.c > thr[:, None, None]

    def crop(self, ys: slice, xs: slice, pad: int, work: _Scratch | None = None,
             name: str = "crop") -> np.ndarray:
        """The normalised maps over rows `ys` and columns `xs` as a tall mosaic
        (:func:`_mosaic`, `pad` rows of zeros before each frame and after the last),
        float32, in `work`'s array `name` when given."""
        out, tiles = _mosaic_of(len(self.c), ys.stop - ys.start, xs.stop - xs.start, pad,
                                work=work, name=name)
        np.multiply(self.c[:, ys, xs], (1.0 / (self.gap * self.div)).astype(np.float32)[:, None, None],
                    out=tiles)
        tiles -= (self.lev / self.gap).astype(np.float32)[:, None, None]
        return out


@dataclass
class _Detector:
    """Per-block detection on binned frames: differences -> noise thresholds -> edges ->
    morphology -> components (in input pixels).

    :meth:`process` depends only on its frames (and, for cue "both", on the background
    that the blocks before it left), so that without a background the blocks can be
    analysed concurrently; each thread has its own work arrays.
    """

    bin: int
    smooth: int
    k_sigma: float
    lag: int
    n_int: int
    min_area: int
    long: tuple[int, ...] = ()               # the longer lags [frames] (_gradient_motion)
    background: np.ndarray | None = None     # binned rolling background (cue "both")
    min_gap: float = 0.5                     # the maps' threshold floor [counts] (_Maps)
    lossy: bool = False                      # footage from a lossy inter-frame codec
    n_frames: int = 0                        # the video's frames (0: unknown)
    prev_last: np.ndarray | None = None      # last binned frame of the previous block
    _k_close: np.ndarray = field(init=False)
    _k_open: np.ndarray = field(init=False)
    _k_local: np.ndarray = field(init=False)
    _local: threading.local = field(init=False, default_factory=threading.local)
    _body: list[tuple[float, int, float]] = field(init=False, default_factory=list)
    _floor: list[int] = field(init=False, default_factory=list)  # noise-free frames, per block
    # per-frame values kept for the whole video (_per_video): lag -> (2, n_frames) pair
    # fits (_lag_fits), "stats" -> (2, n_frames) medians and MADs (_match_stats)
    _video: dict = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        s = self.smooth
        self._k_close = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (s, s))
        self._k_open = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (s + 4, s + 4))
        self._k_local = np.ones((2 * s + 1, 2 * s + 1), np.uint8)

    @property
    def _work(self) -> _Scratch:
        """This thread's work arrays."""
        work = getattr(self._local, "work", None)
        if work is None:
            work = self._local.work = _Scratch()
        return work

    def process(self, seq: np.ndarray, samp: np.ndarray, p0: int, n: int, g0: int = 0
                ) -> list[np.ndarray]:
        """Component tables of the frames ``seq[p0:p0 + n]`` (see :func:`_components`).

        `seq` holds binned frames: the block's, with the ``lag + n_int`` frames before and
        after it (fewer at the video's ends); `samp` their noise samples (every
        :func:`_noise_step`-th pixel); ``seq[0]`` is the video's frame `g0`. The whole
        frames are differenced,
        box-averaged and thresholded; the edges, morphology and components (the costly
        part) only run in the window of the block's frames that holds pixels above
        threshold (:meth:`_window`: the result is that of the whole frames). The window's
        maps are laid out as tall mosaics, frames separated by `pad` rows of zeros, so
        that every OpenCV call covers the whole block (no per-frame call overhead) and no
        filter mixes two frames.
        """
        f = seq[p0 : p0 + n]
        n_y, n_x = seq.shape[1:]
        pad = self.smooth + 1
        st = _noise_step((n_y, n_x))
        one, mean, short = self._motion_maps(seq, samp, p0, n, st, g0)
        moving = mean.above()
        self._floor.append(int(np.count_nonzero(mean.at_floor)))
        proj = np.logical_or.reduce(moving, axis=0)  # above threshold in some frame
        if not proj.any():  # nothing moves: nothing flows (changed texture is a ghost)
            self._finish_block(f)
            return [_NO_COMPONENTS] * n
        d_bg = None
        if self.background is not None:
            d_bg = self._background_maps(f, st)
            proj |= np.logical_or.reduce(d_bg.above(), axis=0)
        window = self._window(proj)
        if window is None:
            self._finish_block(f)
            return [_NO_COMPONENTS] * n
        ys, xs, (bx, by, bw, bh) = window
        work = self._work
        mosaic = mean.crop(ys, xs, pad, work, "crop-mean")
        level = one.crop(ys, xs, pad, work, "crop-one") if one is not mean else mosaic
        if d_bg is not None:
            bg = d_bg.crop(ys, xs, pad, work, "crop-bg")
            np.maximum(mosaic, bg, out=mosaic)
            level = mosaic if level is mosaic else np.maximum(level, bg, out=level)
        period = pad + (ys.stop - ys.start)
        body: list[tuple[float, int]] = []
        # the frames' own maps' median with their neighbours' (see _SURE_NOISE), formed
        # only where _edge_mask reads it
        own = ((lambda: _median_of_three(level, n, period, work)) if level is not mosaic
               else None)
        m = _edge_mask(mosaic, self._k_close, self._k_local, level=level, work=work,
                       body=body if short is None else None, own=own)
        if short is not None:  # the bodies' level is the short lag's (see _BODY_MIN)
            sm = short.crop(ys, xs, pad, work, "crop-short")
            if d_bg is not None:
                np.maximum(sm, bg, out=sm)
            _core_level(sm, self._k_close, work, body)
        gap = float(np.median(mean.gap))  # counts per threshold, typically, in this block
        self._body.extend((lv, k, gap) for lv, k in body)  # atomic: blocks share it
        # texture patches that happen to match leave dents and holes (closing); grains
        # thrown ahead of a front or rolling beside it are not the avalanche (opening over
        # two windows: removes what is narrower, keeps convex edges in place)
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, self._k_close)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, self._k_open)
        tiles = m[: n * period].reshape(n, period, -1)
        tiles[:, : pad + by] = 0  # the pads, and outside the box (see _window)
        tiles[:, pad + by + bh :] = 0
        tiles[:, :, :bx] = 0
        tiles[:, :, bx + bw :] = 0
        mv = _mosaic(moving[:, ys, xs], pad, dtype=np.uint8)
        out = _components(m, self.min_area, mv, self.bin, period=period, offset=pad, n=n,
                          origin=(xs.start, ys.start), level=mosaic)
        self._finish_block(f)
        return out

    def _motion_maps(self, seq: np.ndarray, samp_seq: np.ndarray, p0: int, n: int, st: int,
                     g0: int = 0) -> tuple[_Maps, _Maps, _Maps | None]:
        """Box-summed motion maps (:func:`_motion_singles`, :func:`_box_mosaic`) of
        ``seq[p0:p0 + n]``: the single-frame maps, and their temporal mean over frames
        ``t - n_int .. t + n_int`` (fewer at the ends of `seq`, the video's ends);
        ``seq[0]`` is the video's frame `g0`.

        A temporal mean of N nearly independent noise maps has ``1/sqrt(N)`` of their
        noise; a front's map is smeared symmetrically about its position at t. The box
        sum is linear, so the sum of the box-summed maps is the box-summed sum: one filter
        serves both (the rows next to the separators are corrected to a mean map's own
        separators at its median).
        """
        lo, hi = max(0, p0 - self.n_int), min(len(seq), p0 + n + self.n_int)
        m, s, pad = hi - lo, self.smooth, self.smooth + 1
        work = self._work
        d = _motion_singles(seq, samp_seq, lo, m, self.lag, work)
        raw = _sample(d, st)                       # the unaveraged maps' noise samples
        if raw.dtype.kind in "ui":
            raw = raw.astype(np.int32)
        sep = _median_rows(raw)                    # their static levels: the separators
        tall, unit = _box_mosaic(d, sep, s, pad, 2 * self.n_int + 1, work)
        i0 = p0 - lo
        area = unit * s * s                        # a box sum per unit of the mean map
        one = _Maps.of(tall[i0 : i0 + n, pad:], np.full(n, area), st, self.k_sigma,
                       self.min_gap, lossy=self.lossy)
        short = None  # the short lag's maps alone (the bodies' level, see process)
        if self.long:
            pre = work.get(f"short-{tall.dtype.name}", tall.shape, tall.dtype.type)
            np.copyto(pre, tall)
            sep0 = sep.copy()  # (_uncover moves the separators of the combined maps)
            if self._add_long(tall[:, pad:], one, seq, lo, i0, st, g0, samp_seq):
                one.forget()
                short = pre
        # the short lag's maps alone are separated as they are without the long lag (the
        # frames they show covered, by their own test): before 2026-12-24 they kept their
        # covered frames' separators at the avalanche's level, which lowered the bodies'
        # level under _BODY_MIN and grew the scale (sweep cases 152, 211: +13 / +8 % area).
        # A frame that the short maps show covered is covered in the combined mean maps
        # too (the detection's): their own test missed it (the long map lifts the quiet
        # tiles' level and spread too), and their threshold rose to the avalanche's: case
        # 152 at 7 px, gap 0.7 -> 2.1-2.5 thresholds of the short maps' in its most
        # covered frames, area -34.5 % -> +3.3 %. The single-frame maps (the edges') keep
        # their own test: forced as well, case 211 read -24.5 % area (-4.1 % without)
        if self.n_int == 0:
            if one.covered.any():
                self._uncover(tall, raw, sep, st, unit, area)
                one.forget()
            if short is not None:
                short = _Maps.of(short[i0 : i0 + n, pad:], np.full(n, area), st, self.k_sigma,
                                 self.min_gap, lossy=self.lossy)
                if short.covered.any():
                    self._uncover(pre, raw, sep0, st, unit, area)
                    short.forget()
            return one, one, short
        mean, level, samp, sums = self._temporal_mean(tall, raw, sep, i0, n, st, unit, "total")
        if short is not None:  # (the same samples, separators and medians: `sums`)
            short = self._temporal_mean(short, raw, sep, i0, n, st, unit, "total-short",
                                        sums)[0]
            if short.covered.any():  # (see above)
                mean.force = short.covered.copy()
                mean.forget()
        for maps in (short, mean):
            cov = None if maps is None else maps.covered
            if cov is None or not cov.any():
                continue
            # their medians are the avalanche's: the separators go to the quiet ones
            if maps is mean:
                self._uncover(tall, raw, sep, st, unit, area)
            quiet = level.copy()
            quiet[cov] = _quiet_median_mad(samp[cov], _grid(d.shape[1:], st))[0]
            _reseparate(maps.c, unit * (quiet - level),
                        unit * (_below(quiet) - _below(level)), s)
            maps.forget()
        return one, mean, short

    def _temporal_mean(self, tall: np.ndarray, raw: np.ndarray, sep: np.ndarray, i0: int,
                       n: int, st: int, unit: float, name: str, sums: tuple | None = None
                       ) -> tuple[_Maps, np.ndarray, np.ndarray, tuple]:
        """The temporal mean over frames ``t - n_int .. t + n_int`` of the box mosaic
        `tall` (:func:`_box_mosaic`, m frames) for its frames ``i0 .. i0 + n`` (see
        :meth:`_motion_maps`): its maps, the summed maps' medians and their noise samples
        (from `raw`, the unaveraged maps' samples, separated at `sep`), and those with the
        summed separators and counts (`sums`: given, as another mosaic's with the same
        `raw` and `sep`, they are not summed again); `name` its work array."""
        work = self._work
        m, s, pad = len(tall), self.smooth, self.smooth + 1
        area = unit * s * s
        period, n_x = tall.shape[1:]
        c = tall.reshape(-1, n_x)
        total = work.get(f"{name}-{c.dtype.name}", (n, period, n_x), c.dtype.type)
        flat = total.reshape(-1, n_x)
        fresh = True  # `total` not yet written: the first full term writes it
        again = sums is None
        if again:
            samp = raw[i0 : i0 + n].copy()       # the unaveraged mean's noise samples
            sep_below = _below(sep)              # level of the pad rows under each frame
            top, bottom = sep[i0 : i0 + n].copy(), sep_below[i0 : i0 + n].copy()
            count = np.ones(n)
        t = np.arange(i0, i0 + n)
        for k in range(1, self.n_int + 1):
            for j in (t - k, t + k):
                ok = (j >= 0) & (j < m)
                if ok.all():  # one call over the block
                    first = c[i0 * period : (i0 + n) * period] if fresh else flat
                    cv2.add(first, c[j[0] * period : (j[-1] + 1) * period], dst=flat)
                else:
                    if fresh:
                        np.copyto(total, tall[i0 : i0 + n])
                    for q in np.flatnonzero(ok):
                        cv2.add(total[q], tall[j[q]], dst=total[q])
                fresh = False
                if again:
                    samp[ok] += raw[j[0] : j[-1] + 1] if ok.all() else raw[j[ok]]
                    top[ok] += sep[j[ok]]
                    bottom[ok] += sep_below[j[ok]]
                    count += ok
        if fresh:
            np.copyto(total, tall[i0 : i0 + n])
        if again:
            level = _median_rows(samp)           # the summed maps' medians
            sums = (level, samp, top, bottom, count)
        level, samp, top, bottom, count = sums
        _reseparate(total[:, pad:], unit * (level - top), unit * (_below(level) - bottom), s)
        mean = _Maps.of(total[:, pad:], area * count, st, self.k_sigma, self.min_gap,
                        lossy=self.lossy)
        return mean, level, samp, sums

    def _add_long(self, maps: np.ndarray, one: _Maps, seq: np.ndarray, lo: int, i0: int,
                  st: int, g0: int = 0, samp: np.ndarray | None = None) -> bool:
        """Raise the box-summed short-lag maps `maps` (m, ny, nx) of frames ``seq[lo:lo +
        m]`` to the long lags' box-averaged texture-change maps (:func:`_gradient_motion`)
        where these stand higher, in place; whether any was.

        `one` holds the block's frames' maps (``maps[i0:i0 + n]``) with their static
        levels and noise gaps. The long maps are formed only in the window of the block's
        frames (:meth:`_window`) where the short maps stand above their threshold in some
        frame: a part that only they see must lie within the window's margin (~3 windows)
        of one that the short lag sees. Each partner frame is first brought to the
        frame's brightness (:func:`_brightness_match`; each pair of frames fitted once per
        video, :meth:`_lag_fits`: ``seq[0]`` is the video's frame `g0`; `samp`, when
        given, the frames' noise samples, ``_sample(seq, st)``). The long maps are
        brought to the
        short ones' noise: each pixel is put as far above the short map's static level,
        in the short map's noise gaps, as it stands above its own static level in its own
        gaps (those of the block's middle frame over the whole frame; the match never
        makes a count of the long map worth more than one of the short map, and the gap
        is at least :data:`_LONG_FLOOR`: on noise-free footage a still surface whose
        brightness changes flips the rounding of some grey levels, which changes their
        gradients by a count or two); the threshold is then set from the combined maps'
        own noise (:class:`_Maps`).

        Without the brightness match (before 2026-12-24) lamp flicker made the long
        maps' static level jump from frame to frame (sweep case 307, ``benchmarks/
        sweep.py``: 100 Hz flicker at 500 fps, 37-71 counts, MAD 10-17), so that the
        middle frame's level and noise did not hold for the block's other frames, whose
        still surface in the window read as motion: area +80 %, length +55 %.
        """
        n = len(one.c)
        window = self._window(np.logical_or.reduce(one.above(), axis=0))
        if window is None:
            return False
        ys, xs, _ = window
        work = self._work
        n_seq, n_y, n_x = seq.shape
        m, s, r = len(maps), self.smooth, self.smooth // 2
        g = self.k_sigma * MAD_TO_SIGMA
        floor = max(self.min_gap, _LONG_FLOOR)
        a, b = max(0, lo - max(self.long)), min(n_seq, lo + m + max(self.long))
        # static levels and noise: the short maps' per frame (the block's nearest frame's
        # for its neighbours); the long maps' of the block's middle frame, whole (a covered
        # frame's from its quiet tiles, :func:`_static_median_mad`); each partner frame
        # brought to the frame's brightness (lamp flicker: _brightness_match)
        bright = (_sample(seq[a:b], st) if samp is None else samp[a:b]).astype(np.float32)
        fits = {l: self._lag_fits(bright, g0 + a, l) for l in self.long}
        qm = n // 2
        mid = _gradient_motion(seq[a:b], lo - a + i0 + qm, 1, self.long, work, bright, fits)[0]
        med, mad, _ = _static_median_mad(
            _sample(cv2.boxFilter(mid, cv2.CV_32F, (s, s))[None], st), _grid((n_y, n_x), st),
            self.k_sigma, floor, lossy=self.lossy)
        gap_l = max(g * float(mad[0]), floor)
        k = np.clip(np.arange(m) - i0, 0, n - 1)
        # never amplified: a count of the long map is at most a count of the short one
        ratio = (np.minimum(one.gap[k] / gap_l, 1.0) * one.div[k]).astype(np.float32)
        offset = (one.lev[k] * one.div[k] - ratio * float(med[0])).astype(np.float32)
        integer = maps.dtype.kind == "u"
        if integer:  # rounded to the nearest unit (truncation of non-negative values)
            offset += np.float32(0.5)
        # the maps: the window and the box's reach around it, then cut to the window
        y0, y1 = max(0, ys.start - r), min(n_y, ys.stop + r)
        x0, x1 = max(0, xs.start - r), min(n_x, xs.stop + r)
        # (the crop's ends are seq's where seq's are; a view: the matched differences
        # read it frame by frame)
        crop = seq[a:b, y0:y1, x0:x1]
        per_px = _gradient_motion(crop, lo - a, m, self.long, work, bright, fits)
        cut = (slice(ys.start - y0, ys.stop - y0), slice(xs.start - x0, xs.stop - x0))
        top = np.iinfo(maps.dtype).max // (2 * self.n_int + 1) if integer else np.inf
        v = work.get("long-box", (m, ys.stop - ys.start, xs.stop - xs.start))
        _box_frames(per_px, s, cut, v, work)
        v *= ratio[:, None, None]
        v += offset[:, None, None]
        np.clip(v, 0.0, top, out=v)  # (integer sums: their temporal sums fit)
        target = maps[:, ys, xs]
        np.maximum(target, v.astype(maps.dtype) if integer else v, out=target)
        return True

    def _lag_fits(self, samp: np.ndarray, g0: int, lag: int
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Gains and offsets (p,) float64 that bring each frame i of a sequence to the
        brightness of frame ``i + lag`` (:func:`_brightness_match`, ``F_{i + lag} ~ gain
        F_i + offset``; NaN for the last `lag`): `samp` (p, k) the frames' noise samples,
        its first row the video's frame `g0`.

        Each pair of frames is fitted once per video (the blocks' sequences overlap by
        ~2 (lag + n_int) frames, and a frame's two partners' pairs are the same pairs
        seen from either end); the fit is symmetric in the two frames (its inverse brings
        ``F_{i + lag}`` to ``F_i``; :func:`_match_of`). Before (2026-12-24) every block
        fitted each of its frames' two pairs, and its middle frame's again: ~2.2 x the
        fits, and 17 calls per block, 0.12 s of the 0.40 s CPU of ``measure`` on the
        sand preset with ``lag_factors=(4,)``.
        """
        p = len(samp)
        gain, off = np.full(p, np.nan), np.full(p, np.nan)
        if p <= lag:
            return gain, off
        fits = self._per_video(lag, g0 + p)
        idx = g0 + np.arange(p - lag)
        todo = idx[np.isnan(fits[0, idx]) | np.isnan(fits[1, idx])]
        if len(todo):
            stats = self._match_stats(samp, g0, todo + lag), self._match_stats(samp, g0, todo)
            fits[0, todo], fits[1, todo] = _brightness_match(
                samp[todo - g0 + lag], samp[todo - g0], stats=stats)
        gain[: p - lag], off[: p - lag] = fits[0, idx], fits[1, idx]
        return gain, off

    def _per_video(self, key, n: int) -> np.ndarray:
        """The (2, n_frames) float64 array of per-frame values kept under `key` for the
        whole video, NaN where not yet computed (the blocks' threads share it: a frame's
        value is the same in any block), or a fresh one of `n` frames where the video's
        length does not hold them (not kept)."""
        arr = self._video.get(key)
        if arr is None or arr.shape[1] < n:
            arr = np.full((2, max(self.n_frames, n)), np.nan)
            if self.n_frames >= n:
                arr = self._video.setdefault(key, arr)
        return arr

    def _match_stats(self, samp: np.ndarray, g0: int, frames: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Median and MAD (len(frames),) float64 of the fitted samples of the video's
        `frames` (:func:`_match_samples`; `samp` as in :meth:`_lag_fits`), each frame's
        computed once per video: a frame is in the pairs of both its partners."""
        stats = self._per_video("stats", g0 + len(samp))
        new = np.unique(frames[np.isnan(stats[0, frames])])
        if len(new):
            stats[0, new], stats[1, new] = _median_mad_rows(_match_samples(samp[new - g0]))
        return stats[0, frames], stats[1, frames]

    def _background_maps(self, f: np.ndarray, st: int) -> _Maps:
        """Box-summed differences from the rolling background (cue "both"), each less its
        median (global flicker)."""
        f = f.astype(np.float32, copy=False)
        offset = _median_rows(_sample(f - self.background, st)).astype(np.float32)
        d = np.abs(f - offset[:, None, None] - self.background)
        pad = self.smooth + 1
        tall, unit = _box_mosaic(d, _median_rows(_sample(d, st)), self.smooth, pad, 1,
                                 self._work, name="bg")
        return _Maps.of(tall[:, pad:], np.full(len(f), unit * self.smooth**2), st,
                        self.k_sigma, self.min_gap, quiet=False)

    def _uncover(self, tall: np.ndarray, raw: np.ndarray, sep: np.ndarray, st: int,
                 unit: float, area: float) -> None:
        """Put the separator rows of the frames of a box mosaic that an avalanche covers
        mostly at their quiet tiles' level, in place.

        `tall` is :func:`_box_mosaic`'s of maps whose noise samples (every `st`-th pixel)
        are `raw`, separated by rows at their medians `sep`; `unit` its units per count,
        `area` per count of the box average. A covered frame's median is the avalanche's
        (:func:`_static_median_mad`, decided on the box sums, where the noise is resolved:
        the unaveraged maps are mostly 0 or 1 where it is about a count), and its
        separators would add that level to the rows next to them: they are put at the
        quiet tiles' median of its unaveraged map instead (the sums of those rows
        corrected, :func:`_reseparate`); `sep` is updated. Only called for a block that
        holds a covered frame: other blocks are left as they are.
        """
        maps = tall[:, self.smooth + 1 :]
        grid = _grid(maps.shape[1:], st)
        covered = _static_median_mad(_sample(maps, st), grid, self.k_sigma, 0.5 * area,
                                     lossy=self.lossy)[2]
        if not covered.any():
            return
        new = sep.copy()
        new[covered] = _quiet_median_mad(raw[covered], grid)[0]
        _reseparate(maps, unit * (new - sep), unit * (_below(new) - _below(sep)), self.smooth)
        sep[:] = new

    def _window(self, proj: np.ndarray
                ) -> tuple[slice, slice, tuple[int, int, int, int]] | None:
        """Rows and columns of the block's frames where footprints can be, or None.

        `proj` (ny, nx) bool marks the pixels above threshold in some frame of the block.

        Every footprint lies in the closing-then-opening of the union over the block of
        the pixels above threshold (both filters are increasing, and the edge mask is part
        of those pixels): isolated noise pixels cannot make one. The window is that
        region's bounding box (returned as ``x, y, w, h`` in window pixels), widened by
        more than the reach of the edge and morphology filters, so that what they give in
        the box is what they would give on the whole frames; its origin and height are
        aligned to 4 px (the edge mask samples every 4th pixel of the mosaic).
        """
        n_y, n_x = proj.shape
        proj = cv2.morphologyEx(proj.view(np.uint8), cv2.MORPH_CLOSE, self._k_close)
        x, y, w, h = cv2.boundingRect(cv2.morphologyEx(proj, cv2.MORPH_OPEN, self._k_open))
        if w == 0:
            return None
        s = self.smooth
        # > the reach of the edge mask (local window s + erosion 2 (s // 2)), the closing
        # (2 (s // 2)) and the opening (2 ((s + 4) // 2))
        r = s + 4 * (s // 2) + 2 * ((s + 4) // 2) + 1
        y0, x0 = max(0, y - r) // 4 * 4, max(0, x - r) // 4 * 4
        h_c = min(y + h + r, n_y) - y0
        h_c = min(h_c + (n_y - h_c) % 4, n_y - y0)  # period = the whole frame's, mod 4
        return slice(y0, y0 + h_c), slice(x0, min(x + w + r, n_x)), (x - x0, y - y0, w, h)

    def floor_frames(self) -> int:
        """The number of frames so far whose maps show no noise (noise-free or denoised
        footage: :attr:`_Maps.at_floor`)."""
        return sum(self._floor)

    def body_level(self, *, counts: bool = False) -> float:
        """The level of the footprints' bodies [noise thresholds], over the blocks so far:
        the median, over all their core samples, of the blocks' median detection-map
        levels on the cores of their footprints (see :func:`_edge_mask`); inf when no
        block held a core. With `counts`, in counts above the static level (each block's
        level times its frames' median threshold gap)."""
        if not self._body:
            return math.inf
        level, count, gap = np.array(self._body).T
        if counts:
            level = level * gap
        order = np.argsort(level)
        cum = np.cumsum(count[order])
        return float(level[order][np.searchsorted(cum, 0.5 * cum[-1])])

    def _finish_block(self, f: np.ndarray) -> None:
        if self.background is not None:
            self._update_background(f)

    def _update_background(self, f: np.ndarray) -> None:
        """Still pixels join the background.

        A pixel is still when the box-averaged difference between the last frames of this
        and the previous block stays within the noise-set threshold: texture moving by
        more than about a pixel per block is never still; a ghost (background that no
        longer matches a static scene) lasts at most one block.
        """
        last = f[-1].astype(np.float32)
        if self.prev_last is not None:
            change = cv2.boxFilter(cv2.absdiff(last, self.prev_last), -1, (self.smooth, self.smooth))
            st = max(1, int(math.sqrt(change.size / 4096)))
            still = change <= robust_threshold(change[::st, ::st], self.k_sigma)
            if still.any():
                self.background[still] = 0.5 * (last[still] + self.prev_last[still])
        self.prev_last = last


def _motion_singles(seq: np.ndarray, samp: np.ndarray, lo: int, m: int, lag: int,
                    work: _Scratch) -> np.ndarray:
    """Three-frame motion maps of frames ``seq[lo:lo + m]``, (m, ny, nx).

    Frame i's map is ``min(|F_i - F_{i-l}|, |F_i - F_{i+l}|)``, each difference less its
    median (a global flicker or gain step is not motion). Material moving at frame i
    differs from both neighbours; the region it covered only `l` frames before (or after)
    differs from one of them only, so the minimum locates the moving region at frame i
    itself, with no smear. ``l = lag``, or less near the ends of `seq` (the video's ends);
    at its first and last frame the difference is one-sided, with the next (previous)
    frame, so that the smear is one frame's motion. The medians come from the frames'
    noise samples `samp` (n_seq, k); when they are all 0 (no flicker) the maps are formed
    in the frames' own dtype (exact, and several times faster), else in float32. `work`
    holds the arrays.
    """
    n_y, n_x = seq.shape[1:]
    j = np.arange(lo, lo + m)
    full = np.minimum(j, len(seq) - 1 - j) >= lag
    inner = np.flatnonzero(full)  # a run: both partners `lag` away
    off = np.zeros((m, 2))
    if len(inner):
        a, b = lo + inner[0], lo + inner[-1] + 1
        off[inner, 0] = _difference_medians(samp[a:b], samp[a - lag : b - lag])
        off[inner, 1] = _difference_medians(samp[a:b], samp[a + lag : b + lag])
    partners = {q: _motion_partners(len(seq), lo + q, lag) for q in np.flatnonzero(~full)}
    for q, pq in partners.items():
        for k, i in enumerate(pq):
            off[q, k] = _difference_medians(samp[lo + q : lo + q + 1], samp[i : i + 1])[0]
    native = not off.any()
    dtype = seq.dtype if native else np.dtype(np.float32)
    d = work.get(f"motion-{dtype.name}", (m, n_y, n_x), dtype.type)
    if len(inner):
        here = seq[a:b].reshape(-1, n_x)
        out = d[inner[0] : inner[-1] + 1].reshape(-1, n_x)
        other = work.get(f"motion2-{dtype.name}", out.shape, dtype.type)
        for dk, l in ((out, -lag), (other, lag)):
            partner = seq[a + l : b + l].reshape(-1, n_x)
            if native:
                cv2.absdiff(here, partner, dst=dk)
            else:
                cv2.subtract(here, partner, dst=dk, dtype=cv2.CV_32F)
                _abs_centred(dk.reshape(b - a, n_y, n_x), off[inner, 0 if l < 0 else 1])
        cv2.min(out, other, dst=out)
    for q, pq in partners.items():
        d[q] = _motion_near_end(seq, lo + q, pq, off[q], native)
    return d


#: the long lags' threshold floor [counts above the static level] (see _Detector._add_long)
_LONG_FLOOR = 2.0


def _gradient_motion(seq: np.ndarray, lo: int, m: int, lags: tuple[int, ...],
                     work: _Scratch, samp: np.ndarray | None = None,
                     fits: dict[int, tuple[np.ndarray, np.ndarray]] | None = None
                     ) -> np.ndarray:
    """Per-pixel texture-change maps of frames ``seq[lo:lo + m]`` at the long `lags`, (m,
    ny, nx) [counts]: int16 for 8-bit frames (exact), else float32 (and with `samp`).

    For a partner frame j, ``D = F_i - F_j`` and the pixel's change is the smaller of
    ``|D|`` and ``|dx D| + |dy D|`` (forward differences; 0 across the last column and
    row). Frame i's map is, over the `lags`, the largest of the smaller over its two
    partners (:func:`_motion_partners`: ``i -+ l``, fewer frames near the ends of `seq`,
    one neighbour at its first and last frame). A texture that moved changes both its
    grey levels and its gradients (at the grain scale by about as much); a still surface
    whose brightness changed smoothly (the light a thickening or thinning layer scatters,
    a shadow, flicker, illumination drift: changes that grow with the lag while the
    texture's own decorrelation saturates) changes its gradients only by the gain, a few
    per cent; the gradient of a contrast step reaches a pixel outside a region whose grey
    levels did not change, which ``|D|`` leaves out. The minimum over the two partners
    keeps a translating front and a stopping tail unsmeared at any lag (a pixel the front
    reaches between i and i + l equals F_{i - l} at i; one that stopped before i equals
    F_{i + l}). With `samp`, the frames' noise samples (n_seq, k), each partner frame is
    first brought to frame i's brightness (:func:`_brightness_match`); `fits` may hold,
    per lag l, the fits of the pairs ``(i, i + l)`` (:meth:`_Detector._lag_fits`: gain
    and offset (n_seq,) that bring frame i to frame i + l's brightness; else fitted here
    from `samp`), a pair's fit serving both its frames. `work` holds the arrays.
    """
    n_seq, n_y, n_x = seq.shape
    small = seq.dtype == np.uint8 and samp is None  # matched brightness: float32
    dtype, depth = (np.int16, cv2.CV_16S) if small else (np.float32, cv2.CV_32F)
    name = np.dtype(dtype).name
    out = work.get(f"grad-out-{name}", (m, n_y, n_x), dtype)
    for k, l in enumerate(lags):
        dst = out if k == 0 else work.get(f"grad-best-{name}", (m, n_y, n_x), dtype)
        j = np.arange(lo, lo + m)
        full = np.minimum(j, n_seq - 1 - j) >= l
        inner = np.flatnonzero(full)  # a run: both partners `l` away
        if len(inner):
            a0, b0 = lo + inner[0], lo + inner[-1] + 1
            run = dst[inner[0] : inner[-1] + 1]
            back = ahead = None
            if samp is not None:
                fit = (fits or {}).get(l)
                if fit is None:
                    fit = _pair_fits(samp, l)
                gain, off = fit  # frame i to i + l: F_{i+l} ~ gain F_i + off
                back = gain[a0 - l : b0 - l], off[a0 - l : b0 - l]
                ahead = 1.0 / gain[a0:b0], -off[a0:b0] / gain[a0:b0]  # the inverse
            _texture_change(seq, a0, b0, -l, run, depth, work, "grad-one", back)
            other = work.get(f"grad-two-{name}", run.shape, dtype)
            _texture_change(seq, a0, b0, l, other, depth, work, "grad-one", ahead)
            cv2.min(run.reshape(-1, n_x), other.reshape(-1, n_x), dst=run.reshape(-1, n_x))
        # near the ends (shorter lags): all their pairs' brightness fitted in one call
        ends = [(q, p) for q in np.flatnonzero(~full) for p in _motion_partners(n_seq, lo + q, l)]
        if samp is not None and ends:
            qs, ps = np.array(ends).T
            g_end, c_end = _brightness_match(samp[lo + qs], samp[ps])
        where = {pair: e for e, pair in enumerate(ends)}
        for q in np.flatnonzero(~full):
            partners = _motion_partners(n_seq, lo + q, l)
            if not partners:
                dst[q] = 0
                continue
            for n, p in enumerate(partners):
                v = dst[q : q + 1] if n == 0 else work.get(f"grad-end-{name}", (1, n_y, n_x), dtype)
                e = where[q, p]
                match = None if samp is None else (g_end[e : e + 1], c_end[e : e + 1])
                _texture_change(seq, lo + q, lo + q + 1, p - lo - q, v, depth, work, "grad-e",
                                match)
                if n:
                    cv2.min(dst[q], v[0], dst=dst[q])
        if k:
            cv2.max(out.reshape(-1, n_x), dst.reshape(-1, n_x), dst=out.reshape(-1, n_x))
    return out


def _box_frames(maps: np.ndarray, s: int, cut: tuple[slice, slice], out: np.ndarray,
                work: _Scratch) -> None:
    """The ``s x s`` box averages of each map (m, h, w) float32 (OpenCV's borders, each
    map's own), cut to rows and columns `cut`, into `out` (m, ...), in one call over the
    maps stacked as one tall image: a box reaches across a map's top or bottom row only
    within ``s // 2`` rows of it, and those rows of the cut (where it comes that near)
    are filtered again from a strip of their own map. The same values as one call per
    map (OpenCV sums float32 boxes in float64: exact, so in any order), ~20 % faster."""
    m, h, w = maps.shape
    r = s // 2
    top, bottom = cut[0].start, cut[0].stop
    if h < 3 * r + 1 or m < 2:
        for q in range(m):
            out[q] = cv2.boxFilter(maps[q], cv2.CV_32F, (s, s))[cut]
        return
    tall = cv2.boxFilter(maps.reshape(-1, w), cv2.CV_32F, (s, s),
                         dst=work.get("box-frames", (m * h, w)))
    np.copyto(out, tall.reshape(m, h, w)[(slice(None),) + cut])
    if top < r:  # the map's first r rows: their own top border
        k = min(r, bottom)
        for q in range(m):
            out[q, : k - top] = cv2.boxFilter(maps[q, : 3 * r], cv2.CV_32F, (s, s))[top:k, cut[1]]
    if bottom > h - r:  # and its last r
        a = max(top, h - r)
        for q in range(m):
            out[q, a - top :] = cv2.boxFilter(maps[q, h - 3 * r :], cv2.CV_32F,
                                              (s, s))[a - (h - 3 * r) : bottom - (h - 3 * r), cut[1]]


def _texture_change(seq: np.ndarray, a: int, b: int, shift: int, out: np.ndarray,
                    depth: int, work: _Scratch, name: str,
                    match: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """``min(|D|, |dx D| + |dy D|)`` of ``D = seq[i] - seq[i + shift]`` for frames ``a <= i
    < b`` into `out` (b - a, ny, nx) (see :func:`_gradient_motion`); `depth` the OpenCV
    depth of `out`. With `match`, the gains g and offsets c (b - a,) that bring each
    partner to frame i's brightness (:func:`_brightness_match`): ``D = F_i - (g F_j +
    c)`` in float32 (`out` float32)."""
    n_x = out.shape[2]
    d = work.get(f"{name}-d-{out.dtype.name}", out.shape, out.dtype.type)
    g = work.get(f"{name}-g-{out.dtype.name}", out.shape, out.dtype.type)
    d2, g2, o2 = (x.reshape(-1, n_x) for x in (d, g, out))
    if match is None:
        cv2.subtract(seq[a:b].reshape(-1, n_x), seq[a + shift : b + shift].reshape(-1, n_x),
                     dst=d2, dtype=depth)
    else:
        # float32 whatever the frames' type (the same maps); `seq` may be a view. One
        # pass a frame (F_i - g F_j - c; three passes over the block before 2026-12-24)
        for q, (gq, cq) in enumerate(zip(*(np.asarray(x, np.float64) for x in match))):
            cv2.addWeighted(seq[a + q], 1.0, seq[a + q + shift], -float(gq), -float(cq),
                            dst=d[q], dtype=cv2.CV_32F)
    # forward differences on the flat arrays (contiguous); the last column and each
    # frame's last row, which would difference across a row's or frame's end, set to 0
    df, gf, of = d.reshape(-1), g.reshape(-1), out.reshape(-1)
    np.subtract(df[1:], df[:-1], out=gf[:-1])
    g[:, :, -1] = 0
    np.subtract(df[n_x:], df[:-n_x], out=of[:-n_x])
    out[:, -1] = 0
    for x in (g2, o2, d2):
        cv2.absdiff(x, 0, dst=x) if depth == cv2.CV_32F else np.abs(x, out=x)
    np.add(o2, g2, out=o2)  # (cv2.add saturates int16 several times slower)
    np.minimum(o2, d2, out=o2)


#: rounds of :func:`_brightness_match` (each keeps the samples its last fit explains)
_MATCH_ROUNDS = 3

#: samples of each frame :func:`_brightness_match` fits on, at most (every k-th of the
#: noise samples): the gain to ~noise / contrast / 30, and 4x faster than 4096 (with all
#: of them it was two thirds of the stage's CPU time with the long lag)
_MATCH_SAMPLES = 1024


def _pair_fits(samp: np.ndarray, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """Gains and offsets (p,) float64 that bring each frame i to frame i + `lag`'s
    brightness (:func:`_brightness_match`), from the frames' noise samples `samp` (p, k);
    NaN for the last `lag` frames."""
    gain, off = np.full(len(samp), np.nan), np.full(len(samp), np.nan)
    if len(samp) > lag:
        gain[:-lag], off[:-lag] = _brightness_match(samp[lag:], samp[:-lag])
    return gain, off


def _match_samples(samp: np.ndarray) -> np.ndarray:
    """The noise samples (p, k) that :func:`_brightness_match` fits on: at most
    :data:`_MATCH_SAMPLES` of each row, float64."""
    return samp[:, :: max(1, samp.shape[1] // _MATCH_SAMPLES)].astype(np.float64)


def _brightness_match(u: np.ndarray, v: np.ndarray, *,
                      stats: tuple[tuple[np.ndarray, np.ndarray], ...] | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Gain and offset (p,) float64 that bring each row of samples `v` (p, k) to the
    brightness of the same row of `u`: ``u ~ gain v + offset`` on their static majority;
    `stats`, when given, the median and MAD of each row of :func:`_match_samples` of `u`
    and of `v` (``((med_u, mad_u), (med_v, mad_v))``: computed once per frame by
    :meth:`_Detector._match_stats`).

    Lamp flicker and exposure drift change a frame's brightness as a whole, ``F = P + g
    S`` (a pedestal P, the light's gain g on the scene S); between two frames the still
    pixels then differ by ``(g_i / g_j - 1) (F_j - P)``, which on a textured surface is
    as much a texture change as motion (the gradients scale with it), and differs from
    one partner frame to the other, and from frame to frame: the long map's static level
    jumps with the flicker's phase, and where one partner holds the avalanche (just
    ahead of its front, just behind its tail) the two-sided minimum takes the other
    partner's, which stands above the still surface's. Measured (2026-12-24, sweep case
    307, ``benchmarks/sweep.py``: 100 Hz flicker at 500 fps, 12-bit): the still surface
    37-71 counts from frame to frame (MAD 10-17), area +80 %; case 292 (the same at 2000
    fps): the still surface 75 counts against one partner, 35 against the other, which
    with each frame's own static level (a variant tried) read a band of ~50 px ahead of
    the front and behind the tail (+13 % area). With the match: +0.9 and +3.3 %. The fit: start from the rows' medians and the ratio
    of their MADs, keep the samples whose residual is within 3 sigma (1.4826 MAD of the
    residuals, at least half a count), and take again the ratio of the kept samples'
    standard deviations and the difference of their means (symmetric in the two frames'
    noise, unlike a least-squares slope, which the noise of `v` biases towards 0), for
    :data:`_MATCH_ROUNDS` rounds, on at most :data:`_MATCH_SAMPLES` of them; a row whose
    kept samples did not change in a round has its fit (the next rounds would give it
    again, to the bit). Identical still pixels (clean footage) give gain 1 and offset 0
    exactly.
    """
    u, v = _match_samples(u), _match_samples(v)
    (mu, su), (mv, sv) = stats if stats is not None else (_median_mad_rows(u),
                                                          _median_mad_rows(v))
    gain = np.where((su > 0) & (sv > 0), su / np.where(sv > 0, sv, 1.0), 1.0)
    off = mu - gain * mv
    rows, kept = np.arange(len(u)), None  # the rows still being fitted, their samples kept
    for _ in range(_MATCH_ROUNDS):
        # the residuals' median and MAD in float32 (their sorts ~1.7x faster than float64's)
        res = (u - gain[rows, None] * v - off[rows, None]).astype(np.float32)
        rm, mad = _median_mad_rows(res)
        keep = (np.abs(res - rm.astype(np.float32)[:, None])
                <= (3.0 * np.maximum(MAD_TO_SIGMA * mad, 0.5)).astype(np.float32)[:, None])
        n = np.maximum(keep.sum(axis=1), 1)
        mean_u = (u * keep).sum(axis=1) / n
        mean_v = (v * keep).sum(axis=1) / n
        var_u = (((u - mean_u[:, None]) ** 2) * keep).sum(axis=1)
        var_v = (((v - mean_v[:, None]) ** 2) * keep).sum(axis=1)
        g = np.where((var_u > 0) & (var_v > 0), np.sqrt(var_u / np.where(var_v > 0, var_v, 1.0)),
                     1.0)
        gain[rows], off[rows] = g, mean_u - g * mean_v
        if kept is not None:
            moved = (keep != kept).any(axis=1)
            if not moved.any():
                break
            rows, keep, u, v = rows[moved], keep[moved], u[moved], v[moved]
        kept = keep
    return gain, off


def _motion_partners(n_seq: int, i: int, lag: int) -> list[int]:
    """The frames differenced with frame i of a sequence of `n_seq`: ``i -+ l`` (``l =
    lag``, or less near the ends), or the one neighbour at an end (none for one frame)."""
    l = min(lag, i, n_seq - 1 - i)
    if l >= 1:
        return [i - l, i + l]
    return [j for j in (i + 1, i - 1) if 0 <= j < n_seq][:1]


def _motion_near_end(seq: np.ndarray, i: int, partners: list[int], off: np.ndarray,
                     native: bool) -> np.ndarray:
    """The motion map of ``seq[i]`` (:func:`_motion_singles`) within `lag` frames of an
    end of `seq`, against `partners`, the differences less `off`."""
    if not partners:
        return np.zeros(seq.shape[1:], seq.dtype if native else np.float32)
    if native:
        d = np.stack([cv2.absdiff(seq[i], seq[j]) for j in partners])
    else:
        d = np.stack([cv2.subtract(seq[i], seq[j], dtype=cv2.CV_32F) for j in partners])
        _abs_centred(d, off[: len(partners)])
    return d.min(axis=0)


def _box_mosaic(d: np.ndarray, level: np.ndarray, size: int, pad: int, terms: int,
                work: _Scratch, *, name: str = "box") -> tuple[np.ndarray, float]:
    """Sums over `size` x `size` pixels of each map of `d` (m, ny, nx), as if each map
    were continued by rows at its static `level` (its median) above and at the next map's
    below, and mirrored at its left and right edges.

    The maps are laid out as one tall mosaic, `pad` rows at each map's `level` before it
    (and after the last), and filtered by one call; the filter cannot mix two maps. uint8
    maps are summed as uint16 counts of half units (the medians of integers end in .5):
    the pad rows at the whole part of `level`, the sums doubled and the rows next to the
    pads corrected for the half (exact, and about twice as fast as float32), while
    `terms` such sums still fit; other maps in float32.

    Returns
    -------
    tall : array, (m, pad + ny, nx)
        Map k's sums in ``tall[k, pad:]`` (the rows before it: its separators').
    unit : float
        Units of `tall` per unit of `d` (2 for half units, else 1).
    """
    m, n_y, n_x = d.shape
    period = pad + n_y
    half = d.dtype == np.uint8 and 2 * size * size * 255 * terms <= np.iinfo(np.uint16).max
    src = np.uint8 if half else np.float32
    mos = work.get(f"{name}-in-{np.dtype(src).name}", (m * period + pad, n_x), src)
    tall = mos[: m * period].reshape(m, period, n_x)
    sep = np.floor(level) if half else level
    tall[:, :pad] = sep.astype(src)[:, None, None]
    mos[m * period :] = sep[-1]
    tall[:, pad:] = d
    dtype, depth = (np.uint16, cv2.CV_16U) if half else (np.float32, cv2.CV_32F)
    out = work.get(f"{name}-{np.dtype(dtype).name}", mos.shape, dtype)
    cv2.boxFilter(mos, depth, (size, size), dst=out, normalize=False)
    out = out[: m * period].reshape(m, period, n_x)
    if not half:
        return out, 1.0
    cv2.add(out.reshape(-1, n_x), out.reshape(-1, n_x), dst=out.reshape(-1, n_x))
    frac = 2.0 * (level - sep)  # the halves left out of the pads, in half units (0 or 1)
    _reseparate(out[:, pad:], frac, _below(frac), size)
    return out, 2.0


def _below(level: np.ndarray) -> np.ndarray:
    """The level of the pad rows under each frame of a mosaic: the next frame's (the last
    frame's own under the last)."""
    return np.append(level[1:], level[-1])


def _reseparate(c: np.ndarray, d_top: np.ndarray, d_bottom: np.ndarray, size: int) -> None:
    """Box sums (`size`) of the frames of a mosaic (n, ny, nx) as if the pad rows above
    (below) each frame had been `d_top` (`d_bottom`) higher, in place: the rows within
    ``size // 2`` of the frame's edge hold ``size // 2 - i`` pad rows (of `size` pixels)
    of the window. Integer sums stay exact (the changes are whole units)."""
    r = size // 2
    if not r or not (np.any(d_top) or np.any(d_bottom)):
        return
    w = (size * np.arange(r, 0, -1, dtype=np.float64))[None, :, None]
    for rows, delta in ((slice(0, r), w * d_top[:, None, None]),
                        (slice(c.shape[1] - r, None), w[:, ::-1] * d_bottom[:, None, None])):
        if c.dtype.kind == "u":
            c[:, rows] = (c[:, rows] + np.rint(delta)).astype(c.dtype)
        else:
            c[:, rows] += delta.astype(c.dtype)


def _abs_centred(d: np.ndarray, med: np.ndarray) -> None:
    """``d[k] = |d[k] - med[k]|`` in place, for a block of differences (k, ny, nx)."""
    if not med.any():
        cv2.absdiff(d.reshape(-1, d.shape[-1]), 0.0, dst=d.reshape(-1, d.shape[-1]))
        return
    for k, v in enumerate(med):
        cv2.absdiff(d[k], float(v), dst=d[k])


def _mosaic(maps: np.ndarray, pad: int, *, dtype: type = np.float32) -> np.ndarray:
    """Maps (n, ny, nx) as a tall mosaic with `pad` rows of zeros before each frame and
    after the last (frame k in rows ``k (pad + ny) + pad ..``)."""
    out, tiles = _mosaic_of(*maps.shape, pad, dtype=dtype)
    tiles[...] = maps
    return out


def _mosaic_of(n: int, n_y: int, n_x: int, pad: int, *, dtype: type = np.float32,
               work: _Scratch | None = None, name: str = "mosaic"
               ) -> tuple[np.ndarray, np.ndarray]:
    """A mosaic (:func:`_mosaic`) of n frames (n_y, n_x) and the view of its frames
    (n, n_y, n_x); zeros, or, in `work`'s array `name`, zero pads and frames to be
    written."""
    shape = (n * (pad + n_y) + pad, n_x)
    if work is None:
        out = np.zeros(shape, dtype)
    else:
        out = work.get(name, shape, dtype)
        out[n * (pad + n_y) :] = 0
        out[: n * (pad + n_y)].reshape(n, pad + n_y, n_x)[:, :pad] = 0
    return out, out[: n * (pad + n_y)].reshape(n, pad + n_y, n_x)[:, pad:]


def _noise_step(shape: tuple[int, int]) -> int:
    """Pixel step of the noise samples of a map of `shape`: ~4096 samples a frame."""
    return max(1, int(math.sqrt(shape[0] * shape[1] / 4096)))


def _sample(maps: np.ndarray, st: int) -> np.ndarray:
    """Every `st`-th pixel of each map (n, ny, nx) -> (n, k): the noise samples."""
    return maps[:, ::st, ::st].reshape(len(maps), -1)


def _grid(shape: tuple[int, int], st: int) -> tuple[int, int]:
    """Rows and columns of the noise samples (:func:`_sample`) of a map of `shape`."""
    return -(-shape[0] // st), -(-shape[1] // st)


#: side of the tiles of noise samples [samples] whose quietest ones give a frame's static
#: level and noise when the avalanche covers most of it (:func:`_static_median_mad`): the
#: samples are every st-th pixel, ~4096 a frame (:func:`_noise_step`), so a tile is 8 x 8
#: binned pixels of a map of 64 x 64 or less, 32 x 32 of a 256 x 256 one; at 16 the static
#: corners of a frame covered 76-83 % (tests) were too small to hold whole tiles and
#: nothing was found
_TILE = 8

#: the quietest 1 / _QUIET of the tiles are pooled (at least one): 4 tiles (256 samples)
#: of a 64 x 64 sample grid, whose static part must hold at least 4 whole tiles (6 %)
_QUIET = 16

#: a frame's own median and MAD are its static level and noise unless its threshold stands
#: more than this many of its quiet tiles' noise gaps above their level (see
#: :func:`_static_median_mad`): above the 3.5 measured at 20 % coverage (where the frame's
#: own values hold; 3.1 on the independent renderer's looks, tests/altgen.py), below the
#: 39 measured (median) at 46 % (where they already fail: area -9 %); at 4 the frames at
#: 35 % coverage switched to the quiet tiles' threshold (~2.4 x lower) and read 0.9 %
#: larger: 6 leaves them as they were
_CONTAMINATED = 6.0


def _static_median_mad(samp: np.ndarray, grid: tuple[int, int], k_sigma: float,
                       floor: np.ndarray | float, *, lossy: bool = False,
                       force: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Static level and noise (median, MAD) of each row of noise samples (n, k), laid out
    on a `grid` (gy, gx) of the frame, float64, in the samples' units, and which rows took
    their quiet tiles' (bool).

    The median and MAD of a frame hold while the static pixels are its majority; an
    avalanche covering most of the frame sets them itself (its map's level and spread)
    and the threshold rises above it. The frame's quietest tiles (:data:`_TILE` samples
    square, the 1 / :data:`_QUIET` of them with the lowest medians, pooled) are static
    while the avalanche leaves some of the frame uncovered. A frame whose own threshold
    (``median + k_sigma x 1.4826 x MAD``) stands more than :data:`_CONTAMINATED` of their
    gaps (``k_sigma x 1.4826 x MAD``, at least `floor`) above their median takes theirs;
    any other keeps its own. Measured (2026-12-24, box-averaged motion maps): the excess
    is at most 2.4 gaps on avalanche-free analytic clips, 2.1 on the project's presets (2
    materials x 3 noise levels x 2 seeds: sizes unchanged to the bit), 3.0 at 11 % and
    3.5 at 18-21 % coverage, 4.8 (median; at most 7.8) at 35 %, 39 and 74 (medians) at
    46 and 51 %, where the frame's own threshold lies in the avalanche's map. A frame
    that the avalanche covers wholly (no static tile) is not recognised. The tiles are
    only cut for frames that could pass the test (an excess over their lowest sample
    of more than `_CONTAMINATED` floors).

    A frame whose samples spread above their median more than :data:`_SKEW` times as
    far as below it (:func:`_upper_heavy`) holds an avalanche that its own threshold
    already clears; it is clipped at :data:`_SKEW_CLIP` sigma instead, down to the
    static majority's spread.

    With `lossy` (footage from a lossy inter-frame codec) quiet tiles without noise (MAD
    0) do not count: the codec leaves static blocks unchanged where the sensor noise was
    and refines others now and then, also around the avalanche (see :data:`_PEAK_MIN`),
    so the frame's own noise is the codec's, not the avalanche's (measured: H.264 crf 20,
    sand, 54 -> 76 % of the frames at the floor and area +2.5 -> +4.8 % without this).

    Rows in `force` (n,) bool take their quiet tiles' values whatever the test (the long
    lag's combined mean maps, where the short lag's alone are covered: see
    :meth:`_Detector._motion_maps`).
    """
    # each row sorted once, in its own dtype (integer and float32 sorts are several
    # times faster than float64's; the same order): its extremes, and the clipping's;
    # integer samples' median and MAD from it (the same values as _median_mad_rows's)
    ordered = np.sort(samp, axis=1)
    keys = _row_keys(ordered)  # (integer rows: their counts by one search, _sorted_count)
    if samp.dtype.kind in "ui" and samp.shape[1]:
        med, mad = _sorted_median_mad(ordered, keys=keys)
    else:
        med, mad = _median_mad_rows(samp)
    g = k_sigma * MAD_TO_SIGMA
    floor = np.broadcast_to(np.asarray(floor, dtype=np.float64), med.shape)
    # without the samples above the threshold (an avalanche covering part of the frame)
    part = (mad > 0) & (ordered[:, -1] > med + np.maximum(g * mad, floor))
    # an avalanche covering much of the frame whose map does not reach above the
    # threshold it inflates: the upper side spread far wider than the lower one, clipped
    # at _SKEW_CLIP sigma
    skew = (mad > 0) & _upper_heavy(ordered, med, floor)
    clip = part | skew
    if clip.any():
        g_clip = np.where(skew[clip], _SKEW_CLIP * MAD_TO_SIGMA, g)
        every = bool(clip.all())  # (usually: no copy of the rows, the same keys)
        med[clip], mad[clip] = _clipped_median_mad(
            ordered if every else ordered[clip], med[clip], mad[clip], g_clip, floor[clip],
            keys=keys if every else None)
    # the quiet tiles' median is at least the lowest sample: a frame under this bound
    # keeps its own values whatever its tiles
    maybe = (med - ordered[:, 0]) + g * mad > _CONTAMINATED * floor
    if force is not None:
        maybe |= force
    bad = np.zeros(len(med), bool)
    if not maybe.any():
        return med, mad, bad
    q_med, q_mad = _quiet_median_mad(samp[maybe], grid)
    bad[maybe] = ((med[maybe] - q_med) + g * mad[maybe]
                  > _CONTAMINATED * np.maximum(g * q_mad, floor[maybe]))
    if force is not None:
        bad[maybe] |= force[maybe]
    if lossy:  # noise-free tiles are the codec's static blocks, not a quiet part
        bad[maybe] &= q_mad > 0
    if not bad.any():
        return med, mad, bad
    med, mad = med.copy(), mad.copy()
    pick = bad[maybe]
    med[bad], mad[bad] = q_med[pick], q_mad[pick]
    return med, mad, bad


#: a frame's noise samples hold an avalanche's besides the static ones when the median
#: of their deviations above their median exceeds this many times that of those below
#: (:func:`_upper_heavy`). An avalanche covering ~40 % of the frame whose map spreads
#: from the static level upward lifts the frame's median and MAD until its threshold
#: stands above all of the avalanche's samples: leaving out those above the threshold
#: (:func:`_clipped_median_mad` at k_sigma) removes none. Measured (2026-12-24): the
#: ratio is 1.0 for Gaussian noise, 1.1-1.3 on the motion maps of static frames (sweep
#: case 134 before its avalanche enters; analytic avalanche-free clips at noise 2-6
#: counts: <= 1.67), 2.0 exactly on quantised maps of clean 8-bit footage (noise 0.5:
#: at a 0.04-count difference, which the floor test leaves out), and 2.2-6.5 in the
#: frames of case 134 where the threshold rose from 4.9 to 20 gaps
_SKEW = 2.0

#: such frames are clipped at this many sigma of their MAD, not k_sigma (the
#: threshold is still ``k_sigma`` sigma above the clipped level): the avalanche's samples
#: above 3 sigma of the inflated spread go first, and each round's spread is narrower
#: (the static samples above 3 sigma go too: 0.13 % of Gaussian noise)
_SKEW_CLIP = 3.0


def _upper_heavy(ordered: np.ndarray, med: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """Whether each row of noise samples (n, k), `ordered` (each row sorted), spreads
    above its median `med` (n,) more than :data:`_SKEW` times as far as below it (the
    medians of the deviations on either side), and by more than `floor` (n,), the least
    gap of a threshold above the level (quantised maps of clean footage: ratios of 2 at a
    0.04-count difference)."""
    k = ordered.shape[1]
    h = k // 2
    if not h:
        return np.zeros(len(ordered), bool)
    a, b = (h - 1) // 2, h // 2  # the medians of the lower and upper halves
    s = ordered[:, [a, b, k - h + a, k - h + b]].astype(np.float64)  # (the columns read)
    lo = med - 0.5 * (s[:, 0] + s[:, 1])
    up = 0.5 * (s[:, 2] + s[:, 3]) - med
    return (lo > 0) & (up > _SKEW * lo) & (up - lo > floor)


#: most rounds of :func:`_clipped_median_mad` (it stops as soon as no sample changes side)
_CLIP_ROUNDS = 8


def _clipped_median_mad(ordered: np.ndarray, med: np.ndarray, mad: np.ndarray,
                        g: float | np.ndarray, floor: np.ndarray, *,
                        keys: _RowKeys | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Median and MAD of each row of noise samples (n, k), `ordered` (each row sorted),
    float64, without the samples above the threshold they set: from the rows' own `med`,
    `mad` (n,), the samples above ``med + max(g mad, floor)`` (`g` a scalar or one per
    row) are left out and the median and MAD taken again from the rest, until no sample
    changes side (at most :data:`_CLIP_ROUNDS` rounds). Each round's MAD is picked from
    the sorted rows (:func:`_deviation_ranks`), without forming and sorting the
    deviations (the same values: before 2026-12-24 each round sorted them, most of the
    noise statistics' CPU time). The rows are read in their own dtype (the values picked
    are exact in float64); `keys`, when given, :func:`_row_keys` of `ordered`.

    An avalanche's map only stands above the static level. While its footprint covers a
    small part of the frame its samples barely move the frame's median and MAD, but as
    it grows their spread inflates the MAD: on the independent renderer
    (tests/altgen.py) the threshold rose 2-6x above that of the frame's noise alone at
    25-45 % coverage, where the quiet tiles' test of :func:`_static_median_mad` does not
    take over, so that a body 3-7 thresholds above the level at first fell under it in
    those frames, and its track broke in two to four with gaps of 10-20 frames. Each
    round leaves out what stands above the threshold, so the threshold only falls, and
    it stops where the static majority's median and spread hold it. A frame without
    samples above its threshold is not passed here (pure noise: ~1e-9 of them at 6
    sigma) and keeps its values to the bit, unless its samples are skewed (:data:`_SKEW`:
    then `g` is :data:`_SKEW_CLIP` sigmas). Measured (2026-12-24) on the randomized
    sweep (``benchmarks/sweep.py``, 400 cases): one avalanche read as several tracks in
    24 -> 8 cases, area / length / width > 10 % off in 41 / 17 / 7 -> 14 / 3 / 0, median
    |area| 1.92 -> 1.48 %. Started from the quiet tiles' values instead (a threshold
    rising to its lowest fixed point) it also joined 4 of the other 8, but read the
    blurred sand of case 350 +32 % (area) and +71 % (length) large: the quietest tiles
    are quieter than the frame's static majority where the lighting varies.
    """
    s = ordered
    if keys is None:
        keys = _row_keys(s)
    n = len(s)
    idx = np.arange(n)
    med, mad = med.copy(), mad.copy()
    thr = med + np.maximum(g * mad, floor)
    kept = np.full(n, -1)
    for _ in range(_CLIP_ROUNDS):
        new = np.maximum(_sorted_count(s, thr, right=True, keys=keys), 1)
        if np.array_equal(new, kept):
            break
        kept = new
        lo, hi = (kept - 1) // 2, kept // 2
        med = 0.5 * (s[idx, lo].astype(np.float64) + s[idx, hi])
        dev_lo, dev_hi = _deviation_ranks(s, med, kept, (lo, hi), keys=keys)
        mad = 0.5 * (dev_lo + dev_hi)
        thr = med + np.maximum(g * mad, floor)
    return med, mad


def _sorted_median_mad(ordered: np.ndarray, *, keys: _RowKeys | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Median and MAD (n,) float64 of each row of `ordered` (n, k), each row sorted
    (:func:`_deviation_ranks`; `keys`, when given, :func:`_row_keys` of `ordered`); for
    integers, the values of :func:`_median_mad_rows`."""
    n, k = ordered.shape
    s = ordered
    lo, hi = np.full(n, (k - 1) // 2), np.full(n, k // 2)
    med = ((s[:, (k - 1) // 2].astype(np.float64) + s[:, k // 2]) / 2.0 if not k % 2
           else s[:, k // 2].astype(np.float64))
    dev_lo, dev_hi = _deviation_ranks(s, med, np.full(n, k), (lo, hi), keys=keys)
    return med, 0.5 * (dev_lo + dev_hi)


#: ways of each step of :func:`_deviation_ranks`'s and :func:`_sorted_count`'s
#: searches (4096 samples: 3 steps)
_RANK_WAYS = 64


class _RowKeys(NamedTuple):
    """Integer rows' values as one ascending run (:func:`_row_keys`)."""

    flat: np.ndarray  # (n k,) int32 or int64: row r's values - lo + r span
    lo: int           # the smallest value of all rows
    span: int         # their range + 2


def _row_keys(s: np.ndarray) -> _RowKeys | None:
    """For integer rows `s` (n, k), each sorted: their values as one ascending run of
    integers (row r's values less the smallest of all, plus r times their range + 2,
    flat), which one :func:`numpy.searchsorted` counts in for all rows
    (:func:`_sorted_count`); None for other rows (or 64-bit integers)."""
    n = len(s)
    if s.dtype.kind not in "ui" or s.dtype.itemsize > 4 or not s.size:
        return None
    lo, hi = int(s[:, 0].min()), int(s[:, -1].max())
    span = hi - lo + 2
    # (8- and 16-bit values are exact in int32 before the subtraction)
    dtype = np.int32 if s.dtype.itemsize <= 2 and n * span < 2**31 else np.int64
    keys = np.subtract(s, lo, dtype=dtype)
    keys += (np.arange(n, dtype=dtype) * dtype(span))[:, None]
    return _RowKeys(keys.reshape(-1), lo, span)


def _keyed_count(keys: _RowKeys, s: np.ndarray, v: np.ndarray, right: bool) -> np.ndarray:
    """:func:`_sorted_count` of integer rows `s` by one search of their :func:`_row_keys`:
    ``x <= v`` is ``x <= floor(v)`` for an integer x, ``x < v`` is ``x <= ceil(v) - 1``."""
    n, k = s.shape
    q = np.floor(v) if right else np.ceil(v) - 1.0
    q -= keys.lo  # within the run: -1 (under every value) .. span - 2 (at most the largest)
    np.clip(q, -1.0, keys.span - 2.0, out=q)
    q[np.isnan(q)] = -1.0
    rows = np.arange(n)
    q += rows * float(keys.span)  # (exact: far below 2**53)
    at = np.searchsorted(keys.flat, q.astype(keys.flat.dtype), side="right")
    return at - rows * k


def _sorted_count(s: np.ndarray, v: np.ndarray, *, right: bool = False,
                  keys: _RowKeys | None = None) -> np.ndarray:
    """How many values of each row of `s` (n, k), each row sorted, are under `v` (n,)
    (at most `v` with `right`): :func:`numpy.searchsorted` of each row, all rows at once
    (a search of :data:`_RANK_WAYS` ways a step; counting the comparisons over the
    whole rows costs several times more); with `keys` (:func:`_row_keys` of integer
    rows), one search of them (the same counts, ~20 x faster on 32 rows of 4096)."""
    if keys is not None:
        return _keyed_count(keys, s, v, right)
    n, k = s.shape
    flat = s.reshape(-1)
    base = (np.arange(n) * k)[:, None]
    lo, hi = np.zeros(n, np.int64), np.full(n, k, np.int64)
    j = np.arange(_RANK_WAYS)
    vv = v[:, None]
    while True:  # the answer is the first index whose value is not under (at most) v
        w = hi - lo
        if not w.any():
            break
        mid = lo[:, None] + (w[:, None] * j) // _RANK_WAYS
        x = flat.take(base + mid, mode="clip")
        under = (mid < hi[:, None]) & ((x <= vv) if right else (x < vv))
        lo = np.where(under, mid + 1, lo[:, None]).max(axis=1)
        hi = np.where(under, hi[:, None], mid).min(axis=1)
    return lo


def _deviation_ranks(s: np.ndarray, med: np.ndarray, kept: np.ndarray,
                     ranks: tuple[np.ndarray, ...], *, keys: _RowKeys | None = None
                     ) -> list[np.ndarray]:
    """The `ranks`-th smallest (from 0; each (n,) int) of ``|s[r, j] - med[r]|`` over
    ``j < kept[r]``, per row r of `s` (n, k) (any real dtype: the values picked are
    exact in float64), each row sorted, with ``med[r]`` (float64) within the kept part;
    `keys`, when given, :func:`_row_keys` of `s`.

    The deviations below the median, ``med - s[p - 1 - i]``, and from it on, ``s[p + i] -
    med``, are two ascending runs (p samples under the median); the t-th of their merge
    is found by a search on how many of the t + 1 smallest come from the first (all rows
    and ranks at once, :data:`_RANK_WAYS` candidates a step), and is the very value that sorting the deviations puts at t
    (``med - s`` is ``|s - med|`` to the bit).
    """
    n, k = s.shape
    q = len(ranks)
    flat = s.reshape(-1)
    p = _sorted_count(s, med, keys=keys)  # the first run's length, per row
    def tile(x: np.ndarray) -> np.ndarray:  # (np.tile's values, without its overhead)
        return np.concatenate((x,) * q)

    base = tile(np.arange(n) * k + p)               # the median's position in `flat`
    t = np.concatenate(ranks)
    m2, a = tile(med), tile(p)
    lo = np.maximum(0, t + 1 - (tile(kept) - a))  # taken from the first run
    hi = np.minimum(t + 1, a)
    up, down = (base + t)[:, None], (base - 1)[:, None]
    j = np.arange(_RANK_WAYS)
    while True:  # a search of _RANK_WAYS ways: (hi - lo) shrinks that many times a step
        w = hi - lo
        if not w.any():
            break
        mid = lo[:, None] + (w[:, None] * j) // _RANK_WAYS  # (the first is lo)
        # more from the first run while the second's last taken exceeds the first's next
        # (its [t - mid] against the first's [mid]); the answer is the first mid where
        # not: lo after the last that says more, hi at the first that does not
        more = (mid < hi[:, None]) & (flat.take(up - mid, mode="clip") - m2[:, None]
                                      > m2[:, None] - flat.take(down - mid, mode="clip"))
        lo = np.where(more, mid + 1, lo[:, None]).max(axis=1)
        hi = np.where(more, hi[:, None], mid).min(axis=1)
    first = np.where(lo > 0, m2 - flat.take(base - lo, mode="clip"), -np.inf)
    second = np.where(t >= lo, flat.take(base + t - lo, mode="clip") - m2, -np.inf)
    out = np.maximum(first, second)
    return [out[i * n : (i + 1) * n] for i in range(q)]  # (np.split's views)


def _quiet_median_mad(samp: np.ndarray, grid: tuple[int, int]
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Median and MAD (:func:`_median_mad_rows`) of each row's quietest tiles: the
    samples (n, k) on `grid` cut into tiles of about :data:`_TILE` x :data:`_TILE` (the
    last partial rows and columns left out), the 1 / :data:`_QUIET` of them with the
    lowest medians pooled (ties in tile order: deterministic)."""
    n = len(samp)
    gy, gx = grid
    ty, tx = max(1, gy // _TILE), max(1, gx // _TILE)
    hy, hx = gy // ty, gx // tx
    tiles = (samp.reshape(n, gy, gx)[:, : ty * hy, : tx * hx]
             .reshape(n, ty, hy, tx, hx).transpose(0, 1, 3, 2, 4).reshape(n, ty * tx, hy * hx))
    n_q = max(1, (ty * tx) // _QUIET)
    if n_q < ty * tx:
        med_t = _median_rows(tiles.reshape(n * ty * tx, -1)).reshape(n, ty * tx)
        pick = np.argsort(med_t, axis=1, kind="stable")[:, :n_q]
        tiles = np.take_along_axis(tiles, pick[:, :, None], axis=1)
    return _median_mad_rows(tiles.reshape(n, -1))


#: integer rows (16, 32 bits) of at most this many values are sorted for their median
#: (:func:`_median_rows`; measured 2026-12-24: rows of 64 and 1024 uint16 or int32, sort
#: 1.1-2.5x faster than the keyed partition; of 4096 as fast or slower)
_SORT_MEDIAN = 1024


def _median_rows(a: np.ndarray, *, bits: int | None = None) -> np.ndarray:
    """:func:`numpy.median` of each row of `a` (n, k), float64, from one partition of
    distinct keys; `bits`, when given, says that the values are integers in ``0 ..
    2**bits - 1``.

    Difference maps of clean footage are mostly one value (0 where nothing changes), and
    numpy's introselect slows ~20x on such ties; keys that order the values and then
    their position are all distinct, so the partition stays fast, and they give back the
    values themselves (exact). Floating-point rows, and 16- and 32-bit integer rows of at
    most :data:`_SORT_MEDIAN` values, are sorted instead (numpy's vectorised sort: 4-10x
    faster than the partition of float keys or numpy's median, 1.2-2.5x than the keys'
    for such integers; the same middle values; NaN where a row holds one, as numpy's).
    """
    n, k = a.shape
    if n and k and (a.dtype.kind == "f" or (a.dtype.kind in "ui" and a.dtype.itemsize in (2, 4)
                                            and k <= _SORT_MEDIAN)):
        s = np.sort(a, axis=1)
        h = k // 2
        med = s[:, h].astype(np.float64)
        if not k % 2:
            med = (s[:, h - 1] + med) / 2.0
        med[np.isnan(s[:, -1])] = np.nan
        return med
    if not (n and k) or a.dtype.kind not in "ui" or a.dtype.itemsize > 4:
        return np.median(a, axis=1).astype(np.float64)
    sh = max(1, (k - 1).bit_length())
    if bits is None and a.dtype.kind == "u":
        bits = a.dtype.itemsize * 8
    if bits is not None and bits + sh <= 31:  # the common case: no bounds to find
        key = np.left_shift(a, sh, dtype=np.int32)
    else:
        key = _order_keys(a, 31 - sh)
        key <<= sh
    key |= np.arange(k, dtype=key.dtype)
    h = k // 2
    key.partition(h, axis=1)  # (in place: the keys are this function's own)
    p = key
    rows, mask = np.arange(n), (1 << sh) - 1
    upper = a[rows, p[:, h] & mask].astype(np.float64)
    if k % 2:
        return upper
    return (a[rows, p[:, :h].max(axis=1) & mask] + upper) / 2.0


def _order_keys(a: np.ndarray, bits: int) -> np.ndarray:
    """Integers in the order of `a`'s values (ties equal): int32 when they fit in `bits`
    bits, else int64."""
    if a.dtype.kind == "f":  # float32 bits as integers: ordered for >= 0, reversed below
        i = a.astype(np.float32, copy=False).view(np.int32).astype(np.int64)
        i = np.where(i < 0, -(i & 0x7FFFFFFF), i)
        return i - i.min()
    lo, hi = int(a.min()), int(a.max())
    key = a.astype(np.int32 if hi - lo < (1 << bits) else np.int64)
    if lo:
        key -= lo
    return key


def _median_mad_rows(samp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Median and median absolute deviation of each row of noise samples (n, k), float64;
    integer samples in integer arithmetic (twice the deviation: the median may end in
    .5)."""
    med = _median_rows(samp)
    if samp.dtype.kind == "u" and samp.dtype.itemsize <= 2:
        twice = np.left_shift(samp, 1, dtype=np.int32)
        twice -= np.rint(2 * med).astype(np.int32)[:, None]
        return med, _median_rows(np.abs(twice, out=twice), bits=17) / 2.0
    if samp.dtype.kind in "ui":
        twice = samp.astype(np.int64) * 2 - np.rint(2 * med).astype(np.int64)[:, None]
        return med, _median_rows(np.abs(twice, out=twice)) / 2.0
    return med, _median_rows(np.abs(samp - med.astype(samp.dtype)[:, None]))


def _row_counts(flags: np.ndarray) -> np.ndarray:
    """The number of True values in each row of a boolean array (n, k), int32: one
    OpenCV row sum of its bytes (exact; ~7 x faster than ``np.count_nonzero(axis=1)``,
    which casts every value to an integer first: 8 against 58 us on 34 x 4096)."""
    if not flags.size:
        return np.zeros(len(flags), np.int32)
    return cv2.reduce(np.ascontiguousarray(flags).view(np.uint8), 1, cv2.REDUCE_SUM,
                      dtype=cv2.CV_32S).ravel()


def _difference_medians(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Medians of the rows of ``u - v`` (n, k), float64, exact; for integers, the rows
    whose middle values are 0 (at most half the values on either side of 0, as in footage
    without flicker) from two comparisons, without forming or sorting the differences."""
    if u.dtype.kind not in "ui":
        return _median_rows(u.astype(np.float32) - v)
    k = u.shape[1]
    zero = (_row_counts(np.less(u, v)) <= (k - 1) // 2) & (
        _row_counts(np.greater(u, v)) <= k - 1 - k // 2)
    out = np.zeros(len(u))
    if not zero.all():
        out[~zero] = _median_rows(u[~zero].astype(np.int32) - v[~zero])
    return out


def _binned_dtype(dtype: np.dtype) -> type:
    """dtype of :func:`_bin_block`'s frames: uint8, uint16 and float32 kept, else float32."""
    return dtype.type if dtype in (np.uint8, np.uint16, np.float32) else np.float32


def _binned_shape(shape: tuple[int, int], b: int) -> tuple[int, int]:
    return shape[0] // b, shape[1] // b


def _bin_block(blk: np.ndarray, b: int) -> np.ndarray:
    """:func:`_bin` of every frame of a block (n, ny // b, nx // b), of dtype
    :func:`_binned_dtype` (the means of integers rounded); the block itself when there is
    nothing to do."""
    f = np.asarray(blk)
    dtype = _binned_dtype(f.dtype)
    if f.dtype != dtype:
        f = f.astype(dtype)
    if b == 1:
        return f
    n, (n_y, n_x) = len(f), _binned_shape(f.shape[1:], b)
    out = np.empty((n, n_y, n_x), dtype)
    if n:
        f = np.ascontiguousarray(f[:, : n_y * b, : n_x * b]).reshape(n * n_y * b, n_x * b)
        cv2.resize(f, (n_x, n * n_y), dst=out.reshape(n * n_y, n_x), interpolation=cv2.INTER_AREA)
    return out


def _core(norm: np.ndarray, kernel: np.ndarray, work: _Scratch, name: str
          ) -> tuple[np.ndarray, np.ndarray]:
    """The pixels of a noise-normalised map `norm` above threshold (uint8 0 / 1) and its
    core (those eroded twice by `kernel`: off the edge ramps), in `work`'s arrays."""
    coarse = np.greater(norm, 1.0, out=work.get(f"{name}-coarse", norm.shape, np.bool_)).view(np.uint8)
    core = cv2.erode(coarse, kernel, dst=work.get(f"{name}-core", norm.shape, np.uint8), iterations=2)
    return coarse, core


def _core_level(norm: np.ndarray, kernel: np.ndarray, work: _Scratch, body: list) -> None:
    """Append ``(median of norm over its core, number of core samples)`` (every 4th
    pixel's) to `body`, as :func:`_edge_mask` does; nothing when there is no core."""
    core = _core(norm, kernel, work, "body")[1]
    sub_core = core[::4, ::4] > 0
    if sub_core.any():
        body.append((float(np.median(norm[::4, ::4][sub_core])), int(np.count_nonzero(sub_core))))


#: the forced core of a footprint (:func:`_edge_mask`) is also where the median of the
#: frame's own map and its two neighbours' stands above this level [the single-frame maps'
#: thresholds], eroded by half a window (the box average spreads a sharp edge by half a
#: window, so the median's contour eroded so is at or inside the edge): the median of
#: three independent samples spreads 0.67 times as far as one (sd, Gaussian noise), so this
#: is the median's own k_sigma. (Eroded by a whole window, the sand preset's soft tail lost
#: 0.65 px: tests/test_pipeline.py's length against the moving region -1.66 -> -2.07 %.)
#: Why: the detection map is the mean over frames t - n_int .. t + n_int, which holds a
#: front moving u px/frame at all of their positions; its core reached u n_int px (less
#: the two windows' erosion) ahead of the front and behind the tail, and forced into the
#: footprint it moved both ends out with the speed (an analytic ellipse at 6 px/frame,
#: smooth_px 3: +7.5..+10.9 px per frame; the independent renderer's sand, 4-6
#: px/frame: +1 to +3 px at each end). A pixel the front covers in one of the three
#: frames only is static in their median, which is nearly as quiet as the mean (0.67
#: against 0.58 of one map's noise) and is not smeared. Not where the frame's own map
#: stands under _OWN_EDGE on the cores (see there): the mean's core as before
_SURE_NOISE = 0.67

#: the frames' own maps must stand at least this many of their thresholds on the
#: footprints' cores (their median, in a block) for the median of three
#: (:data:`_SURE_NOISE`) to bound the forced core. Under 2, half the core level falls
#: under the frame's own threshold and its noise, not the contrast, sets its contour (the
#: reasoning of _BODY_MIN); the mean's core then fills the holes and dents of the noisy
#: body alone (sweep cases 135, 211, faint motion-blurred sand at 2.5 mean thresholds:
#: area -1.8, -4.3 % so; -10.6, -9.3 % with the median's core)
_OWN_EDGE = 2.0


def _median_of_three(level: np.ndarray, n: int, period: int, work: _Scratch) -> np.ndarray:
    """Per frame of a mosaic `level` (n tiles of `period` rows), the pixelwise median of
    its map and its two neighbours' in the block (a block's first and last frames: of
    their own map twice and their neighbour's, i.e. their own map), in `work`.

    The inner frames' from views of the mosaic shifted by one tile (no gathered copies
    of it); the two end frames are copied (the median of ``a, a, b`` is ``a``)."""
    out = work.get("median3", level.shape, level.dtype.type)
    out[n * period :] = 0
    tl = level[: n * period].reshape(n, period, -1)
    mt = out[: n * period].reshape(n, period, -1)
    mt[0], mt[n - 1] = tl[0], tl[n - 1]
    if n > 2:
        prev, cur, nxt, mid = tl[:-2], tl[1:-1], tl[2:], mt[1:-1]
        lo = np.minimum(prev, cur, out=work.get("median3-lo", mid.shape, level.dtype.type))
        np.maximum(prev, cur, out=mid)
        np.minimum(mid, nxt, out=mid)
        np.maximum(lo, mid, out=mid)
    return out


def _edge_mask(norm: np.ndarray, kernel: np.ndarray, local: np.ndarray, *,
               level: np.ndarray | None = None, work: _Scratch | None = None,
               body: list | None = None,
               own: Callable[[], np.ndarray] | None = None) -> np.ndarray:
    """Footprints at half their local contrast, from a noise-normalised averaged map.

    `norm` is a box-averaged difference in units of its noise threshold (0 at the static
    level). Above threshold a pixel is in when it exceeds half the mean core level around
    it (over a ``2 window + 1`` neighbourhood; the core: the region above threshold eroded
    by two windows, off the edge ramps). A box average turns an
    edge into a ramp centred on it, so the half-contrast contour lies on the edge whatever
    the window and the contrast (to ~window**2 / (24 R) px on an edge of curvature radius
    R), whereas a noise-level threshold would put it half a window outside; the local
    core level follows a footprint whose contrast varies along it. `level`, when given,
    is the map the half-contrast test uses (the single-frame map, when `norm` is its
    temporal mean: detection from the quieter mean, edges from the unsmeared map). The
    core is in as well (it fills the holes that the test leaves in a noisy body); with
    `own` (a function that returns it, called only where it is read), the median of the
    frame's and its neighbours' `level` maps, only where that
    median's core is too, unless `level` stands under :data:`_OWN_EDGE` thresholds on the
    core: the temporal mean's core is smeared ahead of a front and behind a tail (see
    :data:`_SURE_NOISE`). `work` holds the arrays. When `body` is given, ``(median of norm
    over the core, number of core samples)`` is appended to it (every 4th pixel's; nothing
    when there is no core).
    """
    work = _Scratch() if work is None else work
    shape = norm.shape
    coarse, core = _core(norm, kernel, work, "edge")
    lv = norm if level is None else level
    size = local.shape[::-1]
    den = cv2.boxFilter(core, cv2.CV_32F, size, dst=work.get("edge-den", shape),
                        normalize=False)  # core pixels around
    on_core = np.multiply(lv, core, out=work.get("edge-on", shape))  # lv on the core, else 0
    num = cv2.boxFilter(on_core, cv2.CV_32F, size, dst=work.get("edge-num", shape),
                        normalize=False)  # their summed level
    sub_core = core[::4, ::4] > 0
    if sub_core.any():
        fallback = float(np.median(lv[::4, ::4][sub_core]))
        if body is not None:  # list.append is atomic: blocks on two threads may share it
            body.append((float(np.median(norm[::4, ::4][sub_core])), int(np.count_nonzero(sub_core))))
    else:  # footprints too small for a core: their upper values
        fallback = float(np.percentile(lv[coarse > 0], 90)) if coarse.any() else 1.0
    # above half the mean core level around (where there is no core, den = num = 0 and the
    # test fails), or, with no core around, above half the footprints' typical level
    twice = cv2.multiply(lv, den, dst=on_core, scale=2.0)
    keep = cv2.compare(twice, num, cv2.CMP_GT, dst=work.get("edge-keep", shape, np.uint8))
    alone = cv2.compare(lv, 0.5 * fallback, cv2.CMP_GT, dst=work.get("edge-alone", shape, np.uint8))
    far = cv2.compare(den, 0.5, cv2.CMP_LE, dst=work.get("edge-far", shape, np.uint8))
    cv2.bitwise_and(alone, far, dst=alone)
    cv2.bitwise_or(keep, alone, dst=keep)
    if own is not None and fallback >= _OWN_EDGE:  # not the mean's smear (_SURE_NOISE)
        sure = cv2.compare(own(), _SURE_NOISE, cv2.CMP_GT, dst=work.get("edge-sure", shape, np.uint8))
        cv2.bitwise_and(sure, 1, dst=sure)
        cv2.erode(sure, kernel, dst=sure)  # half a window: the box's ramp beyond the edge
        cv2.bitwise_and(core, sure, dst=core)
    cv2.bitwise_or(keep, core, dst=keep)
    return cv2.bitwise_and(keep, coarse)  # 0 or 1: coarse is


#: exponents q of the chords' growth ``c**q ~ delta`` near a footprint's extreme that
#: :func:`_edge_spans` tries: 2 a smooth extreme (first: kept unless another fits
#: better), 1 a corner (a straight side meeting the extreme at an angle), and three
#: between (a rounded nose into a straight flank, as in a teardrop's widest point)
_EXTREME_POWERS = (2.0, 1.75, 1.5, 1.25, 1.0)  # (written out by square roots in _edge_spans)
#: relative margin by which another exponent's squared correlation must beat 2's
#: (round-off: on an exact or nearly straight fit every exponent ties)
_EXTREME_TIE = 1e-9
#: one-sided false-alarm rate of the squared chords' convexity test (Student's t of
#: their parabola's quadratic term) that lets an exponent under 2 be tried: a smooth
#: extreme's squared chords are straight but for the boundary's noise
_EXTREME_P = 0.01

#: columns of a component table: area [px], x0, x1, y0, y1 [px, inclusive], cx, cy [px],
#: peak (the detection map's largest value on the footprint) [noise thresholds]
_NO_COMPONENTS = np.zeros((0, 8))


def _edge_spans(counts: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel positions [px, index units] of the two ends of each footprint along a
    line, from its projection (one array of >= 1 line each); the ends (lo, hi) as two
    arrays.

    Each of `counts` holds a footprint's chords across each line; line i spans
    ``[i - 0.5, i + 0.5]``. Near a smooth extreme (an avalanche's flank or nose, of
    curvature radius R) a chord grows as ``c**2 = 8 R delta`` with the distance delta
    from the extreme; near a corner (a rounded nose meeting a straight flank at the
    widest point of a teardrop, a pointed tail) it grows as ``c = k delta``. So a
    least-squares line through ``c**q`` over the lines whose chord is under half the
    largest (and over a tenth of it: shorter chords are the boundary's noise) gives the
    extreme where it reaches 0, for the exponent q of :data:`_EXTREME_POWERS` (1: a
    corner .. 2: smooth) whose ``c**q`` is the most linear in the line (the largest
    squared correlation), tried only where the squared chords are convex beyond their
    noise (Student's t of their parabola's quadratic term, one-sided, p =
    :data:`_EXTREME_P`; 4 lines at least): otherwise 2, as the boundary's noise alone
    makes a lower exponent look as straight on a smooth extreme and reads it out. With
    q = 2 alone the teardrop's flanks read ~3.5 % of the width in (the squared chords of
    a corner grow quadratically, and the line through them reaches 0 inside the
    extreme). The mask's own extreme line is set by
    the noise (the boundary jitters by about a pixel along the whole edge and the
    bounding box takes its worst excursion: ~1 px out per side, more with a wider
    window); the fit averages over the lines near the extreme. Where that fails (a flat
    end: fewer than 2 such lines, or no growth) the end is the outer edge of the first
    line whose chord is over half the largest, moved out by the area of the lines
    beyond it in units of that chord, so that the bumps out and the dents in of its
    jittering boundary cancel. The result is clipped to the mask's extent.

    All projections are done at once, by numpy over their concatenation (the fits'
    sums by segment over the flanks' lines alone): no Python per footprint.
    """
    lens = np.array([len(c) for c in counts])  # each >= 1
    start = np.concatenate([[0], np.cumsum(lens)[:-1]])
    end = start + lens
    c = np.concatenate(counts).astype(np.int64)
    lo, hi = np.zeros(len(counts)), np.zeros(len(counts))
    largest = np.maximum.reduceat(c, start)
    half = np.repeat(0.5 * largest, lens)
    some = np.maximum.reduceat(c != 0, start)
    if not some.any():
        return lo, hi
    scale = np.maximum(largest[some], 1).astype(np.float64)
    start, end = start[some], end[some]
    def first_last(flags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        idx = np.flatnonzero(flags)
        return idx[np.searchsorted(idx, start)], idx[np.searchsorted(idx, end) - 1]
    i0, i1 = first_last(c != 0)
    k0, k1 = first_last(c > half)
    # the fit leaves out the lines of the boundary's noise (chords under a tenth of the
    # largest): a flat end has only those beyond its first full line
    f0, f1 = first_last(c >= 0.2 * half)          # half: half the largest chord
    def zero(a: np.ndarray, b: np.ndarray, base: np.ndarray, scale: np.ndarray
             ) -> np.ndarray:
        """Where the line through chords**q of lines a .. b - 1 reaches 0 (NaN: none), in
        lines from `base`, q the exponent of :data:`_EXTREME_POWERS` whose line fits
        best; `scale` the footprints' largest chords."""
        n = b - a
        best_e = np.full(len(a), np.nan)
        fit = n >= 2
        if not fit.any():
            return best_e
        a, n, sc, base = a[fit], n[fit], scale[fit], base[fit]
        # the fits' lines, concatenated: index i - a within each, chords in units of
        # their footprint's largest (near 1: the sums keep their precision)
        first = np.cumsum(n) - n
        x = np.arange(int(n.sum()), dtype=np.int64) - np.repeat(first, n)
        cf = c[np.repeat(a, n) + x] / np.repeat(sc, n)
        x = x.astype(np.float64)
        nf = n.astype(np.float64)
        mid = 0.5 * (nf - 1)
        sxx = nf * (nf * nf - 1) / 12.0               # sum (i - mean)**2
        root = np.sqrt(cf)
        fourth = np.sqrt(root)
        y = np.stack([cf * cf, cf * root * fourth, cf * root, cf * fourth, cf])  # c**q
        sums = np.add.reduceat(np.concatenate([y, x * y, y * y]), first, axis=1)
        total, sxy, syy = np.split(sums, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            sxy = sxy - mid * total
            syy = syy - total * total / nf
            slope = sxy / sxx
            e = (a - base) + mid - total / nf / slope
            r2 = np.where(syy > 0, sxy * sxy / (sxx * syy), 0.0)
        # the squared chords' convexity (the quadratic term of their least-squares
        # parabola, over its standard error): a corner's grow quadratically, a smooth
        # extreme's linearly (slightly concave)
        y2 = y[0]
        p2 = nf * (nf * nf - 1) * (3 * nf * nf - 7) / 240.0 - sxx * sxx / nf  # sum P2**2
        s_p2y = (np.add.reduceat(x * x * y2, first) - 2 * mid * (sxy[0] + mid * total[0])
                 + mid * mid * total[0]) - sxx / nf * total[0]   # sum (xc**2 - sxx/n) y
        with np.errstate(divide="ignore", invalid="ignore"):
            rss = syy[0] - sxy[0] * sxy[0] / sxx - s_p2y * s_p2y / p2
            convex = s_p2y / np.sqrt(np.maximum(rss, 0.0) / (nf - 3) * p2)
        cornered = (n >= 4) & (convex > 0)
        if cornered.any():  # Student's quantile once per number of lines
            dof, which = np.unique(n[cornered] - 3, return_inverse=True)
            cornered[cornered] = convex[cornered] > stdtrit(dof, 1 - _EXTREME_P)[which]
        ok = (slope != 0) & np.isfinite(e)
        ok[1:] &= cornered
        # 2 (the first) unless the squared chords are convex and another is more linear
        r2 = np.where(ok, r2, -np.inf)
        r2[0] *= 1.0 + _EXTREME_TIE
        k = np.argmax(r2, axis=0)
        cols = np.arange(len(a))
        e_fit = np.where(ok[k, cols], e[k, cols], np.nan)
        best_e[fit] = e_fit
        return best_e
    j0, j1, l0, l1 = i0 - start, i1 - start, k0 - start, k1 - start  # within each
    # a flat end: the outer edge of the first line whose chord is over half the largest,
    # moved out by the area of the lines beyond it in units of its chord (the boundary's
    # bumps out and dents in then cancel, where the extreme line takes the worst bump)
    q = np.concatenate([[0], np.cumsum(c)])
    flat_lo = (l0 - 0.5) - (q[k0] - q[i0]) / c[k0]
    flat_hi = (l1 + 0.5) + (q[i1 + 1] - q[k1 + 1]) / c[k1]
    e_lo, e_hi = np.split(zero(np.concatenate([f0, k1 + 1]), np.concatenate([k0, f1 + 1]),
                            np.concatenate([start, start]), np.concatenate([scale, scale])), 2)
    lo_s = np.where(np.isnan(e_lo), flat_lo,
                    np.minimum(np.maximum(e_lo, j0 - 0.5), np.maximum(l0 - 0.5, j0 - 0.5)))
    hi_s = np.where(np.isnan(e_hi), flat_hi,
                    np.minimum(np.maximum(e_hi, np.minimum(l1 + 0.5, j1 + 0.5)), j1 + 0.5))
    lo[some], hi[some] = lo_s, hi_s
    return lo, hi


def _components(mask: np.ndarray, min_area: int, moving: np.ndarray, b: int, *,
                period: int, offset: int, n: int, origin: tuple[int, int] = (0, 0),
                level: np.ndarray | None = None) -> list[np.ndarray]:
    """Footprints of a block mosaic `mask` (frame k in rows ``k period + offset ..``).

    Per frame, a (k, 7) table in input pixels (binning factor `b`) of the 8-connected
    footprints, holes filled, of >= `min_area` binned px that hold a moving pixel (their
    box ends sub-pixel, see :func:`_edge_spans`); `origin` (x, y) [binned px] is the
    mosaic's first column and row in the frame. Each outer contour is drawn filled into its bounding box, so the cost is that of the
    footprints, not of the frames.
    """
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    frame: list[int] = []
    corner: list[tuple[int, int, int]] = []  # x, y [frame px], area of each footprint
    proj: list[np.ndarray] = []              # its column sums, then its row sums
    peak: list[float] = []                   # the map's largest value on it
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        if w * h < min_area:
            continue
        sub = np.zeros((h, w), np.uint8)
        cv2.drawContours(sub, [c], -1, 1, thickness=cv2.FILLED, offset=(-x, -y))
        cols = sub.sum(axis=0, dtype=np.int64)  # the footprint's projections
        m00 = int(cols.sum())
        if m00 < min_area or not cv2.countNonZero(sub & moving[y : y + h, x : x + w]):
            continue
        k, y0 = divmod(y, period)
        frame.append(k)
        corner.append((x + origin[0], y0 + origin[1] - offset, m00))
        proj += [cols, sub.sum(axis=1, dtype=np.int64)]
        peak.append(cv2.minMaxLoc(level[y : y + h, x : x + w], sub)[1] if level is not None
                    else math.inf)
    out = [_NO_COMPONENTS] * n
    if not frame:
        return out
    # the box spans pixel centres: ends at e_lo, e_hi -> e_lo + 0.5 .. e_hi - 0.5
    e_lo, e_hi = _edge_spans(proj)
    x_f, y0, m00 = (np.array(v, dtype=float) for v in zip(*corner))
    moment = np.array([float(q @ np.arange(len(q))) for q in proj]) / np.repeat(m00, 2)
    a = np.column_stack([m00, x_f + e_lo[0::2] + 0.5, x_f + e_hi[0::2] - 0.5,
                         y0 + e_lo[1::2] + 0.5, y0 + e_hi[1::2] - 0.5,
                         x_f + moment[0::2], y0 + moment[1::2], peak])
    # binned pixel i covers input pixels b i .. b i + b - 1 (centre b i + (b - 1) / 2)
    a[:, 0] *= b * b
    a[:, 1:7] *= b
    a[:, [2, 4]] += b - 1
    a[:, 5:7] += (b - 1) / 2
    frame_a = np.asarray(frame)
    order = np.argsort(frame_a, kind="stable")
    ks, starts = np.unique(frame_a[order], return_index=True)
    for k, part in zip(ks, np.split(a[order], starts[1:])):
        out[k] = part
    return out


# ---------------------------------------------------------------------------- tracking
@dataclass
class _Track:
    id: int
    rows: dict[int, np.ndarray]          # frame index -> aggregated (7,) component row
    last: int
    vel: np.ndarray                      # centroid velocity (vx, vy) [px frame-1]
    # the rows as Python floats (what _predict and _velocity read: each row converted once)
    floats: dict[int, list[float]] = field(default_factory=dict)


@dataclass
class _Tracker:
    """Keeps identities: a footprint joins the open track whose (predicted, padded) box it
    overlaps most; unclaimed footprints open new tracks; a track unseen for more than
    `max_gap` frames is closed.

    A track's predicted box is the union of its footprints' boxes over its last
    ``max_gap + 1`` frames, each moved on to the frame by the track's velocity, and that
    velocity is the median of its centroid's steps over the same frames (see
    :func:`_predict`): a body that fades for a frame or two (flicker, a faint body near
    the threshold) leaves fragments whose box and centroid jump, and neither the next
    fragment nor the body's return may fall outside the track it belongs to.
    """

    max_gap: int
    open: list[_Track] = field(default_factory=list)
    closed: list[_Track] = field(default_factory=list)
    next_id: int = 0

    def update(self, i: int, comps: np.ndarray) -> None:
        for tr in list(self.open):
            if i - tr.last > self.max_gap + 1:
                self.open.remove(tr)
                self.closed.append(tr)
        if not len(comps):  # nothing to claim (the boxes only serve the claims)
            return
        span = self.max_gap + 1
        boxes = {tr.id: _predict(tr, i, span) for tr in self.open}
        claims: dict[int, list[int]] = {}
        for j, c in enumerate(comps):
            best, best_ov = None, 0.0
            box = c[1:5].tolist()
            for tr in self.open:
                ov = _overlap(box, boxes[tr.id])
                if ov > best_ov:
                    best, best_ov = tr.id, ov
            if best is None:
                tr = _Track(self.next_id, {}, i, np.zeros(2))
                self.next_id += 1
                self.open.append(tr)
                x0, x1, y0, y1 = box  # later footprints of this frame may join it
                boxes[tr.id] = (x0 - _TRACK_PAD, x1 + _TRACK_PAD, y0 - _TRACK_PAD,
                                y1 + _TRACK_PAD)
                best = tr.id
            claims.setdefault(best, []).append(j)
        for tr in self.open:
            if tr.id in claims:
                tr.rows[i] = _aggregate(comps[claims[tr.id]])
                tr.floats[i] = tr.rows[i].tolist()
                tr.last = i
                tr.vel = _velocity(tr, span)

    def finish(self, *, min_frames: int) -> list[_Track]:
        tracks = sorted(self.closed + self.open, key=lambda tr: (min(tr.rows), tr.id))
        return [tr for tr in tracks if len(tr.rows) >= min_frames]


#: [px] added on every side of a track's predicted box (:func:`_predict`), and of the box
#: of a footprint that opens a track, for its frame's later footprints
_TRACK_PAD = 2.0


def _recent(tr: _Track, span: int) -> list[int]:
    """The frames of `tr`'s footprints within `span` frames before its last one, oldest first."""
    ks = []
    for k in reversed(tr.rows):  # rows are added in frame order
        if k < tr.last - span:
            break
        ks.append(k)
    return ks[::-1]


def _velocity(tr: _Track, span: int) -> np.ndarray:
    """Median of `tr`'s centroid steps (vx, vy) [px frame-1] between its footprints of the
    last `span` frames; zero with a single footprint. (In Python floats: a handful of
    values a track and frame, where numpy's calls cost ~5x more; the same values.)"""
    ks = _recent(tr, span)
    if len(ks) < 2:
        return np.zeros(2)
    c = [tr.floats[k][5:7] for k in ks]
    steps = [((c1[0] - c0[0]) / (k1 - k0), (c1[1] - c0[1]) / (k1 - k0))
             for k0, k1, c0, c1 in zip(ks, ks[1:], c, c[1:])]
    return np.array([statistics.median(v[0] for v in steps),
                     statistics.median(v[1] for v in steps)])


def _predict(tr: _Track, i: int, span: int) -> tuple[float, float, float, float]:
    """The union of `tr`'s boxes of its last `span` frames, each moved by the track's
    velocity to frame `i`, padded by the motion since its last footprint + 2 px."""
    vx, vy = (float(v) for v in tr.vel)
    moved = [(tr.floats[k][1:5], i - k) for k in _recent(tr, span)]
    pad = _TRACK_PAD + (abs(vx) + abs(vy)) * (i - tr.last)
    return (min(b[0] + vx * dt for b, dt in moved) - pad,
            max(b[1] + vx * dt for b, dt in moved) + pad,
            min(b[2] + vy * dt for b, dt in moved) - pad,
            max(b[3] + vy * dt for b, dt in moved) + pad)


def _overlap(a, b) -> float:
    """Overlap area of boxes (x0, x1, y0, y1) [px2]; 0 when disjoint."""
    w = min(a[1], b[1]) - max(a[0], b[0]) + 1
    h = min(a[3], b[3]) - max(a[2], b[2]) + 1
    return float(w * h) if w > 0 and h > 0 else 0.0


def _aggregate(rows: np.ndarray) -> np.ndarray:
    """One footprint from several components: summed area, union box, weighted centroid."""
    if len(rows) == 1:
        return rows[0].copy()
    a = rows[:, 0]
    return np.array([a.sum(), rows[:, 1].min(), rows[:, 2].max(), rows[:, 3].min(),
                     rows[:, 4].max(), np.average(rows[:, 5], weights=a),
                     np.average(rows[:, 6], weights=a), rows[:, 7].max()])


# ---------------------------------------------------------------------------- output
def _maxima(series: np.ndarray, in_view: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of `series` (n, t), the largest value of its :data:`_MAX_WINDOW`-frame
    running median (:func:`_running_median`) over the frames where the footprint is in
    view (`in_view`, (n, t) bool), when there are at least :data:`_MAX_WINDOW` of them;
    else over all frames. Also, per row, whether that largest value stands within half a
    window of the first or the last frame of `series` (where the window reaches past the
    clip, and the series may still rise beyond it: the maximum is a lower bound).

    A footprint cut by the frame's edge is a cut shape: its area and length are those of
    the part in view (never more than the whole footprint's), and near its cross-slope
    extremes the cut leaves truncated chords, whose extreme fit (:func:`_edge_spans`)
    reads its width ~1 px wide (measured: +1 to +2 px on an 80 px ellipse entering and
    leaving the field). An avalanche seen whole for a running-median window is measured
    there; one never (or hardly) seen whole -- longer than the field, or always touching
    its side -- is measured from all the frames it is seen in.
    """
    out = np.zeros(len(series))
    at_end = np.zeros(len(series), dtype=bool)
    for a, (s, v) in enumerate(zip(series, in_view)):
        idx = np.flatnonzero(v) if np.count_nonzero(v) >= _MAX_WINDOW else np.arange(s.size)
        m = _running_median(s[idx][None], _MAX_WINDOW)[0]
        out[a] = m.max()
        top = idx[m == out[a]]
        at_end[a] = top[0] <= _MAX_WINDOW // 2 or top[-1] >= s.size - 1 - _MAX_WINDOW // 2
    return out, at_end


def _running_median(series: np.ndarray, size: int) -> np.ndarray:
    """The `size`-frame running median of each row of `series` (n, t), mirrored at its
    ends (edge frame not repeated: with repeats, the 4 copies of an end frame and itself
    would be the majority of the last window, and that one frame would set the median
    there)."""
    size = min(size, series.shape[1]) or 1
    return ndimage.median_filter(series, size=(1, size), mode="mirror")


_VARS = {
    "area": ("m2", "footprint area"),
    "length": ("m", "down-slope extent of the footprint"),
    "width": ("m", "cross-slope extent of the footprint"),
    "centroid_x": ("m", "down-slope position of the footprint's centroid"),
    "centroid_y": ("m", "cross-slope position of the footprint's centroid"),
    "x_min": ("m", "up-slope edge of the bounding box (pixel centre)"),
    "x_max": ("m", "down-slope edge of the bounding box (pixel centre)"),
    "y_min": ("m", "lower cross-slope edge of the bounding box (pixel centre)"),
    "y_max": ("m", "upper cross-slope edge of the bounding box (pixel centre)"),
}


def _to_dataset(tracks: list[_Track], frames: xr.DataArray, mpp: float, *,
                h_s: float | None, shape: tuple[int, int], meta: dict) -> xr.Dataset:
    t = np.asarray(frames["t"].values, dtype=float)
    x = np.asarray(frames["x"].values, dtype=float)
    y = np.asarray(frames["y"].values, dtype=float)
    ny, nx = shape  # the analysed part of the frame (cropped to whole bins)
    n_a, n_t = len(tracks), len(t)
    table = np.full((n_a, n_t, 8), np.nan)
    for a, tr in enumerate(tracks):
        idx = np.fromiter(tr.rows, dtype=int)
        table[a, idx] = np.stack([tr.rows[i] for i in idx])
    seen = np.isfinite(table[..., 0])
    area_px = np.where(seen, table[..., 0], 0.0)
    x0, x1, y0, y1, cx, cy = (table[..., k] for k in range(1, 7))
    in_view = seen & (x0 > 0) & (y0 > 0) & (x1 < nx - 1) & (y1 < ny - 1)
    data = {
        "area": area_px * mpp**2,
        "length": np.where(seen, x1 - x0 + 1, 0.0) * mpp,
        "width": np.where(seen, y1 - y0 + 1, 0.0) * mpp,
        "centroid_x": x[0] + cx * mpp,
        "centroid_y": y[0] + cy * mpp,
        "x_min": x[0] + x0 * mpp,
        "x_max": x[0] + x1 * mpp,
        "y_min": y[0] + y0 * mpp,
        "y_max": y[0] + y1 * mpp,
    }
    dims = ("avalanche", "t")
    # every variable first, then one Dataset (each assignment to a Dataset aligns and
    # merges it again: ~0.5 ms a variable)
    variables = {k: (dims, v, {"units": _VARS[k][0], "long_name": _VARS[k][1]})
                 for k, v in data.items()}
    variables["avalanche_id"] = ("avalanche", np.array([tr.id for tr in tracks], dtype=np.int64),
                                 {"units": "1", "long_name": "avalanche number"})
    variables["t"] = ("t", t, {"units": "s", "long_name": "time"})
    variables["in_view"] = (dims, in_view, {"units": "1",
                                            "long_name": "footprint clear of the frame edges"})
    # maxima of the 9-frame running median (a single frame's noise cannot set them), over
    # the frames with two-sided motion differences (not the first and last), and in view
    # where the avalanche is in view long enough (see _maxima)
    inner = slice(1, -1) if n_t > 2 else slice(None)
    at_end = np.zeros(n_a, dtype=bool)
    for k, long in (("area", "largest footprint area"), ("length", "largest down-slope extent"),
                    ("width", "largest cross-slope extent")):
        v, end = _maxima(data[k][:, inner], in_view[:, inner])
        at_end |= end
        variables[f"{k}_max"] = ("avalanche", v, {
            "units": _VARS[k][0], "long_name": f"{long} (9-frame running median)"})
    variables["max_at_clip_end"] = ("avalanche", at_end, {
        "units": "1", "long_name": "a maximum stands within half the running median's window "
        "of the clip's first or last frame: the avalanche may be larger outside the clip "
        "(a lower bound)"})
    first = np.array([t[min(tr.rows)] for tr in tracks]) if n_a else np.zeros(0)
    last = np.array([t[max(tr.rows)] for tr in tracks]) if n_a else np.zeros(0)
    variables["t_start"] = ("avalanche", first, {"units": "s",
                                                 "long_name": "first frame the avalanche is seen"})
    variables["t_end"] = ("avalanche", last, {"units": "s",
                                              "long_name": "last frame the avalanche is seen"})
    if h_s is not None:
        variables["A_max"] = ("avalanche", variables["area_max"][1] / h_s**2,
                              {"units": "1", "long_name": "dimensionless area area_max / h_s**2"})
    # (the coordinates where they were: after the per-frame variables)
    ds = xr.Dataset(variables).set_coords("avalanche_id")
    if h_s is not None:
        ds.attrs["h_s"] = float(h_s)
    method = "three-frame motion differencing"
    if meta.get("cue") == "both":
        method += " and a rolling static background"
    ds.attrs.update(m_per_px=mpp, method=method, **meta)
    return ds


# ---------------------------------------------------------------------------- pieces
def join(tracks: xr.Dataset, groups) -> xr.Dataset:
    """Tracks that are pieces of one avalanche, joined into one.

    A tracker can cut one avalanche into pieces: an avalanche released inside the view
    first shows as separate spots that later grow into one footprint (each spot opens its
    own track), or a faint body is lost and found again. The space-time stage finds the
    pieces that are one avalanche (``track_ids`` of :func:`granimg.spacetime.measure`);
    here their footprints are joined frame by frame, as the tracker joins the footprints
    that one track claims in a frame: areas summed, boxes united (length and width are
    the united box's extents), centroids weighted by area, in view where every piece seen
    is; and the maxima are those of the joined series (the same 9-frame running median
    over the frames in view as :func:`measure`'s), ``t_start`` and ``t_end`` the first
    and last frame of any piece. A piece seen only inside a larger piece's passage
    (first seen after it and lost before it: grains thrown ahead of a sand front, a flank
    parting for a few frames) is listed but adds nothing to the footprint: on the
    pipeline benchmark's sand scene (3051 frames) such a track would have lengthened its
    avalanche by 15 % (40.1 -> 45.9 mm, against 42.8 mm for the next one).

    Parameters
    ----------
    tracks : Dataset
        Output of :func:`measure` (dims ``avalanche``, ``t``; coord ``avalanche_id``).
    groups : iterable of iterables of int
        The ids of the pieces of each avalanche (a DataArray (avalanche, piece) padded
        with negative values, such as :func:`granimg.spacetime.measure`'s ``track_ids``,
        or lists). Ids not in `tracks` are ignored, so that joining twice changes nothing;
        a track in no group stays on its own.

    Returns
    -------
    Dataset
        As `tracks`, one entry per avalanche under the smallest id of its pieces (a track
        on its own unchanged), in the order of the ids, with ``track_ids`` (avalanche,
        piece): the ids of the pieces joined into each, -1 past the last.

    Examples
    --------
    >>> tracks = granimg.lateral.measure(frames)               # doctest: +SKIP
    >>> speeds = granimg.spacetime.measure(frames, tracks=tracks)  # doctest: +SKIP
    >>> whole = join(tracks, speeds["track_ids"])              # doctest: +SKIP
    """
    n = tracks.sizes.get("avalanche", 0)
    ids = (np.asarray(tracks["avalanche_id"].values, dtype=int) if "avalanche_id" in tracks.coords
           else np.arange(n))
    pos = {int(a): i for i, a in enumerate(ids)}
    own = _pieces_of(tracks, ids)
    rows = np.asarray(groups.values if isinstance(groups, xr.DataArray) else
                      [list(g) for g in groups] if groups is not None else [], dtype=object)
    members: list[list[int]] = []    # per joined avalanche, positions in `tracks`
    taken: set[int] = set()
    for g in rows:
        at = sorted({pos[int(a)] for a in np.ravel(g) if int(a) >= 0 and int(a) in pos} - taken)
        if at:
            members.append(at)
            taken.update(at)
    members += [[i] for i in range(n) if i not in taken]
    members.sort(key=lambda m: ids[m].min())
    keep = [min(m, key=lambda i: ids[i]) for m in members]
    pieces = [sorted({q for i in m for q in own[i]}) for m in members]
    out = tracks.isel(avalanche=keep)
    width = max([len(q) for q in pieces] + [1])
    tid = np.full((len(members), width), -1, dtype=np.int64)
    for k, q in enumerate(pieces):
        tid[k, :len(q)] = q
    seen = np.isfinite(np.asarray(tracks["x_min"].values, dtype=float)) if n else None
    parts = {k: _outside_passages(m, seen, tracks) for k, m in enumerate(members) if len(m) > 1}
    parts = {k: q for k, q in parts.items() if q != [keep[k]]}
    if parts:
        out = out.copy(deep=True)
        for k, q in parts.items():
            _join_into(out, k, tracks.isel(avalanche=q))
    out["track_ids"] = (("avalanche", "piece"), tid,
                        {"units": "1", "long_name": "ids of the track pieces joined into the "
                         "avalanche (-1: none)"})
    return out


def _outside_passages(members: list[int], seen: np.ndarray, tracks: xr.Dataset) -> list[int]:
    """The `members` (positions in `tracks`) whose footprints join the avalanche's: all
    but those seen only inside another member's passage -- first seen after it and lost
    before it, or within it and for fewer frames -- and smaller than it (its largest
    area), such as the grains thrown ahead of a sand front or a flank parting for a few
    frames: pieces :func:`granimg.pipeline.table` never counted as avalanches either.
    Pieces in sequence (the spots a release grows from, a body lost and found) and
    pieces seen over the same frames (a footprint parted across the slope) all join."""
    span = []
    for i in members:
        on = np.flatnonzero(seen[i])
        span.append((on[0], on[-1]) if on.size else (math.inf, -math.inf))
    top = np.asarray(tracks["area_max"].values, dtype=float)[members] if "area_max" in tracks \
        else np.zeros(len(members))
    keep = []
    for a, (i, (f0, f1)) in enumerate(zip(members, span)):
        inside = any(g0 <= f0 and f1 <= g1 and (g0 < f0 or f1 < g1) and top[b] > top[a]
                     for b, (g0, g1) in enumerate(span) if b != a)
        if not inside:
            keep.append(i)
    return keep or list(members)


def _pieces_of(tracks: xr.Dataset, ids: np.ndarray) -> list[list[int]]:
    """Per track, the ids of the pieces already joined into it (its own id alone when the
    tracks were never joined)."""
    if "track_ids" not in tracks:
        return [[int(a)] for a in ids]
    tid = np.asarray(tracks["track_ids"].values, dtype=int).reshape(len(ids), -1)
    return [[int(q) for q in row if q >= 0] or [int(a)] for row, a in zip(tid, ids)]


def _join_into(out: xr.Dataset, k: int, parts: xr.Dataset) -> None:
    """Entry `k` of `out` (in place) becomes the frame-by-frame union of `parts`' tracks
    (see :func:`join`)."""
    mpp = float(parts.attrs.get("m_per_px", np.nan))
    if not np.isfinite(mpp):
        raise MeasurementError("join: tracks lack attrs['m_per_px']; pass lateral.measure(...)")
    x0, x1, y0, y1 = (np.asarray(parts[v].values, dtype=float)
                      for v in ("x_min", "x_max", "y_min", "y_max"))
    seen = np.isfinite(x0)
    any_seen = seen.any(axis=0)
    area = np.where(seen, np.asarray(parts["area"].values, dtype=float), 0.0)
    total = area.sum(axis=0)
    united = {"x_min": np.fmin.reduce(x0, axis=0), "x_max": np.fmax.reduce(x1, axis=0),
              "y_min": np.fmin.reduce(y0, axis=0), "y_max": np.fmax.reduce(y1, axis=0)}
    data = {"area": total,
            "length": np.where(any_seen, united["x_max"] - united["x_min"] + mpp, 0.0),
            "width": np.where(any_seen, united["y_max"] - united["y_min"] + mpp, 0.0),
            **united}
    for c in ("centroid_x", "centroid_y"):
        v = np.where(seen, np.asarray(parts[c].values, dtype=float), 0.0)
        w = np.where(seen, area, 0.0)
        mean = np.where(seen, v, 0.0).sum(axis=0) / np.maximum(seen.sum(axis=0), 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            weighted = (v * w).sum(axis=0) / w.sum(axis=0)
        data[c] = np.where(any_seen, np.where(w.sum(axis=0) > 0, weighted, mean), np.nan)
    view = np.asarray(parts["in_view"].values, dtype=bool) if "in_view" in parts else seen
    data["in_view"] = any_seen & np.all(view | ~seen, axis=0)
    for v, series in data.items():
        if v in out:
            out[v][k] = series
    n_t = total.size
    inner = slice(1, -1) if n_t > 2 else slice(None)
    at_end = False
    for v in ("area", "length", "width"):
        top, end = _maxima(data[v][None, inner], data["in_view"][None, inner])
        at_end |= bool(end[0])
        if f"{v}_max" in out:
            out[f"{v}_max"][k] = top[0]
    if "max_at_clip_end" in out:
        out["max_at_clip_end"][k] = at_end
    if "A_max" in out and "h_s" in out.attrs:
        out["A_max"][k] = float(out["area_max"][k]) / float(out.attrs["h_s"]) ** 2
    for v, pick in (("t_start", np.min), ("t_end", np.max)):
        if v in out:
            out[v][k] = float(pick(np.asarray(parts[v].values, dtype=float)))
