"""A third, blind synthetic-avalanche renderer: grains as lit objects, a growing
teardrop footprint, a non-uniform Lagrangian velocity field, and a camera model.

Written from the seed paper (Börzsönyi, Halsey & Ecke 2005: avalanches running down a
static layer; sand ``u_p/u_f ~ 1.4`` with a fast packet overrunning the front, glass
beads ``u_p/u_f ~ 0.7`` with grains accelerated just ahead of the body) and from what
top-view high-speed footage of grains looks like, WITHOUT reading the project's two other
renderers (``synthetic/``, ``tests/altgen.py``' code). Every difference from them is a
field of :class:`Blind` so it can be switched off (ablated) one at a time.

Kinematics (calibrated pixel units: ``s`` down-slope, ``c`` across, ``t`` in frames)
------------------------------------------------------------------------------------
Front on the centreline ``X_f(t) = s_0 + U_f (t - t_0)``; distance behind it
``xi = X_f - s``; the footprint (where grains move) is ``0 < xi < L(t)``,
``|c - c_0| < b(xi, t) = W(t) g(xi / L(t))`` with a teardrop ``g`` (elliptic nose over
``eta_n``, a taper to ``w_tail`` and a rounded tail end) or an ellipse
(``shape="ellipse"``). Width and length grow as the front runs down
(``W = W_0 (1 + growth_w X_f / n_s)``, likewise ``L``), so the footprint is not rigid.
Surface speed ``u = u_p R(xi) T(eta) (1 - (c'/b)^2)^alpha`` (``c' = c - c_0``): ``R`` a
sine ramp over ``delta`` px behind the front for beads (1 for sand: a shock), ``T`` a
cos^p decay from ``eta_d`` to the tail; speed 0 outside. Grains are advected by that field:
a material-coordinate map ``A(s, c, t)`` (the down-slope position at t = 0 of the grain at
``s``) is carried semi-Lagrangian-ly (``A(s, t + dt) = A(s - u dt)``, midpoint departure
points) in ``subframes`` steps per frame; the frame shows the grain texture at ``A``.
Sand: the static bed is shown until the front reaches a point, then the flowing layer
(its own texture, advected; it dives under the front since ``u_p > u_f``), which stays
frozen as the deposit after the tail has passed. Beads: the bed's own grains are set in
motion (one layer).

Truth (SI): ``u_f = U_f m_per_px fps`` (constant speed: the mean over the frames it is in
view is the same); ``u_p`` the plateau speed on the centreline just behind the front (and
behind the ramp for beads); sizes: ``area_max``, ``length_max``, ``width_max`` of the
region ``u > 0`` clipped to the view (the maximum over the frames of each), and the
``*_10`` variants for ``u >= 0.1 u_p``, by quadrature over ``xi`` (1/8 px steps), at the
time of the first sensor row at the start of the exposure.
"""
from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import xarray as xr

from granimg.calibration import Calibration

__all__ = [
    "ABLATIONS",
    "GROUPS",
    "Blind",
    "ablated",
    "footprint_truth",
    "geometry",
    "grain_texture",
    "render_blind",
    "speed_field",
]


@dataclass(frozen=True)
class Blind:
    """Every knob of the blind renderer (defaults: all features on).

    Kinematics: ``shape`` {"teardrop", "ellipse"}; ``growth_w``, ``growth_l`` [1] width and
    length growth over one field length (0: rigid); ``alpha`` [1] cross-slope profile
    exponent (0: uniform across); ``tail`` decay of the speed in the rear (False: uniform
    along); ``ratio`` u_p/u_f (None: sand 1.2-1.6, beads 0.6-0.8 drawn from the seed);
    ``delta_frac`` beads' ramp length / L; ``release`` {"top", "inside"}.
    Grains: ``grain_px`` mean diameter [px]; ``poly`` log-normal spread of sand diameters;
    ``irregular`` angular modulation of sand outlines; ``lit`` directional lighting
    (False: flat discs of random albedo); ``specular``, ``shadows``; ``body_packing``
    areal coverage of the sand flowing layer (< bed: dilated, gaps); ``flow_gain``.
    Camera: ``exposure`` fraction of the frame period integrated (motion blur);
    ``subframes`` steps per frame; ``rolling`` readout time of the sensor rows / frame
    period; ``vignette``, ``gradient`` of the light; ``prnu`` [1] gain spread; ``hot``
    hot pixels; ``full_well`` electrons at full scale (shot noise; 0: none);
    ``read_noise`` [fraction of full scale]; ``bit_depth`` 8, 10 or 12; ``black``
    offset [DN]; ``h264_crf`` (0: no codec; 8 bit only).
    Scene: ``wall`` dark side wall width [px] (0: none); ``ruler`` tick marks; ``jitter``
    camera shake rms [px]; ``downslope`` the image axis pointing down-slope.
    """

    shape: Literal["teardrop", "ellipse"] = "teardrop"
    growth_w: float = 0.5
    growth_l: float = 0.4
    alpha: float = 0.7
    tail: bool = True
    ratio: float | None = None
    delta_frac: float = 0.12
    release: Literal["top", "inside"] = "top"
    grain_px: float = 4.0
    poly: float = 0.3
    irregular: bool = True
    lit: bool = True
    specular: bool = True
    shadows: bool = True
    body_packing: float = 0.75
    flow_gain: float = 0.85
    exposure: float = 0.6
    subframes: int = 3
    rolling: float = 0.3
    vignette: float = 0.3
    gradient: float = 0.2
    prnu: float = 0.01
    hot: int = 12
    full_well: float = 4000.0
    read_noise: float = 0.006
    bit_depth: int = 8
    black: int = 0
    h264_crf: int = 0
    wall: int = 18
    ruler: bool = True
    jitter: float = 0.25
    downslope: Literal["+x", "-x", "+y", "-y"] = "+x"


