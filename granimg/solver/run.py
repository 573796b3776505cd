"""The time loop of the Saint-Venant solver: validated inputs in, an xarray Dataset out.

:func:`simulate` integrates equations (2)-(3) of Börzsönyi, Halsey & Ecke (2005) in 1D
(``x`` down-slope) or 2D (``y`` across), with conservative finite volumes: MUSCL
reconstruction of depth and velocity, gravity ``g sin(theta)`` and basal friction as
sources, a CFL-adaptive step.  Friction is applied as a projection that stops a flow
exactly, so static layers stay at rest and avalanches erode and re-deposit them.  Two
time schemes share the reconstruction, boundaries and friction:

* ``scheme="hancock"`` (default): MUSCL-Hancock, one flux evaluation per step at CFL 0.9,
  Roe fluxes (Harten-Hyman entropy fix) with HLL at dry and thin faces, compiled with
  numba (:mod:`granimg.solver._hancock`);
* ``scheme="ssp-rk2"``: HLL fluxes bounded by the characteristic speeds of eq. (5)
  (:mod:`granimg.solver.fluxes`, numpy) and SSP-RK2 at CFL 0.45, positivity-preserving by
  construction; Hancock falls back on it for a step that would make a depth negative.

On the wet dam break 3 | 1 (``benchmarks/solver.py``), Hancock's L1 error is 0.6-0.7 x
SSP-RK2's at half the steps; on Ritter's dry dam break it is ~2 x SSP-RK2's (the first
full-CFL steps leave an error at the sonic point x = 0, where no wave carries it away):
pass ``scheme="ssp-rk2"`` or a smaller ``cfl`` for releases onto a dry bed.

What the solver shows for the paper's two scenarios
---------------------------------------------------
(``tests/test_solver.py::test_two_scenarios_against_the_paper``; presets of
:mod:`granimg.theory`, alpha = 4/3, K = 1, inviscid, an avalanche of twice the layer's
thickness released on a static layer 40 % of the way from h_stop to h_start: 1.46 mm of
sand at 36.8 deg, 3.0 mm of glass beads at 24.3 deg; dx = 0.5 mm, t = 1 s; figures of the
default MUSCL-Hancock scheme, SSP-RK2's within 0.01-0.02 of each, the toe's jump
fraction within 0.08.)

* Both materials give erosion-deposition waves of near-permanent form: the front speed
  obeys ``c = u h/(h - h_s)`` (to < 2 % once steady), the layer ahead is untouched and is
  left behind thinner, draining slowly towards h_stop.  Crest heights ``h_m/h_s``: 1.9
  (sand; paper 2.5 +- 0.2) and 1.35 (beads; paper 1.45 +- 0.1).  Front Froude numbers
  ``u_f/sqrt(g h_s cos theta)``: 2.0 (sand; paper's Fig. 3: 2.12) and 1.3 (beads; paper
  0.55).  The paper's criterion evaluated at the simulated crest gives the paper's regime
  for both (a/c+ = 1.24 sand, "shock"; 0.39 beads, "continuous").
* Sand: the crest is at the front, a shock carrying > 90 % of the amplitude, as the paper
  says; but it travels at 0.74 c+(crest), not at c+.  ``u_s/u_f = 2 u/c = 0.93`` (paper:
  ~1.4).
* Glass beads: a smooth, gently rising body with the crest ~7.7 cm behind the front, as in
  the paper's continuous picture, but led by a jump at the toe (~80 % of the amplitude):
  in these equations a front advancing into a layer at rest faster than its own
  ``sqrt(K g cos(theta) h_s)`` must be a shock.  It travels at 1.7 a(h_m), not at a(h),
  and 0.84 c+; ``u_s/u_f = 0.44`` (paper: ~0.7).
* The speed that governs both is the erosion-deposition one, ``u_f = u h_m/(h_m - h_s)``;
  with the paper's own h_m/h_s it gives ``u_s/u_f = 2 (h_m - h_s)/h_m ~ 1.2`` (sand) and
  ``~ 0.62`` (beads), close to the measured 1.4 and 0.7.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np
import xarray as xr
from scipy.optimize import brentq

from granimg.errors import SolverError
from granimg.solver import _hancock as hk
from granimg.solver import fluxes as fx

__all__ = [
    "avalanche_on_layer",
    "front_positions",
    "gray_edwards_viscosity",
    "profile_factor",
    "simulate",
]

BoundaryArg = Literal["outflow", "periodic", "wall"] | Sequence[str]


class FrictionLaw(Protocol):
    """What the solver needs of a rheology (e.g. :class:`granimg.theory.Rheology`)."""

    def mu(self, h: Any, Fr: Any) -> Any:  # dynamic friction, Fr = |u|/sqrt(g h cos theta)
        ...

    def mu_start(self, h: Any) -> Any:  # static friction of a layer of depth h at rest
        ...


class _Coulomb:
    """Constant (Coulomb) friction ``tan(delta)``, static and dynamic alike."""

    def __init__(self, tan_delta: float) -> None:
        self.tan_delta = float(tan_delta)

    def mu(self, h: np.ndarray, Fr: np.ndarray) -> np.ndarray:
        return np.full(np.shape(h), self.tan_delta)

    def mu_start(self, h: np.ndarray) -> np.ndarray:
        return np.full(np.shape(h), self.tan_delta)


@dataclass(frozen=True)
class _Setup:
    """Everything the kernels need, validated once (private)."""

    ndim: int
    dx: float
    dy: float
    alpha: float
    k: float  # K g cos(theta) [m s-2]
    g_sin: float
    g_cos: float
    limiter: fx.Limiter
    bx: tuple[str, str]
    by: tuple[str, str]
    law: Any  # FrictionLaw or None
    nu: float  # viscosity coefficient [m^(3/2) s-1], 0: none
    shower: np.ndarray | None  # mass source [m s-1] per cell, or None
    h_dry: float
    h_alpha: float  # depth below which alpha relaxes to 1 [m]


# ----------------------------------------------------------------------------------------
# The surface-velocity profile factor
# ----------------------------------------------------------------------------------------


def _alpha_of_p(p: float) -> float:
    return (1.0 - 2.0 / (p + 1.0) + 1.0 / (2.0 * p + 1.0)) * (p + 1.0) ** 2 / p**2


def profile_factor(alpha: float) -> float:
    """Surface over depth-averaged speed, ``u_s / u``, of the flow profile with shape factor alpha.

    The profiles ``u(z) = u_s (1 - (1 - z/h)^p)`` have ``alpha = <u^2>/<u>^2`` and
    ``u_s/<u> = (p + 1)/p``: plug flow (``p -> inf``): alpha = 1, factor 1; Bagnold
    (``p = 3/2``): alpha = 5/4, factor 5/3; linear (``p = 1``): alpha = 4/3, factor 2
    (DESIGN.md).  Other alpha in [1, 2) are mapped through the same family.

    Raises
    ------
    SolverError
        ``alpha`` outside [1, 2).
    """
    if not (math.isfinite(alpha) and 1.0 <= alpha < 2.0):
        raise SolverError(f"alpha = {alpha!r}: the profile shape factor must be in [1, 2)")
    for a, f in ((1.0, 1.0), (1.25, 5.0 / 3.0), (4.0 / 3.0, 2.0)):
        if abs(alpha - a) < 1e-12:
            return f
    p = brentq(lambda p: _alpha_of_p(p) - alpha, 1e-6, 1e9, xtol=1e-14, rtol=1e-14)
    return (p + 1.0) / p


# ----------------------------------------------------------------------------------------
# Kernels of one step
# ----------------------------------------------------------------------------------------


#: Cells per block of the flux computation: the ~40 temporaries of a block stay in the CPU
#: cache (a whole 16000-cell or 512 x 128 grid at once is memory-bound, ~2x slower).
_BLOCK = 4096


#: Restrict the flux computation to the window of cells in motion (plus a 3-cell margin);
#: every face outside it joins two cells at rest, whose fluxes are known in closed form.
_WINDOW = True


def _sweep(
    h: np.ndarray, mn: np.ndarray, mt: np.ndarray | None, d: float, bc: tuple[str, str], S: _Setup
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Flux differences ``-(F_{i+1/2} - F_{i-1/2})/d`` along the last axis.

    With friction, only the window of cells in motion goes through the HLL kernel; the
    static layer around it gets its closed-form at-rest fluxes (no mass flux, the mean
    pressure), the same values the kernel gives there, so results do not depend on it.
    """
    left, right = bc
    he = fx.extend(h, left, right)
    une = fx.extend(fx.velocity(h, mn, S.h_dry), left, right, odd=True)
    ute = None if mt is None else fx.extend(fx.velocity(h, mt, S.h_dry), left, right)
    n = h.shape[-1]
    if S.law is None:
        return _blocked(he, une, ute, None, d, S)
    rest = mn == 0.0
    if mt is not None:
        rest &= mt == 0.0
    re = fx.extend(rest.astype(np.float64), left, right)
    lo, hi = 0, n
    if _WINDOW:
        idx = np.flatnonzero(~rest if rest.ndim == 1 else ~rest.all(axis=0))
        if idx.size == 0:
            lo = hi = 0
        else:
            lo, hi = max(int(idx[0]) - 3, 0), min(int(idx[-1]) + 4, n)
            if left == "periodic" and (idx[0] < 3 or idx[-1] > n - 4):
                lo, hi = 0, n  # motion near an end reaches the other end's ghost cells
    if (lo, hi) == (0, n):
        return _blocked(he, une, ute, re, d, S)
    h2 = he * he
    p_rest = 0.25 * S.k * (h2[..., 1:-2] + h2[..., 2:-1])
    inv = -1.0 / d
    dm = inv * (p_rest[..., 1:] - p_rest[..., :-1])
    dh = np.zeros(h.shape)
    dn = None if mt is None else np.zeros(h.shape)
    if hi > lo:
        e = slice(lo, hi + 4)
        res = _blocked(
            he[..., e], une[..., e], None if ute is None else ute[..., e], re[..., e], d, S
        )
        _put((dh, dm, dn), (Ellipsis, slice(lo, hi)), res)
    return dh, dm, dn


