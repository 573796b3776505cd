"""An independent synthetic-avalanche renderer, to test that granimg generalises.

It is written from the physics of the seed paper (top-view footage of an avalanche
running over a static grain layer, 1000 fps; surface grains move at ``u_p`` behind a
front moving at ``u_f``; sand ``u_p/u_f ~ 1.4``, glass beads ``~ 0.7``) and from what
real high-speed footage looks like, and deliberately NOT from the project's own
generator (``synthetic/``): the measurement stages are scored on another team's
renderer too, so they must not depend on how ours draws grains.

What differs from a disc-grain renderer
---------------------------------------
* Grains are laser-like speckle: the squared modulus of a band-passed complex Gaussian
  field (exponential intensity statistics, correlation length ``grain_px``), not discs.
* The flowing region may be brighter, DARKER (shadowed, less reflective) or unchanged
  (only motion shows it): :class:`Look` ``flow_gain``.
* Illumination gradient and vignetting, slow drift and 100 Hz mains flicker of the lamps
  (a 10-frame period at 1000 fps).
* Down-slope along any image axis (``+x``, ``-x``, ``+y``, ``-y``).
* Camera defocus (Gaussian blur), exposure motion blur, real JPEG compression (cv2),
  shot and read noise, 12-bit counts in uint16 above an offset black level.

Kinematics (exact, in calibrated pixel units: ``s`` down-slope, ``c`` across)
-----------------------------------------------------------------------------
The footprint is an ellipse (semi-axes ``a`` down-slope, ``b`` across, centre
``s_c(t) = s_c0 + u_f t``, ``c0``) translating at ``u_f``: it enters at the top edge of the
frame (``s = 0``) and leaves at the bottom. Outside it the texture is static.

* sand (``u_p > u_f``): inside the ellipse the texture is the static texture advected at
  ``u_p``: ``T(s - u_p t, c)``. It is overrun (hidden) at the front, and a few grains
  (~0.15 per frame, dark or bright) are thrown 4-12 px ahead of it; they are not part of
  the truth footprint.
* beads (``u_p < u_f``): grains are Lagrangian. A grain ahead of the front is
  accelerated in a zone of length ``delta`` where its speed ramps linearly from 0 (at
  ``delta`` ahead of the ellipse's edge) to ``u_p`` (at the edge), moves at ``u_p``
  inside the ellipse and stops at its tail. The texture shown at ``s`` is
  ``T(s - D(s, c, t), c)`` with the grain's displacement ``D`` in closed form (see
  :func:`bead_displacement`); the streaks inside have slope exactly ``u_p``.

Truth footprint: the region where grains move (sand: the ellipse; beads: the ellipse
swept forward by ``delta``, the acceleration zone included), clipped to the field of
view ``[-0.5, n - 0.5]`` px on each axis; area, length and width at their maxima over
the frames, by quadrature of the analytic chords (relative error < 1e-5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import dask.array as da
import numpy as np
import xarray as xr

from granimg.calibration import Calibration

__all__ = [
    "LOOKS",
    "Look",
    "bead_displacement",
    "footprint_stats",
    "render_alt",
    "speckle_texture",
]

Downslope = Literal["+x", "-x", "+y", "-y"]


@dataclass(frozen=True)
class Look:
    """How the camera and the lighting render the scene.

    Parameters
    ----------
    grain_px : float
        Correlation length of the speckle texture [px].
    flow_gain : float
        Brightness factor of the flowing region (>1 brighter, <1 darker, 1 unchanged).
    flow_contrast : float
        Texture contrast factor inside the flowing region.
    gradient : float
        Relative illumination change across the field (linear ramp plus vignetting).
    flicker : float
        Relative amplitude of the 100 Hz lamp flicker (plus a slow drift of half that).
    blur_px : float
        Gaussian defocus sigma [px]; 0 for none.
    subframes : int
        Sub-frames averaged over the exposure (motion blur); 1 for none.
    jpeg_quality : int
        JPEG quality of cv2 compression of every frame (8-bit only); 0 for none.
    bit_depth : {8, 12}
        Counts: uint8, or 12-bit in uint16.
    black : int
        Black level [counts].
    read_noise : float
        Read-noise sigma as a fraction of the signal range.
    downslope : {"+x", "-x", "+y", "-y"}
        Image axis and sign that point down-slope.
    shake_px : float
        Camera shake: every frame's image moved by an independent random shift with this
        rms [px] along each axis (an exact band-limited shift, as the optics move the
        image before the sensor samples it); 0 for none.
    """

    grain_px: float = 2.5
    flow_gain: float = 1.15
    flow_contrast: float = 1.0
    gradient: float = 0.0
    flicker: float = 0.0
    blur_px: float = 0.0
    subframes: int = 1
    jpeg_quality: int = 0
    bit_depth: int = 8
    black: int = 0
    read_noise: float = 0.01
    downslope: Downslope = "+x"
    shake_px: float = 0.0


#: named looks; each departs from a clean "bright discs on a dark plane" renderer
LOOKS: dict[str, Look] = {
    # speckle texture, flowing region a little brighter: the closest to a usual renderer
    "speckle": Look(),
    # shadowed flowing region: darker and lower contrast, illumination gradient
    "dark": Look(flow_gain=0.75, flow_contrast=0.8, gradient=0.35),
    # no brightness change at all, only motion; 100 Hz flicker and drift
    "motion_only": Look(flow_gain=1.0, flicker=0.04, gradient=0.2),
    # camera defocus and exposure motion blur, down-slope towards -x
    "defocus": Look(blur_px=1.3, subframes=3, downslope="-x", grain_px=3.0),
    # JPEG blockiness, down-slope along +y (frames are tall)
    "jpeg": Look(jpeg_quality=75, downslope="+y", flow_gain=0.9),
    # 12-bit counts in uint16 above a black level, down-slope along -y, shot noise
    "raw12": Look(bit_depth=12, black=240, downslope="-y", flow_gain=1.1, read_noise=0.015,
                  gradient=0.25),
    # a shaking camera: white sub-pixel jitter of the whole image, with flicker
    "shaken": Look(shake_px=0.3, flicker=0.02, flow_gain=1.05),
}


# --------------------------------------------------------------------------- texture
def speckle_texture(shape: tuple[int, int], *, grain_px: float,
                    rng: int | np.random.Generator | None) -> np.ndarray:
    """Speckle intensity: |band-passed complex Gaussian field|**2, mean 1.

    Parameters
    ----------
    shape : (n_c, n_s)
        Size [px].
    grain_px : float
        Correlation length [px] (the pass band is centred on 1 / (2 grain_px)).
    rng : int, Generator or None
        Random source.

    Returns
    -------
    ndarray (n_c, n_s) float32
        Intensity, exponential statistics, clipped at 4 (saturated glints).
    """
    g = np.random.default_rng(rng)
    ky = np.fft.fftfreq(shape[0])[:, None]
    kx = np.fft.fftfreq(shape[1])[None, :]
    k = np.hypot(ky, kx)
    k0 = 1.0 / (2.0 * grain_px)
    filt = np.exp(-0.5 * ((k - k0) / (0.6 * k0)) ** 2)
    noise = g.standard_normal(shape) + 1j * g.standard_normal(shape)
    field = np.fft.ifft2(np.fft.fft2(noise) * filt)
    inten = np.abs(field) ** 2
    inten /= inten.mean()
    return np.minimum(inten, 4.0).astype(np.float32)


# ---------------------------------------------------------------------- kinematics
def bead_displacement(xi: np.ndarray, h: np.ndarray, *, u_f: float, u_p: float,
                      delta: float) -> np.ndarray:
    """Down-slope displacement of the grain seen at `xi` (beads, ``u_p < u_f``).

    Parameters
    ----------
    xi : ndarray
        Position relative to the ellipse centre [px], down-slope positive.
    h : ndarray
        Half-chord of the ellipse on the grain's line [px]; NaN where the line misses it.
    u_f, u_p : float
        Front and particle speeds [px frame-1], ``0 < u_p < u_f``.
    delta : float
        Acceleration-zone length [px].

    Returns
    -------
    ndarray
        ``D`` [px], 0 ahead of the zone and off the ellipse's lines. A grain feels speed
        ``v(xi)`` and drifts back in the front's frame at ``u_f - v``, so
        ``D(xi) = int_xi^{h+delta} v / (u_f - v) dxi'``: in the zone
        (``v = k w``, ``w = h + delta - xi``, ``k = u_p/delta``)
        ``D = -w - (u_f/k) ln(1 - k w / u_f)``; in the ellipse ``D`` grows by
        ``u_p/(u_f-u_p)`` per px; behind the tail it is constant (the deposit).
    """
    k = u_p / delta
    on = np.isfinite(h)
    hh = np.where(on, h, 0.0)
    w = np.clip(hh + delta - xi, 0.0, delta)
    d_zone = -w - (u_f / k) * np.log1p(-k * w / u_f)
    inside = np.clip(hh - xi, 0.0, 2.0 * hh)
    return np.where(on, d_zone + inside * u_p / (u_f - u_p), 0.0)


def _half_chord(c: np.ndarray, *, c0: float, a: float, b: float) -> np.ndarray:
    """Half-chord [px] of the ellipse along s at cross positions `c`; NaN off it."""
    r = 1.0 - ((c - c0) / b) ** 2
    return np.where(r > 0, a * np.sqrt(np.clip(r, 0, None)), np.nan)


def footprint_stats(s_c: np.ndarray, *, c0: float, a: float, b: float, delta: float,
                    n_s: int, n_c: int, n_quad: int = 20001) -> dict[str, np.ndarray]:
    """Area, length and width [px] of the footprint clipped to the field of view.

    Parameters
    ----------
    s_c : ndarray (n_t,)
        Ellipse centre down-slope [px] per frame.
    c0, a, b, delta : float
        Centre across, semi-axes and zone length [px]; the footprint at a line ``c`` is
        ``[s_c - h(c), s_c + h(c) + delta]``.
    n_s, n_c : int
        Field of view [px]: ``[-0.5, n - 0.5]`` on each axis.
    n_quad : int
        Quadrature nodes across (midpoint rule on the chord lengths).

    Returns
    -------
    dict of ndarray (n_t,)
        ``area`` [px2], ``length`` [px], ``width`` [px].
    """
    lo_c, hi_c = max(c0 - b, -0.5), min(c0 + b, n_c - 0.5)
    edges = np.linspace(lo_c, hi_c, n_quad + 1)
    c = 0.5 * (edges[1:] + edges[:-1])
    dc = edges[1] - edges[0]
    h = _half_chord(c, c0=c0, a=a, b=b)[None, :]
    sc = np.asarray(s_c, float)[:, None]
    lo = np.maximum(sc - h, -0.5)
    hi = np.minimum(sc + h + delta, n_s - 0.5)
    seg = np.clip(hi - lo, 0.0, None)
    area = seg.sum(axis=1) * dc
    s_lo = np.maximum(s_c - a, -0.5)
    s_hi = np.minimum(s_c + a + delta, n_s - 0.5)
    length = np.clip(s_hi - s_lo, 0.0, None)
    hit = seg > 0
    any_hit = hit.any(axis=1)
    first = np.argmax(hit, axis=1)
    last = hit.shape[1] - 1 - np.argmax(hit[:, ::-1], axis=1)
    width = np.where(any_hit, (last - first + 1) * dc, 0.0)
    return {"area": area, "length": length, "width": width}


# ------------------------------------------------------------------------- rendering
def _illumination(n_c: int, n_s: int, gradient: float, rng: np.random.Generator) -> np.ndarray:
    """Static gain map (n_c, n_s): a linear ramp in a random direction and vignetting."""
    cc, ss = np.meshgrid(np.linspace(-1, 1, n_c), np.linspace(-1, 1, n_s), indexing="ij")
    ang = rng.uniform(0, 2 * math.pi)
    ramp = 0.5 * gradient * (math.cos(ang) * ss + math.sin(ang) * cc)
    vign = 1.0 - 0.5 * gradient * 0.5 * (ss**2 + cc**2)
    return ((1.0 + ramp) * vign).astype(np.float32)


def _to_raw(a: np.ndarray, downslope: str) -> np.ndarray:
    """Calibrated (.., c, s) array -> raw image axes (the inverse of Calibration.apply)."""
    if downslope == "+x":
        return a
    if downslope == "-x":
        return a[..., ::-1]
    t = np.swapaxes(a, -1, -2)
    return t if downslope == "+y" else t[..., ::-1, :]


def render_alt(
    kind: Literal["sand", "beads"] = "sand",
    *,
    seed: int,
    shape: tuple[int, int] = (128, 512),
    n_frames: int = 260,
    fps: float = 1000.0,
    m_per_px: float = 1.0e-4,
    look: str | Look = "speckle",
    avalanche: bool = True,
    chunks: int | None = 64,
) -> tuple[xr.DataArray, Calibration, dict]:
    """Render raw top-view footage of one avalanche and its exact truth.

    Parameters
    ----------
    kind : {"sand", "beads"}
        sand: ``u_p/u_f = 1.4``, texture overrun at the front, grains thrown ahead;
        beads: ``u_p/u_f = 0.7`` with an acceleration zone ahead of the front.
    seed : int
        Seeds the texture, the noise, the geometry jitter and the thrown grains.
    shape : (ny, nx)
        Raw image size [px]; the longer down-slope axis is the one `look` names (so a
        ``+y`` look wants tall frames).
    n_frames : int
        Frames; the front speed is chosen so that the avalanche enters at the top edge
        and has left at the bottom by the last frame.
    fps : float
        Frame rate [s-1].
    m_per_px : float
        Scale [m px-1].
    look : str or Look
        A name of :data:`LOOKS` or a :class:`Look`.
    avalanche : bool
        False renders the same scene with no avalanche (static texture, lighting, noise).
    chunks : int or None, default: 64
        Frames per dask chunk (like :func:`granimg.io.open_frames`); None for numpy.

    Returns
    -------
    frames : DataArray (t, y, x), uint8 or uint16
        Raw counts (dask-backed, chunked along t, unless ``chunks=None``) with pixel coords, ``t`` [s], ``frame``, attrs ``fps``, ``bit_depth``,
        ``source``, ``format``, ``exposure_s`` (as :func:`granimg.io.open_frames`).
    calibration : Calibration
        Its calibration (``downslope`` of the look).
    truth : dict
        ``u_f``, ``u_p`` [m s-1], ``area_max`` [m2], ``length_max``, ``width_max`` [m],
        ``t_start``, ``t_end`` [s] (first and last frame the footprint is in view),
        ``centreline_y`` [m] (calibrated cross-slope position of the ellipse axis),
        ``n_avalanches``; speeds and sizes are None when ``avalanche`` is False.
    """
    lk = LOOKS[look] if isinstance(look, str) else look
    if kind not in ("sand", "beads"):
        raise ValueError(f"render_alt: kind = {kind!r}; expected 'sand' or 'beads'")
    g = np.random.default_rng(seed)
    ny, nx = shape
    n_c, n_s = (ny, nx) if lk.downslope[1] == "x" else (nx, ny)

    # geometry [px] and speeds [px frame-1], jittered by the seed
    a = 0.2 * n_s * g.uniform(0.95, 1.05)
    b = 0.32 * n_c * g.uniform(0.95, 1.05)
    c0 = 0.5 * (n_c - 1) + g.uniform(-0.05, 0.05) * n_c
    ratio = 1.4 if kind == "sand" else 0.7
    delta = 0.0 if kind == "sand" else 0.02 * 2 * a
    margin = 4.0
    s_head0 = -0.5 - margin
    travel = n_s + 2 * a + delta + 2 * margin
    u_f = travel / (n_frames - 1) * g.uniform(1.0, 1.05)
    u_p = ratio * u_f
    s_c0 = s_head0 - a - delta

    # static texture on a canvas long enough for every upstream sample
    if kind == "sand":
        reach = u_p * n_frames + 2 * a
    else:
        reach = 2 * a * u_p / (u_f - u_p) + 2 * delta * u_f / (u_f - u_p) + 8
    pad = math.ceil(reach) + 8
    tex = speckle_texture((n_c, n_s + pad), grain_px=lk.grain_px, rng=g)

    illum = _illumination(n_c, n_s, lk.gradient, g)
    s1 = np.arange(n_s, dtype=np.float32)[None, :]
    map_y = np.repeat(np.arange(n_c, dtype=np.float32)[:, None], n_s, axis=1)
    h = np.nan_to_num(_half_chord(np.arange(n_c, dtype=np.float64), c0=c0, a=a, b=b),
                      nan=-1.0).astype(np.float32)[:, None]
    # thrown grains (sand): launched from the front at random lines, fly up to 12 px ahead
    throws = []
    if kind == "sand" and avalanche:
        n_throw = int(g.poisson(0.15 * n_frames))
        for _ in range(n_throw):
            throws.append((g.uniform(0, n_frames), g.uniform(c0 - 0.8 * b, c0 + 0.8 * b),
                           g.uniform(4, 12), g.choice([-1.0, 1.0]) * g.uniform(0.8, 1.5)))
    n_sub = max(1, int(lk.subframes))
    t_idx = np.arange(n_frames, dtype=np.float64)
    full = 2 ** lk.bit_depth - 1
    span = (full - lk.black) / 2.2           # mean level ~ 0.45 of the range
    dtype = np.uint8 if lk.bit_depth == 8 else np.uint16
    counts = np.empty((n_frames, n_c, n_s), dtype=dtype)
    shakes = np.zeros((n_frames, 2))  # (rows, columns) [px] of the rendered (canonical) frame
    for i in range(n_frames):
        acc = np.zeros((n_c, n_s), np.float32)
        for j in range(n_sub):
            t = i + (j - (n_sub - 1) / 2) / n_sub * 0.8   # exposure 80 % of the frame time
            acc += _scene(t, tex, s1, map_y, h, kind=kind, avalanche=avalanche, s_c0=s_c0,
                          u_f=u_f, u_p=u_p, a=a, b=b, c0=c0, delta=delta, pad=pad, look=lk,
                          throws=throws)
        flick = 1.0 + lk.flicker * math.sin(2 * math.pi * 100.0 * i / fps + 0.3) \
            + 0.5 * lk.flicker * math.sin(2 * math.pi * i / max(n_frames, 2))
        img = acc * np.float32(flick / n_sub) * illum
        if lk.blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), lk.blur_px)
        if lk.shake_px > 0:
            shakes[i] = g.normal(0.0, lk.shake_px, 2)
            img = _shake(img, shakes[i])
        counts[i] = _camera(img, span=span, black=lk.black, full=full,
                            read_noise=lk.read_noise, rng=g)
    raw = _to_raw(counts, lk.downslope)
    if lk.jpeg_quality and lk.bit_depth == 8:
        raw = np.stack([cv2.imdecode(cv2.imencode(".jpg", np.ascontiguousarray(f),
                                                  [cv2.IMWRITE_JPEG_QUALITY, lk.jpeg_quality])[1],
                                     cv2.IMREAD_GRAYSCALE) for f in raw])
    raw = np.ascontiguousarray(raw)
    data = da.from_array(raw, chunks=(max(1, min(int(chunks), n_frames)), -1, -1)) if chunks else raw

    frames = xr.DataArray(
        data, dims=("t", "y", "x"), name="frames",
        coords={
            "t": xr.Variable("t", t_idx / fps, attrs={"units": "s", "long_name": "time"}),
            "frame": xr.Variable("t", np.arange(n_frames),
                                 attrs={"units": "1", "long_name": "frame number in the file"}),
            "y": xr.Variable("y", np.arange(raw.shape[1]), attrs={"units": "px", "long_name": "pixel row"}),
            "x": xr.Variable("x", np.arange(raw.shape[2]), attrs={"units": "px", "long_name": "pixel column"}),
        },
        attrs={"units": "counts", "long_name": "raw intensity", "fps": float(fps),
               "exposure_s": 0.8 / fps, "bit_depth": int(lk.bit_depth),
               "source": f"altgen:{kind}:{look if isinstance(look, str) else 'custom'}:{seed}",
               "format": "altgen"},
    )
    cal = Calibration(fps=fps, m_per_px=m_per_px, theta_deg=34.0 if kind == "sand" else 28.0,
                      downslope=lk.downslope)
    truth = _truth(avalanche, s_c0=s_c0, u_f=u_f, u_p=u_p, a=a, b=b, c0=c0, delta=delta,
                   n_s=n_s, n_c=n_c, n_frames=n_frames, fps=fps, mpp=m_per_px)
    truth["shake_px"] = shakes  # across-slope, down-slope [px], frame by frame
    return frames, cal, truth


def _shake(img: np.ndarray, shift: np.ndarray, pad: int = 16) -> np.ndarray:
    """`img` moved by `shift` (rows, columns) [px]: Fourier shift of the mirror-padded image."""
    big = np.pad(img, pad, mode="reflect")
    spec = np.fft.rfft2(big)
    ky = np.fft.fftfreq(big.shape[0])[:, None]
    kx = np.fft.rfftfreq(big.shape[1])[None, :]
    spec *= np.exp(-2j * np.pi * (ky * shift[0] + kx * shift[1]))
    out = np.fft.irfft2(spec, s=big.shape)
    return np.maximum(out[pad:-pad, pad:-pad], 0.0).astype(np.float32)  # no ringing below 0


def _camera(img: np.ndarray, *, span: float, black: int, full: int, read_noise: float,
            rng: np.random.Generator) -> np.ndarray:
    """Counts of one frame: pedestal + signal, shot noise (variance ~ signal), read noise,
    black level, rounding and clipping to the bit depth."""
    sig = img * np.float32(0.35 * span)
    noise = rng.standard_normal(img.shape, dtype=np.float32)
    sd = np.sqrt(sig * np.float32(span / 400.0) + np.float32((read_noise * span) ** 2))
    out = np.float32(black + 0.3 * span) + sig + sd * noise
    return np.clip(np.rint(out), 0, full)


def _scene(t: float, tex: np.ndarray, s1: np.ndarray, map_y: np.ndarray, h: np.ndarray, *,
           kind: str, avalanche: bool, s_c0: float, u_f: float, u_p: float, a: float,
           b: float, c0: float, delta: float, pad: int, look: Look, throws: list) -> np.ndarray:
    """Scene intensity (n_c, n_s) at time `t` [frames], before lighting and camera.

    `s1` (1, n_s) and `h` (n_c, 1) are the down-slope pixel positions and the ellipse's
    half-chords per line (negative off the ellipse); `map_y` the remap rows.
    """
    n_c, n_s = map_y.shape
    if not avalanche:
        return tex[:, pad:pad + n_s].copy()
    s_c = s_c0 + u_f * t
    xi = s1 - np.float32(s_c)
    if kind == "sand":
        disp = np.where(np.abs(xi) < h, np.float32(u_p * t), np.float32(0.0))
    else:
        disp = bead_displacement(xi, np.where(h > 0, h, np.nan), u_f=u_f, u_p=u_p,
                                 delta=delta).astype(np.float32)
    map_x = (s1 + np.float32(pad)) - disp
    img = cv2.remap(tex, map_x, map_y, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    # soft (1 px) edge of the flowing region's brightness/contrast change
    if look.flow_gain != 1.0 or look.flow_contrast != 1.0:
        w = np.clip(np.float32(0.5) + (np.where(h > 0, h, -5.0) - np.abs(xi)), 0.0, 1.0)
        flowing = look.flow_gain * (1.0 + look.flow_contrast * (img - 1.0))
        img = img + w * (flowing - img)
    for (t0, c, reach, sign) in throws:
        age = t - t0
        life = reach / (u_p - u_f) if u_p > u_f else 0.0
        if not 0 <= age <= life:
            continue
        s = s_c + _half_chord(np.array(c), c0=c0, a=a, b=b) + (u_p - u_f) * age
        if not np.isfinite(s):
            continue
        i_lo, i_hi = max(0, int(s) - 4), min(n_s, int(s) + 6)
        j_lo, j_hi = max(0, int(c) - 4), min(n_c, int(c) + 6)
        if i_lo >= i_hi or j_lo >= j_hi:
            continue
        ps = np.arange(i_lo, i_hi)[None, :] - s
        pc = np.arange(j_lo, j_hi)[:, None] - c
        img[j_lo:j_hi, i_lo:i_hi] += (sign * 1.5 * np.exp(-(ps**2 + pc**2) / (2 * 1.2**2))
                                      ).astype(np.float32)
    return np.maximum(img, 0.0)


def _truth(avalanche: bool, *, s_c0, u_f, u_p, a, b, c0, delta, n_s, n_c, n_frames, fps,
           mpp) -> dict:
    """Truth dict in SI units (see :func:`render_alt`)."""
    if not avalanche:
        return {"n_avalanches": 0, "u_f": None, "u_p": None, "area_max": None,
                "length_max": None, "width_max": None, "t_start": None, "t_end": None,
                "centreline_y": None}
    s_c = s_c0 + u_f * np.arange(n_frames)
    st = footprint_stats(s_c, c0=c0, a=a, b=b, delta=delta, n_s=n_s, n_c=n_c)
    seen = np.flatnonzero(st["area"] > 0)
    return {
        "n_avalanches": 1,
        "u_f": u_f * mpp * fps,
        "u_p": u_p * mpp * fps,
        "u_p_over_u_f": u_p / u_f,
        "area_max": float(st["area"].max()) * mpp**2,
        "length_max": float(st["length"].max()) * mpp,
        "width_max": float(st["width"].max()) * mpp,
        "t_start": float(seen[0]) / fps,
        "t_end": float(seen[-1]) / fps,
        "centreline_y": c0 * mpp,
    }