#: one ablation per feature group: the fields that turn the group into the plain
#: renderer the two others share (rigid uniform ellipse, flat grains, ideal camera,
#: empty scene)
ABLATIONS: dict[str, dict] = {
    "shape": {"shape": "ellipse"},
    "growth": {"growth_w": 0.0, "growth_l": 0.0},
    "profile": {"alpha": 0.0, "tail": False},
    "lit": {"lit": False, "specular": False, "shadows": False, "irregular": False},
    "dilated": {"body_packing": None, "flow_gain": 1.0},
    "blur": {"exposure": 0.0},
    "rolling": {"rolling": 0.0},
    "light": {"vignette": 0.0, "gradient": 0.0},
    "fpn": {"prnu": 0.0, "hot": 0},
    "noise": {"full_well": 0.0, "read_noise": 0.0},
    "h264": {"h264_crf": 0},
    "wall": {"wall": 0, "ruler": False},
    "jitter": {"jitter": 0.0},
    "release": {"release": "top"},
    # the profile's two halves apart (not in --ablate-each's default list)
    "across": {"alpha": 0.0},
    "along": {"tail": False},
}

#: the groups --ablate-each runs
GROUPS = tuple(k for k in ABLATIONS if k not in ("across", "along"))


def ablated(b: Blind, *names: str) -> Blind:
    """`b` with the feature groups `names` of :data:`ABLATIONS` switched off."""
    kw: dict = {}
    for n in names:
        kw.update(ABLATIONS[n])
    if kw.get("body_packing", 0) is None:
        kw["body_packing"] = 0.95
    return dataclasses.replace(b, **kw)


# --------------------------------------------------------------------------- geometry
def geometry(kind: str, rng: np.random.Generator, n_s: int, n_c: int, n_frames: int,
             look: Blind, wall_side: int) -> dict:
    """Draw the avalanche: sizes [px], speeds [px frame-1], release, centre line."""
    ratio = look.ratio
    if ratio is None:
        ratio = rng.uniform(1.2, 1.6) if kind == "sand" else rng.uniform(0.6, 0.8)
    usable = n_c - look.wall - (14 if look.ruler else 0)
    W_end = 0.34 * usable * rng.uniform(0.9, 1.05)              # half-width at the far end
    gw = look.growth_w
    W0 = W_end / (1.0 + gw)
    L_end = rng.uniform(0.28, 0.4) * n_s
    L0 = L_end / (1.0 + look.growth_l)
    lo = look.wall if wall_side == 0 else (14 if look.ruler else 0)
    c0 = lo + 0.5 * usable + rng.uniform(-0.04, 0.04) * usable
    if look.release == "inside":
        s0 = rng.uniform(0.15, 0.3) * n_s                        # front at release
        t0 = float(rng.integers(8, 20))
        travel = n_s - s0 + L_end + 8
    else:
        s0 = -0.5
        t0 = float(rng.integers(6, 16))
        travel = n_s + L_end + 8
    U_f = travel / max(n_frames - t0 - 2, 1)
    return {"ratio": float(ratio), "U_f": float(U_f), "U_p": float(ratio * U_f), "W0": W0, "L0": L0,
                "c0": float(c0), "s0": float(s0), "t0": t0, "n_s": n_s, "n_c": n_c,
                "gw": gw, "gl": look.growth_l, "shape": look.shape, "alpha": look.alpha, "tail": look.tail,
                "delta": (look.delta_frac if kind == "beads" else 0.0), "release": look.release,
                "eta_n": 0.3, "w_tail": 0.35, "eta_t": 0.85, "eta_d": 0.35, "p_tail": 1.5}


