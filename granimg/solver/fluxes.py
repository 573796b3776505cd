"""Array kernels of the finite-volume Saint-Venant solver's SSP-RK2 scheme, and friction.

The equations (2)-(3) of Börzsönyi, Halsey & Ecke (2005) in slope-aligned coordinates
(``x`` down-slope, ``y`` across, depth ``h`` normal to the plane), in 2D::

    h_t + (h u)_x + (h v)_y = 0
    (h u)_t + (alpha h u^2 + k h^2/2)_x + (alpha h u v)_y = g h sin(theta) - g h cos(theta) mu u/|U|
    (h v)_t + (alpha h u v)_x + (alpha h v^2 + k h^2/2)_y =                - g h cos(theta) mu v/|U|

with ``k = K g cos(theta)``.  Every kernel here works on whole arrays along the LAST axis
(the sweep direction), so the same code does the x sweep of a ``(ny, nx)`` grid and, on
swapped axes, its y sweep.  No kernel loops over cells in Python; the HLL flux of one
face is written once, compiled, in :mod:`granimg.solver._hancock` (which the
MUSCL-Hancock scheme also uses at dry and thin faces).

Wave speeds are those of eq. (5): along the sweep, the Jacobian of the flux has the
eigenvalues ``lambda± = alpha u ± sqrt(alpha (alpha - 1) u^2 + k h)``, i.e.
``c± = u (alpha ± sqrt(alpha (alpha - 1) + K / Fr^2))`` with ``Fr = u/sqrt(g h cos theta)``,
and ``alpha u`` for the transverse momentum (a shear wave).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from granimg.solver import _hancock as hk

__all__ = [
    "Boundary",
    "Limiter",
    "extend",
    "friction_projection",
    "hll_flux",
    "limited_slopes",
    "velocity",
]

Limiter = Literal["mc", "minmod", "none"]
Boundary = Literal["outflow", "periodic", "wall"]

#: Number of ghost cells on each side (a MUSCL stencil needs two).
NGHOST = 2


def extend(q: np.ndarray, left: Boundary, right: Boundary, *, odd: bool = False) -> np.ndarray:
    """Pad ``q`` with two ghost cells on each side of its last axis.

    Parameters
    ----------
    q : ndarray, (..., n)
        Cell averages along the sweep.
    left, right : {"outflow", "periodic", "wall"}
        Boundary condition on each side: zero gradient, wrap-around, or reflection.
    odd : bool, default: False
        The quantity changes sign under reflection (the normal momentum or velocity).

    Returns
    -------
    ndarray, (..., n + 4)
    """
    s = -1.0 if odd else 1.0
    if left == "periodic":
        lo = q[..., -2:]
    elif left == "wall":
        lo = s * q[..., 1::-1]
    else:
        lo = q[..., :1].repeat(2, axis=-1)
    if right == "periodic":
        hi = q[..., :2]
    elif right == "wall":
        hi = s * q[..., :-3:-1]
    else:
        hi = q[..., -1:].repeat(2, axis=-1)
    return np.concatenate((lo, q, hi), axis=-1)


def limited_slopes(q: np.ndarray, *, limiter: Limiter = "mc") -> np.ndarray:
    """Half the limited cell increments of ``q`` (MUSCL), for cells 1 .. n-2 of ``q``.

    Parameters
    ----------
    q : ndarray, (..., n)
        Cell averages along the last axis (ghost cells included).
    limiter : {"mc", "minmod", "none"}
        Monotonised central (van Leer 1977), minmod, or none (first order: zero slopes).

    Returns
    -------
    ndarray, (..., n - 2)
        ``0.5 * dx * dq/dx`` for cells ``1 .. n-2``: the left face value of cell ``i`` is
        ``q[i] - s``, the right ``q[i] + s``.  Both lie between the cell's neighbours, so
        a non-negative ``q`` gives non-negative face values.
    """
    if limiter == "none":
        return np.zeros(q[..., 1:-1].shape)
    d = q[..., 1:] - q[..., :-1]
    a = d[..., :-1]
    b = d[..., 1:]
    m = np.abs(a)
    np.minimum(m, np.abs(b), out=m)
    if limiter == "minmod":
        m *= 0.5
        c = a + b  # carries the common sign when a and b agree
    else:
        # MC: minmod(2a, 2b, (a+b)/2), halved
        c = a + b
        c *= 0.25
        np.minimum(m, np.abs(c), out=m)
    np.copysign(m, c, out=m)
    ab = a * b
    m *= ab > 0.0  # zero at extrema (a boolean product is ~2x faster than masked assignment)
    return m


def velocity(h: np.ndarray, m: np.ndarray, h_dry: float) -> np.ndarray:
    """``m / h`` where ``h > h_dry``, else 0 [m s-1] (no division by a vanishing depth)."""
    wet = h > h_dry
    return np.where(wet, m / np.where(wet, h, 1.0), 0.0)


def hll_flux(
    hL: np.ndarray,
    uL: np.ndarray,
    hR: np.ndarray,
    uR: np.ndarray,
    *,
    alpha: float,
    k: float,
    vL: np.ndarray | None = None,
    vR: np.ndarray | None = None,
    h_alpha: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """HLL numerical flux at faces with the wave-speed bounds of eq. (5) and dry fronts.

    Parameters
    ----------
    hL, uL, hR, uR : ndarray, same shape
        Depth [m] and normal velocity [m s-1] left and right of each face (``h >= 0``).
    alpha, k : float
        Profile factor and ``K g cos(theta)`` [m s-2].
    vL, vR : ndarray, optional
        Tangential velocity [m s-1] (2D): its momentum is upwinded with the mass flux
        (the HLLC treatment of the shear wave, Toro 2001 §10.4).
    h_alpha : float, default: 0
        Depth [m] below which ``alpha`` relaxes to 1 (``granimg.solver._hancock._alpha_eff``:
        ``1 + (alpha - 1) w(h / (2 h_alpha))``, ``w(s) = s^2 (3 - 2 s)`` below 1); 0: constant.

    Returns
    -------
    Fh, Fm, Fn : ndarray
        Fluxes of ``h`` [m2 s-1], of the normal momentum ``h u`` [m3 s-2], and of the
        tangential momentum (None in 1D).

    Notes
    -----
    ``S_L = min(lambda-_L, lambda-_R, 0)``, ``S_R = max(lambda+_L, lambda+_R, 0)`` (Davis),
    with the dry-bed front estimates ``u_L + 2 sqrt(k h_L)`` (right state dry) and
    ``u_R - 2 sqrt(k h_R)`` (left dry), exact for ``alpha = 1`` (Toro 2001 §10.6).  Since
    ``lambda- <= u <= lambda+`` for ``alpha >= 1``, ``S_L <= u_L, u_R <= S_R`` always, which
    makes the HLL intermediate depth non-negative: with face depths from a limited
    reconstruction and a CFL number <= 1/2 the scheme keeps ``h >= 0`` (Einfeldt et al.
    1991).  For ``alpha > 1`` the exact rarefaction into a dry bed has an unbounded front
    speed (``u ~ h^(1/2 - q)`` with ``q = 3/2 - alpha + sqrt(alpha (alpha-1)) > 1/2``), so no
    finite bound is exact there; positivity does not depend on it.
    """
    shape = np.broadcast_shapes(np.shape(hL), np.shape(uL), np.shape(hR), np.shape(uR))
    flat = [
        np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), shape)).ravel()
        for a in (hL, uL, np.zeros(shape) if vL is None else vL, hR, uR,
                  np.zeros(shape) if vR is None else vR)
    ]
    Fh, Fm, Fn = (np.empty(flat[0].size) for _ in range(3))
    hk.hll_faces(*flat, float(alpha), float(k), float(h_alpha), Fh, Fm, Fn)
    return Fh.reshape(shape), Fm.reshape(shape), (None if vL is None else Fn.reshape(shape))


def friction_projection(
    h: np.ndarray,
    mx: np.ndarray,
    my: np.ndarray | None,
    *,
    at_rest: np.ndarray,
    mu_dyn: np.ndarray,
    mu_static: np.ndarray,
    impulse_scale: np.ndarray,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Apply basal friction to predicted momenta so that it can stop a flow exactly.

    Parameters
    ----------
    h : ndarray
        Depth at the start of the stage [m].
    mx, my : ndarray
        Momenta after the explicit update by fluxes and gravity [m2 s-1] (``my`` None in 1D).
    at_rest : ndarray of bool
        Cells whose momentum was exactly zero at the start of the stage.
    mu_dyn, mu_static : ndarray
        Dynamic friction of moving cells and static friction ``mu_start(h)`` [1].
    impulse_scale : ndarray
        ``dt g cos(theta) h`` [m2 s-1]: the impulse of a unit friction coefficient.

    Returns
    -------
    mx, my : ndarray
        The projected momenta.  A cell at rest stays at rest (momentum set to exactly zero)
        where the predicted momentum (the driving impulse of gravity and the pressure
        gradient) does not exceed the static resistance ``mu_static * impulse_scale``; a
        moving cell loses ``mu_dyn * impulse_scale`` of momentum along its direction of
        motion and stops exactly (zero) where that is more than it has: friction never
        reverses the motion (the semi-implicit Coulomb treatment of Mangeney-Castelnau
        et al. 2003).
    """
    mag = np.abs(mx) if my is None else np.hypot(mx, my)
    mu = np.where(at_rest, mu_static, mu_dyn)
    loss = mu * impulse_scale
    keep = mag > loss
    factor = np.where(keep, 1.0 - loss / np.where(keep, mag, 1.0), 0.0)
    return mx * factor, (None if my is None else my * factor)
