"""Camera shake: frames steadied onto a reference before they are differenced.

A high-speed camera looking down on an inclined plane shakes with the flow and the
building: whole-image displacements of a fraction of a pixel from frame to frame. Image
differencing sees such a shift as change everywhere there is texture (a 0.3 px shift of
grains of contrast 50 counts changes a pixel by ~15 counts), which drowns the motion of
the avalanche: the lateral stage then breaks an avalanche into pieces and loses most of
its area. This module measures the shift of every frame and moves the frames back.

Measurement: the shift of frame ``F`` relative to a reference frame ``R`` (the first
frame) is found by phase correlation of the frames binned 2 x 2 (:func:`cv2.phaseCorrelate`, Hanning window: the
static majority of the field dominates the correlation peak, the moving avalanche does
not), then refined by a Lucas–Kanade step at full resolution: ``F`` is resampled at the
estimate (Keys' cubic convolution), and the least-squares translation of the residual
``F(x + d) - R(x)`` on the reference's gradients is solved over the pixels that agree with
the reference (residual within 3 robust sigmas: the moving grains are left out). On the
synthetic generator's shaken footage (0.3 px rms) this recovers the shifts to 0.02-0.04 px
rms under heavy noise.

:func:`steadied` probes a few frames spread over the video first and returns the frames
unchanged when they do not shake (rms below ``min_shake_px``), so steady footage costs
nothing; shaken frames are resampled chunk by chunk (lazy, dask), at a few ms per 512 x
512 frame.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import xarray as xr

from granimg._robust import MAD_TO_SIGMA
from granimg.errors import MeasurementError

__all__ = ["frame_shifts", "steadied"]

_LK_STEPS = 2
"""Lucas–Kanade refinements after the phase correlation: from its ~0.1 px to the noise
floor (0.02-0.04 px under heavy noise; a second step gains nothing there)."""

_MARGIN = 8
"""Border [px] left out of the least squares (the resampling reflects at the edges)."""

_MAX_SHIFT_PX = 3.0
"""Largest shift [px] taken for camera shake; a larger estimate is a frame the static
field does not dominate (an avalanche over most of it, a scene change), left unshifted."""


class _Reference:
    """A reference frame with what aligning other frames onto it needs."""

    def __init__(self, frame: np.ndarray) -> None:
        r = np.asarray(frame, dtype=np.float32)
        if r.ndim != 2 or min(r.shape) < 4 * _MARGIN:
            raise MeasurementError(f"stabilize: frames of shape {r.shape} are too small to align "
                                   f"(need >= {4 * _MARGIN} px each way)")
        self.image = r
        self.coarse = _half(r)
        self.window = cv2.createHanningWindow(self.coarse.shape[::-1], cv2.CV_32F)
        m = _MARGIN
        self.gx = (cv2.Sobel(r, cv2.CV_32F, 1, 0, ksize=3) / 8.0)[m:-m, m:-m]
        self.gy = (cv2.Sobel(r, cv2.CV_32F, 0, 1, ksize=3) / 8.0)[m:-m, m:-m]

    def align(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The shift ``(dy, dx)`` [px] of `frame` and the frame resampled onto the reference."""
        f = np.asarray(frame, dtype=np.float32)
        (dx, dy), _ = cv2.phaseCorrelate(self.coarse, _half(f), self.window)
        d = 2.0 * np.array([dx, dy], dtype=np.float64)
        if not np.all(np.abs(d) <= _MAX_SHIFT_PX):
            return np.zeros(2), f
        m = _MARGIN
        for _ in range(_LK_STEPS):
            warped = _shifted(f, d)
            r = (warped - self.image)[m:-m, m:-m]
            s = max(MAD_TO_SIGMA * float(np.median(np.abs(r[::4, ::4]))), 1e-6)
            w = (np.abs(r) <= 3.0 * s).astype(np.float32)
            wx, wy = w * self.gx, w * self.gy
            a = np.array([[np.vdot(wx, self.gx), np.vdot(wx, self.gy)],
                          [np.vdot(wx, self.gy), np.vdot(wy, self.gy)]], dtype=np.float64)
            b = np.array([np.vdot(wx, r), np.vdot(wy, r)], dtype=np.float64)
            if abs(np.linalg.det(a)) <= 1e-12 * max(np.trace(a) ** 2, 1e-30):
                break  # no texture to align on: keep the phase-correlation estimate
            d = d - np.linalg.solve(a, b)
        if not np.all(np.abs(d) <= _MAX_SHIFT_PX):
            return np.zeros(2), f
        warped = _shifted(f, d)
        return d[::-1].copy(), warped