def _front(ge: dict, t) -> np.ndarray:
    return ge["s0"] + ge["U_f"] * (np.asarray(t, float) - ge["t0"])


def _sizes(ge: dict, xf):
    """W(t), L(t) [px] for the front at xf (released avalanches grow from the release)."""
    d = np.maximum(xf - max(ge["s0"], 0.0), 0.0) / ge["n_s"]
    W = ge["W0"] * (1 + ge["gw"] * np.minimum(d, 1.0))
    L = ge["L0"] * (1 + ge["gl"] * np.minimum(d, 1.0))
    if ge["release"] == "inside":
        L = np.minimum(L, np.maximum(xf - ge["s0"] + 0.12 * ge["L0"], 1e-6))
        W = W * np.minimum(1.0, 0.4 + 0.6 * (xf - ge["s0"]) / (0.5 * ge["L0"]))
    return W, L


def _g(ge: dict, eta):
    """Half-width profile g(eta) in [0, 1] (eta = xi / L)."""
    eta = np.asarray(eta, float)
    inside = (eta > 0) & (eta < 1)
    if ge["shape"] == "ellipse":
        g = np.sqrt(np.clip(1 - (2 * eta - 1) ** 2, 0, None))
    else:
        en, wt, et = ge["eta_n"], ge["w_tail"], ge["eta_t"]
        q = np.clip(eta / en, 0, 1)
        nose = np.sqrt(q * (2 - q))
        taper = 1 - (1 - wt) * np.clip((eta - en) / (1 - en), 0, 1)
        r = np.clip((eta - et) / (1 - et), 0, 1)
        g = nose * taper * np.sqrt(np.clip(1 - r * r, 0, None))
    return np.where(inside, g, 0.0)


def _along(ge: dict, xi, L):
    """R(xi) T(eta): the speed along the centreline over u_p."""
    xi = np.asarray(xi, float)
    eta = xi / L
    f = np.ones_like(xi)
    if ge["delta"] > 0:
        f = np.sin(0.5 * np.pi * np.clip(xi / (ge["delta"] * L), 0, 1))
    if ge["tail"]:
        r = np.clip((eta - ge["eta_d"]) / (1 - ge["eta_d"]), 0, 1)
        f = f * np.cos(0.5 * np.pi * r) ** ge["p_tail"]
    return f


