"""Camera shake: frames steadied onto a reference before they are differenced.

A high-speed camera looking down on an inclined plane shakes with the flow and the
building: whole-image displacements of a fraction of a pixel from frame to frame. Image
differencing sees such a shift as change everywhere there is texture (a 0.3 px shift of
grains of contrast 50 counts changes a pixel by ~15 counts), which drowns the motion of
the avalanche: the lateral stage then breaks an avalanche into pieces and loses most of
its area. This module measures the shift of every frame and moves the frames back.

Measurement: the shift of frame ``F`` relative to a reference frame ``R`` (the first
frame) is found by phase correlation of the frames binned 2 x 2, tile by tile (Hanning
windows), the densest cluster of the tiles' peaks near no shift being the static field's
and not the one an avalanche over much of the field makes at its own displacement (see
``_Reference._phase_peak``), then refined by Lucas–Kanade steps at full resolution:
``F`` is resampled at the estimate (separable Lanczos-4), and the least-squares
translation of the residual ``F(x + d) - R(x)`` on the reference's spectral gradients is
solved with Tukey's biweight at 3 robust sigmas (moving grains weigh nothing), together
with the frame's extra blur: the variances ``(vy, vx)`` [px2] of a kernel
``[v/2, 1 - v, v/2]`` per axis, on half the reference's second derivatives (the residual
is taken against the blurrier of the two blurred to the other's sharpness, so the fit
is not held to its linear term). On shaken
synthetic footage (0.3 px rms) this recovers the shifts to 0.02-0.04 px rms under heavy
noise; an avalanche that covers most of the field and creeps pulls the estimate (on the
independent renderer's bead case 0.05-0.06 px rms, 0.2 px at worst; 0.08-0.10 and 0.45
when one whole-frame correlation gave the first estimate). The tiles are correlated all
at once (one batched FFT): a 256 x 256 px frame aligns in ~2.5 ms.

Correction: only the fast part of the shifts is undone (the shifts less their running
median over 65 frames). Shake is fast; a drift of the camera is harmless to differences
over a few frames, and the pull of a large avalanche on the estimate is slow. And every
frame is blurred up to the 95th percentile of the frames' blurs: a shaken frame's
texture can be softer or sharper than its neighbours' by a different amount each frame
(linear interpolation by a fraction ``u`` of a pixel, in a renderer or a camera's own
processing, blurs by ``u (1 - u)``, up to 0.25 px2; motion blur of the shake within the
exposure), and two registered frames then still differ at every edge of the texture:
a noise the lateral stage's threshold rises to, under which slowly creeping margins
fall (the blind renderer's case 3, shaken 0.25 px: area -7.5 % of its 10 % region with
the shifts undone, -7.4 % with its true shifts; +0.5 % with the blur evened out).

:func:`steadied` probes a few frames spread over the video first and returns the frames
unchanged when they do not shake (frame-to-frame steps below ``min_shake_px``), so steady
footage costs 48 alignments; shaken footage costs one pass to measure every frame's shift
and then a resampling chunk by chunk (lazy, dask), a few ms per 512 x 512 frame in all.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pandas as pd
import xarray as xr

from granimg._chunks import time_chunks
from granimg._robust import MAD_TO_SIGMA, parabola_vertex
from granimg.errors import MeasurementError

__all__ = ["frame_shifts", "steadied"]

_LK_STEPS = 3
"""Lucas–Kanade refinements after the phase correlation (binned: ~0.2 px) down to the
noise floor (0.02-0.04 px under heavy noise)."""

_TILE_PX = 24
"""Side [binned px] of the tiles whose phase correlations vote for the first estimate
(48 px of the frame: big enough for a peak on grain textures, small enough that a field
of 256 px has ~25 of them)."""

_MARGIN = 8
"""Border [px] left out of the least squares (the resampling reflects at the edges)."""

_PROBE_PX = 256
"""Side [px] of the central crop the shake probe aligns."""

_SLOW_FRAMES = 65
"""Frames of the running median that takes the slow part out of the shifts: it follows a
drift or an avalanche's pull (linear over the window: exactly), and leaves of a fast shake
1.25 / sqrt(65) = 0.16 of its rms."""

_BLUR_QUANTILE = 95.0
"""Percentile of the frames' blurs (against the reference) every frame is blurred up to
(:func:`_blur_deficit`): nearly the blurriest, but not one outlier's."""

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
        coarse = _half(r)
        self.tile_shape = _tile_grid(coarse.shape, _TILE_PX)
        ty, tx = self.tile_shape[2:]
        self.window = cv2.createHanningWindow((tx, ty), cv2.CV_32F)
        self.spectra = np.fft.rfft2(_tile_stack(coarse, self.tile_shape) * self.window)
        m = _MARGIN
        gy, gx, gyy, gxx = _gradients(r, second=True)
        # the least squares' basis, one row each, flat: d/dx, d/dy and half the second
        # derivatives (a small extra blur of variance (vy, vx) [px2] adds
        # (vx R_xx + vy R_yy) / 2 to the frame: the heat equation)
        inner = (slice(m, -m), slice(m, -m))
        self.basis = np.stack([gx[inner], gy[inner], 0.5 * gxx[inner], 0.5 * gyy[inner]]
                              ).reshape(4, -1)

    def _phase_peak(self, coarse: np.ndarray) -> np.ndarray:
        """``(dx, dy)`` [coarse px] of the static field's phase-correlation peak.

        The binned frame is cut into tiles of about :data:`_TILE_PX` px; each tile's
        phase correlation with the reference's gives its peak within a few pixels of
        zero (:data:`_MAX_SHIFT_PX`, rounded up to whole coarse pixels, plus one), and the
        densest cluster of the tiles' peaks (:func:`_mode`, 0.5 coarse px) is the static
        field's: tiles of an avalanche peak at its own displacement since the reference,
        or nowhere in particular, and a whole-frame correlation lets them win when the
        avalanche is large or contrasted (or simply in the middle, where a window puts
        the weight).
        """
        r = math.ceil(_MAX_SHIFT_PX / 2.0) + 1
        ty, tx = self.tile_shape[2:]
        cross = self.spectra.conj() * np.fft.rfft2(_tile_stack(coarse, self.tile_shape) * self.window)
        cross /= np.maximum(np.abs(cross), 1e-12)
        corr = np.fft.irfft2(cross, s=(ty, tx))            # all tiles at once
        near = np.roll(corr, (r, r), axis=(1, 2))[:, : 2 * r + 1, : 2 * r + 1]
        n = near.shape[0]
        flat = np.argmax(near.reshape(n, -1), axis=1)
        iy = np.clip(flat // (2 * r + 1), 1, 2 * r - 1)
        ix = np.clip(flat % (2 * r + 1), 1, 2 * r - 1)
        tile = np.arange(n)
        c = near[tile, iy, ix].astype(np.float64)
        dx = parabola_vertex(near[tile, iy, ix - 1], c, near[tile, iy, ix + 1])
        dy = parabola_vertex(near[tile, iy - 1, ix], c, near[tile, iy + 1, ix])
        peaks = np.column_stack([ix - r + dx, iy - r + dy])
        return _mode(peaks, 0.5) if n > 1 else peaks[0]

    def shift(self, frame: np.ndarray) -> np.ndarray:
        """The shift ``(dy, dx)`` [px] of `frame` relative to the reference; NaN when the
        static field does not decide it (larger than :data:`_MAX_SHIFT_PX`)."""
        return self.align(frame)[0]

    def align(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The shift ``(dy, dx)`` [px] of `frame` relative to the reference and its blur.

        Returns
        -------
        shift : array (2,)
            ``(dy, dx)`` [px]; NaN when the static field does not decide it (larger than
            :data:`_MAX_SHIFT_PX`).
        blur : array (2,)
            ``(vy, vx)`` [px2]: the variance of the extra blur along each axis that the
            frame's static field shows against the reference's (negative: sharper),
            fitted with the shift (Lucas–Kanade on the first and half the second
            derivatives of the reference); NaN with the shift.
        """
        f = np.asarray(frame, dtype=np.float32)
        d = 2.0 * self._phase_peak(_half(f))
        v = np.zeros(2)
        m = _MARGIN
        basis = self.basis
        for _ in range(_LK_STEPS):
            # the residual against the blur found so far (the blurrier of the two is
            # matched by blurring the other: F - B(v) R for v > 0, B(-v) F - R for v < 0,
            # both ~ (v_true - v) R''/2), so that the fit is not held to the linear term
            r = _shifted(f, d, blur=(max(-v[0], 0.0), max(-v[1], 0.0)))
            if v[0] > 0 or v[1] > 0:
                r -= _blurred(self.image, max(v[0], 0.0), max(v[1], 0.0))
            else:
                r -= self.image
            r = r[m:-m, m:-m]
            # the biweight's scale from the best-aligned quarter of the residuals (their
            # 25th percentile is 0.3186 sigma for Gaussian noise), not their median: an
            # avalanche may cover half of the field
            s = max(float(np.percentile(np.abs(r[::4, ::4]), 25.0)) / 0.3186, 1e-6)
            r = np.ascontiguousarray(r).reshape(-1)
            q = np.minimum(np.abs(r) / np.float32(3.0 * s), 1.0)
            w = (1.0 - q * q) ** 2  # Tukey's biweight: moving grains weigh nothing
            wb = basis * w
            a = (wb @ basis.T).astype(np.float64)
            b = (wb @ r).astype(np.float64)
            a2 = a[:2, :2]
            if abs(np.linalg.det(a2)) <= 1e-12 * max(np.trace(a2) ** 2, 1e-30):
                break  # no texture to align on: keep the phase-correlation estimate
            # the blur is even, the shift odd: nearly orthogonal, fitted together (a
            # blurred frame does not bias the shift)
            try:
                p = np.linalg.solve(a, b)
            except np.linalg.LinAlgError:
                p = np.concatenate([np.linalg.solve(a2, b[:2]), [0.0, 0.0]])
            d = d - p[:2]
            v = np.clip(v + p[2:], -0.5, 0.5)
        if not np.all(np.abs(d) <= _MAX_SHIFT_PX):
            return np.full(2, np.nan), np.full(2, np.nan)
        return d[::-1].copy(), v[::-1].copy()


def _tile_grid(shape: tuple[int, int], size: int) -> tuple[int, int, int, int]:
    """(rows, columns, tile height, tile width) of equal tiles of about `size` px covering
    `shape` (at least one each way; the few px of remainder at the far ends left out)."""
    ny, nx = max(1, shape[0] // size), max(1, shape[1] // size)
    return ny, nx, shape[0] // ny, shape[1] // nx


def _tile_stack(img: np.ndarray, grid: tuple[int, int, int, int]) -> np.ndarray:
    """The tiles of `img` on `grid` (:func:`_tile_grid`) as one (n, ty, tx) array."""
    ny, nx, ty, tx = grid
    return img[: ny * ty, : nx * tx].reshape(ny, ty, nx, tx).swapaxes(1, 2).reshape(-1, ty, tx)


def _mode(v: np.ndarray, h: float, steps: int = 30) -> np.ndarray:
    """The densest cluster of 2-D points `v` (n, 2): the point with the most neighbours
    under a Gaussian kernel of width `h` (of at most 512 points, evenly taken), then mean
    shift with that kernel from it."""
    sub = v[:: max(1, len(v) // 512)]
    d2 = np.sum((sub[:, None, :] - sub[None, :, :]) ** 2, axis=-1)
    c = sub[int(np.argmax(np.exp(-0.5 * d2 / (h * h)).sum(axis=1)))]
    for _ in range(steps):
        w = np.exp(-0.5 * np.sum((v - c) ** 2, axis=1) / (h * h))
        c_new = (w[:, None] * v).sum(axis=0) / w.sum()
        done = np.all(np.abs(c_new - c) < 1e-4 * h)
        c = c_new
        if done:
            break
    return c


def _gradients(f: np.ndarray, pad: int = 16, *, second: bool = False) -> tuple[np.ndarray, ...]:
    """d/dy and d/dx of `f` [counts px-1], spectrally (mirror-padded): exact up to the
    sampling limit, where grain textures have much of their detail and finite
    differences fall short (a Lucas–Kanade step on them converges slowly). With
    `second`, also d2/dy2 and d2/dx2 [counts px-2]."""
    big = np.pad(f, pad, mode="reflect")
    spec = np.fft.rfft2(big)
    ky = 2j * np.pi * np.fft.fftfreq(big.shape[0])[:, None]
    kx = 2j * np.pi * np.fft.rfftfreq(big.shape[1])[None, :]
    if big.shape[1] % 2 == 0:
        kx[:, -1] = 0.0  # the Nyquist column has no sign: no derivative there
    if big.shape[0] % 2 == 0:
        ky[big.shape[0] // 2] = 0.0
    crop = (slice(pad, -pad), slice(pad, -pad))
    gy = np.fft.irfft2(spec * ky, s=big.shape)[crop].astype(np.float32)
    gx = np.fft.irfft2(spec * kx, s=big.shape)[crop].astype(np.float32)
    if not second:
        return gy, gx
    ky2 = -(2 * np.pi * np.fft.fftfreq(big.shape[0])[:, None]) ** 2
    kx2 = -(2 * np.pi * np.fft.rfftfreq(big.shape[1])[None, :]) ** 2
    gyy = np.fft.irfft2(spec * ky2, s=big.shape)[crop].astype(np.float32)
    gxx = np.fft.irfft2(spec * kx2, s=big.shape)[crop].astype(np.float32)
    return gy, gx, gyy, gxx


def _half(f: np.ndarray) -> np.ndarray:
    """`f` binned 2 x 2 (the phase correlation's first estimate needs no more: the
    Lucas–Kanade step refines it at full resolution)."""
    return cv2.resize(f, (f.shape[1] // 2, f.shape[0] // 2), interpolation=cv2.INTER_AREA)


def _shifted(f: np.ndarray, d: np.ndarray, *, blur: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """``f`` (float32) sampled at ``x + d``, ``d = (dx, dy)`` [px]: separable Lanczos-4.

    `blur` ``(vx, vy)`` [px2, each in 0..0.5] adds a blur of that variance along each
    axis, the 3-tap kernel ``[v/2, 1 - v, v/2]`` convolved with the Lanczos taps (one
    filter pass).

    A translation is separable: the fractional part is an 8-tap windowed-sinc filter
    along each axis (:func:`cv2.sepFilter2D`, reflected at the edges), the whole-pixel part
    a slice of the reflected border. Grain textures reach the sampling limit, where cubic
    interpolation damps detail by an amount that depends on the fraction of a pixel (and
    would itself look like change between frames); Lanczos-4 keeps it to ~1 %.
    """
    n = np.floor(d).astype(int)
    u = d - n
    kx, ky = _lanczos(u[0]), _lanczos(u[1])
    if blur[0] > 0 or blur[1] > 0:
        kx, ky = _widened(kx, blur[0]), _widened(ky, blur[1])
        anchor = (4, 4)
    else:
        anchor = (3, 3)
    tmp = cv2.sepFilter2D(f, cv2.CV_32F, kx, ky, anchor=anchor, borderType=cv2.BORDER_REFLECT)
    if not n.any():
        return tmp
    p = int(np.abs(n).max())
    ny, nx = f.shape
    if p >= min(ny, nx):
        raise MeasurementError(f"stabilize: a shift of {d} px is larger than the frame")
    big = cv2.copyMakeBorder(tmp, p, p, p, p, cv2.BORDER_REFLECT)
    return np.ascontiguousarray(big[p + n[1]:p + n[1] + ny, p + n[0]:p + n[0] + nx])


def _widened(taps: np.ndarray, var: float) -> np.ndarray:
    """`taps` convolved with ``[var/2, 1 - var, var/2]`` (variance `var` [px2] <= 0.5):
    two taps longer, the anchor one further on."""
    h = 0.5 * min(max(float(var), 0.0), 0.5)
    return np.convolve(taps, np.array([h, 1.0 - 2.0 * h, h], dtype=np.float32)).astype(np.float32)


def _blurred(f: np.ndarray, vx: float, vy: float) -> np.ndarray:
    """`f` (float32) blurred by ``[v/2, 1 - v, v/2]`` along each axis (variances `vx`,
    `vy` [px2], each in 0..0.5), reflected at the edges."""
    one = np.ones(1, dtype=np.float32)
    return cv2.sepFilter2D(f, cv2.CV_32F, _widened(one, vx), _widened(one, vy), anchor=(1, 1),
                           borderType=cv2.BORDER_REFLECT)


def _lanczos(u: float, a: int = 4) -> np.ndarray:
    """Taps at ``-a+1 .. a`` of the Lanczos-`a` kernel for sampling at ``u`` in [0, 1), summing to 1."""
    x = np.arange(-a + 1, a + 1, dtype=np.float64) - u
    w = np.sinc(x) * np.sinc(x / a)
    return (w / w.sum()).astype(np.float32)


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
        moved by this much relative to the reference; NaN where the static field does
        not decide it (an estimate beyond 3 px).

    Raises
    ------
    MeasurementError
        Not (t, y, x) frames, no frames, or frames too small to align.
    """
    _check(frames)
    shifts, _ = _alignments(frames, reference)
    return xr.DataArray(shifts, dims=("t", "axis"),
                        coords={"t": frames["t"], "axis": ["y", "x"]}, name="shift",
                        attrs={"units": "px", "long_name": "whole-image shift relative to the reference"})


def _alignments(frames: xr.DataArray, reference: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Every frame's shift ``(dy, dx)`` [px] and extra blur ``(vy, vx)`` [px2] against the
    reference (default: the first frame), each (n, 2) (:meth:`_Reference.align`)."""
    ref = _Reference(np.asarray(frames.isel(t=0).values) if reference is None else reference)
    out = [ref.align(f) for block in time_chunks(frames) for f in block]
    return np.array([o[0] for o in out]).reshape(-1, 2), np.array([o[1] for o in out]).reshape(-1, 2)


def steadied(frames: xr.DataArray, *, min_shake_px: float = 0.05, n_probe: int = 48) -> xr.DataArray:
    """The frames with camera shake taken out, or the frames themselves when steady.

    Parameters
    ----------
    frames : DataArray, dims ("t", "y", "x")
        Footage, numpy- or dask-backed.
    min_shake_px : float, default: 0.05
        Shake below which the frames are left alone: the rms [px] of the frame-to-frame
        steps of the shift (about their median in each run of probed frames) over
        `n_probe` frames spread over the video, over sqrt(2) (robust: 1.4826 MAD per
        axis; a few hundredths of a pixel is what the estimate itself scatters under
        heavy noise). Steps, not the shifts themselves: an avalanche covering most of the
        field can drag the estimate steadily, shake moves it at random.
    n_probe : int, default: 48
        Frames probed for shake: runs of consecutive frames at four places spread over
        the video (four seeks in a compressed video, not one per frame).

    Returns
    -------
    DataArray
        Same dims, coords and dtype (resampled values rounded to the input's integers),
        lazily computed chunk by chunk when the input is dask-backed. ``attrs`` gain
        ``shake_rms_px`` (the probe's estimate; NaN for fewer than 4 frames or frames under
        32 px a side, which are left as they are) and ``steadied`` (1 when resampled).

    Raises
    ------
    MeasurementError
        Not (t, y, x) frames, no frames, or bad options.
    """
    _check(frames)
    if not (math.isfinite(min_shake_px) and min_shake_px >= 0):
        raise MeasurementError(f"stabilize: min_shake_px = {min_shake_px!r} must be a number >= 0")
    if int(n_probe) != n_probe or n_probe < 2:
        raise MeasurementError(f"stabilize: n_probe = {n_probe!r} must be an integer >= 2")
    n = frames.sizes["t"]
    if n < 4 or min(frames.sizes["y"], frames.sizes["x"]) < 4 * _MARGIN:
        out = frames.copy()  # too few frames, or too small, to tell shake: left as they are
        out.attrs.update(shake_rms_px=float("nan"), steadied=0)
        return out
    # the probe looks at the centre of the field (shake moves the whole image; 256 x 256
    # px are plenty to see 0.05 px, at a quarter of a 512 x 512 frame's cost)
    ny, nx = frames.sizes["y"], frames.sizes["x"]
    cy, cx = max(0, (ny - _PROBE_PX) // 2), max(0, (nx - _PROBE_PX) // 2)
    centre = (slice(cy, cy + _PROBE_PX), slice(cx, cx + _PROBE_PX))
    ref = _Reference(np.asarray(frames.isel(t=0).values)[centre])
    steps = []
    for run in _probe_runs(n, int(n_probe)):
        shifts = np.array([ref.shift(f[centre]) for f in np.asarray(frames.isel(t=run).values)])
        d = np.diff(shifts, axis=0)
        d = d[np.isfinite(d).all(axis=1)]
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
    shifts, blurs = _alignments(frames)
    moves = _fast_part(shifts)
    extra = _blur_deficit(blurs)
    data = frames.data
    if hasattr(data, "map_blocks"):
        steady = data.map_blocks(_steady_block, moves=moves, extra=extra, dtype=frames.dtype)
    else:
        steady = _steady_block(np.asarray(data), moves=moves, extra=extra,
                               block_info={0: {"array-location": [(0, n)]}})
    out = frames.copy(data=steady)
    out.attrs.update(shake_rms_px=rms, steadied=1)
    return out


def _fast_part(shifts: np.ndarray) -> np.ndarray:
    """The shifts (n, 2) [px] less their running median over :data:`_SLOW_FRAMES` frames.

    Shake is fast; what changes slowly is left alone: a drift of the camera (harmless to
    differences over a few frames) and, above all, the pull of an avalanche that covers
    much of the field on the estimate against the reference (its texture has moved since
    the reference frame). Frames without an estimate (NaN) are not moved.
    """
    df = pd.DataFrame(shifts)
    slow = df.rolling(_SLOW_FRAMES, center=True, min_periods=1).median().to_numpy()
    fast = shifts - slow
    return np.where(np.isfinite(fast), fast, 0.0)


def _blur_deficit(blurs: np.ndarray) -> np.ndarray:
    """The blur variance (n, 2) [px2] that brings every frame to the common sharpness.

    `blurs` are the frames' extra blurs against the reference (:meth:`_Reference.align`).
    A shaken frame's texture can be softer or sharper than its neighbours' by a
    different amount each frame (motion blur of the shake within the exposure, a camera
    or renderer that resamples by the fraction of a pixel: linear interpolation at half a
    pixel has a variance of 0.25 px2), and a difference of two registered frames then
    shows the texture's edges everywhere, a noise the lateral threshold rises to. Every
    frame is blurred up to the :data:`_BLUR_QUANTILE` quantile of the frames' blurs (a
    few outliers do not blur the video), by at most 0.5 px2 (a 3-tap kernel); frames
    without an estimate are not blurred.
    """
    v = np.asarray(blurs, dtype=np.float64)
    ok = np.isfinite(v).all(axis=1)
    if not ok.any():
        return np.zeros_like(v)
    target = np.percentile(v[ok], _BLUR_QUANTILE, axis=0)
    extra = np.clip(target - v, 0.0, 0.5)
    return np.where(np.isfinite(extra), extra, 0.0)


def _probe_runs(n: int, n_probe: int, n_runs: int = 4) -> list[slice]:
    """`n_runs` runs of consecutive frames, ``n_probe`` frames in all, spread over ``0..n-1``."""
    per = max(2, -(-n_probe // n_runs))
    starts = np.unique(np.linspace(0, max(n - per, 0), n_runs).round().astype(int))
    return [slice(int(a), int(min(a + per, n))) for a in starts]


def _steady_block(block: np.ndarray, *, moves: np.ndarray, extra: np.ndarray | None = None,
                  block_info=None) -> np.ndarray:
    """Every frame of a block moved back by its shake (and blurred by `extra` [px2],
    ``(vy, vx)`` per frame: :func:`_blur_deficit`), in the block's dtype."""
    start = block_info[0]["array-location"][0][0] if block_info else 0
    out = np.empty(block.shape, dtype=block.dtype)
    info = np.iinfo(block.dtype) if np.issubdtype(block.dtype, np.integer) else None
    for k in range(block.shape[0]):
        dy, dx = moves[start + k]
        vy, vx = extra[start + k] if extra is not None else (0.0, 0.0)
        w = _shifted(np.asarray(block[k], dtype=np.float32), np.array([dx, dy]),
                     blur=(float(vx), float(vy)))
        if info is not None:
            np.clip(np.rint(w, out=w), info.min, info.max, out=w)
        out[k] = w
    return out