def _half(f: np.ndarray) -> np.ndarray:
    """`f` binned 2 x 2 (the phase correlation's first estimate needs no more: the
    Lucas–Kanade step refines it at full resolution)."""
    return cv2.resize(f, (f.shape[1] // 2, f.shape[0] // 2), interpolation=cv2.INTER_AREA)


def _shifted(f: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``f`` (float32) sampled at ``x + d``, ``d = (dx, dy)`` [px]: Keys' cubic convolution.

    A translation is separable: the fractional part is a 4-tap filter along each axis
    (:func:`cv2.sepFilter2D`, reflected at the edges), the whole-pixel part a slice of the
    reflected border (~5x faster than a bicubic :func:`cv2.warpAffine`).
    """
    n = np.floor(d).astype(int)
    u = d - n
    tmp = cv2.sepFilter2D(f, cv2.CV_32F, _keys(u[0]), _keys(u[1]), anchor=(1, 1),
                          borderType=cv2.BORDER_REFLECT)
    if not n.any():
        return tmp
    p = int(np.abs(n).max())
    ny, nx = f.shape
    if p >= min(ny, nx):
        raise MeasurementError(f"stabilize: a shift of {d} px is larger than the frame")
    big = cv2.copyMakeBorder(tmp, p, p, p, p, cv2.BORDER_REFLECT)
    return np.ascontiguousarray(big[p + n[1]:p + n[1] + ny, p + n[0]:p + n[0] + nx])


def _keys(u: float) -> np.ndarray:
    """Taps at -1, 0, 1, 2 of Keys' cubic convolution kernel (a = -1/2) for sampling at ``u`` in [0, 1)."""
    x = np.abs(np.array([-1.0, 0.0, 1.0, 2.0]) - u)
    near = (1.5 * x - 2.5) * x * x + 1.0
    far = ((-0.5 * x + 2.5) * x - 4.0) * x + 2.0
    return np.where(x <= 1.0, near, far).astype(np.float32)


def _check(frames: xr.DataArray) -> None:
    if not isinstance(frames, xr.DataArray) or tuple(frames.dims) != ("t", "y", "x"):
        dims = getattr(frames, "dims", type(frames).__name__)
        raise MeasurementError(f"stabilize: expected frames with dims ('t', 'y', 'x'), got {dims}")
    if frames.sizes["t"] == 0:
        raise MeasurementError("stabilize: no frames")


def frame_shifts(frames: xr.DataArray, *, reference: np.ndarray | None = None) -> xr.DataArray:
    """Whole-image shift of every frame relative to a reference.

    Parameters
    ----------
    frames : DataArray, dims ("t", "y", "x")
        Footage (raw or calibrated; numpy- or dask-backed, computed frame by frame).
    reference : array (ny, nx), optional
        The frame the others are aligned to; default: the first frame.

    Returns
    -------
    DataArray, dims ("t", "axis")
        Shift [px] along ``y`` and ``x`` (coord ``axis``): frame ``t`` shows the scene
        moved by this much relative to the reference.

    Raises
    ------
    MeasurementError
        Not (t, y, x) frames, no frames, or frames too small to align.
    """
    _check(frames)
    ref = _Reference(np.asarray(frames.isel(t=0).values) if reference is None else reference)
    shifts = np.array([ref.align(np.asarray(frames.isel(t=k).values))[0]
                       for k in range(frames.sizes["t"])])
    return xr.DataArray(shifts, dims=("t", "axis"),
                        coords={"t": frames["t"], "axis": ["y", "x"]}, name="shift",
                        attrs={"units": "px", "long_name": "whole-image shift relative to the reference"})


def steadied(frames: xr.DataArray, *, min_shake_px: float = 0.1, n_probe: int = 24) -> xr.DataArray:
    """The frames with camera shake taken out, or the frames themselves when steady.

    Parameters
    ----------
    frames : DataArray, dims ("t", "y", "x")
        Footage, numpy- or dask-backed.
    min_shake_px : float, default: 0.1
        Shake below which the frames are left alone: the rms [px] of the frame-to-frame
        steps of the shift (about their median in each run of probed frames) over
        `n_probe` frames spread over the video, over sqrt(2) (robust: 1.4826 MAD per
        axis; a few hundredths of a pixel is what the estimate itself scatters under
        heavy noise). Steps, not the shifts themselves: an avalanche covering most of the
        field can drag the estimate steadily, shake moves it at random.
    n_probe : int, default: 24
        Frames probed for shake: runs of consecutive frames at four places spread over
        the video (four seeks in a compressed video, not one per frame).

    Returns
    -------
    DataArray
        Same dims, coords and dtype (resampled values rounded to the input's integers),
        lazily computed chunk by chunk when the input is dask-backed. ``attrs`` gain
        ``shake_rms_px`` (the probe's estimate) and ``steadied`` (1 when resampled).

    Raises
    ------
    MeasurementError
        Not (t, y, x) frames, no frames, frames too small, or bad options.
    """
    _check(frames)
    if not (math.isfinite(min_shake_px) and min_shake_px >= 0):
        raise MeasurementError(f"stabilize: min_shake_px = {min_shake_px!r} must be a number >= 0")
    if int(n_probe) != n_probe or n_probe < 2:
        raise MeasurementError(f"stabilize: n_probe = {n_probe!r} must be an integer >= 2")
    n = frames.sizes["t"]
    ref_frame = np.asarray(frames.isel(t=0).values)
    ref = _Reference(ref_frame)
    steps = []
    for run in _probe_runs(n, int(n_probe)):
        shifts = np.array([ref.align(f)[0] for f in np.asarray(frames.isel(t=run).values)])
        d = np.diff(shifts, axis=0)
        steps.append(d - np.median(d, axis=0) if len(d) else d)
    steps = np.concatenate(steps)
    # shake moves every frame against its neighbours, by random steps; an avalanche that
    # dominates the field drags the estimate relative to the reference steadily (steps of
    # one size and sign within a run), which the steps' spread about their run's median
    # does not see. rms of the shake from that of its steps (robust: 1.4826 MAD per axis;
    # the difference of two independent shifts has twice the variance)
    mad = MAD_TO_SIGMA * np.median(np.abs(steps), axis=0) if len(steps) else np.zeros(2)
    rms = float(np.sqrt(np.sum(mad**2) / 2.0))
    if rms < min_shake_px:
        out = frames.copy()
        out.attrs.update(shake_rms_px=rms, steadied=0)
        return out
    dtype = frames.dtype
    data = frames.data
    if hasattr(data, "map_blocks"):
        steady = data.map_blocks(_steady_block, ref=ref, dtype=dtype)
    else:
        steady = _steady_block(np.asarray(data), ref=ref)
    out = frames.copy(data=steady)
    out.attrs.update(shake_rms_px=rms, steadied=1)
    return out


def _probe_runs(n: int, n_probe: int, n_runs: int = 4) -> list[slice]:
    """`n_runs` runs of consecutive frames, ``n_probe`` frames in all, spread over ``0..n-1``."""
    per = max(2, -(-n_probe // n_runs))
    starts = np.unique(np.linspace(0, max(n - per, 0), n_runs).round().astype(int))
    return [slice(int(a), int(min(a + per, n))) for a in starts]


def _steady_block(block: np.ndarray, *, ref: _Reference) -> np.ndarray:
    """Every frame of a block resampled onto the reference, in the block's dtype."""
    out = np.empty(block.shape, dtype=block.dtype)
    info = np.iinfo(block.dtype) if np.issubdtype(block.dtype, np.integer) else None
    for k in range(block.shape[0]):
        _, w = ref.align(block[k])
        if info is not None:
            np.clip(np.rint(w, out=w), info.min, info.max, out=w)
        out[k] = w
    return out