def speed_field(ge: dict, t: float, s: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Surface speed u [px frame-1] at down-slope `s`, across `c` [px], time `t` [frames]."""
    xf = float(_front(ge, t))
    W, L = _sizes(ge, xf)
    xi = xf - s
    b = W * _g(ge, xi / L)
    cp = c - ge["c0"]
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(b > 0, 1 - (cp / np.where(b > 0, b, 1)) ** 2, -1.0)
    ok = (q > 0) & (xi > 0) & (xi < L)
    prof = np.where(ok, np.clip(q, 0, None) ** ge["alpha"], 0.0)
    return ge["U_p"] * _along(ge, xi, L) * prof


def footprint_truth(ge: dict, t: np.ndarray, n_s: int, n_c: int, level: float = 0.0) -> dict:
    """Area [px2], length, width [px] per frame of ``u > level * u_p`` clipped to the view
    ``[-0.5, n - 0.5]``, by quadrature over xi (1/8 px)."""
    out = {k: np.zeros(len(t)) for k in ("area", "length", "width")}
    for i, tt in enumerate(np.asarray(t, float)):
        xf = float(_front(ge, tt))
        W, L = _sizes(ge, xf)
        if xf < -0.5 or L <= 0:
            continue
        xi = np.arange(0.0625, L, 0.125)
        s = xf - xi
        b = W * _g(ge, xi / L)
        f = _along(ge, xi, L)
        if level > 0:
            with np.errstate(divide="ignore", invalid="ignore"):
                frac = np.where(f > level, 1 - (level / f) ** (1 / ge["alpha"]) if ge["alpha"] > 0
                                else 1.0, 0.0)
            b = b * np.sqrt(np.clip(frac, 0, 1))
        lo = np.maximum(ge["c0"] - b, -0.5)
        hi = np.minimum(ge["c0"] + b, n_c - 0.5)
        chord = np.clip(hi - lo, 0, None) * ((s > -0.5) & (s < n_s - 0.5)) * (b > 0)
        if not chord.any():
            continue
        out["area"][i] = chord.sum() * 0.125
        k = np.flatnonzero(chord > 0)
        out["length"][i] = (k[-1] - k[0] + 1) * 0.125
        out["width"][i] = chord.max()
    return out


# --------------------------------------------------------------------------- grains
def grain_texture(shape: tuple[int, int], rng: np.random.Generator, *, grain_px: float,
                  poly: float, irregular: bool, lit: bool, specular: bool, shadows: bool,
                  packing: float, light_az: float, light_el: float = 0.6) -> np.ndarray:
    """An image [0, 1] (rows across, cols down-slope) of randomly piled grains: a height
    field of sphere caps (max over the grains: occlusion), lit from azimuth `light_az`
    [rad] and elevation `light_el` [rad]: Lambert shading, a Blinn-Phong highlight
    (`specular`), cast shadows by marching the height field toward the light.

    Returns the image, the column and row of the centre of the grain seen at each pixel
    (-1e6 on gaps) and its id (-1 on gaps), float32 (for nearest-neighbour remaps)."""
    ny, nx = shape
    r_mean = 0.5 * grain_px
    n = int(packing * ny * nx / (math.pi * r_mean**2) * 1.3)
    r = r_mean * (np.exp(rng.normal(0, poly, n)) if poly > 0 else rng.normal(1, 0.04, n))
    r = np.clip(r, 0.6, 2 * r_mean)
    cy = rng.uniform(-2, ny + 2, n)
    cx = rng.uniform(-2, nx + 2, n)
    base = rng.uniform(0, 0.3, n) * r
    alb = rng.uniform(0.55, 1.0, n) if poly > 0 else rng.uniform(0.85, 1.0, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    R = math.ceil(r.max() * 1.25) + 1
    H = np.zeros(ny * nx, np.float32)
    ID = np.full(ny * nx, -1, np.int64)
    iy0, ix0 = np.floor(cy).astype(int), np.floor(cx).astype(int)
    for dy in range(-R, R + 1):
        for dx in range(-R, R + 1):
            py, px = iy0 + dy, ix0 + dx
            ok = (py >= 0) & (py < ny) & (px >= 0) & (px < nx)
            ey, ex = py[ok] + 0.5 - cy[ok] - 0.5, px[ok] + 0.5 - cx[ok] - 0.5
            rr = r[ok]
            if irregular and poly > 0:
                phi = np.arctan2(ey, ex)
                rr = rr * (1 + 0.15 * np.cos(3 * phi + ph[ok]) + 0.08 * np.cos(5 * phi + 2 * ph[ok]))
            d2 = ey * ey + ex * ex
            z = base[ok] + np.sqrt(np.clip(rr * rr - d2, 0, None))
            inside = d2 < rr * rr
            idx = (py[ok] * nx + px[ok])[inside]
            z = z[inside].astype(np.float32)
            gid = np.flatnonzero(ok)[inside]
            np.maximum.at(H, idx, z)
            win = z >= H[idx]
            ID[idx[win]] = gid[win]
    H = H.reshape(ny, nx)
    ID = ID.reshape(ny, nx)
    A = np.where(ID >= 0, alb[np.clip(ID, 0, None)], 0.0)
    cxm = np.where(ID >= 0, cx[np.clip(ID, 0, None)], -1e6).astype(np.float32)
    cym = np.where(ID >= 0, cy[np.clip(ID, 0, None)], -1e6).astype(np.float32)
    idm = ID.astype(np.float32)
    if not lit:
        img = 0.08 + 0.8 * A * (ID >= 0)
        return cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.5), cxm, cym, idm
    gy, gx = np.gradient(H.astype(np.float64))
    nz = 1.0 / np.sqrt(1 + gx * gx + gy * gy)
    nxv, nyv = -gx * nz, -gy * nz
    l = np.array([math.cos(light_el) * math.cos(light_az), math.cos(light_el) * math.sin(light_az),
                  math.sin(light_el)])
    diff = np.clip(nxv * l[0] + nyv * l[1] + nz * l[2], 0, None)
    img = 0.06 + 0.85 * A * diff
    if specular:
        h = l + np.array([0, 0, 1.0])
        h /= np.linalg.norm(h)
        spec = np.clip(nxv * h[0] + nyv * h[1] + nz * h[2], 0, None) ** 40
        img = img + 0.6 * spec * (ID >= 0)
    if shadows:
        sh = np.zeros_like(H)
        tan_el = math.tan(light_el)
        for k in (1, 2, 3, 4):
            oy, ox = round(k * math.sin(light_az)), round(k * math.cos(light_az))
            Hs = np.roll(np.roll(H, -oy, axis=0), -ox, axis=1)
            sh = np.maximum(sh, (Hs - H - k * tan_el * 0.35 > 0.3).astype(np.float32))
        img = img * (1 - 0.55 * sh)
    return cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.5), cxm, cym, idm


# --------------------------------------------------------------------------- render
def _stretch(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(dA/ds, dA/dc) of the material map: dA/ds < 1 stretched, > 1 compressed, clipped
    to [0.15, 4]; dA/dc the shear across."""
    Js = np.clip(cv2.blur(np.gradient(A, axis=1), (5, 1)), 0.15, 4.0)
    Jc = cv2.blur(np.gradient(A, axis=0), (1, 5))
    return Js, Jc


def _grains(tex, ax, ay, J, under):
    """Texture `tex` = (image, centre column, centre row, id) seen through the material
    map `ax` (texture columns, rows `ay`), each grain keeping its shape: the grain seen at
    a pixel is drawn undistorted about its current centre (the map's local Jacobian
    `J` = (dA/ds, dA/dc) undone), and the layer `under` shows where that falls off the
    grain (gaps open where the flow stretches or shears)."""
    img, cxm, cym, idm = tex
    Js, Jc = J
    id0 = cv2.remap(idm, ax, ay, cv2.INTER_NEAREST)
    cx = cv2.remap(cxm, ax, ay, cv2.INTER_NEAREST)
    cy = cv2.remap(cym, ax, ay, cv2.INTER_NEAREST)
    a2 = cx - (cx - ax - Jc * (cy - ay)) / Js
    a2 = np.where(id0 >= 0, a2, ax).astype(np.float32)
    id2 = cv2.remap(idm, a2, ay, cv2.INTER_NEAREST)
    val = cv2.remap(img, a2, ay, cv2.INTER_LINEAR)
    return np.where((id2 == id0) & (id0 >= 0), val, under)


def _to_raw(img: np.ndarray, ds: str) -> np.ndarray:
    """Calibrated (c, s) image -> raw sensor orientation for down-slope `ds`."""
    if ds == "+x":
        return img
    if ds == "-x":
        return img[:, ::-1]
    if ds == "+y":
        return img.T
    return img[:, ::-1].T


def render_blind(
    kind: Literal["sand", "beads"] = "sand",
    *,
    seed: int,
    n_s: int = 384,
    n_c: int = 192,
    n_frames: int = 200,
    fps: float = 1000.0,
    m_per_px: float = 1.0e-4,
    look: Blind | None = None,
) -> tuple[xr.DataArray, Calibration, dict]:
    """Render raw top-view footage of one avalanche and its truth.

    Parameters
    ----------
    kind : {"sand", "beads"}
        sand: a shock front overrun by the flowing layer (``u_p > u_f``), polydisperse
        irregular grains; beads: a continuous front with an acceleration ramp
        (``u_p < u_f``), monodisperse spheres with a specular highlight.
    seed : int
        Seeds everything (textures, geometry, noise, shake).
    n_s, n_c : int
        Field size down-slope and across [px] (the raw frame is (n_c, n_s) for an x
        down-slope axis, (n_s, n_c) for y).
    n_frames : int
        Frames; the front speed is set so the avalanche has left by the last one.
    fps : float
        Frame rate [s-1].
    m_per_px : float
        Scale [m px-1].
    look : Blind, optional
        The features (default :class:`Blind`, sand/beads grain defaults applied).

    Returns
    -------
    raw : DataArray (t, y, x), uint8 or uint16 counts, coord ``frame``
    cal : Calibration
    truth : dict
        SI: ``u_f``, ``u_p`` [m s-1], ``u_p_over_u_f``, ``regime`` ("roll" for sand,
        "flood" for beads), ``area_max`` [m2], ``length_max``, ``width_max`` [m] (u > 0)
        and ``*_10`` (u >= 0.1 u_p), ``m_per_px``, ``fps``, ``downslope``, plus the
        per-frame series ``series`` (px units) and the geometry ``geometry``.
    """
    lk = look or Blind()
    if kind == "beads" and look is None:
        lk = dataclasses.replace(lk, poly=0.0, irregular=False)
    if kind == "sand":
        lk = dataclasses.replace(lk, specular=False) if look is None else lk
    rng = np.random.default_rng(seed)
    wall_side = int(rng.integers(0, 2))
    ge = geometry(kind, rng, n_s, n_c, n_frames, lk, wall_side)
    K = max(1, int(lk.subframes))
    n_exp = max(1, round(lk.exposure * K)) if lk.exposure > 0 else 1
    k_ro = round(lk.rolling * K)
    az = rng.uniform(0, 2 * np.pi)
    # the advected grid reaches E px up-slope of the view: everything the footprint
    # covers from frame 0 on; textures reach further up by the largest displacement
    E = math.ceil(ge["U_f"] * ge["t0"] + ge["L0"] * (1 + ge["gl"]) + 4 * lk.grain_px + 8)
    if kind == "sand":
        disp = ge["U_p"] * n_frames
    else:
        disp = min(ge["U_p"] * n_frames, ge["ratio"] / (1 - ge["ratio"]) * 1.3 * ge["L0"]
                   * (1 + ge["gl"]) + 20) if ge["ratio"] < 1 else ge["U_p"] * n_frames
    pad_up = int(E + disp + 4 * lk.grain_px + 16)
    m = 8
    tex_kw = {"grain_px": lk.grain_px, "poly": lk.poly, "irregular": lk.irregular, "lit": lk.lit,
                  "specular": lk.specular, "shadows": lk.shadows, "light_az": az}
    bed = grain_texture((n_c + 2 * m, n_s + 2 * m + pad_up), rng, packing=0.95, **tex_kw)
    if kind == "sand":
        body = grain_texture((n_c + 2 * m, n_s + 2 * m + pad_up), rng,
                             packing=lk.body_packing, **tex_kw)
    else:
        body = bed
    off = m + pad_up                                        # texture column of s = 0
    # static structures (calibrated frame), jittered with the camera
    struct_a = np.ones((n_c + 2 * m, n_s + 2 * m), np.float32)    # multiplicative
    struct_b = np.zeros_like(struct_a)                             # additive
    if lk.wall:
        w = lk.wall + m
        sl = slice(0, w) if wall_side == 0 else slice(n_c + 2 * m - w, None)
        struct_a[sl] = 0.0
        struct_b[sl] = 0.05 + 0.02 * rng.random(struct_a[sl].shape)
        rim = w - 1 if wall_side == 0 else n_c + 2 * m - w
        struct_b[rim] = 0.7
    if lk.ruler:
        side = slice(n_c + 2 * m - 14 - m, n_c + m) if wall_side == 0 else slice(m, m + 14)
        struct_a[side] = 0.0
        struct_b[side] = 0.8
        ticks = np.arange(m, n_s + m, max(4, round(1e-3 / m_per_px)))
        rows = np.arange(side.start, side.stop)
        row_t = rows[:5] if wall_side == 1 else rows[-5:]
        for j, tc in enumerate(ticks):
            ln = 10 if j % 10 == 0 else (7 if j % 5 == 0 else 4)
            rr = rows[:ln] if wall_side == 1 else rows[-ln:]
            struct_b[rr, tc] = 0.1
        del row_t
    # lighting and fixed pattern in raw orientation
    raw_shape = (n_c, n_s) if lk.downslope[1] == "x" else (n_s, n_c)
    yy, xx = np.mgrid[0:raw_shape[0], 0:raw_shape[1]].astype(np.float32)
    ry = (yy - raw_shape[0] / 2) / (raw_shape[0] / 2)
    rx = (xx - raw_shape[1] / 2) / (raw_shape[1] / 2)
    ga = rng.uniform(0, 2 * np.pi)
    light = (1 - lk.vignette * 0.5 * (rx**2 + ry**2)) * (
        1 + lk.gradient * 0.5 * (np.cos(ga) * rx + np.sin(ga) * ry))
    gain = light * (1 + lk.prnu * rng.standard_normal(raw_shape).astype(np.float32))
    hot_idx = rng.integers(0, raw_shape[0] * raw_shape[1], lk.hot)
    shake = np.zeros((n_frames * K + K * (2 + k_ro) + n_exp, 2))
    if lk.jitter > 0:
        wn = rng.standard_normal(shake.shape)
        sm = cv2.GaussianBlur(wn, (1, 0), sigmaX=1, sigmaY=2.0 * K).astype(float)
        sm = sm / (sm.std(axis=0) + 1e-12) * lk.jitter
        shake = sm
    # the advection state, on s in [-E, n_s)
    Ns = n_s + E
    cgrid, sgrid = np.mgrid[0:n_c, 0:Ns].astype(np.float32)
    sgrid -= E
    A = sgrid.copy()                                        # material coordinate
    covered = np.zeros((n_c, Ns), bool)
    dt = 1.0 / K
    vs = np.s_[:, E:]                                       # the view
    _cgv, _sgv = cgrid[vs], sgrid[vs]

    A2 = sgrid.copy()
    half = 20 * K                                           # substeps between renewals
    span = max(pad_up - E - int(ge["U_p"] * 45) - 40, 1)
    # the still scene (bed and structures) and the canvas: only the footprint's box is
    # re-rendered each substep; the shake moves the whole composed image
    still = (bed[0][m:m + n_c, off:off + n_s] * struct_a[m:m + n_c, m:m + n_s]
             + struct_b[m:m + n_c, m:m + n_s]).astype(np.float32)
    canvas = still.copy()

    def sub_image(j: int) -> np.ndarray:
        nonlocal A, A2, covered
        t = j * dt                                          # time of substep j [frames]
        xf = float(_front(ge, t))
        W, L = _sizes(ge, xf)
        # rows and columns that can move: the bounding box (grid columns)
        c_lo = max(0, int(ge["c0"] - W - 2))
        c_hi = min(n_c, int(ge["c0"] + W + 3))
        s_lo = max(0, int(xf - L - 2) + E)
        s_hi = min(Ns, int(xf + ge["U_p"] * dt + 3) + E)
        um = None
        if c_hi > c_lo and s_hi > s_lo:
            ss = sgrid[c_lo:c_hi, s_lo:s_hi]
            cc = cgrid[c_lo:c_hi, s_lo:s_hi]
            u1 = speed_field(ge, t + 0.5 * dt, ss, cc)
            um = speed_field(ge, t + 0.5 * dt, ss - 0.5 * dt * u1, cc).astype(np.float32)
            if um.any():
                mx = (ss + E - um * dt).astype(np.float32)
                my = cc - c_lo
                A[c_lo:c_hi, s_lo:s_hi] = cv2.remap(A[c_lo:c_hi], mx, my, cv2.INTER_LINEAR,
                                                    borderMode=cv2.BORDER_REPLICATE)
                if kind == "sand":
                    A2[c_lo:c_hi, s_lo:s_hi] = cv2.remap(A2[c_lo:c_hi], mx, my,
                                                         cv2.INTER_LINEAR,
                                                         borderMode=cv2.BORDER_REPLICATE)
                covered[c_lo:c_hi, s_lo:s_hi] |= um > 0
            if kind == "sand" and j and j % half == 0:
                # the surface of the flowing layer renews (grains surface and dive): the
                # older map restarts, where grains move, on another part of the texture
                k = j // half
                fresh = ss - float((k * 0.6180339887 * span) % span) - 20.0
                tgt = A if k % 2 else A2
                tgt[c_lo:c_hi, s_lo:s_hi] = np.where(um > 0, fresh, tgt[c_lo:c_hi, s_lo:s_hi])
        # re-render the box (view columns, 3 px margins for the stretch's stencil)
        v_lo, v_hi = max(s_lo - 3, E) - E, min(s_hi + 3, Ns) - E
        r_lo, r_hi = max(c_lo - 3, 0), min(c_hi + 3, n_c)
        if um is not None and v_hi - v_lo >= 3 and r_hi - r_lo >= 3:
            rr, gc = slice(r_lo, r_hi), slice(v_lo + E, v_hi + E)
            mapy = (cgrid[rr, gc] + m).astype(np.float32)
            st = still[rr, v_lo:v_hi]
            if kind == "sand":
                # the two maps' less stretched one, per pixel
                J1, J2 = _stretch(A[rr, gc]), _stretch(A2[rr, gc])
                use2 = J2[0] / (1 + np.abs(J2[1])) > J1[0] / (1 + np.abs(J1[1]))
                ax = (np.where(use2, A2[rr, gc], A[rr, gc]) + off).astype(np.float32)
                Jb = (np.where(use2, J2[0], J1[0]), np.where(use2, J2[1], J1[1]))
                flow = _grains(body, ax, mapy, Jb, 0.5 * st)
                canvas[rr, v_lo:v_hi] = np.where(covered[rr, gc], flow, st)
            else:
                ax = (A[rr, gc] + off).astype(np.float32)
                canvas[rr, v_lo:v_hi] = _grains(bed, ax, mapy, _stretch(A[rr, gc]), 0.3 * st)
        img = canvas
        if lk.flow_gain != 1.0 and um is not None:
            img = canvas.copy()
            b0, b1 = max(s_lo, E), s_hi
            if b1 > b0:
                rel = np.sqrt(np.clip(um[:, b0 - s_lo:b1 - s_lo] / max(ge["U_p"], 1e-9), 0, 1))
                img[c_lo:c_hi, b0 - E:b1 - E] *= 1 + (lk.flow_gain - 1) * rel
        dy, dx = shake[j]
        if dx or dy:
            img = cv2.warpAffine(img, np.float32([[1, 0, -dx], [0, 1, -dy]]), (n_s, n_c),
                                 flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        return _to_raw(img, lk.downslope)

    bits = int(lk.bit_depth)
    top = 2**bits - 1
    dtype = np.uint8 if bits == 8 else np.uint16
    out = np.empty((n_frames,) + raw_shape, dtype)
    buf: dict[int, np.ndarray] = {}
    nxt = 0
    ro_k = np.round(np.arange(raw_shape[0]) / raw_shape[0] * k_ro).astype(int)
    for f in range(n_frames):
        need = f * K + k_ro + n_exp
        while nxt < need:
            buf[nxt] = sub_image(nxt)
            nxt += 1
        fr = np.empty(raw_shape, np.float32)
        for k in np.unique(ro_k):
            rows = ro_k == k
            acc = sum(buf[f * K + k + e][rows] for e in range(n_exp))
            fr[rows] = acc / n_exp
        for key in [k for k in buf if k < (f + 1) * K]:
            del buf[key]
        sig = np.clip(fr * gain, 0, None)
        # shot (variance sig / full_well, in full-scale units) and read noise, one draw
        var = (sig / lk.full_well if lk.full_well > 0 else 0.0) + lk.read_noise**2
        if lk.full_well > 0 or lk.read_noise > 0:
            sig = sig + np.sqrt(var) * rng.standard_normal(raw_shape, dtype=np.float32)
        dn = lk.black + sig * 0.85 * (top - lk.black)
        dn.reshape(-1)[hot_idx] = top * 0.9
        out[f] = np.clip(np.round(dn), 0, top).astype(dtype)
    if lk.h264_crf and bits == 8:
        out = _h264(out, lk.h264_crf)
    raw = xr.DataArray(out, dims=("t", "y", "x"),
                       coords={"frame": ("t", np.arange(n_frames))},
                       attrs={"fps": float(fps), "units": "counts"})
    cal = Calibration(fps=fps, m_per_px=m_per_px, theta_deg=36.8 if kind == "sand" else 24.3,
                      downslope=lk.downslope)
    truth = _truth(ge, n_frames, n_s, n_c, fps, m_per_px, kind, lk)
    return raw, cal, truth


def _truth(ge, n_frames, n_s, n_c, fps, mpp, kind, lk) -> dict:
    t = np.arange(n_frames, dtype=float)
    st = footprint_truth(ge, t, n_s, n_c)
    st10 = footprint_truth(ge, t, n_s, n_c, level=0.1)
    xf = _front(ge, t)
    front_in = int(np.sum((xf > 0) & (xf < n_s - 1)))
    tr = {"u_f": ge["U_f"] * mpp * fps, "u_p": ge["U_p"] * mpp * fps, "u_p_over_u_f": ge["ratio"],
              "regime": "roll" if kind == "sand" else "flood",
              "area_max": float(st["area"].max()) * mpp**2, "length_max": float(st["length"].max()) * mpp,
              "width_max": float(st["width"].max()) * mpp,
              "area_max_10": float(st10["area"].max()) * mpp**2,
              "length_max_10": float(st10["length"].max()) * mpp,
              "width_max_10": float(st10["width"].max()) * mpp,
              "m_per_px": mpp, "fps": fps, "downslope": lk.downslope, "front_in": front_in,
              "series": {k: v.tolist() for k, v in st.items()},
              "geometry": {k: (float(v) if isinstance(v, (int, float, np.floating)) else v)
                        for k, v in ge.items()}}
    return tr


def _h264(frames: np.ndarray, crf: int) -> np.ndarray:
    """Encode/decode through H.264 (PyAV, yuv420p, the luma plane back)."""
    import av

    n, h, w = frames.shape
    H, Wd = h + (h % 2), w + (w % 2)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "clip.mp4")
        with av.open(path, "w") as c:
            st = c.add_stream("libx264", rate=100)
            st.width, st.height, st.pix_fmt = Wd, H, "yuv420p"
            st.options = {"crf": str(int(crf)), "preset": "veryfast"}
            for f in frames:
                img = np.zeros((H, Wd), np.uint8)
                img[:h, :w] = f
                yuv = np.concatenate([img, np.full((H // 2, Wd), 128, np.uint8)])
                vf = av.VideoFrame.from_ndarray(yuv.reshape(H * 3 // 2, Wd), format="yuv420p")
                for p in st.encode(vf):
                    c.mux(p)
            for p in st.encode():
                c.mux(p)
        out = []
        with av.open(path) as c:
            for vf in c.decode(video=0):
                out.append(vf.to_ndarray(format="gray")[:h, :w])
    return np.stack(out[:n])
