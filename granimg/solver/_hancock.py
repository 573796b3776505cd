"""Compiled kernels of the MUSCL-Hancock scheme (numba): one step of the Saint-Venant solver.

One step, on the whole grid, in three passes over the cells (no Python loop per cell):

1. **Reconstruction and predictor** (per cell): limited slopes of the primitive variables
   ``(h, u, v)`` along each axis give the cell's face states; their conservative values
   are advanced by half a step with the cell's own flux differences and gravity (the
   Hancock predictor, Toro 2009 §14.4; in 2D both axes' differences, unsplit).  A cell
   whose predicted face depth would be negative falls back to first order (its average).
2. **Fluxes** at every face: Roe's linearisation with Harten and Hyman's entropy fix
   (transonic rarefactions split in two) where both
   sides are wet and deep enough for ``alpha`` to be constant (with constant ``alpha`` the
   Roe average ``u~ = (sqrt(hL) uL + sqrt(hR) uR)/(sqrt(hL) + sqrt(hR))``, ``h~ = (hL +
   hR)/2`` satisfies Roe's property exactly: ``Delta(alpha m^2/h + k h^2/2) = alpha (2 u~
   Delta m - u~^2 Delta h) + k h~ Delta h``); HLL with the eq. (5) speeds and dry-front
   bounds (the same flux as :func:`granimg.solver.fluxes.hll_flux`) at dry or thin faces
   and wherever Roe's intermediate depth is not positive.  Faces between two cells at rest
   (with friction) carry no mass and the mean pressure; the viscous flux is added.
3. **Update** of the conserved variables, with gravity ``g sin(theta)`` by the trapezoid
   rule and the shower's mass source.

Boundaries (outflow, periodic, wall) map ghost indices onto the grid for the slopes: an
outflow ghost repeats its boundary cell (zero gradient); a wall ghost is the mirror image of
the boundary cell's face state (normal momentum reversed); periodic wraps.  At an outflow
boundary the face's outer state is the boundary cell's own predicted face state
(transmissive: the flux there is the physical flux of that state).

Friction is not here: the caller projects the momenta afterwards (it needs the rheology).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["BC_CODES", "LIMITER_CODES", "Workspace", "hll_faces", "max_rate", "step"]

#: boundary codes of the kernels
BC_CODES = {"outflow": 0, "periodic": 1, "wall": 2}
#: limiter codes of the kernels
LIMITER_CODES = {"mc": 0, "minmod": 1, "none": 2}

_jit = nb.njit(cache=True, fastmath=False, nogil=True)


@nb.njit(cache=True, inline="always")
def _half_slope(a: float, b: float, lim: int) -> float:
    """Half the limited increment from the backward and forward differences a, b."""
    if lim == 2 or a * b <= 0.0:
        return 0.0
    m = min(abs(a), abs(b))
    if lim == 1:
        m *= 0.5
    else:
        m = min(m, 0.25 * abs(a + b))
    return math.copysign(m, a + b)


@nb.njit(cache=True, inline="always")
def _alpha_eff(h: float, alpha: float, h_alpha: float) -> tuple[float, float]:
    """Profile factor relaxed to plug flow in thin layers, and ``h d(alpha_eff)/dh``.

    ``alpha_eff = 1 + (alpha - 1) w(h / (2 h_alpha))`` with the smooth step
    ``w(s) = s^2 (3 - 2 s)`` for ``s < 1`` and 1 beyond: exactly ``alpha`` in layers deeper
    than ``2 h_alpha``, plug flow (1) as ``h -> 0``.  With a constant ``alpha > 1`` the
    rarefaction onto a dry bed has an unbounded front speed (the velocity grows like
    ``h^(1/2 - q)``, ``q = 3/2 - alpha + sqrt(alpha (alpha - 1))``), hence the relaxation.
    ``dalpha = h d(alpha)/dh`` adds ``dalpha u^2`` under the root of the eq. (5) speeds
    ``lambda± = alpha u ± sqrt((alpha (alpha - 1) + dalpha) u^2 + k h)`` (the flux
    ``alpha(h) h u^2`` has that Jacobian).
    """
    if alpha == 1.0 or h_alpha <= 0.0 or h >= 2.0 * h_alpha:
        return alpha, 0.0
    s = min(h * (0.5 / h_alpha), 1.0)
    s2 = s * s
    return 1.0 + (alpha - 1.0) * s2 * (3.0 - 2.0 * s), (alpha - 1.0) * 6.0 * s2 * (1.0 - s)


@nb.njit(cache=True, inline="always")
def _index(i: int, n: int, bc_lo: int, bc_hi: int) -> tuple[int, float]:
    """Grid index of (ghost) cell ``i`` and the sign of the normal component there."""
    if i < 0:
        if bc_lo == 1:
            return i + n, 1.0
        if bc_lo == 2:
            return -i - 1, -1.0
        return 0, 1.0
    if i >= n:
        if bc_hi == 1:
            return i - n, 1.0
        if bc_hi == 2:
            return 2 * n - 1 - i, -1.0
        return n - 1, 1.0
    return i, 1.0


@nb.njit(cache=True, inline="always")
def _phys_flux(h: float, un: float, ut: float, alpha: float, k: float, h_alpha: float
               ) -> tuple[float, float, float]:
    """Physical flux along the sweep of the state (h, normal u, tangential u)."""
    a, _ = _alpha_eff(h, alpha, h_alpha)
    m = h * un
    return m, a * m * un + 0.5 * k * h * h, a * m * ut


@nb.njit(cache=True, inline="always")
def _hll(hL, uL, vL, hR, uR, vR, alpha, k, h_alpha):
    """HLL flux of one face (see :func:`granimg.solver.fluxes.hll_flux`)."""
    aL, daL = _alpha_eff(hL, alpha, h_alpha)
    aR, daR = _alpha_eff(hR, alpha, h_alpha)
    c2L = k * hL
    c2R = k * hR
    rL = math.sqrt((aL * (aL - 1.0) + daL) * uL * uL + c2L)
    rR = math.sqrt((aR * (aR - 1.0) + daR) * uR * uR + c2R)
    auL = aL * uL
    auR = aR * uR
    sL = min(auL - rL, auR - rR, 0.0)
    sR = max(auL + rL, auR + rR, 0.0)
    if hR <= 0.0:
        sR = max(sR, uL + 2.0 * math.sqrt(c2L))
    if hL <= 0.0:
        sL = min(sL, uR - 2.0 * math.sqrt(c2R))
    mL = hL * uL
    mR = hR * uR
    fmL = auL * mL + 0.5 * c2L * hL
    fmR = auR * mR + 0.5 * c2R * hR
    inv = 1.0 / max(sR - sL, 1e-300)
    ss = sL * sR
    Fh = (sR * mL - sL * mR + ss * (hR - hL)) * inv
    Fm = (sR * fmL - sL * fmR + ss * (mR - mL)) * inv
    Fn = Fh * (aL * vL if Fh >= 0.0 else aR * vR)
    return Fh, Fm, Fn


@nb.njit(cache=True, inline="always")
def _lambda(h: float, m: float, alpha: float, k: float, sign: float) -> float:
    """lambda- (sign -1) or lambda+ (sign +1) of eq. (5) at the state (h, m), h > 0."""
    u = m / h
    return alpha * u + sign * math.sqrt(alpha * (alpha - 1.0) * u * u + k * h)


@nb.njit(cache=True, inline="always")
def _face_flux(hL, uL, vL, hR, uR, vR, alpha, k, h_alpha, h_dry):
    """Roe flux (Harten-Hyman entropy fix) with HLL at dry or thin faces and as the
    positivity fallback."""
    if hL <= h_dry or hR <= h_dry or (alpha != 1.0 and h_alpha > 0.0
                                      and min(hL, hR) < 2.0 * h_alpha):
        return _hll(hL, uL, vL, hR, uR, vR, alpha, k, h_alpha)
    sL = math.sqrt(hL)
    sR = math.sqrt(hR)
    ut = (sL * uL + sR * uR) / (sL + sR)
    hb = 0.5 * (hL + hR)
    r = math.sqrt(alpha * (alpha - 1.0) * ut * ut + k * hb)
    l1 = alpha * ut - r
    l2 = alpha * ut + r
    mL = hL * uL
    mR = hR * uR
    dh = hR - hL
    dm = mR - mL
    a2 = (dm - l1 * dh) / (l2 - l1)
    a1 = dh - a2
    h_mid = hL + a1
    if h_mid <= h_dry:
        return _hll(hL, uL, vL, hR, uR, vR, alpha, k, h_alpha)
    m_mid = mL + a1 * l1
    fmL = alpha * mL * uL + 0.5 * k * hL * hL
    fmR = alpha * mR * uR + 0.5 * k * hR * hR
    # Harten & Hyman (1983; LeVeque 2002 §15.3.5): a transonic rarefaction is split into
    # two waves moving at the speeds on its two sides
    l1L = _lambda(hL, mL, alpha, k, -1.0)
    if l1L < 0.0 and l1 > l1L:
        l1M = _lambda(h_mid, m_mid, alpha, k, -1.0)
        if l1M > 0.0:
            b = (l1M - l1) / (l1M - l1L)
            Fh = mL + b * l1L * a1
            Fm = fmL + b * l1L * a1 * l1
            return Fh, Fm, Fh * (alpha * vL if Fh >= 0.0 else alpha * vR)
    l2R = _lambda(hR, mR, alpha, k, 1.0)
    if l2R > 0.0 and l2 < l2R:
        l2M = _lambda(h_mid, m_mid, alpha, k, 1.0)
        if l2M < 0.0:
            b = (l2R - l2) / (l2R - l2M)
            Fh = mR - (1.0 - b) * l2R * a2
            Fm = fmR - (1.0 - b) * l2R * a2 * l2
            return Fh, Fm, Fh * (alpha * vL if Fh >= 0.0 else alpha * vR)
    n1 = min(l1, 0.0) * a1
    n2 = min(l2, 0.0) * a2
    Fh = mL + n1 + n2
    Fm = fmL + n1 * l1 + n2 * l2
    return Fh, Fm, Fh * (alpha * vL if Fh >= 0.0 else alpha * vR)


@_jit
def hll_faces(hL, uL, vL, hR, uR, vR, alpha, k, h_alpha, Fh, Fm, Fn):
    """:func:`_hll` at every face of flat arrays (the SSP-RK2 scheme's flux)."""
    for f in range(hL.size):
        Fh[f], Fm[f], Fn[f] = _hll(hL[f], uL[f], vL[f], hR[f], uR[f], vR[f], alpha, k, h_alpha)


@_jit
def _velocities(h, mx, my, h_dry, u, v):
    ny, nx = h.shape
    for j in range(ny):
        for i in range(nx):
            hh = h[j, i]
            if hh > h_dry:
                u[j, i] = mx[j, i] / hh
                v[j, i] = my[j, i] / hh
            else:
                u[j, i] = 0.0
                v[j, i] = 0.0


@_jit
def _predict(h, u, v, dt, dx, dy, two_d, alpha, k, h_alpha, ax, ay, lim, bx0, bx1, by0, by1,
             fx, fy):
    """Face states after the half-step predictor (``ax``, ``ay``: the sources' accelerations
    [m s-2] along x and y, gravity less friction, at the step's start).

    ``fx[c, s, j, i]``: component c (h, h u, h v) of cell (j, i)'s x face s (0 left, 1
    right); ``fy`` likewise for the y faces (0 bottom, 1 top).
    """
    ny, nx = h.shape
    hx = 0.5 * dt / dx
    hy = 0.5 * dt / dy
    for j in range(ny):
        for i in range(nx):
            h0 = h[j, i]
            u0 = u[j, i]
            v0 = v[j, i]
            ia, sa = _index(i - 1, nx, bx0, bx1)
            ib, sb = _index(i + 1, nx, bx0, bx1)
            shx = _half_slope(h0 - h[j, ia], h[j, ib] - h0, lim)
            sux = _half_slope(u0 - sa * u[j, ia], sb * u[j, ib] - u0, lim)
            svx = _half_slope(v0 - v[j, ia], v[j, ib] - v0, lim)
            shy = suy = svy = 0.0
            if two_d:
                ja, ta = _index(j - 1, ny, by0, by1)
                jb, tb = _index(j + 1, ny, by0, by1)
                shy = _half_slope(h0 - h[ja, i], h[jb, i] - h0, lim)
                suy = _half_slope(u0 - u[ja, i], u[jb, i] - u0, lim)
                svy = _half_slope(v0 - ta * v[ja, i], tb * v[jb, i] - v0, lim)
            # x faces: primitive -> flux difference
            hl, hr = h0 - shx, h0 + shx
            ul, ur = u0 - sux, u0 + sux
            vl, vr = v0 - svx, v0 + svx
            a1, b1, c1 = _phys_flux(hl, ul, vl, alpha, k, h_alpha)
            a2, b2, c2 = _phys_flux(hr, ur, vr, alpha, k, h_alpha)
            dh = hx * (a2 - a1)
            dmx = hx * (b2 - b1)
            dmy = hx * (c2 - c1)
            hb = ht = h0
            ub = ut = u0
            vb = vt = v0
            if two_d:
                hb, ht = h0 - shy, h0 + shy
                ub, ut = u0 - suy, u0 + suy
                vb, vt = v0 - svy, v0 + svy
                # y flux of (h, h u, h v): (h v, alpha h u v, alpha h v^2 + k h^2/2)
                p1, q1, r1 = _phys_flux(hb, vb, ub, alpha, k, h_alpha)
                p2, q2, r2 = _phys_flux(ht, vt, ut, alpha, k, h_alpha)
                dh += hy * (p2 - p1)
                dmx += hy * (r2 - r1)
                dmy += hy * (q2 - q1)
            dmx -= 0.5 * dt * ax[j, i] * h0
            dmy -= 0.5 * dt * ay[j, i] * h0
            ok = hl - dh >= 0.0 and hr - dh >= 0.0
            if two_d:
                ok = ok and hb - dh >= 0.0 and ht - dh >= 0.0
            if not ok:  # first order in this cell
                fx[0, 0, j, i] = fx[0, 1, j, i] = h0
                fx[1, 0, j, i] = fx[1, 1, j, i] = h0 * u0
                fx[2, 0, j, i] = fx[2, 1, j, i] = h0 * v0
                if two_d:
                    fy[0, 0, j, i] = fy[0, 1, j, i] = h0
                    fy[1, 0, j, i] = fy[1, 1, j, i] = h0 * u0
                    fy[2, 0, j, i] = fy[2, 1, j, i] = h0 * v0
                continue
            fx[0, 0, j, i] = hl - dh
            fx[0, 1, j, i] = hr - dh
            fx[1, 0, j, i] = hl * ul - dmx
            fx[1, 1, j, i] = hr * ur - dmx
            fx[2, 0, j, i] = hl * vl - dmy
            fx[2, 1, j, i] = hr * vr - dmy
            if two_d:
                fy[0, 0, j, i] = hb - dh
                fy[0, 1, j, i] = ht - dh
                fy[1, 0, j, i] = hb * ub - dmx
                fy[1, 1, j, i] = ht * ut - dmx
                fy[2, 0, j, i] = hb * vb - dmy
                fy[2, 1, j, i] = ht * vt - dmy


@nb.njit(cache=True, inline="always")
def _prim(hh: float, mn: float, mt: float, h_dry: float) -> tuple[float, float, float]:
    if hh > h_dry:
        return hh, mn / hh, mt / hh
    return max(hh, 0.0), 0.0, 0.0


@_jit
def _x_fluxes(h, u, v, fx, rest, use_rest, nu, dx, alpha, k, h_alpha, h_dry, bx0, bx1, Fh, Fm, Fn):
    """Fluxes at the nx + 1 x faces of every row (face i: between cells i - 1 and i)."""
    ny, nx = h.shape
    for j in range(ny):
        for f in range(nx + 1):
            # left state: cell f-1's right face; right state: cell f's left face
            if f == 0:
                if bx0 == 1:
                    hL, uL, vL = _prim(fx[0, 1, j, nx - 1], fx[1, 1, j, nx - 1],
                                       fx[2, 1, j, nx - 1], h_dry)
                elif bx0 == 2:
                    hL, uL, vL = _prim(fx[0, 0, j, 0], -fx[1, 0, j, 0], fx[2, 0, j, 0], h_dry)
                else:  # transmissive: the boundary cell's own (predicted) face state
                    hL, uL, vL = _prim(fx[0, 0, j, 0], fx[1, 0, j, 0], fx[2, 0, j, 0], h_dry)
            else:
                hL, uL, vL = _prim(fx[0, 1, j, f - 1], fx[1, 1, j, f - 1], fx[2, 1, j, f - 1],
                                   h_dry)
            if f == nx:
                if bx1 == 1:
                    hR, uR, vR = _prim(fx[0, 0, j, 0], fx[1, 0, j, 0], fx[2, 0, j, 0], h_dry)
                elif bx1 == 2:
                    hR, uR, vR = _prim(fx[0, 1, j, nx - 1], -fx[1, 1, j, nx - 1],
                                       fx[2, 1, j, nx - 1], h_dry)
                else:
                    c = nx - 1
                    hR, uR, vR = _prim(fx[0, 1, j, c], fx[1, 1, j, c], fx[2, 1, j, c], h_dry)
            else:
                hR, uR, vR = _prim(fx[0, 0, j, f], fx[1, 0, j, f], fx[2, 0, j, f], h_dry)
            ia, sa = _index(f - 1, nx, bx0, bx1)
            ib, sb = _index(f, nx, bx0, bx1)
            if use_rest and rest[j, ia] and rest[j, ib]:
                a = 0.0
                b = 0.25 * k * (h[j, ia] * h[j, ia] + h[j, ib] * h[j, ib])
                c = 0.0
            else:
                a, b, c = _face_flux(hL, uL, vL, hR, uR, vR, alpha, k, h_alpha, h_dry)
            if nu > 0.0:
                hf = 0.5 * (h[j, ia] + h[j, ib])
                coef = nu * hf * math.sqrt(hf) / dx
                b -= coef * (sb * u[j, ib] - sa * u[j, ia])
                c -= coef * (v[j, ib] - v[j, ia])
            Fh[j, f] = a
            Fm[j, f] = b
            Fn[j, f] = c


@_jit
def _y_fluxes(h, u, v, fy, rest, use_rest, nu, dy, alpha, k, h_alpha, h_dry, by0, by1, Gh, Gm, Gn):
    """Fluxes at the ny + 1 y faces of every column (Gm: of h v, the normal momentum).

    The same steps as :func:`_x_fluxes` along the other axis, written out: one kernel for
    both axes (the axis a compile-time constant, face loops in memory order) ran the 1-D
    dam break 25 % slower, and its per-face body inlined into two loops 3x slower."""
    ny, nx = h.shape
    for f in range(ny + 1):
        for i in range(nx):
            if f == 0:
                if by0 == 1:
                    hL, vL, uL = _prim(fy[0, 1, ny - 1, i], fy[2, 1, ny - 1, i],
                                       fy[1, 1, ny - 1, i], h_dry)
                elif by0 == 2:
                    hL, vL, uL = _prim(fy[0, 0, 0, i], -fy[2, 0, 0, i], fy[1, 0, 0, i], h_dry)
                else:
                    hL, vL, uL = _prim(fy[0, 0, 0, i], fy[2, 0, 0, i], fy[1, 0, 0, i], h_dry)
            else:
                hL, vL, uL = _prim(fy[0, 1, f - 1, i], fy[2, 1, f - 1, i], fy[1, 1, f - 1, i],
                                   h_dry)
            if f == ny:
                if by1 == 1:
                    hR, vR, uR = _prim(fy[0, 0, 0, i], fy[2, 0, 0, i], fy[1, 0, 0, i], h_dry)
                elif by1 == 2:
                    hR, vR, uR = _prim(fy[0, 1, ny - 1, i], -fy[2, 1, ny - 1, i],
                                       fy[1, 1, ny - 1, i], h_dry)
                else:
                    c = ny - 1
                    hR, vR, uR = _prim(fy[0, 1, c, i], fy[2, 1, c, i], fy[1, 1, c, i], h_dry)
            else:
                hR, vR, uR = _prim(fy[0, 0, f, i], fy[2, 0, f, i], fy[1, 0, f, i], h_dry)
            ja, ta = _index(f - 1, ny, by0, by1)
            jb, tb = _index(f, ny, by0, by1)
            if use_rest and rest[ja, i] and rest[jb, i]:
                a = 0.0
                b = 0.25 * k * (h[ja, i] * h[ja, i] + h[jb, i] * h[jb, i])
                c = 0.0
            else:
                a, b, c = _face_flux(hL, vL, uL, hR, vR, uR, alpha, k, h_alpha, h_dry)
            if nu > 0.0:
                hf = 0.5 * (h[ja, i] + h[jb, i])
                coef = nu * hf * math.sqrt(hf) / dy
                b -= coef * (tb * v[jb, i] - ta * v[ja, i])
                c -= coef * (u[jb, i] - u[ja, i])
            Gh[f, i] = a
            Gm[f, i] = b
            Gn[f, i] = c


@_jit
def _update(h, mx, my, dt, dx, dy, two_d, g_sin, shower, Fh, Fm, Fn, Gh, Gm, Gn,
            alpha, k, h_alpha, h_dry, h_new, mx_new, my_new):
    """Conservative update, then the new state's CFL rate.

    Depths within ``h_dry`` below zero (round-off) are set to zero and cells no deeper than
    ``h_dry`` lose their momentum.  Returns ``(most negative new depth before that (0 if
    none), max|lambda_x|/dx (+ max|lambda_y|/dy) [s-1], largest depth [m])``.
    """
    ny, nx = h.shape
    rx = dt / dx
    ry = dt / dy
    worst = 0.0
    sx = 0.0
    sy = 0.0
    hmax = 0.0
    for j in range(ny):
        for i in range(nx):
            hn = h[j, i] - rx * (Fh[j, i + 1] - Fh[j, i]) + dt * shower[j, i]
            dmx = -rx * (Fm[j, i + 1] - Fm[j, i])
            dmy = -rx * (Fn[j, i + 1] - Fn[j, i])
            if two_d:
                hn -= ry * (Gh[j + 1, i] - Gh[j, i])
                dmx -= ry * (Gn[j + 1, i] - Gn[j, i])
                dmy -= ry * (Gm[j + 1, i] - Gm[j, i])
            worst = min(worst, hn)
            mxn = mx[j, i] + dmx + 0.5 * dt * g_sin * (h[j, i] + hn)
            myn = my[j, i] + dmy
            if hn <= h_dry:
                hn = max(hn, 0.0)
                mxn = myn = 0.0
            else:
                hmax = max(hmax, hn)
                a, da = _alpha_eff(hn, alpha, h_alpha)
                c2 = k * hn
                q = a * (a - 1.0) + da
                un = mxn / hn
                sx = max(sx, abs(a * un) + math.sqrt(q * un * un + c2))
                if two_d:
                    vn = myn / hn
                    sy = max(sy, abs(a * vn) + math.sqrt(q * vn * vn + c2))
            h_new[j, i] = hn
            mx_new[j, i] = mxn
            my_new[j, i] = myn
    return worst, sx / dx + (sy / dy if two_d else 0.0), hmax


@_jit
def max_rate(h, mx, my, dx, dy, two_d, alpha, k, h_alpha, h_dry) -> float:
    """max over cells of ``max|lambda_x|/dx (+ max|lambda_y|/dy)`` [s-1] (eq. (5) speeds)."""
    ny, nx = h.shape
    rx = 0.0
    ry = 0.0
    for j in range(ny):
        for i in range(nx):
            hh = h[j, i]
            if hh <= h_dry:
                continue
            a, da = _alpha_eff(hh, alpha, h_alpha)
            u = mx[j, i] / hh
            rx = max(rx, abs(a * u) + math.sqrt((a * (a - 1.0) + da) * u * u + k * hh))
            if two_d:
                v = my[j, i] / hh
                ry = max(ry, abs(a * v) + math.sqrt((a * (a - 1.0) + da) * v * v + k * hh))
    return rx / dx + (ry / dy if two_d else 0.0)


class Workspace:
    """Scratch arrays of one grid shape, reused from step to step."""

    def __init__(self, shape: tuple[int, int], two_d: bool) -> None:
        ny, nx = shape
        self.u = np.empty(shape)
        self.v = np.empty(shape)
        self.fx = np.empty((3, 2) + shape)
        self.fy = np.empty((3, 2) + shape) if two_d else np.empty((3, 2, 1, 1))
        self.F = np.empty((3, ny, nx + 1))
        self.G = np.empty((3, ny + 1, nx)) if two_d else np.empty((3, 1, 1))
        self.rest = np.zeros(shape, dtype=np.bool_)


def step(h, mx, my, dt, *, dx, dy, two_d, alpha, k, h_alpha, h_dry, g_sin, ax, ay, lim, bx,
         by, nu, shower, use_rest, ws, out):
    """One MUSCL-Hancock step of (h, mx, my), all (ny, nx) float64 (1D: ny = 1).

    ``ax``, ``ay`` are the predictor's source accelerations [m s-2]; the update adds gravity
    ``g_sin`` (trapezoid rule) and ``shower`` [m s-1]; friction is the caller's.

    Writes the new state into ``out = (h, mx, my)`` (before friction) and returns what
    :func:`_update` returns: (most negative depth, CFL rate [s-1], largest depth [m]).
    """
    if use_rest:
        np.logical_and(mx == 0.0, my == 0.0, out=ws.rest)
    _velocities(h, mx, my, h_dry, ws.u, ws.v)
    _predict(h, ws.u, ws.v, dt, dx, dy, two_d, alpha, k, h_alpha, ax, ay, lim, bx[0], bx[1],
             by[0], by[1], ws.fx, ws.fy)
    _x_fluxes(h, ws.u, ws.v, ws.fx, ws.rest, use_rest, nu, dx, alpha, k, h_alpha, h_dry,
              bx[0], bx[1], ws.F[0], ws.F[1], ws.F[2])
    if two_d:
        _y_fluxes(h, ws.u, ws.v, ws.fy, ws.rest, use_rest, nu, dy, alpha, k, h_alpha, h_dry,
                  by[0], by[1], ws.G[0], ws.G[1], ws.G[2])
    return _update(h, mx, my, dt, dx, dy, two_d, g_sin, shower, ws.F[0], ws.F[1], ws.F[2],
                   ws.G[0], ws.G[1], ws.G[2], alpha, k, h_alpha, h_dry, out[0], out[1], out[2])
