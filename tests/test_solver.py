"""Tests of granimg.solver: known answers (exact dam breaks, linear stability, steady flows,
erosion-deposition waves) with the tolerance and its reason stated at each assertion."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr
from scipy.optimize import brentq

from granimg.errors import SolverError
from granimg.solver import (
    avalanche_on_layer,
    exact,
    gray_edwards_viscosity,
    profile_factor,
    simulate,
)
from granimg.theory import Rheology

G = 9.81


def _layer(r: Rheology, theta: float) -> float:
    """A static layer 40 % of the way from h_stop to h_start [m], derived from the preset
    (3.0 mm for glass beads at 24.3 deg, 1.46 mm for sand at 36.8 deg with today's presets)."""
    h_stop, h_start = float(r.h_stop(theta)), float(r.h_start(theta))
    return h_stop + 0.4 * (h_start - h_stop)


def _cells(n: int, lo: float, hi: float) -> np.ndarray:
    dx = (hi - lo) / n
    return lo + (np.arange(n) + 0.5) * dx


def _l1(a: np.ndarray, b: np.ndarray, dx: float) -> float:
    return float(np.sum(np.abs(np.asarray(a) - np.asarray(b))) * dx)


def _order(ns, errs) -> float:
    """Least-squares slope of log(error) against log(dx) over all resolutions."""
    return float(-np.polyfit(np.log(ns), np.log(errs), 1)[0])


# ------------------------------------------------------------------------------------------
# Exact dam breaks
# ------------------------------------------------------------------------------------------


SCHEMES = ["hancock", "ssp-rk2"]


@pytest.mark.parametrize("scheme", SCHEMES)
def test_ritter_dry_dam_break_converges_at_first_order(scheme):
    ns = [100, 200, 400]
    errs = []
    for n in ns:
        x = _cells(n, -10.0, 10.0)
        ds = simulate(
            np.where(x < 0, 1.0, 0.0), x=x, theta_deg=0.0, alpha=1.0, g=1.0, t_end=2.0, n_out=2,
            scheme=scheme,
        )
        ref = exact.ritter(x, 2.0, h0=1.0, g=1.0)
        errs.append(_l1(ds.h.isel(t=-1), ref.h, 20.0 / n))
        # positivity at the dry front: no negative depth, no NaN anywhere
        assert np.all(ds.h.values >= 0.0) and np.all(np.isfinite(ds.u.values))
    p = _order(ns, errs)
    # The wet/dry front (h ~ (x_f - x)^2 with a jump in u) limits a second-order MUSCL
    # scheme to first order in L1 (e.g. Toro 2001 §10.6; Audusse et al. 2004): expect ~1.
    assert 0.85 < p < 1.6, (p, errs)
    # absolute accuracy at 400 cells: 0.4 % of the released volume (20 m2), well above
    # round-off and below what a sign or factor error would give
    assert errs[-1] < 0.004 * 10.0


@pytest.mark.parametrize("scheme", SCHEMES)
def test_stoker_wet_dam_break_converges_at_first_order(scheme):
    ns = [100, 200, 400]
    errs = []
    for n in ns:
        x = _cells(n, -10.0, 10.0)
        ds = simulate(
            np.where(x < 0, 3.0, 1.0), x=x, theta_deg=0.0, alpha=1.0, g=1.0, t_end=2.0, n_out=2,
            scheme=scheme,
        )
        ref = exact.stoker(x, 2.0, h_left=3.0, h_right=1.0, g=1.0)
        errs.append(_l1(ds.h.isel(t=-1), ref.h, 20.0 / n))
    p = _order(ns, errs)
    # a shock smeared over a fixed number of cells gives an O(dx) L1 error: expect ~1
    assert 0.85 < p < 1.6, (p, errs)


def test_hancock_is_more_accurate_than_ssp_rk2_on_the_wet_dam_break():
    # Stoker's exact solution, 500 cells (the benchmark's smallest grid): MUSCL-Hancock with
    # Roe fluxes at CFL 0.9 smears the shock and the rarefaction's corners less than
    # MUSCL-HLL-SSP-RK2 at CFL 0.45 (measured 1.25e-2 against 1.96e-2; PyClaw's classic
    # Roe scheme 1.44e-2): demand a 25 % smaller error, and half the steps
    x = _cells(500, -5.0, 5.0)
    ref = exact.stoker(x, 2.0, h_left=3.0, h_right=1.0, g=1.0).h
    runs = {
        sc: simulate(np.where(x < 0, 3.0, 1.0), x=x, theta_deg=0.0, alpha=1.0, g=1.0, t_end=2.0,
                     n_out=2, scheme=sc)
        for sc in SCHEMES
    }
    err = {sc: _l1(ds.h.isel(t=-1), ref, 10.0 / 500) for sc, ds in runs.items()}
    assert err["hancock"] < 0.75 * err["ssp-rk2"], err
    assert runs["hancock"].attrs["n_steps"] < 0.55 * runs["ssp-rk2"].attrs["n_steps"]
    assert runs["hancock"].attrs["n_fallback_steps"] == 0


def test_hancock_converges_at_second_order_on_a_smooth_wave():
    # a smooth periodic hump (alpha = 4/3, K = 1) before any shock forms: against a run at
    # 1600 cells averaged onto each grid, the L1 error falls at ~2nd order (MC clips the
    # extrema a little: demand > 1.7; a first-order step would give ~1)
    def run(n):
        x = _cells(n, 0.0, 1.0)
        h0 = 1e-2 * (1.0 + 0.2 * np.sin(2 * np.pi * x))
        u0 = 0.05 * np.cos(2 * np.pi * x)
        return simulate(h0, x=x, u0=u0, theta_deg=0.0, alpha=4 / 3, t_end=0.1, n_out=2,
                        boundary="periodic").h.values[-1]

    fine = run(1600)
    ns = [50, 100, 200]
    errs = [float(np.abs(run(n) - fine.reshape(n, -1).mean(axis=1)).mean()) for n in ns]
    assert _order(ns, errs) > 1.7, errs


def test_hancock_keeps_depths_positive_where_two_rarefactions_empty_the_middle():
    # h = 1, u = -/+ 6 (g = 1): the two rarefactions empty the middle (a vacuum forms for
    # |u| > 2 sqrt(g h)); depths stay >= 0, mass is conserved to round-off and the solution
    # keeps its mirror symmetry to round-off
    x = _cells(400, -10.0, 10.0)
    ds = simulate(np.ones(400), x=x, u0=np.where(x < 0, -6.0, 6.0), theta_deg=0.0, alpha=1.0,
                  g=1.0, t_end=1.5, n_out=4, boundary="wall")
    h = ds.h.values
    assert np.all(h >= 0.0) and np.all(np.isfinite(ds.u.values))
    assert float(h[-1, 195:205].max()) < 5e-3  # the middle is (nearly) empty
    v = ds.volume.values
    assert np.all(np.abs(v - v[0]) < 1e-12 * v[0])
    np.testing.assert_allclose(h[-1], h[-1, ::-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.u.values[-1], -ds.u.values[-1, ::-1], rtol=0, atol=1e-12)


def test_a_step_that_would_go_negative_is_redone_with_ssp_rk2(monkeypatch):
    # the compiled step reports the most negative depth it produced; below -h_dry the step
    # is thrown away and redone with SSP-RK2 sub-steps (positivity-preserving): force that
    # report on the 3rd step and check the run stays conservative and counts it
    from granimg.solver import run

    real = run.hk.step
    calls = {"n": 0}

    def step(*a, **kw):
        worst, rate, h_max = real(*a, **kw)
        calls["n"] += 1
        return (-1.0 if calls["n"] == 3 else worst), rate, h_max

    monkeypatch.setattr(run.hk, "step", step)
    x = _cells(200, -5.0, 5.0)
    ds = simulate(np.where(x < 0, 3.0, 1.0), x=x, theta_deg=0.0, alpha=1.0, g=1.0, t_end=0.5,
                  n_out=2, boundary="wall")
    assert ds.attrs["n_fallback_steps"] == 1
    v = ds.volume.values
    assert abs(v[-1] - v[0]) < 1e-12 * v[0] and np.all(ds.h.values >= 0.0)
    ref = exact.stoker(x, 0.5, h_left=3.0, h_right=1.0, g=1.0).h
    assert _l1(ds.h.isel(t=-1), ref, 10.0 / 200) < 0.05  # still the dam break


def test_stoker_middle_state_satisfies_rankine_hugoniot():
    hm, um, s = exact.stoker_middle_state(3.0, 1.0, g=1.0)
    # mass and momentum jump conditions across the shock, to round-off (1e-12)
    assert s * (hm - 1.0) == pytest.approx(hm * um, rel=1e-12)
    assert s * hm * um == pytest.approx(hm * um**2 + 0.5 * (hm**2 - 1.0), rel=1e-12)


def test_mangeney_frictional_dam_break_front_and_profile():
    th, de, h0, t = 35.0, 20.0, 0.1, 0.4
    n = 600
    x = _cells(n, -1.5, 1.5)
    dx = 3.0 / n
    ds = simulate(
        np.where(x < 0, h0, 0.0),
        x=x,
        theta_deg=th,
        friction=math.tan(math.radians(de)),
        alpha=1.0,
        t_end=t,
        n_out=5,
    )
    ref = exact.mangeney(x, t, h0=h0, theta_deg=th, delta_deg=de)
    # front: where the exact h equals the solver's threshold front_base + front_tol
    thr = ds.attrs["front_base"] + ds.attrs["front_tol"]
    geff = G * math.cos(math.radians(th))
    shift = ref.attrs["acceleration"] * t * t / 2
    x_thr = shift + t * (2 * math.sqrt(geff * h0) - 3 * math.sqrt(geff * thr))
    # 3 cells: the front is smeared over a few cells by the scheme
    assert float(ds.x_front.isel(t=-1)) == pytest.approx(x_thr, abs=3 * dx)
    # profile: L1 error below 1 % of the moving volume (h0 * 3 c0 t) at 600 cells
    moving = x > -1.2  # away from the upstream boundary (the reservoir slides as a whole)
    err = _l1(ds.h.isel(t=-1).values[moving], ref.h.values[moving], dx)
    assert err < 0.01 * h0 * 3 * math.sqrt(geff * h0) * t
    # the speed behind the front is u = m t + 2 (xi + c0)/3 exactly in the rarefaction
    mid = np.abs(x - shift) < 0.1
    assert np.allclose(ds.u.isel(t=-1).values[mid], ref.u.values[mid], rtol=0.01)


# ------------------------------------------------------------------------------------------
# Conservation, steady states, positivity, symmetry
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("boundary", ["periodic", "wall"])
def test_mass_conserved_to_round_off_1d(boundary, scheme, rng):
    x = _cells(150, 0.0, 0.3)
    h0 = 2e-3 + 3e-3 * rng.random(150) * (rng.random(150) > 0.5)
    ds = simulate(
        h0,
        x=x,
        rheology=Rheology.preset("sand"),
        theta_deg=36.8,
        t_end=0.3,
        n_out=4,
        boundary=boundary,
        scheme=scheme,
    )
    v = ds.volume.values
    # round-off: ~1e-16 per cell-step, over ~1e2 steps and 150 cells
    assert np.all(np.abs(v - v[0]) < 1e-12 * v[0])
    assert float(ds.u.isel(t=-1).pipe(np.abs).max()) > 0.0  # it did move


@pytest.mark.parametrize("scheme", SCHEMES)
def test_mass_conserved_and_dry_zero_depth_2d(scheme, rng):
    x = _cells(60, 0.0, 0.3)
    y = _cells(40, 0.0, 0.2)
    X, Y = np.meshgrid(x, y)
    h0 = np.where((X - 0.1) ** 2 + (Y - 0.1) ** 2 < 0.04**2, 5e-3, 0.0)  # exact zeros around
    ds = simulate(
        h0,
        x=x,
        y=y,
        rheology=Rheology.preset("glass_beads"),
        theta_deg=28.0,
        t_end=0.3,
        n_out=4,
        boundary="wall",
        boundary_y="wall",
        scheme=scheme,
    )
    v = ds.volume.values
    assert np.all(np.abs(v - v[0]) < 1e-12 * v[0])  # round-off, as in 1D
    assert np.all(ds.h.values >= 0.0)
    for name in ("h", "u", "v", "u_s"):
        assert np.all(np.isfinite(ds[name].values)), name
    assert ds.h.dims == ("t", "y", "x")
    assert float(ds.x_front.isel(t=-1)) > float(ds.x_front.isel(t=0))  # the pile spread down


@pytest.mark.parametrize("scheme", SCHEMES)
def test_steady_uniform_flow_stays_steady(scheme):
    r = Rheology.preset("glass_beads")
    th = 24.3
    Fr = 0.5
    h = (Fr + r.Gamma) * float(r.h_stop(th)) / r.beta_pf  # Fr = beta h/h_stop - Gamma
    u = Fr * math.sqrt(G * h * math.cos(math.radians(th)))
    x = _cells(50, 0.0, 0.1)
    ds = simulate(
        np.full(50, h),
        x=x,
        u0=np.full(50, u),
        rheology=r,
        theta_deg=th,
        t_end=1.0,
        n_out=3,
        boundary="periodic",
        scheme=scheme,
    )
    # mu(h, Fr) = tan(theta) is an exact fixed point of the scheme: only round-off remains
    assert np.allclose(ds.h.values, h, rtol=1e-12, atol=0)
    assert np.allclose(ds.u.values, u, rtol=1e-9, atol=0)


def test_2d_run_uniform_across_equals_1d():
    x = _cells(120, -1.0, 1.0)
    # cells 1e6 m wide across: the cross-slope CFL rate (sqrt(k h)/dy) then changes the
    # adaptive step by ~1e-8 relative, so both runs take the same steps to ~1e-8
    y = _cells(7, 0.0, 7e6)
    h1 = np.where(x < 0, 0.2, 0.05)
    kw = {"x": x, "theta_deg": 10.0, "friction": 0.1, "alpha": 4 / 3, "t_end": 0.3, "n_out": 3}
    d1 = simulate(h1, **kw)
    d2 = simulate(np.tile(h1, (7, 1)), y=y, **kw)
    # the cross-slope fluxes vanish identically for a y-uniform state: equal up to the
    # 1e-8 step difference (a dropped or doubled term would differ by percents)
    np.testing.assert_allclose(
        d2.h.values, np.broadcast_to(d1.h.values[:, None, :], d2.h.shape), rtol=1e-6, atol=0
    )
    assert np.all(d2.v.values == 0.0)


def test_2d_transpose_symmetry_on_flat_plane():
    x = _cells(40, -0.2, 0.2)
    X, Y = np.meshgrid(x, x)
    h0 = 1e-2 * np.exp(-((X - 0.03) ** 2 + 2 * (Y + 0.02) ** 2) / 0.004)
    ds = simulate(
        h0,
        x=x,
        y=x,
        theta_deg=0.0,
        friction=0.3,
        t_end=0.2,
        n_out=2,
        boundary="outflow",
        boundary_y="outflow",
    )
    dt = simulate(
        h0.T,
        x=x,
        y=x,
        theta_deg=0.0,
        friction=0.3,
        t_end=0.2,
        n_out=2,
        boundary="outflow",
        boundary_y="outflow",
    )
    # on a flat plane x and y are interchangeable: transposing the input transposes the
    # output, to round-off (catches x/y mix-ups in the 2-D sweeps)
    np.testing.assert_allclose(dt.h.values[-1], ds.h.values[-1].T, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(dt.v.values[-1], ds.u.values[-1].T, rtol=1e-9, atol=1e-12)


def test_blocked_flux_computation_equals_whole_grid(monkeypatch):
    # the numpy SSP-RK2 scheme's cache-sized blocks (the compiled Hancock step has none)
    from granimg.solver import run

    r = Rheology.preset("sand")
    x = _cells(70, 0.0, 0.14)
    y = _cells(9, 0.0, 0.018)
    X, Y = np.meshgrid(x, y)
    h2 = 1.5e-3 + 3e-3 * np.exp(-((X - 0.03) ** 2 + (Y - 0.009) ** 2) / 2e-4)
    kw = {"x": x, "rheology": r, "theta_deg": 36.8, "t_end": 0.1, "n_out": 2, "viscosity": 1e-4,
          "scheme": "ssp-rk2"}
    whole1 = simulate(h2[4], **kw)
    whole2 = simulate(h2, y=y, **kw)
    monkeypatch.setattr(run, "_BLOCK", 16)  # 1D: 5 overlapping slices; 2D: 1-row blocks
    # the blocks see the same stencils: identical to the last bit
    assert np.array_equal(simulate(h2[4], **kw).h.values, whole1.h.values)
    b2 = simulate(h2, y=y, **kw)
    assert np.array_equal(b2.h.values, whole2.h.values)
    assert np.array_equal(b2.v.values, whole2.v.values)


@pytest.mark.parametrize("two_d", [False, True])
def test_moving_window_equals_whole_grid(monkeypatch, two_d):
    # the numpy SSP-RK2 scheme's window of moving cells (the compiled Hancock step has none)
    from granimg.solver import run

    r = Rheology.preset("glass_beads")
    kw = {
        "rheology": r,
        "theta_deg": 24.3,
        "h_s": 3e-3,
        "hump_height": 3e-3,
        "length": 0.2,
        "dx": 1e-3,
        "t_end": 0.3,
        "n_out": 4,
        "hump_length": 0.03,
        "viscosity": 2e-4,
        "scheme": "ssp-rk2",
    }
    if two_d:
        kw.update(width=0.012, hump_width=0.006)
    windowed = avalanche_on_layer(r, **{k: v for k, v in kw.items() if k != "rheology"})
    monkeypatch.setattr(run, "_WINDOW", False)
    whole = avalanche_on_layer(r, **{k: v for k, v in kw.items() if k != "rheology"})
    # outside the window every face joins two cells at rest, whose closed-form fluxes are
    # the kernel's: identical to the last bit
    assert np.array_equal(windowed.h.values, whole.h.values)
    assert np.array_equal(windowed.u.values, whole.u.values)
    assert float(windowed.x_front.isel(t=-1)) < 0.15  # the window was smaller than the grid


def test_viscosity_damps_sound_waves_at_the_linear_rate():
    # frictionless flat layer, u = eps sin(k x): sound waves whose energy decays as
    # exp(-D k^2 t) with D = nu h^(1/2) (linearised eq. with (nu h^(3/2) u_x)_x / h)
    h0, nu, n, lam = 0.1, 0.02, 100, 1.0
    x = _cells(n, 0.0, lam)
    k = 2 * np.pi / lam
    D = nu * math.sqrt(h0)
    kw = {
        "x": x,
        "u0": 1e-4 * np.sin(k * x),
        "theta_deg": 0.0,
        "alpha": 1.0,
        "t_end": 3.0,
        "n_out": 31,
        "boundary": "periodic",
    }
    dv = simulate(np.full(n, h0), viscosity=nu, **kw)
    d0 = simulate(np.full(n, h0), **kw)

    def energy(ds):
        eta = ds.h.values - h0
        return np.sum(h0 * ds.u.values**2 + G * eta**2, axis=1)

    rate = -np.polyfit(dv.t.values, np.log(energy(dv)), 1)[0]
    rate0 = -np.polyfit(d0.t.values, np.log(energy(d0)), 1)[0]
    # 10 %: the scheme's own damping (rate0, subtracted) and the O(D k / c) oscillation
    # of the energy of a damped oscillator
    assert rate - rate0 == pytest.approx(D * k * k, rel=0.10)


# ------------------------------------------------------------------------------------------
# Linear stability of steady flow
# ------------------------------------------------------------------------------------------


def _fr_c_independent(alpha: float, Gamma: float, K: float = 1.0) -> float:
    """Fr where the kinematic speed d(hu)/dh = u (5/2 + Gamma/Fr) of the flow rule
    Fr = beta h/h_stop - Gamma reaches the characteristic speed u (alpha + sqrt(alpha (alpha-1)
    + K/Fr^2)) (Whitham's sub-characteristic condition), solved numerically here."""
    f = lambda fr: 2.5 + Gamma / fr - alpha - math.sqrt(alpha * (alpha - 1) + K / fr**2)
    return brentq(f, 1e-3, 50.0, xtol=1e-14)


def _growth_rate(r: Rheology, Fr: float, alpha: float, theta: float = 24.3, n: int = 128) -> float:
    h = (Fr + r.Gamma) * float(r.h_stop(theta)) / r.beta_pf
    u = Fr * math.sqrt(G * h * math.cos(math.radians(theta)))
    lam = 40 * h
    x = _cells(n, 0.0, lam)
    ds = simulate(
        h * (1 + 1e-3 * np.sin(2 * np.pi * x / lam)),
        x=x,
        u0=np.full(n, u),
        rheology=r,
        theta_deg=theta,
        alpha=alpha,
        t_end=5 * lam / u,
        n_out=11,
        boundary="periodic",
    )
    amp = np.abs(np.fft.rfft(ds.h.values, axis=1)[:, 1])
    return float(np.polyfit(ds.t.values[3:], np.log(amp[3:]), 1)[0])


@pytest.mark.parametrize("alpha", [1.0, 4.0 / 3.0])
def test_perturbation_grows_above_fr_c_and_decays_below(alpha):
    from granimg.theory import stability_threshold

    r = Rheology.preset("glass_beads")  # Gamma = 0
    fr_c = _fr_c_independent(alpha, r.Gamma)
    if alpha == 1.0:
        assert fr_c == pytest.approx(2.0 / 3.0, rel=1e-12)  # Forterre & Pouliquen 2003
    assert stability_threshold(alpha=alpha, Gamma=r.Gamma) == pytest.approx(fr_c, rel=1e-9)
    lo, hi = 0.95 * fr_c, 1.05 * fr_c
    s_lo = _growth_rate(r, lo, alpha)
    s_hi = _growth_rate(r, hi, alpha)
    # decays 5 % below, grows 5 % above: the crossover lies within 5 % of the theory
    assert s_lo < 0.0 < s_hi, (s_lo, s_hi)
    fr_cross = lo + (hi - lo) * (-s_lo) / (s_hi - s_lo)
    assert fr_cross == pytest.approx(fr_c, rel=0.05)


# ------------------------------------------------------------------------------------------
# Static layers, erosion-deposition waves, the two scenarios
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("material,theta", [("sand", 36.8), ("glass_beads", 24.3)])
def test_static_layer_below_h_start_stays_at_rest(material, theta):
    r = Rheology.preset(material)
    h_start = float(r.h_start(theta))
    x = _cells(40, 0.0, 0.1)
    at_rest = simulate(
        np.full(40, 0.99 * h_start),
        x=x,
        rheology=r,
        theta_deg=theta,
        t_end=2.0,
        n_out=3,
        boundary=("wall", "outflow"),
    )
    assert np.all(at_rest.u.values == 0.0)  # exactly: the projection holds it
    assert np.all(at_rest.h.values == at_rest.h.values[0])
    # and the test can fail: a layer 2 % thicker than h_start flows
    flows = simulate(
        np.full(40, 1.02 * h_start),
        x=x,
        rheology=r,
        theta_deg=theta,
        t_end=0.2,
        n_out=3,
        boundary="periodic",
    )
    assert float(flows.u.isel(t=-1).min()) > 0.0


def _wave_state(ds: xr.Dataset, h_s: float, i: int = -1):
    h = ds.h.isel(t=i).values
    u = ds.u.isel(t=i).values
    j = int(np.argmax(h))
    return h, u, j


@pytest.mark.parametrize("material,theta", [("glass_beads", 24.3), ("sand", 36.8)])
def test_avalanche_on_layer_is_an_erosion_deposition_wave(material, theta):
    r = Rheology.preset(material)
    h_s = _layer(r, theta)
    assert r.h_stop(theta) < h_s < r.h_start(theta)
    ds = avalanche_on_layer(
        r,
        theta_deg=theta,
        h_s=h_s,
        hump_height=h_s,
        hump_length=0.05,
        length=0.45,
        dx=1e-3,
        t_end=1.5,
        n_out=16,
        alpha=4 / 3,
    )
    t = ds.t.values
    xf = ds.x_front.values
    # wave speed from the front track over the last third of the run
    c = np.polyfit(t[-6:], xf[-6:], 1)[0]
    h, u, j = _wave_state(ds, h_s)
    c_mass = u[j] * h[j] / (h[j] - h_s)  # permanent form: c (h - h_s) = h u (mass)
    # 2 %: the wave is steady to better than that after 1 s (crest height changes < 1 %)
    assert c == pytest.approx(c_mass, rel=0.02)
    # the relation holds along the body behind the crest too (not inside the front's
    # smeared shock, where the discrete profile is not of permanent form)
    body = np.zeros(h.size, bool)
    body[j - 10 : j + 1] = True
    body &= (u > 0) & (h > 1.05 * h_s)
    assert body.sum() >= 5
    assert np.allclose(u[body] * h[body] / (h[body] - h_s), c, rtol=0.03)
    # it erodes the layer at the front and re-deposits behind: the layer ahead is untouched
    ahead = ds.x.values > xf[-1] + 0.005
    assert np.all(h[ahead] == h_s) and np.all(u[ahead] == 0.0)
    # behind it the layer is re-deposited thinner, draining slowly towards h_stop: well
    # behind the wave (first 0.1 m) slower than a third of the crest and below h_s
    behind = ds.x.values < 0.1
    assert np.all(u[behind] < 0.3 * u[j]) and np.all(h[behind] < h_s)
    assert np.all(h[behind] > 0.9 * float(r.h_stop(theta)))
    # quasi-steady: it picks up (h_s - deposit) per metre travelled, so the crest still
    # grows slowly, by < 5 % over the last third of the run
    h_early = ds.h.isel(t=-6).values.max()
    assert h.max() == pytest.approx(h_early, rel=0.05)


def _front(ds: xr.Dataset, h_s: float) -> dict:
    """Structure of the leading wave at the last output: crest, toe jump, steepness."""
    h, u, j = _wave_state(ds, h_s)
    x = ds.x.values
    dx = x[1] - x[0]
    ahead = h[j:]
    k = int(np.argmax(-np.diff(ahead)))  # steepest drop ahead of the crest: the toe
    return {
        "h_m": h[j],
        "u_m": u[j],
        "x_crest": x[j],
        "x_front": float(ds.x_front.isel(t=-1)),
        # drop over the 4 cells around the toe (a captured shock spans 1-3 cells), as a
        # fraction of the amplitude h_m - h_s
        "jump": (ahead[max(k - 1, 0)] - ahead[k + 2]) / (h[j] - h_s),
        "slope": (ahead[k] - ahead[k + 1]) / dx,
    }


@pytest.mark.parametrize("material,theta", [("sand", 36.8), ("glass_beads", 24.3)])
def test_two_scenarios_against_the_paper(material, theta):
    """What the solver shows for the paper's two scenarios (reported, not tuned).

    An avalanche of twice the layer's thickness released on a static layer between
    h_stop and h_start, alpha = 4/3, inviscid:

    * the paper's criterion a/c+ evaluated at the simulated crest gives the paper's regime
      for both materials ("shock" for sand, "continuous" for glass beads);
    * sand: the crest IS the front, a shock (its steepness doubles when dx halves) carrying
      the whole amplitude, as the paper says; but it travels at ~0.73 c+(crest), not at c+;
    * glass beads: the crest lies several cm behind the front over a smooth, gently rising
      body, as in the paper's "continuous" picture; but the toe is still a jump (~75 % of
      the amplitude): in these equations a front advancing into a layer at rest faster
      than sqrt(K g cos(theta) h_s) must be a shock; it travels at ~1.7 a(h_m), not at a;
    * both travel at the erosion-deposition speed c = u h/(h - h_s) (see the test above).
    """
    from granimg import theory

    r = Rheology.preset(material)
    h_s = _layer(r, theta)
    alpha = 4 / 3
    fronts = []
    for dx in (1e-3, 0.5e-3):
        ds = avalanche_on_layer(
            r,
            theta_deg=theta,
            h_s=h_s,
            hump_height=2 * h_s,
            hump_length=0.05,
            length=0.3,
            dx=dx,
            t_end=1.0,
            n_out=11,
            alpha=alpha,
        )
        fronts.append(_front(ds, h_s))
    f = fronts[-1]
    y = f["h_m"] / h_s
    c = np.polyfit(ds.t.values[-4:], ds.x_front.values[-4:], 1)[0]
    gc = G * math.cos(math.radians(theta))
    c_plus = alpha * f["u_m"] + math.sqrt(alpha * (alpha - 1) * f["u_m"] ** 2 + gc * f["h_m"])
    regime = {"sand": "shock", "glass_beads": "continuous"}[material]
    assert theory.regime(y, r, theta_deg=theta, alpha=alpha) == regime
    # the toe is a discontinuity in both: its steepness scales like 1/dx (ratio ~2 when
    # dx halves; a smooth front would keep it, ratio ~1)
    assert fronts[1]["slope"] > 1.6 * fronts[0]["slope"]
    # faster than the layer's own c+ = sqrt(k h_s): no smooth front can lead it
    assert c > math.sqrt(gc * h_s)
    # disagreement with the paper: the front is slower than c+ at the crest
    assert c < 0.9 * c_plus
    if material == "sand":
        assert f["jump"] > 0.9  # the whole amplitude in one jump: crest at the front
        assert f["x_front"] - f["x_crest"] < 6 * 0.5e-3  # within the smeared shock
        assert 2 * f["u_m"] > 0.9 * c  # u_s = 2 u close to u_f (paper: u_p/u_f ~ 1.4)
    else:
        assert f["jump"] < 0.9  # part of the rise is smooth ...
        assert f["x_front"] - f["x_crest"] > 0.02  # ... and the crest lags by > 2 cm
        assert c > 1.5 * float(theory.a(f["h_m"], r, theta_deg=theta))  # not at a(h_m)
        assert 2 * f["u_m"] < 0.6 * c  # u_s < u_f as in the paper (paper: ~0.7)


def test_shower_feeds_mass_and_starts_avalanches():
    r = Rheology.preset("sand")
    th = 36.8
    h_s = _layer(r, th)
    x = _cells(300, 0.0, 0.3)
    q = 2e-5  # [m2 s-1] ~ 0.03 kg m-1 s-1 / (1600 kg m-3)
    # a short run: the layer stays at rest, the shower zone (top 5 %: 15 cells) thickens
    # uniformly by Q t / (0.05 L), nothing changes below it (exact up to round-off)
    short = simulate(
        np.full(300, h_s),
        x=x,
        rheology=r,
        theta_deg=th,
        shower=q,
        t_end=0.02,
        n_out=2,
        boundary=("wall", "outflow"),
    )
    h = short.h.isel(t=-1).values
    np.testing.assert_allclose(h[:15], h_s + q * 0.02 / (0.05 * 0.3), rtol=1e-12)
    assert np.all(h[15:] == h_s) and np.all(short.u.values == 0.0)
    ds = simulate(
        np.full(300, h_s),
        x=x,
        rheology=r,
        theta_deg=th,
        shower=q,
        t_end=1.5,
        n_out=16,
        boundary=("wall", "outflow"),
    )
    v = ds.volume.values
    t = ds.t.values
    before = (ds.x_front.isnull() | (ds.x_front < 0.29)).values
    # until something reaches the foot, the volume grows at exactly Q (round-off)
    np.testing.assert_allclose(v[before], v[0] + q * t[before], rtol=1e-12)
    # an avalanche starts by itself and runs down beyond the shower zone
    assert float(ds.x_front.max()) > 0.2


# ------------------------------------------------------------------------------------------
# Output conventions and errors
# ------------------------------------------------------------------------------------------


def test_surface_velocity_profile_factors():
    assert profile_factor(1.0) == 1.0
    assert profile_factor(5 / 4) == pytest.approx(5 / 3, rel=1e-12)
    assert profile_factor(4 / 3) == pytest.approx(2.0, rel=1e-12)
    # a value between the named profiles maps monotonically between their factors
    assert 5 / 3 < profile_factor(1.3) < 2.0
    x = _cells(50, -1, 1)
    ds = simulate(np.where(x < 0, 0.1, 0.0), x=x, theta_deg=0.0, alpha=5 / 4, t_end=0.1, n_out=2)
    np.testing.assert_allclose(ds.u_s.values, 5 / 3 * ds.u.values, rtol=1e-12)


def test_two_piles_give_two_fronts():
    x = _cells(100, 0.0, 1.0)
    h0 = np.where((x > 0.2) & (x < 0.3), 0.01, 0.0) + np.where((x > 0.6) & (x < 0.7), 0.01, 0.0)
    ds = simulate(h0, x=x, theta_deg=30.0, friction=0.4, alpha=1.0, t_end=0.2, n_out=3)
    f = ds.x_fronts.values
    assert f.shape == (3, 2) and np.all(np.diff(f, axis=1) > 0.3)  # two, in down-slope order
    np.testing.assert_array_equal(ds.x_front.values, f[:, -1])  # the leading one
    # both piles are identical and far apart: their fronts move alike (to round-off)
    np.testing.assert_allclose(f[:, 1] - f[:, 0], 0.4, atol=1e-9)
    assert np.all(np.diff(f[:, 0]) > 0)


def test_every_output_has_units_and_long_name():
    x = _cells(30, 0.0, 0.1)
    y = _cells(8, 0.0, 0.02)
    for kw in ({}, {"y": y}):
        h0 = np.full((8, 30) if kw else 30, 1e-3)
        ds = simulate(h0, x=x, friction=0.5, theta_deg=20.0, t_end=0.01, n_out=2, **kw)
        for name in list(ds.variables):
            assert "units" in ds[name].attrs and "long_name" in ds[name].attrs, name
        for key in ("theta_deg", "alpha", "K", "g", "cfl", "boundary", "friction", "t_end"):
            assert key in ds.attrs


def test_avalanche_on_layer_checks_the_layer_and_writes_netcdf(tmp_path):
    r = Rheology.preset("glass_beads")
    with pytest.raises(SolverError, match="thicker than h_start"):
        avalanche_on_layer(r, theta_deg=24.3, h_s=1.1 * float(r.h_start(24.3)), hump_height=1e-3)
    ds = avalanche_on_layer(
        r,
        theta_deg=24.3,
        h_s=3e-3,
        hump_height=3e-3,
        length=0.1,
        dx=2e-3,
        t_end=0.05,
        n_out=3,
        width=0.02,
        progress=True,
    )
    assert ds.h.dims == ("t", "y", "x") and ds.attrs["h_s"] == 3e-3
    ds.to_netcdf(tmp_path / "run.nc", engine="scipy")  # attrs are netCDF-friendly
    back = xr.open_dataset(tmp_path / "run.nc", engine="scipy")
    assert back.attrs["hump_height"] == 3e-3
    back.close()


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"h0": np.full(10, -1.0)}, "h0: depths must be >= 0"),
        ({"h0": np.full(9, 1.0)}, r"h0: shape \(9,\) does not match"),
        ({"h0": np.full(10, np.nan)}, "h0: contains NaN"),
        (
            {"x": np.array([0.0, 1.0, 3.0] + list(range(4, 11)))},
            "x: cell centres must be increasing",
        ),
        ({"x": np.zeros((2, 5))}, "x: expected a 1-D array"),
        ({"theta_deg": 95.0}, "theta_deg = 95.0: must be < 90"),
        ({"alpha": 0.9}, "alpha = 0.9: must be >= 1"),
        ({"K": 0.0}, "K = 0.0: must be > 0"),
        ({"t_end": -1.0}, "t_end = -1.0: must be > 0"),
        ({"n_out": 1}, "n_out = 1: expected an integer >= 2"),
        ({"cfl": 1.2}, "cfl = 1.2: must be <= 1.0"),
        ({"cfl": 0.9, "scheme": "ssp-rk2"}, "cfl = 0.9: must be <= 0.5"),
        ({"scheme": "rk4"}, "scheme = 'rk4': expected 'hancock' or 'ssp-rk2'"),
        ({"boundary": "open"}, "boundary = 'open': expected one of"),
        ({"boundary": ("periodic", "wall")}, "periodic must apply to both ends"),
        ({"friction": 0.3, "rheology": Rheology.preset("sand")}, "give rheology or friction"),
        ({"rheology": object()}, "expected an object with mu"),
        ({"friction": -0.1}, "friction = -0.1: must be >= 0"),
        ({"shower": -1.0}, "shower = -1.0: must be >= 0"),
        ({"viscosity": np.inf}, "viscosity = inf: must be finite"),
        ({"limiter": "superbee"}, "limiter = 'superbee'"),
        ({"v0": np.zeros(10)}, "v0: a cross-slope velocity needs a 2-D run"),
        ({"max_steps": 3}, "max_steps = 3 reached"),
    ],
)
def test_bad_input_raises_solver_error(kwargs, match):
    args = {"h0": np.full(10, 1e-2), "x": np.arange(10) * 0.1, "theta_deg": 10.0, "t_end": 1.0}
    args.update(kwargs)
    h0 = args.pop("h0")
    with pytest.raises(SolverError, match=match):
        simulate(h0, **args)


