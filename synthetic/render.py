"""Top-view rendering: a granular surface whose grains move with the prescribed u_s.

The surface is a set of grains (2-6 px blobs, random grey levels, shaded like lit spheres)
on a rough, darker background. Static grains are drawn once into a *bed* image; a grain
starts moving when the surface velocity at its position becomes non-zero (it is then taken
out of the bed and drawn every frame at its own position), and is drawn back into the bed
where it stops. Moving grains follow ``dx/dt = u_s(x, y, t)`` exactly (RK4 sub-steps; in
the u_p window u_s is constant, so their displacement is exactly u_p dt). At a sand front
(u_s jumps from u_p to 0) a grain is buried under the front or, with probability
``throw_fraction``, thrown ahead of it and slides to rest. Where the flow stretches or
compresses the surface, grains surface from below or dive under it so that the surface
density stays that of the static layer (never inside the u_p window, so tracked grains
there live on). Each grain is blurred along its motion over the exposure; the flowing
region is brighter in proportion to (h - h_s)/(h_m - h_s).

Grains are splatted from a precomputed bank of sprites (radius x blur x 1/8-px phase)
with one ``numpy.bincount`` per frame, so a frame costs O(moving grains + pixels).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from synthetic.scene import Avalanche, surface_velocity

__all__ = ["BLUR_STEP", "N_PHASE", "TopView", "splat", "sprite_bank"]

N_PHASE = 8
"""Sub-pixel phases per axis of the sprite bank: centres are exact to 1/16 px."""
BLUR_STEP = 0.5
"""Motion-blur length step of the sprite bank [px]."""
N_BLUR = 9
_SPRITE = (9, 15)  # rows (across), columns (down-slope): radius <= 3 px plus blur <= 4 px
_MARGIN = 10  # canvas margin [px] >= sprite half-size
_RADII = np.array([1.0, 1.4, 1.8, 2.2, 2.6, 3.0])


@functools.lru_cache(maxsize=2)
def sprite_bank(n_phase: int = N_PHASE) -> np.ndarray:
    """Grain sprites, shape (radius, blur, phase_y, phase_x, 9, 15), float32.

    A grain of radius ``_RADII[r]`` [px] centred at (phase_y/n, phase_x/n) [px] from the
    sprite's centre pixel, blurred uniformly along x over ``blur * BLUR_STEP`` px: the mean
    of a lit-sphere profile over 8 x 8 samples per pixel. Sprites keep their centroid at
    the grain centre (the blur is symmetric).
    """
    sy, sx = _SPRITE
    n = n_phase
    pad = n  # one pixel of fine samples on every side, for the phase shifts
    fy = (np.arange(sy * n + 2 * pad) + 0.5) / n - sy / 2 - 1.0
    fx = (np.arange(sx * n + 2 * pad) + 0.5) / n - sx / 2 - 1.0
    d2 = fy[:, None] ** 2 + fx[None, :] ** 2
    bank = np.zeros((len(_RADII), N_BLUR, n, n, sy, sx), dtype=np.float32)
    for ri, r in enumerate(_RADII):
        u = np.clip(1.0 - d2 / r**2, 0.0, None)
        prof = np.sqrt(u) * (0.65 + 0.35 * u)  # hemisphere lit from above, brighter centre
        for bi in range(N_BLUR):
            width = int(round(bi * BLUR_STEP * n))
            blurred = (
                ndimage.uniform_filter1d(prof, size=width + 1, axis=1, mode="constant")
                if width
                else prof
            )
            for py in range(n):
                oy = pad - py
                for px in range(n):
                    ox = pad - px
                    win = blurred[oy : oy + sy * n, ox : ox + sx * n]
                    bank[ri, bi, py, px] = win.reshape(sy, n, sx, n).mean(axis=(1, 3))
    return bank


def splat(
    shape: tuple[int, int],
    y: np.ndarray,
    x: np.ndarray,
    radius: np.ndarray,
    blur: np.ndarray,
    weight: np.ndarray,
    *,
    bank: np.ndarray | None = None,
    out: np.ndarray | None = None,
    sign: float = 1.0,
) -> np.ndarray:
    """Sum of grain sprites on a canvas.

    Parameters
    ----------
    shape : (ny, nx)
        Canvas [px]; grains whose sprite leaves it are dropped.
    y, x : arrays (n,)
        Grain centres [px] in canvas pixel coordinates.
    radius, blur : int arrays (n,)
        Sprite-bank indices.
    weight : array (n,)
        Grain contrast [1].
    out : array (ny, nx), float32, optional
        Canvas to add to (in place); a new zero canvas by default.
    sign : float
        +1 adds the sprites, -1 removes them.

    Returns
    -------
    array (ny, nx), float32
        `out` (or the new canvas).
    """
    bank = sprite_bank() if bank is None else bank
    ny, nx = shape
    img = np.zeros(shape, dtype=np.float32) if out is None else out
    sy, sx = _SPRITE
    n = bank.shape[2]
    qy = np.rint(np.asarray(y) * n).astype(np.int64)
    qx = np.rint(np.asarray(x) * n).astype(np.int64)
    iy, py = np.divmod(qy, n)
    ix, px = np.divmod(qx, n)
    ok = (iy >= sy // 2) & (iy < ny - sy // 2) & (ix >= sx // 2) & (ix < nx - sx // 2)
    if not ok.any():
        return img
    iy, ix, py, px = iy[ok], ix[ok], py[ok], px[ok]
    sprites = bank[np.asarray(radius)[ok], np.asarray(blur)[ok], py, px]  # (m, sy, sx)
    w = sprites * (np.asarray(weight, dtype=np.float32)[ok] * np.float32(sign))[:, None, None]
    # accumulate on the grains' bounding box only (moving grains cover a small part)
    i0, i1 = int(iy.min()) - sy // 2, int(iy.max()) + sy // 2 + 1
    j0, j1 = int(ix.min()) - sx // 2, int(ix.max()) + sx // 2 + 1
    bw = j1 - j0
    offs = (np.arange(sy)[:, None] - sy // 2) * bw + (np.arange(sx)[None, :] - sx // 2)
    idx = ((iy - i0) * bw + (ix - j0))[:, None] + offs.ravel()[None, :]
    acc = np.bincount(idx.ravel(), weights=w.reshape(-1), minlength=(i1 - i0) * bw)
    img[i0:i1, j0:j1] += acc.reshape(i1 - i0, bw).astype(np.float32)
    return img


KNEE = 0.8
"""Scene radiance above which crowded, bright grains are compressed smoothly [1]."""
CEILING = 1.2
"""Radiance the compression tends to (below the camera's white, 1.25) [1]."""


def _soft_clip(img: np.ndarray) -> None:
    """Compress radiance above KNEE towards CEILING in place (overlapping grains add up)."""
    e = img - np.float32(KNEE)  # branch-free: a few full-array passes beat a boolean mask
    np.maximum(e, 0, out=e)
    img -= e
    d = e * np.float32(1.0 / (CEILING - KNEE))
    d += 1
    np.divide(e, d, out=e)
    img += e


@dataclass
class _Grains:
    """Struct of arrays of grains (positions in canvas px)."""

    x: np.ndarray
    y: np.ndarray
    r: np.ndarray
    c: np.ndarray

    @classmethod
    def empty(cls) -> _Grains:
        return cls(np.zeros(0), np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.float32))

    def take(self, m: np.ndarray) -> _Grains:
        return _Grains(self.x[m], self.y[m], self.r[m], self.c[m])

    def __len__(self) -> int:
        return len(self.x)


