"""An independent laser-sheet renderer, to test that granimg.laser generalises.

Written from the geometry of laser-sheet triangulation and from what real laser footage
looks like, and deliberately NOT from the project's own generator (``synthetic/``,
a pixel-integrated Gaussian line with a gain along it): the heights stage is scored on
another team's renderer and on real camera files too.

Geometry (the public contract, DESIGN.md): frames (t, y, x), ``x`` down-slope. The sheet
meets the bare plane along ``x_ref(y) = x0 + tan(tilt) (y - y_c)`` [px] (a line slightly
tilted against the columns); it is a plane inclined at ``phi`` to the bed, so on a surface
of height ``H`` the lit point is where ``x = x_ref(y) + sign * H / (tan(phi) m_per_px)``
(``sign`` = +1 or -1: the side the sheet comes from). The surface is a static layer
``h_s`` plus a frozen avalanche profile moving down-slope at ``u_f``::

    H(x, y, t) = h_s + R f(x - x_c(t)) g(y),     x_c(t) = x_c0 + u_f t

``f`` an asymmetric compact bump (a front of length ``L_f`` down-slope, a tail ``L_t``
up-slope, maximum 1, zero beyond), ``g`` a compact flat-topped profile across
(``(1 - ((y - y_c) / W)^4)^2`` within ``W`` of ``y_c``, so a third of the line or more
always stays on the static layer, which is not raised at all). The lit point solves the implicit equation
by Newton's method (unique: ``L_f`` keeps the shift's slope along x below 0.7).

Truth: the line's centre ``x_line(t, y)`` [px] (the incident sheet's centre: where it
meets the surface), NaN where the line is shadowed or the laser is off; ``h_line`` [m];
``h_s`` [m]; ``h_m`` [m] (the largest true height the line samples); the bare-plane
reference frames' ``x_ref`` [px].

Looks (:class:`LaserLook`, each drawn per case by :func:`draw_look`): the line's profile
across (Gaussian, pseudo-Voigt with Lorentzian tails, flat top-hat, asymmetric from
sub-surface scattering in the grains: an exponential tail on the sheet's far side, toward
smaller heights, the truth staying at the incident centre), its rms width 1-6 px, its
peak (saturated: clipped at the sensor's full scale, up to 3x over), multiplicative
speckle (a 2-D grain-scale field, contrast 0.2-0.8, static on the static layer and fresh
each frame on the moving grains), brightness varying along y, a few shadowed columns,
ambient light with a gradient and a dim top-view grain texture, shot and read noise,
8/10/12-bit counts.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import xarray as xr
from scipy import ndimage, stats
from scipy.special import erf

__all__ = ["LaserLook", "draw_look", "draw_scene", "render_laser", "profile"]

PROFILES = ("gauss", "voigt", "tophat", "asym")


@dataclass(frozen=True)
class LaserLook:
    """How the camera and the laser render the line.

    Parameters
    ----------
    profile : str
        The line's cross-section: "gauss", "voigt", "tophat" or "asym".
    width_px : float
        Rms width [px] (of the Gaussian core for "voigt" and "asym").
    peak : float
        The line's peak [fraction of full scale]; > 1 saturates (clipped).
    speckle : float
        Contrast (rms / mean) of the multiplicative speckle on the line [1].
    grain_px : float
        Correlation length of the speckle and of the ambient texture [px].
    gain_var : float
        Rms of the line's brightness along y [1].
    shadows : int
        Runs of shadowed columns (the line lost) per frame.
    ambient : float
        Ambient background [fraction of full scale].
    gradient : float
        Relative change of the ambient light across the frame [1].
    texture : float
        Rms of the dim top-view grain texture [fraction of full scale].
    read_noise : float
        Read noise [fraction of full scale].
    full_well : float
        Electrons at full scale (shot noise); 0: none.
    bits : int
        Bit depth of the counts (8: uint8, 10/12: uint16).
    tilt_deg : float
        Tilt of the line against the columns [degree].
    asym_weight, asym_tau : float
        For "asym": weight of the scattered tail [1] and its decay length [px].
    plane_scatters : bool
        For "asym": whether the bare plane scatters like the grains (the reference line
        has the same tail).
    off_frames : int
        Frames with the laser off.
    """

    profile: str = "gauss"
    width_px: float = 2.0
    peak: float = 0.6
    speckle: float = 0.0
    grain_px: float = 1.5
    gain_var: float = 0.0
    shadows: int = 0
    ambient: float = 0.03
    gradient: float = 0.0
    texture: float = 0.0
    read_noise: float = 0.0
    full_well: float = 0.0
    bits: int = 8
    tilt_deg: float = 0.0
    asym_weight: float = 0.3
    asym_tau: float = 1.0
    plane_scatters: bool = False
    off_frames: int = 0


def draw_look(g: np.random.Generator, *, clean: bool = False) -> LaserLook:
    """A random look; `clean`: no speckle, noise, texture, shadows nor saturation."""
    prof = str(g.choice(PROFILES))
    width = float(g.uniform(1.0, 6.0))
    sat = bool(g.random() < 0.35) and not clean
    look = dict(
        profile=prof, width_px=width,
        peak=float(g.uniform(1.2, 3.0)) if sat else float(g.uniform(0.25, 0.9)),
        speckle=0.0 if clean else float(g.uniform(0.2, 0.8)),
        grain_px=float(g.uniform(0.8, 3.0)),
        gain_var=float(g.uniform(0.0, 0.3)),
        shadows=0 if clean else int(g.choice([0, 1, 2, 3])),
        ambient=float(g.uniform(0.01, 0.1)),
        gradient=float(g.uniform(0.0, 0.5)),
        texture=0.0 if clean else float(g.uniform(0.0, 0.03)),
        read_noise=0.0 if clean else float(g.choice([0.002, 0.005, 0.01, 0.02])),
        full_well=0.0 if clean else float(g.choice([3000.0, 10000.0, 30000.0])),
        bits=int(g.choice([8, 10, 12])),
        tilt_deg=float(g.uniform(-3.0, 3.0)),
        asym_weight=float(g.uniform(0.1, 0.3)),
        asym_tau=float(g.uniform(0.2, 0.6)) * width,
        plane_scatters=bool(g.random() < 0.5),
        off_frames=0 if clean else int(g.choice([0, 0, 0, 1, 2])),
    )
    return LaserLook(**look)


def profile(d: np.ndarray, look: LaserLook, *, scatter: bool, sign: int) -> np.ndarray:
    """The line's cross-section at signed distance `d` [px] from the incident centre,
    peak 1 (before the pixel integration). `scatter`: the grains' sub-surface tail (for
    "asym"), on the side of smaller heights (``-sign``)."""
    w = look.width_px
    if look.profile == "gauss" or (look.profile == "asym" and not scatter):
        return np.exp(-0.5 * (d / w) ** 2)
    if look.profile == "voigt":
        fwhm = 2.0 * math.sqrt(2.0 * math.log(2.0)) * w
        eta = 0.5
        return eta / (1.0 + (2.0 * d / fwhm) ** 2) + (1 - eta) * np.exp(-0.5 * (d / w) ** 2)
    if look.profile == "tophat":
        edge = 0.35 * w
        half = 0.5 * math.sqrt(12.0 * (w**2 - edge**2))
        s = edge * math.sqrt(2.0)
        return 0.5 * (erf((d + half) / s) - erf((d - half) / s)) / erf(half / s)
    if look.profile == "asym":
        k = look.asym_weight
        core = np.exp(-0.5 * (d / w) ** 2)
        tail = stats.exponnorm.pdf(-sign * d, look.asym_tau / w, scale=w) * math.sqrt(2 * math.pi) * w
        return (1 - k) * core + k * tail
    raise ValueError(f"unknown profile {look.profile!r}")


def draw_scene(g: np.random.Generator) -> dict:
    """Random geometry and avalanche (units: px, frames; heights in px of shift)."""
    phi = float(g.uniform(10.0, 45.0))
    hs_px = float(g.uniform(5.0, 30.0))           # h_s as a shift of the line [px]
    rise = float(g.uniform(0.5, 2.0)) * hs_px     # R as a shift [px]
    lf = max(2.3 * rise, 8.0) * float(g.uniform(1.0, 1.5))   # |dD/dx| <= 1.54 R / lf < 0.7
    lt = float(g.uniform(2.0, 4.0)) * lf
    u_f = float(g.uniform(0.5, 3.0))              # [px frame-1]
    ny = int(g.integers(120, 241))
    return dict(
        phi_deg=phi, hs_px=hs_px, rise_px=rise, front_px=lf, tail_px=lt, u_f_px=u_f,
        ny=ny, nt=int(g.integers(60, 141)), sign=int(g.choice([-1, 1])),
        width_frac=float(g.uniform(0.15, 0.33)), yc_frac=float(g.uniform(0.4, 0.6)),
        cross_frac=float(g.uniform(0.3, 0.6)),    # when the crest crosses the line [of nt]
        m_per_px=float(g.uniform(1e-4, 5e-4)), fps=float(g.choice([500.0, 1000.0, 2000.0])),
        n_ref=8, with_reference=bool(g.random() < 0.75),
    )


def _bump(xi: np.ndarray, lf: float, lt: float) -> tuple[np.ndarray, np.ndarray]:
    """f and df/dxi: a crest at 0, compact flanks ``(1 - (xi / L)^2)^2`` of lengths lf
    (down-slope, the front: xi > 0) and lt (the tail); 0 beyond (the static layer ahead
    and behind is not raised at all)."""
    L = np.where(xi > 0, lf, lt)
    s = np.clip(xi / L, -1.0, 1.0)
    return (1 - s**2) ** 2, -4 * s * (1 - s**2) / L


def render_laser(scene: dict, look: LaserLook, seed: int):
    """Laser frames, bare-plane reference frames and the truth.

    Returns
    -------
    frames, reference : DataArray (t, y, x)
        Calibrated counts (uint8 or uint16), ``x`` [m] down-slope from 0, ``y`` [m],
        ``t`` [s]; attrs ``m_per_px``, ``fps``, ``calibrated``.
    truth : dict
        ``x_line`` (t, y) [px] (NaN: shadow or laser off), ``h_line`` (t, y) [m], ``h_s``,
        ``h_m`` [m], ``x_ref`` (y,) [px], ``lost`` (t, y) bool, ``sign``, ``phi_deg``.
    """
    rng = np.random.default_rng(seed)
    sc, lk = scene, look
    ny, nt, sign = sc["ny"], sc["nt"], sc["sign"]
    tanphi = math.tan(math.radians(sc["phi_deg"]))
    mpp = sc["m_per_px"]
    y = np.arange(ny, dtype=float)
    yc = sc["yc_frac"] * ny
    slope = math.tan(math.radians(lk.tilt_deg))
    tilt_span = abs(slope) * ny
    max_shift = sc["hs_px"] + sc["rise_px"]
    pad = 8 * lk.width_px + 20
    nx = int(math.ceil(2 * pad + max_shift + tilt_span))
    x0 = (pad + tilt_span / 2) if sign > 0 else (nx - pad - tilt_span / 2)
    x_ref = x0 + slope * (y - yc)
    gy = np.clip(1 - ((y - yc) / (sc["width_frac"] * ny)) ** 4, 0.0, None) ** 2
    lf, lt, u_f = sc["front_px"], sc["tail_px"], sc["u_f_px"]
    t_cross = sc["cross_frac"] * nt
    # the crest reaches the (static-layer) line at t_cross
    xline_static = x_ref + sign * sc["hs_px"]

    def shift(x, t):
        """Shift D [px] of the line at down-slope x and its derivative along x."""
        xc = xline_static + u_f * (t - t_cross)
        f, df = _bump(x - xc, lf, lt)
        return sc["hs_px"] + sc["rise_px"] * gy * f, sc["rise_px"] * gy * df

    t_idx = np.arange(nt, dtype=float)
    xl = np.empty((nt, ny))
    dl = np.empty((nt, ny))
    for k, t in enumerate(t_idx):
        x = xline_static.copy()
        for _ in range(30):  # Newton on x - x_ref - sign D(x) = 0 (|D'| < 0.7: monotone)
            D, dD = shift(x, t)
            x = x - (x - x_ref - sign * D) / (1 - sign * dD)
        xl[k], dl[k] = x, shift(x, t)[0]
    h_line = dl * tanphi * mpp
    moving = (dl - sc["hs_px"]) > 0.02 * sc["rise_px"]

    # ---- looks
    fs = float(2 ** lk.bits - 1)
    sub = 5
    xs = (np.arange(nx * sub) + 0.5) / sub - 0.5          # sub-pixel sample positions
    gain = np.ones(ny)
    if lk.gain_var > 0:
        gg = ndimage.gaussian_filter1d(rng.standard_normal(ny), ny / 12.0, mode="wrap")
        gain = np.clip(1 + lk.gain_var * gg / max(gg.std(), 1e-12), 0.3, None)
    lost = np.zeros((nt, ny), bool)
    for _ in range(lk.shadows):
        a = int(rng.integers(0, ny - 10))
        lost[:, a:a + int(rng.integers(2, 9))] = True
    off = rng.choice(np.arange(5, nt - 5), size=lk.off_frames, replace=False) if lk.off_frames else []
    lost[list(off)] = True
    yy, xx = np.mgrid[0:ny, 0:nx].astype(float)
    light = 1.0 + lk.gradient * ((xx / nx - 0.5) * 0.8 + (yy / ny - 0.5) * 0.6)
    tex = ndimage.gaussian_filter(rng.standard_normal((ny, nx)), lk.grain_px)
    tex = tex / max(tex.std(), 1e-12)
    background = fs * (lk.ambient * light + lk.texture * tex)

    def speckle_field():
        if lk.speckle <= 0:
            return np.ones((ny, nx))
        z = (ndimage.gaussian_filter(rng.standard_normal((ny, nx)), lk.grain_px)
             + 1j * ndimage.gaussian_filter(rng.standard_normal((ny, nx)), lk.grain_px))
        e = np.abs(z) ** 2
        e /= e.mean()                                   # exponential: contrast 1
        return (1 - lk.speckle) + lk.speckle * e        # contrast `speckle`

    static_sp = speckle_field()

    def line_image(centres, scatter, sp):
        prof = profile(xs[None, :] - centres[:, None], lk, scatter=scatter, sign=sign)
        img = prof.reshape(ny, nx, sub).mean(axis=2)    # pixel integration
        return img * sp

    def expose(radiance):
        # radiance [fraction of full scale] -> counts, shot + read noise, clipped, quantized
        e = radiance * fs
        if lk.full_well > 0:
            e = e + np.sqrt(np.clip(e, 0, None) * fs / lk.full_well) * rng.standard_normal(e.shape)
        if lk.read_noise > 0:
            e = e + lk.read_noise * fs * rng.standard_normal(e.shape)
        return np.clip(np.rint(e), 0, fs)

    dtype = np.uint8 if lk.bits == 8 else np.uint16
    frames = np.empty((nt, ny, nx), dtype)
    scatter = lk.profile == "asym"
    for k in range(nt):
        sp = np.where(moving[k][:, None], speckle_field(), static_sp) if moving[k].any() else static_sp
        amp = lk.peak * gain * np.where(lost[k], 0.0, 1.0)
        img = background / fs + amp[:, None] * line_image(xl[k], scatter, sp)
        frames[k] = expose(img)
    ref = np.empty((sc["n_ref"], ny, nx), dtype)
    plane_sp = speckle_field()
    plane_bg = fs * lk.ambient * light                 # the bare plane: no grain texture
    for k in range(sc["n_ref"]):
        amp = lk.peak * gain
        img = plane_bg / fs + amp[:, None] * line_image(x_ref, scatter and lk.plane_scatters, plane_sp)
        ref[k] = expose(img)

    truth_x = np.where(lost, np.nan, xl)
    truth = dict(x_line=truth_x, h_line=np.where(lost, np.nan, h_line), lost=lost,
                 h_s=sc["hs_px"] * tanphi * mpp, h_m=float(np.nanmax(np.where(lost, np.nan, h_line))),
                 x_ref=x_ref, sign=sign, phi_deg=sc["phi_deg"], nx=nx)
    return _calibrated(frames, mpp, sc["fps"]), _calibrated(ref, mpp, sc["fps"]), truth


def _calibrated(img: np.ndarray, mpp: float, fps: float) -> xr.DataArray:
    nt, ny, nx = img.shape
    da = xr.DataArray(img, dims=("t", "y", "x"),
                      coords={"t": np.arange(nt) / fps, "y": np.arange(ny) * mpp,
                              "x": np.arange(nx) * mpp})
    for k, u in (("t", "s"), ("x", "m"), ("y", "m")):
        da[k].attrs.update(units=u, long_name=k)
    da.attrs.update(m_per_px=mpp, fps=fps, calibrated=1)
    return da


def case(case_id: int, *, clean: bool | None = None):
    """Case `case_id` of the sweep: (frames, reference, truth, params), all drawn from the
    id alone; one case in five is clean (unless `clean` says)."""
    g = np.random.default_rng(10_000 + case_id)
    is_clean = bool(g.random() < 0.2) if clean is None else clean
    scene = draw_scene(g)
    look = draw_look(g, clean=is_clean)
    seed = int(g.integers(1, 10**6))
    frames, ref, truth = render_laser(scene, look, seed)
    params = dict(id=case_id, clean=is_clean, seed=seed, scene=scene, look=asdict(look))
    return frames, ref, truth, params