def test_gray_edwards_viscosity_scales_and_rejects_bad_angles():
    r = Rheology.preset("glass_beads")
    nu = gray_edwards_viscosity(r, theta_deg=24.3)
    # linear in L and zero as tan(theta) -> mu1 (the formula's structure, exact to round-off)
    assert gray_edwards_viscosity(r.with_(L=2 * r.L), theta_deg=24.3) == pytest.approx(
        2 * nu, rel=1e-12
    )
    assert gray_edwards_viscosity(r, theta_deg=r.zeta1_deg + 1e-6) < 1e-6 * nu
    with pytest.raises(SolverError, match="theta_deg = 40.0: the viscosity is defined for tan"):
        gray_edwards_viscosity(r, theta_deg=40.0)
    with pytest.raises(SolverError, match="needs L, beta_pf, mu1 and mu2"):
        gray_edwards_viscosity(object(), theta_deg=24.3)


def test_exact_solutions_reject_bad_input():
    with pytest.raises(SolverError, match="h_right = 2.0: must be below h_left"):
        exact.stoker(np.zeros(3), 1.0, h_left=1.0, h_right=2.0)
    with pytest.raises(SolverError, match="need 0 <= delta <= theta"):
        exact.mangeney(np.zeros(3), 1.0, h0=1.0, theta_deg=20.0, delta_deg=30.0)
    with pytest.raises(SolverError, match="t = 0.0: must be finite and > 0"):
        exact.ritter(np.zeros(3), 0.0, h0=1.0)
    with pytest.raises(
        SolverError, match=r"alpha = 2.5: the profile shape factor must be in \[1, 2\)"
    ):
        profile_factor(2.5)