def _blocked(
    he: np.ndarray,
    une: np.ndarray,
    ute: np.ndarray | None,
    re: np.ndarray | None,
    d: float,
    S: _Setup,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`_sweep_core` over cache-sized blocks of the extended arrays."""
    n = he.shape[-1] - 4
    shape = he.shape[:-1] + (n,)
    if he.ndim == 1:
        if n <= 2 * _BLOCK:
            return _sweep_core(he, une, ute, re, d, S)
        blocks = [
            (slice(i, min(i + _BLOCK, n)), slice(i, min(i + _BLOCK, n) + 4))
            for i in range(0, n, _BLOCK)
        ]
    else:
        rows = max(1, _BLOCK // n)
        if he.shape[0] <= rows:
            return _sweep_core(he, une, ute, re, d, S)
        blocks = [(slice(i, i + rows), slice(i, i + rows)) for i in range(0, he.shape[0], rows)]
    dh = np.empty(shape)
    dm = np.empty(shape)
    dn = None if ute is None else np.empty(shape)
    for out, src in blocks:
        sel = src if he.ndim == 1 else (src, slice(None))
        res = _sweep_core(
            he[sel],
            une[sel],
            None if ute is None else ute[sel],
            None if re is None else re[sel],
            d,
            S,
        )
        _put((dh, dm, dn), out if he.ndim == 1 else (out, slice(None)), res)
    return dh, dm, dn


def _put(outs: tuple, where, parts: tuple) -> None:
    """``out[where] = part`` for each output array that exists (tangential one: None in 1D)."""
    for out, part in zip(outs, parts):
        if out is not None:
            out[where] = part


def _sweep_core(
    he: np.ndarray,
    une: np.ndarray,
    ute: np.ndarray | None,
    re: np.ndarray | None,
    d: float,
    S: _Setup,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Fluxes of cells with two ghost cells each side (depth, normal and tangential velocity,
    at-rest flags) -> flux differences for the inner cells."""
    sh = fx.limited_slopes(he, limiter=S.limiter)
    su = fx.limited_slopes(une, limiter=S.limiter)
    hc = he[..., 1:-1]
    uc = une[..., 1:-1]
    hL = (hc + sh)[..., :-1]
    hR = (hc - sh)[..., 1:]
    uL = (uc + su)[..., :-1]
    uR = (uc - su)[..., 1:]
    vL = vR = None
    if ute is not None:
        sv = fx.limited_slopes(ute, limiter=S.limiter)
        vc = ute[..., 1:-1]
        vL = (vc + sv)[..., :-1]
        vR = (vc - sv)[..., 1:]
    Fh, Fm, Fn = fx.hll_flux(hL, uL, hR, uR, alpha=S.alpha, k=S.k, vL=vL, vR=vR, h_alpha=S.h_alpha)
    if re is not None:
        # faces between two cells at rest: no mass moves, the momentum flux is the mean
        # pressure (so that the projection sees the pressure gradient as a driving stress)
        rf = (re[..., 1:-2] * re[..., 2:-1]) > 0.0
        if rf.any():
            h2 = he * he
            p_rest = 0.25 * S.k * (h2[..., 1:-2] + h2[..., 2:-1])
            Fh = np.where(rf, 0.0, Fh)
            Fm = np.where(rf, p_rest, Fm)
            if Fn is not None:
                Fn = np.where(rf, 0.0, Fn)
    if S.nu > 0.0:
        hf = 0.5 * (he[..., 1:-2] + he[..., 2:-1])
        coef = S.nu * hf * np.sqrt(hf) / d
        Fm = Fm - coef * (une[..., 2:-1] - une[..., 1:-2])
        if Fn is not None:
            Fn = Fn - coef * (ute[..., 2:-1] - ute[..., 1:-2])
    inv = -1.0 / d
    dh = inv * (Fh[..., 1:] - Fh[..., :-1])
    dm = inv * (Fm[..., 1:] - Fm[..., :-1])
    dn = None if Fn is None else inv * (Fn[..., 1:] - Fn[..., :-1])
    return dh, dm, dn


def _stage(
    h: np.ndarray, mx: np.ndarray, my: np.ndarray | None, dt: float, S: _Setup
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One forward-Euler stage: fluxes, gravity, shower, then the friction projection."""
    dh, dmx, dmy = _sweep(h, mx, my, S.dx, S.bx, S)
    if S.ndim == 2:
        # the y sweep on contiguous transposed copies (strided views are ~2x slower)
        C = lambda a: np.ascontiguousarray(a.T)
        gh, gmy, gmx = _sweep(C(h), C(my), C(mx), S.dy, S.by, S)
        dh += gh.T
        dmx += gmx.T
        dmy += gmy.T
    h1 = h + dt * dh
    mx1 = mx + dt * (dmx + S.g_sin * h)
    my1 = None if my is None else my + dt * dmy
    if S.shower is not None:
        h1 = h1 + dt * S.shower
    if S.law is not None:
        # friction at the stage's starting state (explicit, so a steady uniform flow with
        # mu(h, Fr) = tan(theta) is an exact fixed point of the scheme)
        mx1, my1 = _project(h, mx1, my1, _friction_state(h, mx, my, S), dt, S)
    return _dry_out(h1, mx1, my1, S)


def _friction_state(h, mx, my, S: _Setup) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(at rest, dynamic friction, static friction) of every cell at a state [1]."""
    at_rest = mx == 0.0
    if my is not None:
        at_rest &= my == 0.0
    moving = ~at_rest
    n_moving = int(np.count_nonzero(moving))
    mu_dyn = mu_st = None
    if n_moving:
        sel = slice(None) if n_moving == h.size else moving
        hm = h[sel]
        mag = np.abs(mx[sel]) if my is None else np.hypot(mx[sel], my[sel])
        hh = np.maximum(hm, S.h_dry)
        Fr = mag / (hh * np.sqrt(S.g_cos * hh))
        md = np.asarray(S.law.mu(hm, Fr), dtype=float)
        if n_moving == h.size:
            mu_dyn = md
        else:
            mu_dyn = np.zeros(h.shape)
            mu_dyn[moving] = md
    if n_moving < h.size:
        mu_st = np.asarray(S.law.mu_start(h), dtype=float)
    mu_dyn = mu_st if mu_dyn is None else mu_dyn
    mu_st = mu_dyn if mu_st is None else mu_st
    return at_rest, mu_dyn, mu_st


def _project(h, mx1, my1, fr, dt: float, S: _Setup):
    """Friction (:func:`fluxes.friction_projection`) with the state's coefficients `fr`."""
    at_rest, mu_dyn, mu_st = fr
    return fx.friction_projection(
        h,
        mx1,
        my1,
        at_rest=at_rest,
        mu_dyn=mu_dyn,
        mu_static=mu_st,
        impulse_scale=dt * S.g_cos * h,
    )


def _dry_out(h1, mx1, my1, S: _Setup):
    """Negative round-off depths to zero; no momentum in dry cells."""
    h1 = np.maximum(h1, 0.0)
    dry = h1 <= S.h_dry
    if dry.any():
        mx1 = np.where(dry, 0.0, mx1)
        if my1 is not None:
            my1 = np.where(dry, 0.0, my1)
    return h1, mx1, my1


def _step(h, mx, my, dt, S):
    """SSP-RK2 (Heun; Shu & Osher 1988): the average of the state and two Euler stages."""
    h1, mx1, my1 = _stage(h, mx, my, dt, S)
    h2, mx2, my2 = _stage(h1, mx1, my1, dt, S)
    hn = 0.5 * (h + h2)
    mxn = 0.5 * (mx + mx2)
    myn = None if my is None else 0.5 * (my + my2)
    return hn, mxn, myn


class _Hancock:
    """State of the compiled MUSCL-Hancock step on one grid (scratch arrays, codes)."""

    def __init__(self, shape: tuple[int, ...], S: _Setup) -> None:
        self.shape = shape
        self.grid = shape if len(shape) == 2 else (1, shape[0])
        self.two_d = S.ndim == 2
        self.ws = hk.Workspace(self.grid, self.two_d)
        self.zeros = np.zeros(self.grid)
        self.rate: float | None = None  # CFL rate of the current state [s-1], if known
        self.h_max = 0.0
        self.fallbacks = 0  # steps redone with SSP-RK2 (a depth would have gone negative)
        self.gravity = np.full(self.grid, S.g_sin)
        self.shower = self.zeros if S.shower is None else S.shower.reshape(self.grid)
        self.lim = hk.LIMITER_CODES[S.limiter]
        self.bx = (hk.BC_CODES[S.bx[0]], hk.BC_CODES[S.bx[1]])
        self.by = (hk.BC_CODES[S.by[0]], hk.BC_CODES[S.by[1]])

    def grid_view(self, a: np.ndarray | None) -> np.ndarray:
        return self.zeros if a is None else a.reshape(self.grid)


def _hancock_step(h, mx, my, dt, S: _Setup, H: _Hancock):
    """One MUSCL-Hancock step (:mod:`granimg.solver._hancock`), friction by projection.

    A step that would make a depth negative (beyond round-off) is redone with SSP-RK2
    sub-steps at the positivity-preserving Courant number 0.45.
    """
    fr = None
    ax, ay = H.gravity, H.zeros
    if S.law is not None:
        # the predictor's sources: gravity less the friction of moving cells (none at rest)
        fr = _friction_state(h, mx, my, S)
        at_rest, mu_dyn, _ = fr
        mag = np.abs(mx) if my is None else np.hypot(mx, my)
        per = np.where(at_rest, 0.0, S.g_cos * mu_dyn / np.where(at_rest, 1.0, mag))
        ax = H.grid_view(np.where(at_rest, 0.0, S.g_sin - per * mx))
        ay = H.zeros if my is None else H.grid_view(-per * my)
    out = (np.empty(H.grid), np.empty(H.grid), np.empty(H.grid))
    worst, rate, h_max = hk.step(
        H.grid_view(h), H.grid_view(mx), H.grid_view(my), dt, dx=S.dx, dy=S.dy,
        two_d=H.two_d, alpha=S.alpha, k=S.k, h_alpha=S.h_alpha, h_dry=S.h_dry,
        g_sin=S.g_sin, ax=ax, ay=ay, bx=H.bx, by=H.by, lim=H.lim,
        nu=S.nu, shower=H.shower, use_rest=S.law is not None, ws=H.ws, out=out,
    )
    if worst < -S.h_dry:
        H.rate = None
        H.fallbacks += 1
        n = max(1, math.ceil(dt / _dt_max(h, mx, my, S, 0.45)))
        for _ in range(n):
            h, mx, my = _step(h, mx, my, dt / n, S)
        return h, mx, my
    # the next step's CFL rate, before friction (which only slows the flow)
    H.rate, H.h_max = rate, h_max
    h1 = out[0].reshape(H.shape)
    mx1 = out[1].reshape(H.shape)
    my1 = None if my is None else out[2].reshape(H.shape)
    if fr is not None:
        mx1, my1 = _project(h, mx1, my1, fr, dt, S)
    return h1, mx1, my1


def _dt_max(h, mx, my, S: _Setup, cfl: float, known: _Hancock | None = None) -> float:
    """The largest stable step [s] (CFL on eq. (5) speeds, and the viscous limit); `known`
    holds the rate and largest depth of this state when the last step computed them."""
    if known is not None and known.rate is not None:
        rate, h_max = known.rate, known.h_max
    else:
        grid = h.shape if h.ndim == 2 else (1, h.size)
        rate = hk.max_rate(
            h.reshape(grid), mx.reshape(grid), (mx if my is None else my).reshape(grid),
            S.dx, S.dy, my is not None, S.alpha, S.k, S.h_alpha, S.h_dry,
        )
        h_max = float(np.max(h)) if S.nu > 0.0 else 0.0
    dt = cfl / rate if rate > 0.0 else math.inf
    if S.nu > 0.0:
        D = S.nu * math.sqrt(h_max)  # diffusivity of u [m2 s-1]
        if D > 0.0:
            inv2 = 1.0 / S.dx**2 + (1.0 / S.dy**2 if my is not None else 0.0)
            dt = min(dt, 0.25 / (D * inv2))
    return dt


# ----------------------------------------------------------------------------------------
# Validation helpers
# ----------------------------------------------------------------------------------------


def _finite_scalar(
    name: str,
    value: Any,
    *,
    lo: float | None = None,
    lo_open: bool = False,
    hi: float | None = None,
    hi_open: bool = False,
) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SolverError(f"{name} = {value!r}: expected a number") from None
    if not math.isfinite(v):
        raise SolverError(f"{name} = {value!r}: must be finite")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise SolverError(f"{name} = {value!r}: must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise SolverError(f"{name} = {value!r}: must be {'<' if hi_open else '<='} {hi}")
    return v


def _grid(name: str, c: Any) -> tuple[np.ndarray, float]:
    try:
        c = np.asarray(c, dtype=float)
    except (TypeError, ValueError):
        raise SolverError(f"{name}: expected a 1-D array of cell centres [m]") from None
    if c.ndim != 1 or c.size < 3:
        raise SolverError(
            f"{name}: expected a 1-D array of at least 3 cell centres [m], got shape {c.shape}"
        )
    if not np.all(np.isfinite(c)):
        raise SolverError(f"{name}: cell centres must be finite")
    d = np.diff(c)
    step = float(d.mean())
    if not step > 0.0 or np.max(np.abs(d - step)) > 1e-6 * step:
        raise SolverError(f"{name}: cell centres must be increasing with uniform spacing")
    return c, step


def _boundary(name: str, b: Any) -> tuple[str, str]:
    ok = ("outflow", "periodic", "wall")
    pair = (b, b) if isinstance(b, str) else tuple(b)
    if len(pair) != 2 or any(p not in ok for p in pair):
        raise SolverError(f"{name} = {b!r}: expected one of {ok} or a (low, high) pair of them")
    if (pair[0] == "periodic") != (pair[1] == "periodic"):
        raise SolverError(f"{name} = {b!r}: periodic must apply to both ends")
    return pair  # type: ignore[return-value]


def _field(name: str, a: Any, shape: tuple[int, ...], *, nonneg: bool) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise SolverError(f"{name}: expected an array of numbers") from None
    if arr.shape != shape:
        raise SolverError(f"{name}: shape {arr.shape} does not match the grid {shape} (y, x)")
    if not np.all(np.isfinite(arr)):
        raise SolverError(f"{name}: contains NaN or inf")
    if nonneg and np.any(arr < 0.0):
        raise SolverError(f"{name}: depths must be >= 0, min is {arr.min():.3g} m")
    return arr.copy()


def _law(rheology: Any, friction: Any):
    if rheology is not None and friction is not None:
        raise SolverError("give rheology or friction (Coulomb tan(delta)), not both")
    if friction is not None:
        return _Coulomb(_finite_scalar("friction", friction, lo=0.0))
    if rheology is not None:
        if not (
            callable(getattr(rheology, "mu", None))
            and callable(getattr(rheology, "mu_start", None))
        ):
            raise SolverError(
                f"rheology = {rheology!r}: expected an object with mu(h, Fr) and mu_start(h) "
                "(e.g. granimg.theory.Rheology.preset('sand'))"
            )
        return rheology
    return None


def _describe(obj: Any) -> str:
    if obj is None:
        return "none"
    to_dict = getattr(obj, "to_dict", None)
    if callable(to_dict):
        try:
            return json.dumps(to_dict(), default=str)
        except (TypeError, ValueError):
            pass
    return repr(obj)


# ----------------------------------------------------------------------------------------
# Fronts
# ----------------------------------------------------------------------------------------


def front_positions(h: np.ndarray, x: np.ndarray, threshold: float) -> list[np.ndarray]:
    """Down-slope fronts of the regions where ``h > threshold``, along the last axis.

    Parameters
    ----------
    h : ndarray, (..., nx)
        Depths [m].
    x : ndarray, (nx,)
        Cell centres [m], increasing down-slope.
    threshold : float
        Depth [m] that marks the front (the static layer plus a tolerance).

    Returns
    -------
    list of ndarray
        For each leading index of ``h`` (flattened), the x [m] of every front, ascending:
        the point, linearly interpolated between cell centres ``i`` and ``i + 1``, where
        ``h`` first falls to ``threshold`` going down-slope from a cell above it.
    """
    hh = h.reshape(-1, h.shape[-1])
    above = hh > threshold
    edge = above[:, :-1] & ~above[:, 1:]
    out = []
    dx = x[1] - x[0]
    for row, e in zip(hh, edge):
        i = np.flatnonzero(e)
        w = (row[i] - threshold) / (row[i] - row[i + 1])
        out.append(x[i] + w * dx)
    return out


# ----------------------------------------------------------------------------------------
# Public entry points
# ----------------------------------------------------------------------------------------


def simulate(
    h0: Any,
    *,
    x: Any,
    y: Any = None,
    u0: Any = None,
    v0: Any = None,
    rheology: FrictionLaw | None = None,
    friction: float | None = None,
    theta_deg: float,
    alpha: float = 4.0 / 3.0,
    K: float = 1.0,
    t_end: float,
    n_out: int = 100,
    boundary: BoundaryArg = "outflow",
    boundary_y: BoundaryArg = "wall",
    shower: float | None = None,
    shower_fraction: float = 0.05,
    viscosity: float | None = None,
    cfl: float | None = None,
    g: float = 9.81,
    limiter: fx.Limiter = "mc",
    scheme: Literal["hancock", "ssp-rk2"] = "hancock",
    alpha_depth: float | None = None,
    front_base: float | None = None,
    front_tol: float | None = None,
    max_steps: int = 10_000_000,
    progress: bool = False,
) -> xr.Dataset:
    """Solve the depth-averaged (Saint-Venant) equations (2)-(3) of the paper on a plane.

    In slope-aligned coordinates, ``x`` down-slope and ``y`` across, depth normal to the
    plane::

        h_t + (h u)_x + (h v)_y = 0
        (h u)_t + alpha [(h u^2)_x + (h u v)_y] = (tan(theta) - mu u/|U| - K h_x) g h cos(theta)
        (h v)_t + alpha [(h u v)_x + (h v^2)_y] = (          - mu v/|U| - K h_y) g h cos(theta)

    plus optional viscosity ``(nu h^(3/2) u_x)_x`` (Gray & Edwards 2014), applied to both
    momenta and along both axes in 2D.

    Parameters
    ----------
    h0 : array_like, (nx,) or (ny, nx)
        Initial depth [m], ``>= 0`` (exactly zero is a dry bed).
    x : array_like, (nx,)
        Cell centres down-slope [m], uniform spacing.
    y : array_like, (ny,), optional
        Cell centres across the slope [m]; given, the run is 2D.
    u0, v0 : array_like, optional
        Initial depth-averaged velocities [m s-1] (default: at rest).
    rheology : object with ``mu(h, Fr)`` and ``mu_start(h)``, optional
        Basal friction law, e.g. :class:`granimg.theory.Rheology`; ``Fr = |U| / sqrt(g h
        cos theta)``.  A cell at rest stays at rest while its driving stress (gravity and
        the pressure gradient) is below ``mu_start(h) g h cos(theta)``; a moving cell feels
        ``mu(h, Fr)`` and stops exactly when that would reverse it.
    friction : float, optional
        Coulomb friction coefficient ``tan(delta)`` [1] instead of a rheology (Mangeney et
        al. 2000).  Neither given: frictionless.
    theta_deg : float
        Inclination [deg], ``0 <= theta < 90``.
    alpha : float, default: 4/3
        Profile shape factor in [1, 2): 1 plug, 5/4 Bagnold, 4/3 linear.
    K : float, default: 1
        Earth-pressure coefficient ``sigma_xx/sigma_zz`` [1].
    t_end : float
        Duration [s].
    n_out : int, default: 100
        Number of output times, evenly spaced from 0 to ``t_end`` (both included).
    boundary : {"outflow", "periodic", "wall"} or (low, high), default: "outflow"
        Down-slope boundaries (at the top, x[0], and the foot, x[-1]): zero gradient,
        periodic, or a reflecting wall.  A pair sets the two ends separately.
    boundary_y : same, default: "wall"
        Side boundaries (2D only).
    shower : float, optional
        Grains fed at the volume flux ``Q`` per unit width [m2 s-1] (mass flux divided by
        bulk density), spread evenly over the top ``shower_fraction`` of the plane and
        across its width, deposited at rest (they fall normal to the plane) as in the
        experiment.
    shower_fraction : float, default: 0.05
        Fraction of the plane length fed by the shower.
    viscosity : float, optional
        ``nu`` of the depth-averaged viscous term ``(nu h^(3/2) u_x)_x`` [m^(3/2) s-1]; Gray &
        Edwards (2014) give ``nu = (2/9) (L/beta) sin(theta)/sqrt(cos(theta)) sqrt(g)
        (tan(theta) - mu1)/(mu2 - tan(theta))``.
    cfl : float, optional
        Courant number (of the sum of both axes' rates in 2D): in (0, 1] for "hancock"
        (default 0.9), in (0, 0.5] for "ssp-rk2" (default 0.45; 0.5 bounds its
        positivity-preserving step).
    g : float, default: 9.81
        Gravity [m s-2].
    limiter : {"mc", "minmod", "none"}, default: "mc"
        Slope limiter of the MUSCL reconstruction; "none" is the first-order scheme.
    scheme : {"hancock", "ssp-rk2"}, default: "hancock"
        Time stepping. "hancock": MUSCL-Hancock (one flux evaluation per step: a half-step
        predictor of the face states, then Roe fluxes with an entropy fix, HLL at
        dry and thin faces; compiled, :mod:`granimg.solver._hancock`); a step that would
        make a depth negative is redone with SSP-RK2 sub-steps. "ssp-rk2": MUSCL + HLL +
        SSP-RK2 (two flux evaluations per step, positivity-preserving at CFL <= 1/2;
        numpy, :mod:`granimg.solver.fluxes`).
    alpha_depth : float, optional
        Depth scale [m] below which the profile factor relaxes to plug flow:
        ``alpha_eff = 1 + (alpha - 1) w(h / (2 alpha_depth))`` with the smooth step
        ``w(s) = s^2 (3 - 2 s)`` below ``s = 1`` (``granimg.solver._hancock._alpha_eff``),
        exactly ``alpha`` in layers deeper than ``2 alpha_depth``.  With a constant
        ``alpha > 1`` the equations give an unbounded speed at a front on a dry bed.
        Default: 1 % of the largest initial depth; 0 keeps alpha constant.
    front_base, front_tol : float, optional
        The front is where, going down-slope, ``h`` first falls to ``front_base +
        front_tol`` [m].  Defaults: ``front_base`` the minimum of ``h0`` (the undisturbed
        static layer, or 0 on a dry plane); ``front_tol`` 1 % of the larger of
        ``front_base`` and ``max(h0) - front_base`` (and at least 1e-9 m).
    max_steps : int, default: 10_000_000
        Give up (SolverError) after this many steps.
    progress : bool, default: False
        Show a tqdm progress bar (one tick per output time).

    Returns
    -------
    Dataset
        Coordinates ``t`` [s], ``x`` [m] (and ``y`` [m]); variables ``h`` [m], ``u`` (and
        ``v``) [m s-1] depth-averaged, ``u_s`` [m s-1] the surface speed
        ``profile_factor(alpha) * u`` (1, 5/3, 2 for alpha = 1, 5/4, 4/3), ``x_front(t)``
        [m] the most down-slope front (NaN if none; in 2D over all rows), ``x_front_y(t,
        y)`` in 2D per row, ``x_fronts(t, front)`` in 1D every front (NaN padded),
        ``volume(t)`` [m2 per unit width in 1D, m3 in 2D]; attrs with every run parameter.

    Raises
    ------
    SolverError
        A bad parameter (the message names it), or a run that produced NaN or needed more
        than ``max_steps`` steps.

    Examples
    --------
    >>> import numpy as np
    >>> x = (np.arange(200) + 0.5) * 0.01 - 1.0
    >>> ds = simulate(np.where(x < 0, 1.0, 0.0), x=x, theta_deg=0.0, alpha=1.0, t_end=0.1)
    >>> float(ds.h.isel(t=0).sum() * 0.01)
    1.0
    """
    xs, dx = _grid("x", x)
    ndim = 1
    ys, dy = None, 1.0
    if y is not None:
        ys, dy = _grid("y", y)
        ndim = 2
    shape = (xs.size,) if ndim == 1 else (ys.size, xs.size)
    h = _field("h0", h0, shape, nonneg=True)
    theta = _finite_scalar("theta_deg", theta_deg, lo=0.0, hi=90.0, hi_open=True)
    alpha = _finite_scalar("alpha", alpha, lo=1.0, hi=2.0, hi_open=True)
    factor = profile_factor(alpha)
    K = _finite_scalar("K", K, lo=0.0, lo_open=True)
    g = _finite_scalar("g", g, lo=0.0, lo_open=True)
    t_end = _finite_scalar("t_end", t_end, lo=0.0, lo_open=True)
    if scheme not in ("hancock", "ssp-rk2"):
        raise SolverError(f"scheme = {scheme!r}: expected 'hancock' or 'ssp-rk2'")
    if cfl is None:
        cfl = 0.9 if scheme == "hancock" else 0.45
    cfl = _finite_scalar("cfl", cfl, lo=0.0, lo_open=True, hi=1.0 if scheme == "hancock" else 0.5)
    if isinstance(n_out, bool) or not isinstance(n_out, (int, np.integer)) or n_out < 2:
        raise SolverError(f"n_out = {n_out!r}: expected an integer >= 2")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise SolverError(f"max_steps = {max_steps!r}: expected a positive integer")
    if limiter not in ("mc", "minmod", "none"):
        raise SolverError(f"limiter = {limiter!r}: expected 'mc', 'minmod' or 'none'")
    bx = _boundary("boundary", boundary)
    by = _boundary("boundary_y", boundary_y) if ndim == 2 else ("wall", "wall")
    law = _law(rheology, friction)
    nu = 0.0 if viscosity is None else _finite_scalar("viscosity", viscosity, lo=0.0)
    u = np.zeros(shape) if u0 is None else _field("u0", u0, shape, nonneg=False)
    if v0 is not None and ndim == 1:
        raise SolverError("v0: a cross-slope velocity needs a 2-D run (give y)")
    v = (
        np.zeros(shape)
        if (v0 is None and ndim == 2)
        else (None if ndim == 1 else _field("v0", v0, shape, nonneg=False))
    )

    shower_q = 0.0
    shower_src = None
    if shower is not None:
        shower_q = _finite_scalar("shower", shower, lo=0.0)
        shower_fraction = _finite_scalar(
            "shower_fraction", shower_fraction, lo=0.0, lo_open=True, hi=1.0
        )
        n_sh = max(1, round(shower_fraction * xs.size))
        rate = np.zeros(xs.size)
        rate[:n_sh] = shower_q / (n_sh * dx)  # [m s-1] so that sum(rate) dx = Q
        shower_src = np.broadcast_to(rate, shape).copy()

    h_max0 = float(h.max())
    base = (
        float(h.min()) if front_base is None else _finite_scalar("front_base", front_base, lo=0.0)
    )
    if front_tol is None:
        tol = max(0.01 * max(base, h_max0 - base), 1e-9)
    else:
        tol = _finite_scalar("front_tol", front_tol, lo=0.0, lo_open=True)
    # cells thinner than h_dry carry no momentum (relative to the initial depth scale;
    # 1e-12 m per metre of depth is far below any resolved thickness)
    h_dry = 1e-12 * (h_max0 if h_max0 > 0.0 else 1e-3)

    if alpha_depth is None:
        h_alpha = 0.01 * (h_max0 if h_max0 > 0.0 else 1e-3)
    else:
        h_alpha = _finite_scalar("alpha_depth", alpha_depth, lo=0.0)
    theta_r = math.radians(theta)
    S = _Setup(
        ndim=ndim,
        dx=dx,
        dy=dy,
        alpha=alpha,
        k=K * g * math.cos(theta_r),
        g_sin=g * math.sin(theta_r),
        g_cos=g * math.cos(theta_r),
        limiter=limiter,
        bx=bx,
        by=by,
        law=law,
        nu=nu,
        shower=shower_src,
        h_dry=h_dry,
        h_alpha=h_alpha,
    )
    mx = h * u
    my = None if v is None else h * v
    if h_dry > 0:
        mx = np.where(h > h_dry, mx, 0.0)
        if my is not None:
            my = np.where(h > h_dry, my, 0.0)

    t_out = np.linspace(0.0, t_end, n_out)
    H = np.empty((n_out,) + shape)
    MX = np.empty((n_out,) + shape)
    MY = None if my is None else np.empty((n_out,) + shape)
    H[0], MX[0] = h, mx
    if MY is not None:
        MY[0] = my

    hancock = _Hancock(shape, S) if scheme == "hancock" else None
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_out - 1, desc="simulate", unit="frame")
    t = 0.0
    n_steps = 0
    try:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for j in range(1, n_out):
                t_next = t_out[j]
                while t < t_next:
                    dt = _dt_max(h, mx, my, S, cfl, hancock)
                    if t + dt >= t_next - 1e-12 * t_end:
                        dt = t_next - t
                    if hancock is None:
                        h, mx, my = _step(h, mx, my, dt, S)
                    else:
                        h, mx, my = _hancock_step(h, mx, my, dt, S, hancock)
                    t = t_next if dt == t_next - t else t + dt
                    n_steps += 1
                    if n_steps > max_steps:
                        raise SolverError(
                            f"max_steps = {max_steps} reached at t = {t:.4g} s of t_end = {t_end} s "
                            f"(last dt = {dt:.3g} s): raise max_steps or coarsen the grid"
                        )
                if not (np.all(np.isfinite(h)) and np.all(np.isfinite(mx))):
                    raise SolverError(
                        f"the solution became non-finite before t = {t_next:.4g} s "
                        "(check the parameters: a rheology returning NaN?)"
                    )
                H[j], MX[j] = h, mx
                if MY is not None:
                    MY[j] = my
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()

    return _dataset(
        H,
        MX,
        MY,
        t_out,
        xs,
        ys,
        S=S,
        factor=factor,
        base=base,
        tol=tol,
        n_steps=n_steps,
        attrs={
            "theta_deg": theta,
            "alpha": alpha,
            "K": K,
            "g": g,
            "t_end": t_end,
            "cfl": cfl,
            "limiter": limiter,
            "boundary": f"{bx[0]},{bx[1]}",
            "boundary_y": (f"{by[0]},{by[1]}" if ndim == 2 else "none"),
            "rheology": _describe(rheology),
            "friction": ("none" if friction is None else float(friction)),
            "shower": shower_q,
            "shower_fraction": float(shower_fraction),
            "viscosity": nu,
            "front_base": base,
            "front_tol": tol,
            "profile_factor": factor,
            "n_steps": n_steps,
            "n_fallback_steps": 0 if hancock is None else hancock.fallbacks,
            "alpha_depth": h_alpha,
            "scheme": "finite volumes: MUSCL ("
            + limiter
            + (
                ")-Hancock + Roe (Harten-Hyman entropy fix; HLL with eq. (5) speeds at dry and thin "
                "faces); "
                if scheme == "hancock"
                else ") + HLL with eq. (5) speeds + SSP-RK2; "
            )
            + "friction by projection",
        },
    )


def _dataset(H, MX, MY, t_out, xs, ys, *, S, factor, base, tol, n_steps, attrs) -> xr.Dataset:
    with np.errstate(divide="ignore", invalid="ignore"):
        U = np.where(H > S.h_dry, MX / np.where(H > S.h_dry, H, 1.0), 0.0)
        V = None if MY is None else np.where(H > S.h_dry, MY / np.where(H > S.h_dry, H, 1.0), 0.0)
    dims = ("t", "x") if ys is None else ("t", "y", "x")
    coords = {
        "t": ("t", t_out, {"units": "s", "long_name": "time"}),
        "x": ("x", xs, {"units": "m", "long_name": "down-slope distance"}),
    }
    if ys is not None:
        coords["y"] = ("y", ys, {"units": "m", "long_name": "cross-slope distance"})
    ds = xr.Dataset(coords=coords)
    ds["h"] = (dims, H, {"units": "m", "long_name": "flow depth normal to the plane"})
    ds["u"] = (dims, U, {"units": "m s-1", "long_name": "depth-averaged down-slope velocity"})
    if V is not None:
        ds["v"] = (dims, V, {"units": "m s-1", "long_name": "depth-averaged cross-slope velocity"})
    ds["u_s"] = (
        dims,
        factor * U,
        {
            "units": "m s-1",
            "long_name": f"surface down-slope velocity ({factor:.4g} x depth-averaged, from alpha)",
        },
    )
    thr = base + tol
    fronts = front_positions(H, xs, thr)
    lead = np.array([f[-1] if f.size else np.nan for f in fronts])
    cell = S.dx if ys is None else S.dx * S.dy
    vol_units = "m2" if ys is None else "m3"
    ds["volume"] = (
        "t",
        H.reshape(H.shape[0], -1).sum(axis=1) * cell,
        {
            "units": vol_units,
            "long_name": "grain volume on the plane" + (" per unit width" if ys is None else ""),
        },
    )
    front_note = (
        f"where h first falls to front_base + front_tol = {thr:.4g} m going down-slope "
        "(linear interpolation between cell centres)"
    )
    if ys is None:
        ds["x_front"] = (
            "t",
            lead,
            {"units": "m", "long_name": "leading avalanche front", "description": front_note},
        )
        nmax = max([f.size for f in fronts] + [1])
        allf = np.full((len(fronts), nmax), np.nan)
        for i, f in enumerate(fronts):
            allf[i, : f.size] = f
        ds = ds.assign_coords(
            front=(
                "front",
                np.arange(nmax),
                {"units": "1", "long_name": "front index, up-slope first"},
            )
        )
        ds["x_fronts"] = (
            ("t", "front"),
            allf,
            {
                "units": "m",
                "long_name": "avalanche fronts, down-slope order",
                "description": front_note,
            },
        )
    else:
        lead = lead.reshape(H.shape[0], H.shape[1])
        with np.errstate(all="ignore"):
            ok = np.isfinite(lead).any(axis=1)
            lead_all = np.where(
                ok, np.nanmax(np.where(np.isfinite(lead), lead, -np.inf), axis=1), np.nan
            )
        ds["x_front_y"] = (
            ("t", "y"),
            lead,
            {"units": "m", "long_name": "leading front per row", "description": front_note},
        )
        ds["x_front"] = (
            "t",
            lead_all,
            {
                "units": "m",
                "long_name": "leading avalanche front (over all rows)",
                "description": front_note,
            },
        )
    ds.attrs.update(attrs)
    ds.attrs["title"] = "granimg Saint-Venant run"
    return ds


def gray_edwards_viscosity(rheology: Any, *, theta_deg: float, g: float = 9.81) -> float:
    """Depth-averaged viscosity ``nu`` [m^(3/2) s-1] of Gray & Edwards (2014) for ``simulate``.

    ``nu = (2/9) (L/beta) sin(theta)/sqrt(cos(theta)) sqrt(g) (tan(theta) - mu1)/(mu2 - tan(theta))``
    from the mu(I) rheology behind the Pouliquen–Forterre law (``L``, ``beta_pf``,
    ``mu1 = tan(zeta1)``, ``mu2 = tan(zeta2)`` of the rheology).

    Raises
    ------
    SolverError
        The rheology lacks those fields, or ``theta`` is outside ``(zeta1, zeta2)``.

    References
    ----------
    Gray, J. M. N. T. & Edwards, A. N. 2014 A depth-averaged mu(I)-rheology for shallow
    granular free-surface flows. J. Fluid Mech. 755, 503-534, eq. (3.19).
    """
    try:
        L, beta, mu1, mu2 = (float(getattr(rheology, n)) for n in ("L", "beta_pf", "mu1", "mu2"))
    except (AttributeError, TypeError):
        raise SolverError(
            f"rheology = {rheology!r}: needs L, beta_pf, mu1 and mu2 (a granimg.theory.Rheology)"
        ) from None
    th = math.radians(_finite_scalar("theta_deg", theta_deg, lo=0.0, hi=90.0, hi_open=True))
    t = math.tan(th)
    if not mu1 < t < mu2:
        raise SolverError(
            f"theta_deg = {theta_deg}: the viscosity is defined for tan(theta) between mu1 = "
            f"{mu1:.4g} and mu2 = {mu2:.4g}"
        )
    return (
        (2.0 / 9.0)
        * (L / beta)
        * math.sin(th)
        / math.sqrt(math.cos(th))
        * math.sqrt(g)
        * ((t - mu1) / (mu2 - t))
    )


def avalanche_on_layer(
    rheology: FrictionLaw,
    *,
    theta_deg: float,
    h_s: float,
    hump_height: float,
    hump_length: float | None = None,
    hump_position: float | None = None,
    length: float = 0.5,
    dx: float = 1e-3,
    t_end: float = 1.0,
    width: float | None = None,
    dy: float | None = None,
    hump_width: float | None = None,
    alpha: float = 4.0 / 3.0,
    K: float = 1.0,
    n_out: int = 100,
    viscosity: float | None = None,
    cfl: float | None = None,
    g: float = 9.81,
    progress: bool = False,
    scheme: Literal["hancock", "ssp-rk2"] = "hancock",
) -> xr.Dataset:
    """An avalanche released on a static layer: a hump at rest on a uniform layer of depth h_s.

    The plane ``0 <= x <= length`` has a wall at the top and an open foot; it carries a
    static layer of thickness ``h_s`` and, near the top, a smooth hump
    ``h_s + hump_height cos^2(pi (x - hump_position)/hump_length)`` at rest, which
    collapses when deeper than ``h_start`` and runs down the layer, eroding it at its
    front and re-depositing it at its tail.

    Parameters
    ----------
    rheology : object with ``mu(h, Fr)`` and ``mu_start(h)``
        E.g. ``granimg.theory.Rheology.preset("sand")``.
    theta_deg : float
        Inclination [deg].
    h_s : float
        Static layer thickness [m] (at most ``rheology.h_start(theta_deg)`` when the
        rheology has ``h_start``, so that the layer stays at rest).
    hump_height : float
        Height of the hump ABOVE the static layer [m] (the maximum depth is ``h_s +
        hump_height``).
    hump_length : float, optional
        Down-slope length of the hump [m]; default 10 % of ``length``.
    hump_position : float, optional
        Centre of the hump [m]; default just below the top: ``0.05 length + hump_length/2``.
    length : float, default: 0.5
        Plane length [m].
    dx : float, default: 1e-3
        Cell size [m].
    t_end : float, default: 1
        Duration [s].
    width, dy, hump_width : float, optional
        Give ``width`` [m] for a 2-D run (cells ``dy``, default ``dx``); the hump is then a
        ``cos^2`` bump of cross-slope extent ``hump_width`` (default ``width/2``) centred
        across the plane, with side walls.
    alpha, K, n_out, viscosity, cfl, g, progress, scheme
        As for :func:`simulate`.

    Returns
    -------
    Dataset
        As :func:`simulate`, with extra attrs ``h_s``, ``hump_height``, ``hump_length``,
        ``hump_position``.

    Examples
    --------
    >>> from granimg.theory import Rheology
    >>> ds = avalanche_on_layer(Rheology.preset("sand"), theta_deg=36.8, h_s=1.2e-3,
    ...                         hump_height=2.4e-3, length=0.3, t_end=0.5)  # doctest: +SKIP
    """
    theta = _finite_scalar("theta_deg", theta_deg, lo=0.0, hi=90.0, hi_open=True)
    h_s = _finite_scalar("h_s", h_s, lo=0.0)
    A = _finite_scalar("hump_height", hump_height, lo=0.0)
    length = _finite_scalar("length", length, lo=0.0, lo_open=True)
    dx = _finite_scalar("dx", dx, lo=0.0, lo_open=True)
    if dx > length / 3:
        raise SolverError(f"dx = {dx}: must be at most length/3 = {length / 3:.3g} m")
    ell = (
        0.1 * length
        if hump_length is None
        else _finite_scalar("hump_length", hump_length, lo=0.0, lo_open=True)
    )
    xc = (
        0.05 * length + 0.5 * ell
        if hump_position is None
        else _finite_scalar("hump_position", hump_position)
    )
    h_start = getattr(rheology, "h_start", None)
    if callable(h_start):
        hs_max = float(h_start(theta))
        if h_s > hs_max * (1 + 1e-9):
            raise SolverError(
                f"h_s = {h_s:.4g} m: thicker than h_start({theta} deg) = {hs_max:.4g} m, so the "
                "layer would not stay at rest; choose h_s <= h_start"
            )
    n = round(length / dx)
    xs = (np.arange(n) + 0.5) * dx
    bump_x = np.where(np.abs(xs - xc) < 0.5 * ell, np.cos(np.pi * (xs - xc) / ell) ** 2, 0.0)
    kw = {
        "rheology": rheology,
        "theta_deg": theta,
        "alpha": alpha,
        "K": K,
        "t_end": t_end,
        "n_out": n_out,
        "boundary": ("wall", "outflow"),
        "viscosity": viscosity,
        "cfl": cfl,
        "g": g,
        "progress": progress,
        "scheme": scheme,
        "front_base": h_s,
    }
    if width is None:
        ds = simulate(h_s + A * bump_x, x=xs, **kw)
    else:
        width = _finite_scalar("width", width, lo=0.0, lo_open=True)
        dy = dx if dy is None else _finite_scalar("dy", dy, lo=0.0, lo_open=True)
        wy = (
            0.5 * width
            if hump_width is None
            else _finite_scalar("hump_width", hump_width, lo=0.0, lo_open=True)
        )
        ny = round(width / dy)
        ys = (np.arange(ny) + 0.5) * dy
        yc = 0.5 * width
        bump_y = np.where(np.abs(ys - yc) < 0.5 * wy, np.cos(np.pi * (ys - yc) / wy) ** 2, 0.0)
        ds = simulate(
            h_s + A * bump_y[:, None] * bump_x[None, :], x=xs, y=ys, boundary_y="wall", **kw
        )
    ds.attrs.update(h_s=h_s, hump_height=A, hump_length=ell, hump_position=xc)
    return ds