def _concat(a: _Grains, b: _Grains) -> _Grains:
    return _Grains(
        np.concatenate([a.x, b.x]),
        np.concatenate([a.y, b.y]),
        np.concatenate([a.r, b.r]),
        np.concatenate([a.c, b.c]),
    )


class TopView:
    """Renders the top view frame by frame (float32 scene radiance, about 0..1).

    Parameters
    ----------
    avalanches : list of Avalanche
    shape : (n_across, n_down)
        Canonical frame [px] (rows across, columns down-slope).
    m_per_px : float
        Scale [m px-1].
    fps, exposure_s : float
        Frame rate [s-1] and exposure [s] (motion blur).
    h_s : float
        Static-layer thickness [m].
    rng : numpy Generator
    grain_px : (min, max)
        Grain diameters [px].
    brightness : float
        Relative brightening of the flowing region at h = h_m [1].
    spin_up : float
        Seconds simulated before the first frame so that the first frame already shows a
        developed avalanche.
    density : float
        Surface grains per px2.
    fluctuation : float
        Rms relative spread of the moving grains' speeds (each grain keeps its own factor,
        1 + N(0, fluctuation) truncated at +-0.5, so the mean is exactly u_s) and of their
        cross-slope jostling per frame; 0: the surface moves rigidly with u_s.
    """

    def __init__(
        self,
        avalanches: list[Avalanche],
        *,
        shape: tuple[int, int],
        m_per_px: float,
        fps: float,
        exposure_s: float,
        h_s: float,
        rng: np.random.Generator,
        grain_px: tuple[float, float] = (2.0, 6.0),
        brightness: float = 0.3,
        spin_up: float = 0.0,
        density: float = 0.08,
        fluctuation: float = 0.0,
    ) -> None:
        self.avs = list(avalanches)
        self.na, self.nd = shape
        self.mpp = float(m_per_px)
        self.fps = float(fps)
        self.exposure = float(exposure_s)
        self.h_s = float(h_s)
        self.rng = rng
        self.brightness = float(brightness)
        self.canvas = (self.na + 2 * _MARGIN, self.nd + 2 * _MARGIN)
        self.bank = sprite_bank()
        r_ok = np.flatnonzero(
            (2 * _RADII >= grain_px[0] - 1e-9) & (2 * _RADII <= grain_px[1] + 1e-9)
        )
        self.r_choices = r_ok if len(r_ok) else np.arange(len(_RADII))
        self.density = float(density)  # grains per px2 of the surface
        self.fluctuation = float(fluctuation)
        self.cell = 8
        self.background = self._background()
        self.static = self._new_grains(
            self.density * self.canvas[0] * self.canvas[1],
            (0.0, self.canvas[0]),
            (0.0, self.canvas[1]),
        )
        self.bed = self.background + splat(
            self.canvas,
            self.static.y,
            self.static.x,
            self.static.r,
            np.zeros(len(self.static), np.int64),
            self.static.c,
            bank=self.bank,
        )
        # the bed as it is displayed (highlights compressed), kept up to date where it changes
        self.bed_view = self.bed.copy()
        _soft_clip(self.bed_view)
        self.moving = _Grains.empty()
        self.life = np.zeros(0)  # 0..1 fade of each moving grain
        self.fade = np.zeros(0)  # per-frame change of life (+ surfacing, - diving)
        self.thrown = np.zeros(0, bool)
        self.vx = np.zeros(0)  # thrown grains: speed [px s-1]
        self.decel = np.zeros(0)  # thrown grains: deceleration [px s-2]
        self.phi = np.zeros(0)  # each moving grain's speed factor (mean 1; all 1 when rigid)
        self.t = -float(spin_up)
        self._activate()
        # spin-up in steps of 4 frames (before t = 0 nothing is measured)
        n_spin = int(math.ceil(spin_up * self.fps / 4))
        for k in range(n_spin):
            self._advance(-spin_up + (k + 1) * spin_up / n_spin)

    # ------------------------------------------------------------------ set-up
    def _background(self) -> np.ndarray:
        """Rough dark background: smoothed noise around 0.16 (float32, canvas shape)."""
        rng = self.rng
        coarse = ndimage.gaussian_filter(rng.standard_normal(self.canvas), 3.0) * 6.0
        fine = ndimage.gaussian_filter(rng.standard_normal(self.canvas), 0.8) * 0.8
        return (0.16 + 0.03 * coarse + 0.02 * fine).astype(np.float32)

    def _new_grains(
        self,
        n: float,
        yr: tuple[float, float],
        xr: tuple[float, float],
        *,
        count: int | None = None,
    ) -> _Grains:
        rng = self.rng
        k = int(rng.poisson(n)) if count is None else int(count)
        return _Grains(
            x=rng.uniform(xr[0], xr[1], k),
            y=rng.uniform(yr[0], yr[1], k),
            r=rng.choice(self.r_choices, k).astype(np.int64),
            c=rng.uniform(0.25, 0.75, k).astype(np.float32),
        )

    # ------------------------------------------------------------------ kinematics
    def _to_m(self, xpx: np.ndarray, ypx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (xpx - _MARGIN) * self.mpp, (ypx - _MARGIN) * self.mpp

    def _u_px(self, xpx: np.ndarray, ypx: np.ndarray, t: float) -> np.ndarray:
        """u_s at canvas positions [px s-1]."""
        xm, ym = self._to_m(xpx, ypx)
        return surface_velocity(self.avs, xm, ym, t) / self.mpp

    def _boxes(self) -> list[tuple[float, float, float, float]]:
        """Canvas-pixel boxes (x0, x1, y0, y1) holding each avalanche's support now."""
        out = []
        for av in self.avs:
            x0, x1, y0, y1 = av.bbox(self.t)
            out.append(
                (
                    x0 / self.mpp + _MARGIN - 1,
                    x1 / self.mpp + _MARGIN + 1,
                    y0 / self.mpp + _MARGIN - 1,
                    y1 / self.mpp + _MARGIN + 1,
                )
            )
        return out

    def _near(self, xpx: np.ndarray, ypx: np.ndarray) -> np.ndarray:
        """Points inside some avalanche's box."""
        m = np.zeros(len(xpx), bool)
        for x0, x1, y0, y1 in self._boxes():
            m |= (xpx >= x0) & (xpx <= x1) & (ypx >= y0) & (ypx <= y1)
        return m

    def _activate(self) -> None:
        """Static grains where u_s > 0 start moving (taken out of the bed)."""
        if not len(self.static) or not self.avs:
            return
        near = self._near(self.static.x, self.static.y)
        if not near.any():
            return
        go = np.zeros(len(self.static), bool)
        go[near] = self._u_px(self.static.x[near], self.static.y[near], self.t) > 0
        if not go.any():
            return
        g = self.static.take(go)
        splat(
            self.canvas,
            g.y,
            g.x,
            g.r,
            np.zeros(len(g), np.int64),
            g.c,
            bank=self.bank,
            out=self.bed,
            sign=-1.0,
        )
        self._refresh_view(g)
        self.static = self.static.take(~go)
        self._add_moving(g, life=1.0, fade=0.0)

    def _add_moving(self, g: _Grains, *, life: float, fade: float) -> None:
        n = len(g)
        self.moving = _concat(self.moving, g)
        self.life = np.concatenate([self.life, np.full(n, life)])
        self.fade = np.concatenate([self.fade, np.full(n, fade)])
        self.thrown = np.concatenate([self.thrown, np.zeros(n, bool)])
        self.vx = np.concatenate([self.vx, np.zeros(n)])
        self.decel = np.concatenate([self.decel, np.zeros(n)])
        phi = np.ones(n)
        if self.fluctuation > 0:  # symmetric truncation keeps the mean at exactly 1
            phi += np.clip(self.fluctuation * self.rng.standard_normal(n), -0.5, 0.5)
        self.phi = np.concatenate([self.phi, phi])

    def _keep(self, m: np.ndarray) -> None:
        self.moving = self.moving.take(m)
        for name in ("life", "fade", "thrown", "vx", "decel", "phi"):
            setattr(self, name, getattr(self, name)[m])

    def _deposit(self, m: np.ndarray) -> None:
        """Moving grains `m` come to rest: drawn into the bed, become static."""
        if not m.any():
            return
        g = self.moving.take(m)
        g = _Grains(g.x, g.y, g.r, (g.c * self.life[m]).astype(np.float32))
        splat(
            self.canvas,
            g.y,
            g.x,
            g.r,
            np.zeros(len(g), np.int64),
            g.c,
            bank=self.bank,
            out=self.bed,
        )
        self._refresh_view(g)
        self.static = _concat(self.static, g)
        self._keep(~m)

    def _grain_box(self, g: _Grains) -> tuple[int, int, int, int] | None:
        """Canvas rows/columns (i0, i1, j0, j1) covering the sprites of grains `g`."""
        if not len(g):
            return None
        ny, nx = self.canvas
        i0 = max(int(np.floor(g.y.min())) - 8, 0)
        i1 = min(int(np.ceil(g.y.max())) + 9, ny)
        j0 = max(int(np.floor(g.x.min())) - 8, 0)
        j1 = min(int(np.ceil(g.x.max())) + 9, nx)
        return (i0, i1, j0, j1) if i1 > i0 and j1 > j0 else None

    def _refresh_view(self, g: _Grains) -> None:
        """Recompute the displayed bed where grains `g` were added to or taken from it."""
        box = self._grain_box(g)
        if box is not None:
            i0, i1, j0, j1 = box
            view = self.bed[i0:i1, j0:j1].copy()
            _soft_clip(view)
            self.bed_view[i0:i1, j0:j1] = view

    def _advance(self, t_new: float) -> None:
        """Move every moving grain from self.t to t_new, then apply the surface rules."""
        dt = t_new - self.t
        mv = self.moving
        if len(mv):
            field = ~self.thrown
            x = mv.x.copy()
            y = mv.y
            if field.any():
                xf, yf, t0 = x[field], mv.y[field], self.t
                phi = self.phi[field]
                n_sub = 1
                h = dt / n_sub
                for k in range(n_sub):  # RK4 in time; exact where u_s is constant
                    ta = t0 + k * h
                    k1 = self._u_px(xf, yf, ta) * phi
                    k2 = self._u_px(xf + 0.5 * h * k1, yf, ta + 0.5 * h) * phi
                    k3 = self._u_px(xf + 0.5 * h * k2, yf, ta + 0.5 * h) * phi
                    k4 = self._u_px(xf + h * k3, yf, ta + h) * phi
                    # a stage beyond a sand front (u_s jumps to 0) would stall the grain
                    # there; these steps keep the speed they started with (u_s is constant
                    # behind the front, so this is exact in the u_p window)
                    jump = (k1 > 0) & ((k2 == 0) | (k3 == 0) | (k4 == 0))
                    xf = np.where(jump, xf + h * k1, xf + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))
                x[field] = xf
                if self.fluctuation > 0:  # jostling across the slope, zero mean
                    y = mv.y.copy()
                    step = self.fluctuation * np.abs(k1) * dt
                    y[field] = yf + step * self.rng.standard_normal(len(yf))
            th = self.thrown
            if th.any():
                v0 = self.vx[th]
                tau = np.minimum(dt, np.maximum(v0, 0) / np.maximum(self.decel[th], 1e-12))
                x[th] = x[th] + v0 * tau - 0.5 * self.decel[th] * tau**2
                self.vx[th] = np.where(tau < dt, 0.0, v0 - self.decel[th] * tau)
            self.moving = _Grains(x, y, mv.r, mv.c)
            self.life = np.clip(self.life + self.fade, 0.0, 1.0)
            self.fade[(self.fade > 0) & (self.life >= 1.0)] = 0.0
        self.t = t_new
        self._rules()
        self._activate()
        self._control_density()

    def _rules(self) -> None:
        """Fronts bury or throw grains, grains stop at the tail and edges, thrown grains land."""
        mv = self.moving
        if not len(mv):
            return
        gone = (self.fade < 0) & (self.life <= 0)
        if gone.any():
            self._keep(~gone)
            mv = self.moving
        if not len(mv):
            return
        u = self._u_px(mv.x, mv.y, self.t)
        xm, ym = self._to_m(mv.x, mv.y)
        ahead = np.zeros(len(mv), bool)
        throw_p = np.zeros(len(mv))
        up = np.zeros(len(mv))
        for av in self.avs:
            xi, eta = av.coords(xm, ym, self.t)
            near = (
                (np.abs(eta) < av.half_width * float(av.width_scale(self.t)))
                & (xi > 0)
                & (xi < av.window)
            )
            ahead |= near
            throw_p = np.where(near, av.throw_fraction, throw_p)
            up = np.where(near, av.u_p / self.mpp, up)
        field = ~self.thrown
        stopped = field & (u <= 0)
        front = stopped & ahead & (self.fade >= 0)
        if front.any():  # grains reaching a sand front: thrown ahead or buried under it
            idx = np.flatnonzero(front)
            throw = self.rng.random(len(idx)) < throw_p[idx]
            ti = idx[throw]
            self.thrown[ti] = True
            # thrown out of the front at 1.5-2.2 u_p, sliding 10-40 mm before they would
            # stop (they lead the front by up to ~40 % of that before it overruns them)
            self.vx[ti] = up[ti] * self.rng.uniform(1.5, 2.2, len(ti))
            dist = self.rng.uniform(10e-3, 40e-3, len(ti)) / self.mpp
            self.decel[ti] = self.vx[ti] ** 2 / (2 * dist)
            bi = idx[~throw]
            self.thrown[bi] = True  # buried: rides the front while it fades out
            self.vx[bi] = self._front_speed_px(bi)
            self.decel[bi] = 0.0
            self.fade[bi] = -0.5
        # grains that stop where there is no front (tail, lateral edges) join the bed
        rest = stopped & ~ahead & (self.fade >= 0)
        # thrown grains: back under the field when the avalanche catches them; land when stopped
        caught = self.thrown & (u > 0) & (self.fade >= 0)
        self.thrown[caught] = False
        landed = self.thrown & (self.vx <= 0) & (self.fade >= 0)
        self._deposit(rest | landed)

    def _front_speed_px(self, idx: np.ndarray) -> np.ndarray:
        if not len(idx):
            return np.zeros(0)
        xm, ym = self._to_m(self.moving.x[idx], self.moving.y[idx])
        v = np.zeros(len(idx))
        for av in self.avs:
            xi, eta = av.coords(xm, ym, self.t)
            v = np.where(np.abs(eta) < av.half_width * 2, av.u_f / self.mpp, v)
        return v

    def _control_density(self) -> None:
        """Grains surface where the flow thins the surface out and dive where it crowds it."""
        if not self.avs:
            return
        c = self.cell
        ny, nx = self.canvas
        boxes = self._boxes()
        ci0 = max(int(min(b[2] for b in boxes) // c), 0)
        ci1 = min(int(max(b[3] for b in boxes) // c) + 1, ny // c)
        cj0 = max(int(min(b[0] for b in boxes) // c), 0)
        cj1 = min(int(max(b[1] for b in boxes) // c) + 1, nx // c)
        gy, gx = ci1 - ci0, cj1 - cj0
        if gy <= 0 or gx <= 0:
            return
        cy = (np.arange(ci0, ci1) + 0.5) * c
        cx = (np.arange(cj0, cj1) + 0.5) * c
        n_in = np.zeros((gy, gx))
        uniform = np.ones((gy, gx), bool)
        for oy, ox in (
            (0.0, 0.0),
            (-c / 2 + 0.5, -c / 2 + 0.5),
            (-c / 2 + 0.5, c / 2 - 0.5),
            (c / 2 - 0.5, -c / 2 + 0.5),
            (c / 2 - 0.5, c / 2 - 0.5),
        ):
            u = self._u_px((cx + ox)[None, :], (cy + oy)[:, None], self.t)
            n_in += u > 0
            at_up = np.zeros((gy, gx), bool)
            for av in self.avs:
                at_up |= u == av.u_p / self.mpp
            uniform &= at_up
        # control the cells of the flow (by the fraction of the cell inside it), except
        # where the whole cell is in a u_p window: there the surface neither stretches
        # nor crowds, so tracked grains live on. The cells up-slope of the view are always
        # controlled: grains flow in there from the plane above the canvas (an avalanche
        # entering the view would otherwise leave a bare strip behind its front)
        inflow = (cx < _MARGIN)[None, :]
        ctrl = (n_in > 0) & (~uniform | inflow)
        if not ctrl.any():
            return
        mv = self.moving
        target = self.density * c * c * n_in / 5.0
        tol = np.sqrt(target)
        live = (self.fade >= 0) & ~self.thrown
        ci = np.floor(mv.y / c).astype(np.int64) - ci0
        cj = np.floor(mv.x / c).astype(np.int64) - cj0
        okc = live & (ci >= 0) & (ci < gy) & (cj >= 0) & (cj < gx)
        flat = np.where(okc, ci * gx + cj, gy * gx)
        counts = np.bincount(flat, minlength=gy * gx + 1)[: gy * gx].reshape(gy, gx)
        rate = 0.25
        deficit = np.where(ctrl, target - 0.5 * tol - counts, 0.0)
        excess = np.where(ctrl, counts - 1.5 * target - tol, 0.0)  # crowding allowed up to 1.5x
        if (excess > 0).any():
            p_cell = rate * np.clip(excess, 0, None) / np.maximum(counts, 1)
            p = np.where(okc, p_cell.ravel()[np.minimum(flat, gy * gx - 1)], 0.0)
            dive = self.rng.random(len(p)) < p
            self.fade[dive] = -1.0 / 3.0
        nspawn = self.rng.poisson(np.clip(deficit, 0, None) * rate)
        if nspawn.any():
            cells = np.repeat(np.arange(gy * gx), nspawn.ravel())
            k = len(cells)
            g = self._new_grains(0, (0, 1), (0, 1), count=k)
            g.y = (cells // gx + ci0 + self.rng.random(k)) * c
            g.x = (cells % gx + cj0 + self.rng.random(k)) * c
            g = g.take(self._u_px(g.x, g.y, self.t) > 0)  # cells at the edge: inside the flow only
            self._add_moving(g, life=0.0, fade=1.0 / 3.0)

    # ------------------------------------------------------------------ drawing
    def _brighten(self, img: np.ndarray) -> None:
        """img <- img (1 + b phi) + 0.3 b phi, phi = (h - h_s)/(h_m - h_s), in place, in boxes."""
        if not self.avs:
            return
        dh = max(av.dh for av in self.avs)
        for av in self.avs:
            x0, x1, y0, y1 = av.bbox(self.t)
            j0 = max(int(math.floor(x0 / self.mpp)) + _MARGIN, 0)
            j1 = min(int(math.ceil(x1 / self.mpp)) + _MARGIN + 1, self.canvas[1])
            i0 = max(int(math.floor(y0 / self.mpp)) + _MARGIN, 0)
            i1 = min(int(math.ceil(y1 / self.mpp)) + _MARGIN + 1, self.canvas[0])
            if j1 <= j0 or i1 <= i0:
                continue
            xm = (np.arange(j0, j1) - _MARGIN) * self.mpp
            ym = (np.arange(i0, i1) - _MARGIN) * self.mpp
            phi = (av.excess_height(xm[None, :], ym[:, None], self.t) / dh).astype(np.float32)
            # a dilated, flowing surface scatters more light: the grains brighten and the
            # dark gaps between them lift (so the region shows through the highlight knee)
            box = img[i0:i1, j0:j1]
            box *= 1.0 + np.float32(self.brightness) * phi
            box += np.float32(0.3 * self.brightness) * phi

    def draw(self) -> np.ndarray:
        """The scene at the current time on the canvas (float32, with margins)."""
        img = self.bed_view.copy()
        mv = self.moving
        # what changes this frame lies in the avalanches' boxes and around moving grains:
        # composite and compress the highlights there only (the rest is the displayed bed)
        boxes = [self._grain_box(mv)] if len(mv) else []
        for x0, x1, y0, y1 in self._boxes():
            boxes.append(
                (
                    max(int(y0) - 1, 0),
                    min(int(y1) + 2, self.canvas[0]),
                    max(int(x0) - 1, 0),
                    min(int(x1) + 2, self.canvas[1]),
                )
            )
        boxes = [b for b in boxes if b is not None and b[1] > b[0] and b[3] > b[2]]
        if not boxes:
            return img
        i0, i1 = min(b[0] for b in boxes), max(b[1] for b in boxes)
        j0, j1 = min(b[2] for b in boxes), max(b[3] for b in boxes)
        img[i0:i1, j0:j1] = self.bed[i0:i1, j0:j1]
        if len(mv):
            u = np.where(self.thrown, self.vx, self._u_px(mv.x, mv.y, self.t))
            blur = np.rint(np.abs(u) * self.exposure / BLUR_STEP)
            blur = np.clip(blur, 0, N_BLUR - 1).astype(np.int64)
            splat(self.canvas, mv.y, mv.x, mv.r, blur, mv.c * self.life, bank=self.bank, out=img)
        self._brighten(img)
        sub_img = img[i0:i1, j0:j1]
        _soft_clip(sub_img)
        return img

    def frames(self, n_frames: int) -> np.ndarray:
        """Render `n_frames` frames at t_k = k / fps (float32 (n, n_across, n_down))."""
        out = np.empty((n_frames, self.na, self.nd), dtype=np.float32)
        for k, frame in self.step_frames(n_frames):
            out[k] = frame
        return out

    def step_frames(self, n_frames: int, *, margin: bool = False):
        """Yield (k, canvas or frame) for k = 0..n_frames-1 without holding them all."""
        for k in range(n_frames):
            t_k = k / self.fps
            if abs(t_k - self.t) > 1e-12:
                self._advance(t_k)
            img = self.draw()
            yield k, (img if margin else img[_MARGIN:-_MARGIN, _MARGIN:-_MARGIN])


MARGIN = _MARGIN
"""Canvas margin [px] around the frame (sprites and grains entering from outside)."""