def test_face_fluxes_are_consistent_with_the_physical_flux(rng):
    # equal states on both sides of a face: every numerical flux is the physical flux
    # (h u, alpha h u^2 + k h^2/2, alpha h u v) to round-off, for HLL and for the Roe flux
    # of the Hancock step (dry and thin faces included: alpha relaxes below 2 h_alpha)
    from granimg.solver import _hancock as hk
    from granimg.solver import fluxes as fx

    h = np.concatenate([rng.uniform(1e-3, 1e-2, 50), [0.0, 1e-5, 2e-5]])
    u = rng.uniform(-0.5, 0.5, h.size) * (h > 0)
    v = rng.uniform(-0.5, 0.5, h.size) * (h > 0)
    alpha, k, h_alpha = 4 / 3, 9.81 * 0.8, 5e-5
    a = np.array([hk._alpha_eff(x, alpha, h_alpha)[0] for x in h])
    want = (h * u, a * h * u * u + 0.5 * k * h * h, a * h * u * v)
    got_hll = fx.hll_flux(h, u, h, u, alpha=alpha, k=k, vL=v, vR=v, h_alpha=h_alpha)
    got_roe = np.array([hk._face_flux.py_func(*s, *s, alpha, k, h_alpha, 1e-12)
                        for s in zip(h, u, v)]).T
    for got in (got_hll, got_roe):
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("alpha", [1.0, 4.0 / 3.0])
def test_roe_flux_holds_a_stationary_shock_exactly(alpha):
    # a stationary shock hL < hR with the same mass flux m on both sides, m^2 = k (hL + hR)
    # hL hR / (2 alpha) (Rankine-Hugoniot with zero speed): Roe's linearisation has the
    # jump as its single wave, so its flux equals the physical flux of either side (to
    # round-off), where HLL smears it (HLL's flux differs by percents)
    from granimg.solver import _hancock as hk
    from granimg.solver import fluxes as fx

    k = 9.81 * math.cos(math.radians(30.0))
    hL, hR = 2e-3, 5e-3
    m = math.sqrt(k * (hL + hR) * hL * hR / (2 * alpha))
    uL, uR = m / hL, m / hR
    FL = alpha * m * uL + 0.5 * k * hL**2
    FR = alpha * m * uR + 0.5 * k * hR**2
    assert FL == pytest.approx(FR, rel=1e-12)
    Fh, Fm, _ = hk._face_flux.py_func(hL, uL, 0.0, hR, uR, 0.0, alpha, k, 0.0, 1e-12)
    assert Fh == pytest.approx(m, rel=1e-12) and Fm == pytest.approx(FL, rel=1e-12)
    Hh, _, _ = fx.hll_flux(np.array([hL]), np.array([uL]), np.array([hR]), np.array([uR]),
                            alpha=alpha, k=k)
    assert abs(Hh[0] - m) > 0.01 * m
