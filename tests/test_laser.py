"""Tests of granimg.laser: sub-pixel line centres, triangulation, h_s, h_m, h(x, y)."""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from scipy import ndimage
from scipy.special import erf

from granimg import laser
from granimg.calibration import LaserSetup
from granimg.errors import MeasurementError, NoLaserLineError

MPP = 5.0e-4  # [m px-1]
FPS = 1000.0  # [s-1]
PHI = 15.0  # [degree]


def _calibrated(img: np.ndarray) -> xr.DataArray:
    """Counts (t, y, x) as calibrated laser frames at MPP and FPS."""
    import altlaser

    return altlaser._calibrated(img, MPP, FPS)


def _line_frames(xc, *, nx=90, amp=180.0, sigma=1.4, bg=12.0, noise=0.0, speckle=0.0,
                 texture=0.0, seed=0, dtype=np.uint16):
    """Calibrated frames of a pixel-integrated Gaussian line at true centres `xc` (t, y) [px],
    with read noise [counts], multiplicative speckle (gamma, rms `speckle`) and a static
    surface texture (grains lit by ambient light: correlated over ~2 px, rms `texture`
    [counts])."""
    rng = np.random.default_rng(seed)
    edges = np.arange(nx + 1) - 0.5
    c = (edges[None, None, :] - np.asarray(xc)[..., None]) / (math.sqrt(2) * sigma)
    img = amp * math.sqrt(2 * math.pi) * sigma * 0.5 * (erf(c[..., 1:]) - erf(c[..., :-1]))
    if speckle:
        sp = rng.gamma(1 / speckle**2, speckle**2, size=img.shape)
        sp = ndimage.gaussian_filter(sp, (0, 0.7, 0.7))
        img = img * sp / sp.mean()
    img = bg + img + noise * rng.standard_normal(img.shape)
    if texture:
        tex = ndimage.gaussian_filter(rng.random(img.shape[1:]), 1.0)
        img = img + 3.0 * texture + texture * (tex - tex.mean()) / tex.std()  # no clipping at 0
    img = np.clip(np.rint(img), 0, np.iinfo(dtype).max).astype(dtype)
    return _calibrated(img)


def _wavy(rng, nt=40, ny=70):
    """Sub-pixel centres: a random offset per frame plus a 3 px ripple along y."""
    return 40 + rng.uniform(-0.5, 0.5, (nt, 1)) + 3 * np.sin(np.arange(ny) / 10)[None, :]


def test_line_centre_clean_and_noisy(rng):
    xc = _wavy(rng)
    clean = laser.line_centres(_line_frames(xc))
    err = clean.values / MPP - xc
    # the issue asks 0.1 px; the three-point fit is exact for a Gaussian, what is left is
    # the smoothing across columns of the curved line: sigma_y**2 / 2 |x''| <= 0.015 px on
    # this ripple (3 px amplitude, 10 px radian length), more at the first and last column
    assert np.sqrt(np.mean(err**2)) <= 0.05
    assert np.median(np.abs(err)) <= 0.015
    noisy = laser.line_centres(_line_frames(xc, noise=5.0, speckle=0.4, seed=1))
    err = noisy.values / MPP - xc
    assert np.isfinite(err).mean() >= 0.99
    assert np.sqrt(np.nanmean(err**2)) <= 0.3  # the issue's 0.3 px with speckle and noise
    assert noisy.attrs["units"] == "m" and noisy.dims == ("t", "y")
    assert abs(noisy.attrs["line_sigma_px"] - 1.4) < 0.25  # pixel integration widens it


def test_subpixel_peak_is_exact_for_a_sampled_gaussian(rng):
    d = rng.uniform(-0.5, 0.5, 200)
    s = rng.uniform(0.8, 3.0, 200)
    g = lambda k: np.exp(-((k - d) ** 2) / (2 * s**2))
    np.testing.assert_allclose(laser.subpixel_peak(g(-1), g(0), g(1)), d, atol=1e-9)


@pytest.mark.parametrize("dtype", [np.uint8, np.int8, np.uint16, np.int32, np.int64,
                                   np.float32, np.float64])
@pytest.mark.parametrize("shape, axis", [((7,), None), ((8,), 0), ((3, 5, 128), 2),
                                         ((4, 6, 129), -1), ((6, 33, 4), 1), ((2, 9), 0),
                                         ((3, 1001), 1), ((4, 1000), -1)])  # select, not sort
def test_median_is_numpys_median_bit_for_bit(rng, dtype, shape, axis):
    # laser._median selects the middle element alone (the vectorised selection) and must
    # give np.median's values exactly (exact: it replaces it on the line centres' path),
    # its dtype and shape; odd and even lengths, ties, extreme integers, NaN in floats
    if np.dtype(dtype).kind == "f":
        wide = rng.normal(size=shape).astype(dtype)
        wide[rng.random(shape) < 0.05] = np.nan
        ties = np.round(3 * rng.normal(size=shape)).astype(dtype)
    else:
        info = np.iinfo(dtype)
        wide = rng.integers(info.min, info.max, size=shape, endpoint=True, dtype=dtype)
        ties = rng.integers(0, 3, size=shape).astype(dtype)
    for a in (wide, ties):
        before = a.copy()
        want, got = np.median(a, axis=axis), laser._median(a, axis=axis)
        assert np.asarray(got).dtype == np.asarray(want).dtype
        assert np.shape(got) == np.shape(want)
        np.testing.assert_array_equal(got, want)   # NaN where numpy's is NaN, else equal
        np.testing.assert_array_equal(a, before)   # the input is not modified


def test_lost_line_is_nan_not_filled(rng):
    xc = _wavy(rng, nt=10, ny=60)
    da = _line_frames(xc)
    data = da.values.copy()
    data[:, 20:30, :] = 12  # the line hidden over 10 columns (say, a thrown-grain cloud)
    xl = laser.line_centres(da.copy(data=data))
    assert np.isnan(xl.values[:, 20:30]).all()
    assert np.isfinite(xl.values[:, :19]).all() and np.isfinite(xl.values[:, 31:]).all()


def test_a_frame_without_the_line_is_a_gap(rng):
    xc = _wavy(rng, nt=8, ny=40)
    da = _line_frames(xc, noise=2.0)
    data = da.values.copy()
    data[5] = data[4].min()  # the laser off for one frame
    xl = laser.line_centres(da.copy(data=data))
    assert np.isnan(xl.values[5]).all() and np.isfinite(xl.values[[4, 6]]).all()
    assert xl.attrs["frames_without_line"] == 1


def test_speckle_outlier_is_rejected(rng):
    xc = _wavy(rng, nt=6, ny=60)
    da = _line_frames(xc)
    data = da.values.copy()
    data[3, 33, int(xc[3, 33]) + 7] = 4000  # a speckle hot spot beside the line
    data[2, 20, 80] = 4000  # and one far from it
    xl = laser.line_centres(da.copy(data=data))
    assert np.isnan(xl.values[3, 33])  # rejected, not a 7 px jump
    assert np.isfinite(xl.values[3, 32]) and np.isfinite(xl.values[3, 34])
    # far from the line it is outside the searched band: the centre is unharmed
    assert abs(xl.values[2, 20] / MPP - xc[2, 20]) <= 0.1


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("shape, axis", [((7,), None), ((8,), 0), ((300, 64), 0),
                                         ((40, 65), 1), ((700, 6), 0), ((3, 4, 601), 2)])
def test_nanmedian_is_numpys_nanmedian_bit_for_bit(rng, dtype, shape, axis):
    # laser._nanmedian (one sort) must give np.nanmedian's values exactly, through both of
    # numpy's paths (fewer than 600 values along the axis: a masked array; more: a loop of
    # 1-D medians): odd and even counts of finite values, ties, all-NaN slices
    for frac, ties in ((0.0, False), (0.3, True), (0.9, False)):
        a = rng.normal(size=shape)
        a = (np.round(3 * a) if ties else a).astype(dtype)
        a[rng.random(shape) < frac] = np.nan
        if a.ndim == 2:
            a[:, 1] = np.nan
            a[2, :] = np.nan
        before = a.copy()
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)   # numpy's all-NaN slices
            want = np.nanmedian(a, axis=axis)
        got = laser._nanmedian(a, axis=axis)
        assert np.asarray(got).dtype == np.asarray(want).dtype
        assert np.shape(got) == np.shape(want)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(a, before)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_quantile_is_numpys_quantile_bit_for_bit(rng, dtype):
    # laser._quantile (one selection) must give np.quantile's linear value exactly: every
    # branch of numpy's interpolation (gamma below and above 1/2, the last value), sizes
    # 1-40 and larger, ties; the empty array is NaN (np.nanquantile of an all-NaN row)
    for size in [*range(1, 41), 99, 100, 101, 4097]:
        for q in (0.99, 0.5, 0.02, 0.0, 1.0, 0.37):
            for v in (rng.normal(size=size), np.round(2 * rng.normal(size=size))):
                v = v.astype(dtype)
                want, got = np.quantile(v, q), laser._quantile(v, q)
                assert got == want and np.asarray(got).dtype == np.asarray(want).dtype, (size, q)
    assert np.isnan(laser._quantile(np.zeros(0, dtype), 0.99))


def _centroid_by_samples(r, start, *, half):
    """laser._centroid as it was written first (b9109b6): each stencil sample gathered
    with its index clipped to the profile and masked outside it, every iteration over
    all columns at once; the reference for the windowed gather and the skipped mask."""
    nx = r.shape[2]
    bw = max(2.0, laser._CEN_B * half / laser._CEN_W)
    K = math.ceil(half + bw + 1.0)
    k = np.arange(-K, K + 1, dtype=np.float32)
    rr = r.reshape(-1, nx)
    rows = np.flatnonzero(np.isfinite(start))
    c0 = start.ravel()[rows].astype(np.float32)
    c = c0
    for _ in range(laser._CEN_IT):
        j = np.floor(c + 0.5)[:, None] + k
        inside = (j >= 0) & (j <= nx - 1)
        v = rr[rows[:, None], np.clip(j, 0, nx - 1).astype(np.intp)]
        d = j - c[:, None]
        ad = np.abs(d)
        db = np.where(inside & (ad > half + 0.5) & (ad <= half + 0.5 + bw), d, np.float32(0))
        bg = (db != 0).astype(np.float32)
        s0, s1 = bg.sum(-1), db.sum(-1)
        s2 = np.einsum("ij,ij->i", db, d)
        t0, t1 = np.einsum("ij,ij->i", bg, v), np.einsum("ij,ij->i", db, v)
        det = s0 * s2 - s1 * s1
        good = det > 1e-6
        b = np.where(good, (s0 * t1 - s1 * t0) / np.where(good, det, 1.0), 0.0)
        a = np.where(s0 > 0, (t0 - b * s1) / np.where(s0 > 0, s0, 1.0), 0.0)
        w = np.clip(np.minimum(j + 0.5, c[:, None] + half)
                    - np.maximum(j - 0.5, c[:, None] - half), 0, 1) * inside
        val = np.clip(v - (a[:, None] + b[:, None] * d), 0, None) * w
        tot = val.sum(-1)
        new = np.where(tot > 0, np.einsum("ij,ij->i", val, j) / np.where(tot > 0, tot, 1), c)
        c = np.where(np.abs(new - c0) <= half, new, c)
    out = np.full(start.size, np.nan)
    out[rows] = c
    return out.reshape(start.shape)


@pytest.mark.parametrize("where", ["middle", "left edge", "right edge"])
def test_centroid_is_the_sample_by_sample_centroid(rng, where):
    # laser._centroid reads each stencil as one window of the edge-padded profile and
    # skips the inside mask when every stencil is inside: the same numbers as gathering
    # sample by sample, also where stencils pass the profile's ends (a line at its edge)
    nx, sigma = 40, 1.6
    xc = {"middle": 20.0, "left edge": 2.0, "right edge": 37.5}[where] \
        + rng.uniform(-0.8, 0.8, (6, 50))
    f = _line_frames(xc, nx=nx, sigma=sigma, noise=4.0, speckle=0.3, seed=2)
    r = f.values.astype(np.float32) - 12.0
    start = xc + rng.normal(0, 0.3, xc.shape)
    start[0, :5] = np.nan                                  # columns without a peak
    half = laser._CEN_W * sigma
    got = laser._centroid(r, start, half=half)
    np.testing.assert_array_equal(got, _centroid_by_samples(r, start, half=half))
    assert np.isnan(got[0, :5]).all() and np.isfinite(got[1:]).all()


@pytest.mark.parametrize("per_part", [1, 3])
def test_centres_block_in_parts_is_the_whole_block(rng, monkeypatch, per_part):
    # _centres_block takes the frames a few at a time (cache-sized parts): every step but
    # the band's bounds is frame by frame, so the parts must give the whole block's
    # numbers exactly: peaks and centroids, with columns followed from their neighbours
    # (a textured surface), a steep flank (no smoothing across y there) and a frame
    # without the line
    xc = _wavy(rng, nt=7, ny=120)
    xc[:, 60:] += np.linspace(0, 12, 60)[None, :] * (np.arange(7)[:, None] > 2)
    f = _line_frames(xc, nx=160, texture=0.15 * 180.0, noise=3.0, speckle=0.3, seed=4)
    data = f.values.copy()
    data[5] = data[5, :, ::-1].min()  # the laser off for a frame
    whole = laser._centres_block(data, 1.4, 1.0, 5.0)
    monkeypatch.setattr(laser, "_SUB_VALUES", per_part * 120 * 160)
    assert len(laser._sub_blocks(7, 120 * 160)) == math.ceil(7 / per_part)
    parts = laser._centres_block(data, 1.4, 1.0, 5.0)
    for a, b in zip(whole, parts):
        np.testing.assert_array_equal(a, b)
    assert np.isnan(whole[0][5]).all() and np.isfinite(whole[0][:5]).mean() > 0.9


def _bump_case(sign: int, *, noise=0.0, speckle=0.0):
    """A bare-plane line, a static layer h_s and an avalanche crossing the line."""
    tp = math.tan(math.radians(PHI))
    h_s, h_m = 1.2e-3, 3.0e-3
    nt, ny = 120, 90
    t, y = np.arange(nt), np.arange(ny)
    xref = 45 + 0.02 * (y - 45)
    prof_t = np.where(t >= 40, np.exp(-(t - 40) / 30.0) * (1 - np.exp(-(t - 40) / 4.0)), 0.0)
    prof_t /= prof_t.max()
    h = h_s + (h_m - h_s) * prof_t[:, None] * np.clip(1 - ((y - 45) / 20.0) ** 2, 0, None)[None, :]
    xc = xref[None, :] + sign * h / tp / MPP
    frames = _line_frames(xc, nx=100, noise=noise, speckle=speckle, seed=2)
    ref = _line_frames(np.repeat(xref[None], 8, 0), nx=100, noise=noise, speckle=speckle, seed=3)
    return frames, ref, h, h_s, float(h.max())


@pytest.mark.parametrize("sign", [1, -1])
def test_heights_with_reference_infer_the_sign(sign):
    frames, ref, h, h_s, h_m = _bump_case(sign, noise=3.0, speckle=0.3)
    res = laser.measure(frames, LaserSetup(phi_deg=PHI), reference=ref)
    assert res.attrs["shift_sign"] == sign
    assert res.attrs["h_s_source"] == "reference"
    assert abs(float(res.h_s) / h_s - 1) <= 0.03  # the issue's 3 %
    assert abs(float(res.h_m) / h_m - 1) <= 0.03
    np.testing.assert_allclose(float(res.h_m_over_h_s), float(res.h_m) / float(res.h_s))
    # heights along the line: about the centre noise (0.1 px = 13 um here)
    assert np.sqrt(np.nanmean((res.h_line.values - h) ** 2)) <= 3e-5
    assert abs(float(res.t0) - 0.041) <= 2e-3  # the front reaches the line at frame 40
    for name in ("h_s", "h_m", "h_m_over_h_s", "h_line", "x_line", "x_static", "t0"):
        assert {"units", "long_name"} <= set(res[name].attrs), name


@pytest.mark.parametrize("sign", [1, -1])
def test_heights_without_reference_from_given_h_s(sign):
    frames, _, _, h_s, h_m = _bump_case(sign, noise=2.0)
    res = laser.measure(frames, LaserSetup(phi_deg=PHI, h_s=h_s))
    assert res.attrs["shift_sign"] == sign
    assert res.attrs["sign_source"] == "avalanche"
    assert res.attrs["h_s_source"] == "setup"
    assert abs(float(res.h_m) / h_m - 1) <= 0.03



@pytest.mark.parametrize("sign", [1, -1])
def test_static_layer_without_reference_under_a_wide_avalanche(sign):
    # known answer: no reference, h_s given; the line is tilted (0.05 px per column) and
    # an avalanche covers the middle 64 of its 100 columns in every frame (a flat-topped
    # crest across, (1 - s^4)^2, a tail decaying to 0.4 of its height): the avalanche
    # holds most of the points. Started from the median of all points the quadratic
    # baseline sat on the avalanche (h_m -41 %, 4bdccb6); from the straight line
    # through the still columns it is the static layer. Bounds: the issue's 3 % on h_m,
    # and the heights along the line within 3e-5 m rms (about the centres' noise, 0.1 px
    # = 13 um; measured 5-9 um; 4bdccb6: 840-890 um)
    tp = math.tan(math.radians(PHI))
    h_s, rise = 1.2e-3, 2.0e-3
    nt, ny = 60, 100
    t, y = np.arange(nt), np.arange(ny)
    xref = 40 + 0.05 * (y - 50)
    g = np.clip(1 - ((y - 50) / 33.0) ** 4, 0, None) ** 2
    h = h_s + rise * (0.4 + 0.6 * np.exp(-t / 25.0))[:, None] * g[None, :]
    frames = _line_frames(xref[None, :] + sign * h / tp / MPP, nx=110, noise=2.0, seed=2)
    res = laser.measure(frames, LaserSetup(phi_deg=PHI, h_s=h_s))
    assert res.attrs["shift_sign"] == sign
    assert abs(float(res.h_m) / h.max() - 1) <= 0.03
    assert np.sqrt(np.nanmean((res.h_line.values - h) ** 2)) <= 3e-5

def _shaken(sign: int, seed: int = 7, shift=None):
    """_bump_case with the whole line shifted from frame to frame (camera shake): an
    AR(1) shift of 0.4 px sd (lag-1 correlation 0.7, as the generator's jitter gives), or
    `shift` (120 frames) [px]."""
    rng = np.random.default_rng(seed)
    nt = 120
    if shift is None:
        e = rng.normal(size=nt) * 0.4 * math.sqrt(1 - 0.7**2)
        shift = np.zeros(nt)
        shift[0] = 0.4 * rng.normal()
        for i in range(1, nt):
            shift[i] = 0.7 * shift[i - 1] + e[i]
    tp = math.tan(math.radians(PHI))
    h_s, h_m = 1.2e-3, 3.0e-3
    t, y = np.arange(nt), np.arange(90)
    xref = 45 + 0.02 * (y - 45)
    prof_t = np.where(t >= 40, np.exp(-(t - 40) / 30.0) * (1 - np.exp(-(t - 40) / 4.0)), 0.0)
    prof_t /= prof_t.max()
    h = h_s + (h_m - h_s) * prof_t[:, None] * np.clip(1 - ((y - 45) / 20.0) ** 2, 0, None)[None, :]
    xc = xref[None, :] + sign * h / tp / MPP + shift[:, None]
    frames = _line_frames(xc, nx=100, noise=2.0, seed=2)
    ref = _line_frames(np.repeat(xref[None], 8, 0), nx=100, noise=2.0, seed=3)
    return frames, ref, h, shift * MPP


@pytest.mark.parametrize("sign", [1, -1])
def test_shaken_line_heights(sign, monkeypatch):
    # Known answer: the line's common shift in each frame is measured on its static part
    # and taken out. 0.4 px of shake is 5.4e-5 m of height here, 3 % of the crest's rise;
    # the maximum over frames picked the frame shaken furthest up. Bounds: h_m within the
    # issue's 3 %; the heights along the line within 3e-5 m rms (as on a still line:
    # test_heights_with_reference_infer_the_sign); the shifts recovered to 0.03 px rms
    # (the centres' noise, ~0.05 px, over the >= 50 static columns of a frame)
    frames, ref, h, shift = _shaken(sign)
    res = laser.measure(frames, LaserSetup(phi_deg=PHI), reference=ref)
    assert abs(float(res.h_m) / float(h.max()) - 1) <= 0.03
    assert np.sqrt(np.nanmean((res.h_line.values - h) ** 2)) <= 3e-5
    err = res.line_offset.values - shift
    assert np.sqrt(np.mean((err - err.mean()) ** 2)) <= 0.03 * MPP
    assert res.attrs["line_jitter_m"] == pytest.approx(0.4 * MPP, rel=0.3)
    # the premise: left in, the shake (5.4e-5 m sd of height) is in every height
    monkeypatch.setattr(laser, "_frame_offsets", lambda dev, **kw: np.zeros(dev.shape[0]))
    res = laser.measure(frames, LaserSetup(phi_deg=PHI), reference=ref)
    assert np.sqrt(np.nanmean((res.h_line.values - h) ** 2)) > 4e-5


@pytest.mark.parametrize("seed", [8, 9])
@pytest.mark.parametrize("sign", [1, -1])
def test_h_s_of_a_shaken_line_is_its_mean_position(sign, seed):
    # Known answer: a zero-mean shake whose most common position is not its mean (the
    # square of an AR(1) series of 0.5 px sd, less its mean: the camera rests near -0.25
    # px and kicks up to +1-1.5 px); the unshaken static layer is where the line sits on
    # average over time. The shifts were taken about the densest window of all frames'
    # points pooled, near the rest position, and h_s kept it: 2.3-3.1 % off on these
    # seeds (1707895), 0.10 % now. Bound: h_s within 0.5 % (0.045 px of the 9 px shift:
    # the largest kicks leave their course in time and take interpolated shifts,
    # 0.07-0.09 px rms of shift error over the frames); h_m within the issue's 3 %
    rng = np.random.default_rng(seed)
    e = rng.normal(size=120) * 0.5 * math.sqrt(1 - 0.7**2)
    g = np.zeros(120)
    g[0] = 0.5 * rng.normal()
    for i in range(1, 120):
        g[i] = 0.7 * g[i - 1] + e[i]
    frames, ref, h, _ = _shaken(sign, shift=g**2 - np.mean(g**2))
    res = laser.measure(frames, LaserSetup(phi_deg=PHI), reference=ref)
    assert abs(float(res.h_s) / 1.2e-3 - 1) <= 0.005
    assert abs(float(res.h_m) / float(h.max()) - 1) <= 0.03
    assert abs(float(res.line_offset.mean())) <= 1e-12  # about their mean


def test_frame_offsets_of_frames_without_static_points_are_interpolated():
    # known answer: offsets 1e-5 * t on a line whose columns 0-89 are static; in frames
    # 50-59 an avalanche raises all but 4 columns (fewer than 8 static) by 5e-4 m, a flat
    # crest (a tight cluster too, far off the course of the frames around): those frames
    # take the offset interpolated between frames 49 and 60, exact for a linear drift
    nt, ny = 100, 90
    rng = np.random.default_rng(0)
    noise = 1e-6
    off = 1e-5 * np.arange(nt)
    dev = off[:, None] + noise * rng.normal(size=(nt, ny))
    dev[50:60, 4:] += 5e-4
    for sign in (1, -1):
        got = sign * laser._frame_offsets(sign * dev, sign=sign, noise=noise, k_sigma=5.0)
        ok = np.r_[0:50, 60:nt]
        # the other frames: their 90 static points' mean, to ~noise / sqrt(90) (4 sigma)
        assert np.max(np.abs(got[ok] - off[ok])) <= 4 * noise / math.sqrt(90)
        np.testing.assert_allclose(got[50:60], np.interp(np.arange(50, 60), ok, got[ok]))
    # no frame with static points: no shift
    assert not laser._frame_offsets(np.full((5, 4), 1e-3), sign=1, noise=noise,
                                    k_sigma=5.0).any()


@pytest.mark.parametrize("seed", [0, 1])
def test_frame_offsets_under_static_speckle(seed):
    # Known answer: each column's static position is off by its own fixed amount (static
    # speckle: 2 noise sigmas sd, correlated over ~3 columns), the frames' points by 0.1
    # sigma of frame-to-frame noise, and an avalanche covers a band of columns that widens
    # and moves along y; the line shakes (AR(1), 0.5 sigma sd). The shifts, about their
    # mean, are the shake's. Taken as each frame's location over its static columns,
    # they moved with the columns the avalanche left static: 0.22-0.30 sigma rms of error
    # (b5f1593); with each column's static position out, 0.010-0.011 sigma, the frame
    # noise over ~100 static columns (0.1 / sqrt(100)). Bound: 0.03 sigma rms (3 x that)
    rng = np.random.default_rng(seed)
    nt, ny, noise = 120, 150, 1e-5
    c = ndimage.gaussian_filter1d(rng.normal(size=ny), 3.0)
    col = 2 * noise * c / c.std()
    e = rng.normal(size=nt) * 0.5 * noise * math.sqrt(1 - 0.7**2)
    shift = np.zeros(nt)
    for i in range(1, nt):
        shift[i] = 0.7 * shift[i - 1] + e[i]
    dev = shift[:, None] + col[None, :] + 0.1 * noise * rng.normal(size=(nt, ny))
    t = np.arange(nt)
    lo, hi = (10 + 0.5 * t).astype(int), np.minimum((40 + 0.8 * t).astype(int), ny)
    for k in range(nt):
        dev[k, lo[k]:hi[k]] += 30 * noise * (1 + 0.3 * np.sin(np.arange(hi[k] - lo[k]) / 5))
    for sign in (1, -1):
        got = sign * laser._frame_offsets(sign * dev, sign=sign, noise=noise, k_sigma=5.0)
        err = (got - got.mean()) - (shift - shift.mean())
        assert np.sqrt(np.mean(err**2)) <= 0.03 * noise


def test_frozen_profile_map():
    frames, ref, _, _, h_m = _bump_case(1)
    u_f = 0.2
    res = laser.measure(frames, LaserSetup(phi_deg=PHI), reference=ref, u_f=u_f)
    hmap = res["h"]
    assert hmap.dims == ("y", "x_h")
    x = hmap["x_h"].values
    np.testing.assert_allclose(np.diff(x), u_f / FPS)  # one frame is u_f / fps down-slope
    assert hmap["x_h"].attrs["units"] == "m" and hmap.attrs["units"] == "m"
    # the front (t0) sits at the line; material behind it (later frames) up-slope of it
    x_line = float(np.nanmean(res.x_static.values))
    i_t0 = round(float(res.t0) * FPS)
    np.testing.assert_allclose(x[::-1][i_t0], x_line, atol=1e-12)
    assert abs(float(np.nanmax(hmap.values)) / h_m - 1) <= 0.03


def test_synthetic_shaken_beads_h_m():
    # the bead preset under heavy noise, flicker and jitter (benchmarks/accuracy.py's
    # case, seed 100): the laser line shakes with the camera (sd 4.8e-5 m, 4 x the
    # centres' own noise) and h_m read +4.7 %; with each frame's common shift taken out,
    # +1.9 %. The issue's 3 %
    synthetic = pytest.importorskip("synthetic")
    case = synthetic.make_case("beads", seed=100, noise="heavy", flicker=True, jitter=True)
    cal = case.calibration
    setup = LaserSetup(phi_deg=case.experiment["laser"]["phi_deg"])
    res = laser.measure(cal.apply(case.laser), setup, reference=cal.apply(case.reference))
    assert abs(float(res.h_s) / case.truth["h_s"] - 1) <= 0.03
    assert abs(float(res.h_m) / case.truth["h_m"] - 1) <= 0.03


def test_synthetic_laser_against_truth():
    synthetic = pytest.importorskip("synthetic")
    for noise, tol_px in (("clean", 0.1), ("heavy", 0.3)):  # the issue's line-centre targets
        case = synthetic.make_case("sand", seed=5, noise=noise, n_frames=160)
        cal = case.calibration
        lf, ref = cal.apply(case.laser), cal.apply(case.reference)
        setup = LaserSetup(phi_deg=case.experiment["laser"]["phi_deg"])
        res = laser.measure(lf, setup, reference=ref, u_f=case.truth["u_f"])
        err = (res.x_line.values - case.truth_ds["x_line"].values) / lf.attrs["m_per_px"]
        assert np.isfinite(err).mean() >= 0.99
        assert np.sqrt(np.nanmean(err**2)) <= tol_px, noise
        assert abs(float(res.h_s) / case.truth["h_s"] - 1) <= 0.03  # the issue's 3 %
        assert abs(float(res.h_m) / case.truth["h_m"] - 1) <= 0.03


def _profile_frames(profile, xc, *, nx=96, peak=180.0, clip=None):
    """uint8 calibrated frames of a line of any symmetric `profile` (distance [px] ->
    [0, 1]), centred at `xc` (t, y) [px], sampled at pixel centres over a 20-count floor;
    `clip` saturates the counts (a line brighter than the sensor's range)."""
    d = np.arange(nx)[None, None, :] - np.asarray(xc)[..., None]
    img = 20.0 + peak * profile(d)
    if clip is not None:
        img = np.minimum(img, clip)
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return _calibrated(img)


def _top_hat(width: float, edge: float):
    def f(d):
        s = edge * math.sqrt(2.0)
        return 0.5 * (erf((d + width / 2) / s) - erf((d - width / 2) / s))
    return f


@pytest.mark.parametrize("name", ["narrow gaussian", "wide gaussian", "top hat", "lorentzian",
                                  "saturated"])
def test_line_centre_of_other_line_shapes(rng, name):
    # other cameras and lasers draw other lines: a line not resolved by the pixels, a
    # thick one, a flat-topped (top-hat) sheet, long tails, a line clipped by the
    # sensor. The centre must stay within the issue's 0.1 px on clean frames whatever
    # the shape (measured 0.016-0.021 px rms on these, 2026-12-14: what is left is the
    # smoothing across columns of the curved line, see test_line_centre_clean_and_noisy)
    profile, clip, peak = {
        "narrow gaussian": (lambda d: np.exp(-0.5 * (d / 0.8) ** 2), None, 180.0),
        "wide gaussian": (lambda d: np.exp(-0.5 * (d / 3.5) ** 2), None, 180.0),
        "top hat": (_top_hat(6.0, 0.7), None, 180.0),
        "lorentzian": (lambda d: 1.0 / (1.0 + (d / 2.0) ** 2), None, 180.0),
        "saturated": (lambda d: np.exp(-0.5 * (d / 2.0) ** 2), 255.0, 540.0),
    }[name]
    xc = _wavy(rng, nt=6, ny=120)
    pos = laser.line_centres(_profile_frames(profile, xc, peak=peak, clip=clip)).values / MPP
    err = pos - xc
    assert np.isfinite(err).all()
    assert np.sqrt(np.mean(err**2)) <= 0.1


def test_line_on_a_textured_surface(rng):
    # a static grain texture beside the line with an rms of 15 % of the line's peak: in a
    # single column it stands nearly as high as the line, so the column-wise search alone
    # lost 12 % of the columns here; following the line from its neighbours finds them.
    # The texture skews each column's profile by a fixed amount (0.24-0.30 px rms over
    # seeds 0-5 in a variant), hence 0.35 px, the issue's 0.3 px with some margin
    xc = _wavy(rng, nt=8, ny=200)
    f = _line_frames(xc, nx=200, texture=0.15 * 180.0, noise=2.0, seed=3)
    pos = laser.line_centres(f).values / MPP
    err = pos - xc
    assert np.isfinite(err).mean() >= 0.995
    assert np.sqrt(np.nanmean(err**2)) <= 0.35
    # the same texture without a line: no line is invented
    with pytest.raises(NoLaserLineError, match="no laser line found in any of the 8 frames"):
        laser.line_centres(_line_frames(xc, nx=200, amp=0.0, texture=0.3 * 180.0, noise=2.0, seed=3))


def test_no_laser_line_raises(rng):
    flat = _line_frames(_wavy(rng, nt=5, ny=40), amp=0.0, noise=3.0)
    with pytest.raises(NoLaserLineError, match="laser_frames: no laser line found in any of the 5 frames"):
        laser.measure(flat, LaserSetup(phi_deg=PHI, h_s=1e-3))
    good = _line_frames(_wavy(rng, nt=5, ny=40))
    with pytest.raises(NoLaserLineError, match="reference: no laser line"):
        laser.measure(good, LaserSetup(phi_deg=PHI), reference=flat)


def test_bad_arguments_raise(rng):
    da = _line_frames(_wavy(rng, nt=5, ny=40))
    with pytest.raises(MeasurementError, match="h_s unknown"):
        laser.measure(da, LaserSetup(phi_deg=PHI))
    with pytest.raises(MeasurementError, match="must be a granimg.calibration.LaserSetup"):
        laser.measure(da, {"phi_deg": PHI})
    with pytest.raises(MeasurementError, match="phi_deg = 95"):
        laser.measure(da, LaserSetup(phi_deg=95.0, h_s=1e-3))
    with pytest.raises(MeasurementError, match="u_f = -1"):
        laser.measure(da, LaserSetup(phi_deg=PHI, h_s=1e-3), u_f=-1.0)
    with pytest.raises(MeasurementError, match="laser_frames: no 'x' coordinate"):
        laser.measure(da.drop_vars("x"), LaserSetup(phi_deg=PHI, h_s=1e-3))


def test_dask_and_numpy_agree(rng):
    da = _line_frames(_wavy(rng, nt=30, ny=50), noise=2.0)
    a = laser.line_centres(da).values
    b = laser.line_centres(da.chunk(t=7)).values
    np.testing.assert_allclose(a, b, atol=0.02 * MPP)  # the band is chosen per chunk


def test_height_map_figure():
    from matplotlib.figure import Figure

    from granimg.plots import height_map_figure

    frames, ref, *_ = _bump_case(1)
    res = laser.measure(frames, LaserSetup(phi_deg=PHI), reference=ref, u_f=0.2)
    fig = height_map_figure(res)
    assert isinstance(fig, Figure)
    ax3d = fig.get_axes()[0]
    assert ax3d.get_xlabel() == "x, down-slope [cm]" and "x25" in ax3d.get_title()
    with pytest.raises(MeasurementError, match="no height map 'h'"):
        height_map_figure(laser.measure(frames, LaserSetup(phi_deg=PHI), reference=ref))


def test_line_width_under_fine_speckle(rng):
    # known answer: a Gaussian line of sigma 3 px (3.01 px once integrated over the
    # pixels) under speckle of contrast 0.6 at ~1 px grain. The width was the curvature
    # of the median profile at its maximum sample, which speckle spikes sharpen: it read
    # 1.60 px, the matched smoothing was half the line's and the centres erred by 0.54 px
    # rms. From the half-maximum width of the median profile aligned at each column's
    # smoothed peak it reads 2.55 px (the alignment still favours bright samples at the
    # peak: hence 0.8-1.1 x the truth) and the centres err by 0.35 px (bound 0.42: 20 %
    # over; the speckle's own scatter at this contrast, not the fit's)
    xc = _wavy(rng, nt=8, ny=120)
    f = _line_frames(xc, nx=120, sigma=3.0, speckle=0.6, noise=2.0, seed=1)
    eff = math.sqrt(3.0**2 + 1 / 12)
    assert 0.8 <= laser.line_width(f.values) / eff <= 1.1
    err = laser.line_centres(f).values / MPP - xc
    assert np.isfinite(err).mean() >= 0.99
    assert np.sqrt(np.nanmean(err**2)) <= 0.42


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_speckled_line_centre_meets_the_issue(seed, monkeypatch):
    # known answer: a Gaussian line of sigma 3 px under speckle of contrast 0.6 (~1 px
    # grain) and read noise of 2 counts. The matched filter's peak follows the brightest
    # speckle grains near the line's top: 0.353 / 0.369 / 0.375 px rms on seeds 1-3,
    # above the issue's 0.3 px. The centroid of the whole line averages them, and the
    # blend, weighted by the two estimators' measured scatter, takes it: 0.216 / 0.225 /
    # 0.230 px. Bound: the issue's 0.3 px
    xc = _wavy(np.random.default_rng(0))
    f = _line_frames(xc, nx=120, sigma=3.0, speckle=0.6, noise=2.0, seed=seed)
    err = laser.line_centres(f).values / MPP - xc
    assert np.isfinite(err).mean() >= 0.99
    assert np.sqrt(np.nanmean(err**2)) <= 0.3
    monkeypatch.setattr(laser, "_BLEND", False)  # the matched filter alone misses it
    err = laser.line_centres(f).values / MPP - xc
    assert np.sqrt(np.nanmean(err**2)) > 0.3


@pytest.mark.parametrize(("s_peak", "s_cen", "share", "expect"), [
    (0.3, 0.1, 0.0, 0.9),    # independent errors: a^2 / (a^2 + b^2)
    (0.1, 0.3, 0.0, 0.1),
    (0.3, 0.2, 0.5, 0.72),   # the centroid shares half the peak's error: 0.045 / 0.0625
    (0.2, 0.0, 1.0, 0.5),    # the same estimate twice
])
def test_blend_weight_is_the_minimum_variance_weight(s_peak, s_cen, share, expect):
    # known answer: centres along a curved line (the ripple of _wavy) plus Gaussian
    # errors of sd s_peak (peak), and share x that error + sd s_cen (centroid); 40 frames
    # of 256 columns. The weight of two correlated estimators with the least variance is
    # (a - cov) / (a + b - 2 cov). Tolerance 0.03: the MAD of ~10^4 second differences
    # scatters by ~1 %, the ripple's curvature (0.03 px at most) adds less
    r = np.random.default_rng(7)
    x = _wavy(r, nt=40, ny=256)
    e1 = s_peak * r.standard_normal(x.shape)
    e2 = s_cen * r.standard_normal(x.shape)
    p = x + e1
    p[:, 100:110] = np.nan  # lost columns (NaN in both) are left out
    c = x + share * e1 + e2
    c[:, 100:110] = np.nan
    assert abs(laser._blend_weight(p, c) - expect) <= 0.03


def test_reference_takes_the_frames_centroid_weight(rng, monkeypatch):
    # the heights are differences from the reference: the reference is measured with the
    # frames' weight, so a line shape that moves the two estimators apart cancels
    xc = _wavy(rng, nt=8, ny=120)
    f = _line_frames(xc, nx=120, sigma=3.0, speckle=0.6, noise=2.0, seed=1)
    w = laser.line_centres(f).attrs["centroid_weight"]
    assert 0.5 < w <= 1.0  # speckle on the line: the centroid
    ref = _line_frames(40 + 0.0 * xc, nx=120, sigma=3.0, noise=2.0, seed=2)
    assert laser.line_centres(ref).attrs["centroid_weight"] < 0.5  # white noise: the peak
    seen = []
    line_centres = laser.line_centres
    def spy(frames, **kw):
        out = line_centres(frames, **kw)
        seen.append((kw.get("name"), out.attrs["centroid_weight"]))
        return out
    monkeypatch.setattr(laser, "line_centres", spy)
    laser.measure(f, LaserSetup(phi_deg=PHI), reference=ref)
    assert seen == [("laser_frames", w), ("reference", w)]
    with pytest.raises(MeasurementError, match="centroid_weight = 1.5"):
        line_centres(f, centroid_weight=1.5)


def test_line_width_of_a_saturated_line():
    # known answer: a Gaussian line of sigma 2 px at 2.1 and 6 x the sensor's full scale,
    # clipped: its top is flat over 3-5 samples, so the curvature at the maximum was 0 and
    # the width fell back to 1 px whatever the line. The clipped line is as wide at half
    # its (clipped) maximum as the Gaussian is at 1/(2 x 2.1) and 1/(2 x 6) of its peak:
    # 2 sqrt(2 ln 4.2) sigma and 2 sqrt(2 ln 12) sigma, the half-maximum width's sigma
    # 1.43 x 2 and 1.89 x 2 px; within 10 % (pixel sampling of the flat top's edges)
    prof = lambda d: np.exp(-0.5 * (d / 2.0) ** 2)
    xc = _wavy(np.random.default_rng(3), nt=6, ny=120)
    for over in (2.1, 6.0):
        f = _profile_frames(prof, xc, peak=235.0 * over, clip=255.0)
        want = 2.0 * math.sqrt(math.log(2 * over) / math.log(2))
        assert laser.line_width(f.values) == pytest.approx(want, rel=0.1), over


def test_wide_line_in_a_narrow_frame(rng):
    # a line of sigma 8 px (its band, with the smoothing's margins, 73 px) in a frame of
    # 160 px: no strip as wide as the band fits on either side, so the noise was measured
    # on the band itself, line included, and no line was found. The 27 columns off the
    # band (and its margin) give the noise. Clean: the issue's 0.1 px
    xc = 60 + 0.0 * _wavy(rng, nt=6, ny=60)
    f = _line_frames(xc, nx=160, sigma=8.0, amp=150.0, noise=2.0)
    err = laser.line_centres(f).values / MPP - xc
    assert np.isfinite(err).all()
    assert np.sqrt(np.mean(err**2)) <= 0.1


@pytest.mark.parametrize("sign", [1, -1])
def test_reference_speckle_does_not_move_h_m(sign):
    # known answer: the bare-plane line is straight (0.02 px per column), but its centres
    # carry a static per-column error, as the reference's own static speckle gives (the
    # median over its frames cannot take it out; 1.5 px sd on altlaser's speckled cases):
    # here 1 px sd, correlated over ~1.5 columns. Taken per column, h_m is the maximum
    # over columns of the truth plus that error: on 7f8af94 it moved by +7.9 / +1.3
    # points (sign +1 / -1) from h_m with a clean reference (-0.75 %, the 5x3 median on
    # this peaked crest), and x_reference erred by 0.96 px rms. The reference is now a
    # robust quadratic through its columns: 3 coefficients from ~24 independent grains
    # (90 columns, ~3.8 columns a grain) leave sqrt(3 / 24) ~ 0.35 of the columns' sd
    # (measured 0.22 px rms; h_m moves by 0.15 / 0.16 points, h_s 0.4 %). The bounds:
    # 0.35 px rms, h_m within 0.5 points of the clean reference's, h_s within 1 %.
    frames, ref0, h, h_s, h_m = _bump_case(sign)
    ny = h.shape[1]
    xref = 45 + 0.02 * (np.arange(ny) - 45)
    e = ndimage.gaussian_filter1d(np.random.default_rng(11).standard_normal(ny), 1.5)
    e = 1.0 * (e - e.mean()) / e.std()
    ref = _line_frames(np.repeat((xref + e)[None], 8, 0), nx=100, seed=3)
    clean = laser.measure(frames, LaserSetup(phi_deg=PHI), reference=ref0)
    res = laser.measure(frames, LaserSetup(phi_deg=PHI), reference=ref)
    assert res.attrs["shift_sign"] == sign
    assert abs(float(res.h_m) - float(clean.h_m)) / h_m <= 0.005
    assert abs(float(res.h_s) / h_s - 1) <= 0.01
    assert np.sqrt(np.mean((res.x_reference.values / MPP - xref) ** 2)) <= 0.35


def test_static_layer_under_an_avalanche_holding_most_points():
    # known answer: against a reference the static layer sits at 10 px (scatter 1e-4 px);
    # an avalanche covers 70 of the 100 columns all along, a smooth crest across them
    # raised 24-30 px (its flanks step by up to 1.3 px from column to column). Started
    # from the median of all points, the mode-seeking fit stopped on the avalanche (its
    # crest is denser than its flanks); started at the densest cluster of positions it
    # finds the layer to 1e-3 px (10 x the points' scatter), and the noise measured on
    # the layer's columns is theirs (< 1e-3 px), not the flanks' steps (> 0.1 px)
    rng = np.random.default_rng(4)
    nt, ny = 60, 100
    y = np.arange(ny, dtype=float)
    crest = np.clip(np.sin(np.pi * (y - 30) / 70), 0, None) ** 0.5
    rise = rng.uniform(24, 30, (nt, 1)) * crest[None, :]
    rel = 10.0 + rise + 1e-4 * rng.standard_normal((nt, ny))
    noise = laser._centre_noise(rel)
    assert noise > 0.1  # the flanks' steps
    base, quiet, used = laser._static_baseline(rel, y, noise=noise, k_sigma=5.0, degree=0)
    np.testing.assert_allclose(base, 10.0, atol=1e-3)
    assert used < 1e-3
    assert quiet[:, :30].all() and quiet[:, 31:99].sum() == 0


# ------------------------------------------------------ against an independent renderer
#: cases of tests/altlaser.py (benchmarks/laser_sweep.py's ids): the issue's bounds on
#: each. 24 (clean pseudo-Voigt) and 70 (clean top-hat) raised NoLaserLineError on main
#: c396c84 (a line wider than its flat top's curvature said); 52, 64 and 40 are saturated
#: lines (1.6-2.6 x full scale) under speckle of contrast 0.36-0.55. 10 is clean and
#: asymmetric (a sub-surface scattering tail of weight 0.25, decay 0.51 x the line's 2.4
#: px width): the blend's centres sat 0.25 px toward the tail (rms 0.246 px, a strict
#: xfail on main b9109b6); with the tail's offset taken out (laser._tail_offset) 0.009 px
_ALT_CASES = {
    24: None, 70: None, 101: None, 52: None, 64: None, 40: None, 10: None,
    0: "fine speckle (contrast 0.58, ~1 px grain) on a 4.2 px saturated line: 0.46 px "
       "rms, 2.4 % of the lit columns lost as outliers (the matched peak alone: 0.52 px, "
       "3.8 %; main c396c84: 1.16 px, 8.8 %): the speckle's own scatter of the centre",
}


@pytest.mark.parametrize("case_id", [
    pytest.param(i, marks=[pytest.mark.xfail(strict=True, reason=r)] if r else [])
    for i, r in _ALT_CASES.items()])
def test_against_independent_renderer(case_id):
    # the issue's bounds: centre rms <= 0.1 px clean, <= 0.3 px with speckle and noise
    # (where both the stage and the truth have a centre); <= 2 % of the lit columns lost,
    # <= 2 % of the shadowed ones given a centre (gaps marked, not filled); h_s (with a
    # reference) and h_m within 3 %; the sheet's side found
    here = str(Path(__file__).resolve().parent)
    if here not in sys.path:
        sys.path.insert(0, here)
    import altlaser

    frames, ref, tr, p = altlaser.case(case_id)
    sc = p["scene"]
    if sc["with_reference"]:
        res = laser.measure(frames, LaserSetup(phi_deg=sc["phi_deg"]), reference=ref)
        assert abs(float(res.h_s) / tr["h_s"] - 1) <= 0.03
    else:
        res = laser.measure(frames, LaserSetup(phi_deg=sc["phi_deg"], h_s=tr["h_s"]))
    pos = res.x_line.values / sc["m_per_px"]
    there = np.isfinite(tr["x_line"])
    both = there & np.isfinite(pos)
    rms = np.sqrt(np.mean((pos - tr["x_line"])[both] ** 2))
    assert rms <= (0.1 if p["clean"] else 0.3)
    assert both.sum() >= 0.98 * there.sum()
    assert (~there).sum() == 0 or np.isfinite(pos[~there]).mean() <= 0.02
    assert res.attrs["shift_sign"] == tr["sign"]
    assert abs(float(res.h_m) / tr["h_m"] - 1) <= 0.03


def test_shadowed_columns_beside_a_ramp_stay_gaps(rng):
    # known answer: the line near the frame's right edge (its band reaches the edge) and
    # ambient light rising toward that edge (+60 counts over the last 12 px, 30 noise
    # sigmas); in 12 columns the line is shadowed. There the band's maximum was its last
    # column, the ramp's top, well above 5 noise sigmas, and was taken for the line (a
    # gap filled with centres 12.5 px off); it is no peak (no lower sample beyond it), so
    # the columns stay gaps. The lit columns: the issue's 0.1 px (clean line)
    nt, ny, nx = 6, 80, 100
    xc = 86 + 0.0 * _wavy(rng, nt=nt, ny=ny)
    f = _line_frames(xc, nx=nx, noise=2.0, seed=5)
    data = f.values.astype(float)
    data[:, 30:42, :] = 12 + 2.0 * rng.standard_normal((nt, 12, nx))  # the line shadowed
    ramp = 60.0 * np.clip((np.arange(nx) - 87) / 12.0, 0, None)
    data = np.clip(np.rint(data + ramp), 0, 65535).astype(np.uint16)
    pos = laser.line_centres(f.copy(data=data)).values / MPP
    assert np.isnan(pos[:, 30:42]).all()
    lit = np.r_[0:29, 43:ny]
    assert np.isfinite(pos[:, lit]).all()
    assert np.sqrt(np.mean((pos[:, lit] - xc[:, lit]) ** 2)) <= 0.1


@pytest.mark.parametrize("case_id", [74, 91, 95])
def test_shadowed_columns_of_independent_renderer_stay_gaps(case_id):
    # known answer: the shadowed columns of altlaser cases 74, 91 and 95 (the truth's
    # NaN where the laser is on) hold no line, only the static grain texture, the
    # ambient light and noise. Following the line into them at 3 side-strip noise
    # sigmas gave 17.8, 2.4 and 2.3 % of them a centre (4bdccb6): the band's texture
    # and shot noise peak that high in more than 1 % of the line-free windows. At the
    # level that 99 % of the band's own line-free windows stay below: 0.0, 0.3, 0.8 %.
    # Bound: the issue's 2 % ("gaps marked, not filled")
    here = str(Path(__file__).resolve().parent)
    if here not in sys.path:
        sys.path.insert(0, here)
    import altlaser

    frames, _, tr, p = altlaser.case(case_id)
    pos = laser.line_centres(frames).values / p["scene"]["m_per_px"]
    shadow = ~np.isfinite(tr["x_line"])
    shadow[shadow.all(axis=1)] = False  # frames with the laser off: no shadow to judge
    assert shadow.sum() >= 100
    assert np.isfinite(pos[shadow]).mean() <= 0.02


# ------------------------------------------------------ sub-surface scattering tails
def _tailed(k: float, tau: float, *, sigma: float = 2.0, shape: float = 1.0):
    """A line whose light partly scatters below the surface: a Gaussian core of `sigma`
    [px] convolved with ``(1 - k) delta + k E``, ``E`` a one-sided gamma kernel of mean
    ``|tau|`` [px] and shape `shape` (1: an exponential) toward +x (``tau > 0``) or -x;
    distance from the incident centre [px] -> [0, 1]. Convolved numerically (0.02 px
    grid), not from a closed form."""
    g = np.linspace(-40.0, 40.0, 4001)
    core = np.exp(-0.5 * (g / sigma) ** 2)
    s = np.clip(g, 0.0, None)
    e = np.where(g >= 0, s ** (shape - 1.0) * np.exp(-s * shape / abs(tau)), 0.0)
    e = e / e.sum()
    if tau < 0:
        e = e[::-1]
    prof = (1.0 - k) * core + k * np.convolve(core, e, mode="same")
    prof = prof / prof.max()
    return lambda d: np.interp(d, g, prof)


@pytest.mark.parametrize(("k", "tau"), [(0.25, 1.2), (0.25, -2.0), (0.4, 1.5), (0.15, -3.0),
                                        (0.5, 2.0)])
def test_incident_centre_of_a_tailed_line(k, tau):
    # known answer: a Gaussian core of 2 px with a share k of its light scattered by a
    # one-sided exponential of decay tau [px], clean, 20 frames x 120 columns, the line
    # moving by sub-pixel steps. Every estimator that weighs the light moves toward the
    # tail: without the tail's offset the centres sit 0.17-0.68 px off (the peak/centroid
    # blend, weight 0 on clean lines; as on main b9109b6). Taken out (measured from the
    # phase of the line's aligned spectrum), within the issue's 0.1 px (measured rms
    # 0.002-0.004 px)
    xc = 40 + 0.0 * _wavy(np.random.default_rng(5), nt=20, ny=120) + np.linspace(0, 1, 20)[:, None]
    xc = xc + 0.02 * (np.arange(120) - 60)[None, :]
    f = _profile_frames(_tailed(k, tau), xc, nx=110)
    old = laser.line_centres(f, tail=False).values / MPP - xc
    new = laser.line_centres(f)
    err = new.values / MPP - xc
    assert np.abs(np.mean(old)) > 0.15          # the tail's bias, left in
    assert np.isfinite(err).all()
    assert abs(np.mean(err)) <= 0.1 and np.sqrt(np.mean(err**2)) <= 0.1
    assert np.sign(new.attrs["line_tail_offset_px"]) == -np.sign(tau)


@pytest.mark.parametrize("tau", [(0.7, 3.0), (-1.0, -4.0)])
def test_incident_centre_of_a_tail_not_exactly_exponential(tau):
    # known answer: real tails are not one exponential: here the scattered share (0.3)
    # is half an exponential of decay tau[0] and half one of tau[1] [px]; Gaussian core
    # of 2 px, clean. Left in, the tail moves the centres by +0.279 / -0.307 px; the
    # one-exponential model takes out most of it (left: +0.076 / -0.079 px). Bound: the
    # issue's 0.1 px (a kernel that peaks away from the incident point, a gamma of shape
    # 2, is over-corrected instead: +0.37 -> -0.33 px; see docs/methods.md section 4)
    a, b = _tailed(0.3, tau[0]), _tailed(0.3, tau[1])
    xc = 40 + np.linspace(0, 1, 20)[:, None] + 0.02 * (np.arange(120) - 60)[None, :]
    f = _profile_frames(lambda d: 0.5 * (a(d) + b(d)), xc, nx=110)
    old = laser.line_centres(f, tail=False).values / MPP - xc
    err = laser.line_centres(f).values / MPP - xc
    assert abs(np.mean(old)) > 0.25
    assert abs(np.mean(err)) <= 0.1


@pytest.mark.parametrize("sign", [1, -1])
@pytest.mark.parametrize(("k", "bound", "offset_min", "bias_min"),
                         [(0.3, 0.01, 0.2, 0.02), (1.0, 0.03, 1.0, 0.1)],
                         ids=["tailed share 0.3", "all tail"])
def test_h_s_with_a_tail_on_the_grains_and_none_on_the_bare_plane(sign, k, bound, offset_min,
                                                                  bias_min):
    # known answer: the grains are translucent (a share k of the light scattered below
    # the surface by an exponential of 1.5 px, toward the sheet's far side, -sign along
    # x), the bare plane opaque (no tail: a Gaussian line); Gaussian core of 2 px,
    # clean, h_s a shift of 8.96 px. The frames' centres then sit toward the tail and
    # the reference's do not. k = 0.3: h_s reads -3.50 % (both signs) without the tail's
    # offset (the tailed line's 0.31 px bias), as on main b9109b6; with it within 1 %
    # (reads -0.05 / -0.06 %). k = 1 (all the light scattered, an exponentially modified
    # Gaussian, as glass beads could draw it): the 1.30 px bias reads -14.3 % (as on main
    # baef1d6, which rejected every fit at k = 1); bound the issue's 3 % for h_s
    # (measured +0.14 % both signs, the offset applied 1.296 px). The reference's offset
    # is 0 (a symmetric line)
    res, old, h_s = _tailed_grains_on_an_opaque_plane(sign, k)
    assert res.attrs["shift_sign"] == sign
    assert abs(float(res.h_s) / h_s - 1) <= bound
    assert res.attrs["reference_tail_offset_px"] == 0.0
    assert sign * res.attrs["line_tail_offset_px"] > offset_min
    assert abs(float(old.h_s) / h_s - 1) > bias_min


def _tailed_grains_on_an_opaque_plane(sign: int, k: float):
    """``laser.measure`` of translucent grains (a share `k` of the light scattered below
    the surface by an exponential of 1.5 px toward -`sign` along x, Gaussian core of 2
    px, clean) with an opaque bare-plane reference (a Gaussian line); h_s a shift of
    8.96 px. Returns the result, the result with the tail left in (``tail=False``), and
    the true h_s [m]."""
    _, _, h, h_s, _ = _bump_case(sign)
    tp = math.tan(math.radians(PHI))
    y = np.arange(h.shape[1])
    xref = 45 + 0.02 * (y - 45)
    xc = xref[None, :] + sign * h / tp / MPP
    gauss = lambda d: np.exp(-0.5 * (d / 2.0) ** 2)
    frames = _profile_frames(_tailed(k, -sign * 1.5), xc, nx=100)
    ref = _profile_frames(gauss, np.repeat(xref[None], 8, 0), nx=100)
    res = laser.measure(frames, LaserSetup(phi_deg=PHI), reference=ref)
    with pytest.MonkeyPatch.context() as mp:   # the tail left in: the bias the tests are for
        line_centres = laser.line_centres
        mp.setattr(laser, "line_centres", lambda fr, **kw: line_centres(fr, tail=False, **kw))
        old = laser.measure(frames, LaserSetup(phi_deg=PHI), reference=ref)
    return res, old, h_s


@pytest.mark.parametrize("name", ["gaussian", "top hat", "saturated", "pseudo-voigt"])
@pytest.mark.parametrize("noise", [0.0, 2.0])
def test_symmetric_lines_have_no_tail_offset(name, noise):
    # a symmetric line has a linear phase whatever its shape: no tail is found and the
    # centres are those of the estimator alone, within 0.02 px (measured: 0, the offset
    # not applied, on all eight), clean and with read noise of 2 counts (1 % of the peak)
    profile, clip, peak = {
        "gaussian": (lambda d: np.exp(-0.5 * (d / 2.0) ** 2), None, 180.0),
        "top hat": (_top_hat(6.0, 0.7), None, 180.0),
        "saturated": (lambda d: np.exp(-0.5 * (d / 2.0) ** 2), 255.0, 540.0),
        "pseudo-voigt": (lambda d: 0.5 / (1 + (d / 2.4) ** 2) + 0.5 * np.exp(-0.5 * (d / 2.0) ** 2),
                         None, 180.0),
    }[name]
    xc = 40 + np.linspace(0, 1, 20)[:, None] + 0.02 * (np.arange(120) - 60)[None, :]
    f = _profile_frames(profile, xc, nx=110, peak=peak, clip=clip)
    if noise:
        r = np.random.default_rng(9)
        f = f.copy(data=np.clip(np.rint(f.values + noise * r.standard_normal(f.shape)),
                                0, 255).astype(np.uint8))
    new = laser.line_centres(f)
    old = laser.line_centres(f, tail=False)
    assert np.nanmax(np.abs(new.values - old.values)) / MPP <= 0.02
    assert abs(new.attrs["line_tail_offset_px"]) <= 0.02


@pytest.mark.parametrize(("sigma", "tau"), [(2.0, 1.5), (2.0, -3.0), (4.0, 3.0), (1.0, -1.0)])
def test_incident_centre_of_a_line_that_is_all_tail(sigma, tau):
    # known answer: no unscattered light at all (k = 1: the Gaussian core of `sigma` [px]
    # convolved with a one-sided exponential of decay tau [px], an exponentially modified
    # Gaussian, as translucent glass beads could draw it), clean, 20 frames x 120 columns.
    # Left in, the centres sit 0.81-2.57 px toward the tail (as on main baef1d6: its rule
    # that rejected fits at k = 1 rejected these with the speckle artefacts). Taken out,
    # within the issue's 0.1 px (measured: mean 0.008-0.010 px, rms 0.009-0.011 px)
    xc = 40 + np.linspace(0, 1, 20)[:, None] + 0.02 * (np.arange(120) - 60)[None, :]
    f = _profile_frames(_tailed(1.0, tau, sigma=sigma), xc, nx=110)
    old = laser.line_centres(f, tail=False).values / MPP - xc
    new = laser.line_centres(f)
    err = new.values / MPP - xc
    assert abs(np.mean(old)) > 0.8               # the tail's bias, left in
    assert np.isfinite(err).all()
    assert abs(np.mean(err)) <= 0.1 and np.sqrt(np.mean(err**2)) <= 0.1
    assert np.sign(new.attrs["line_tail_offset_px"]) == -np.sign(tau)


def _speckled_frames(profile, xc, *, contrast: float, grain: float, seed: int, nx: int,
                     noise: float = 1.0):
    """uint8 calibrated frames of `profile` (distance [px] -> [0, 1]) at `xc` (t, y) [px],
    integrated over each pixel (5 samples), under a static multiplicative speckle (a 2-D
    circular-Gaussian field of correlation `grain` [px], exponential intensity mixed to
    contrast `contrast`: a bare plane's, the same in every frame), peak 180 counts over a
    20-count floor, read noise `noise` [counts]."""
    rng = np.random.default_rng(seed)
    nt, ny = np.shape(xc)
    xs = (np.arange(nx * 5) + 0.5) / 5 - 0.5
    img = profile(xs[None, None, :] - np.asarray(xc)[..., None]).reshape(nt, ny, nx, 5).mean(-1)
    z = (ndimage.gaussian_filter(rng.standard_normal((ny, nx)), grain)
         + 1j * ndimage.gaussian_filter(rng.standard_normal((ny, nx)), grain))
    e = np.abs(z) ** 2
    sp = (1 - contrast) + contrast * e / e.mean()
    img = 20.0 + 180.0 * img / img.max() * sp[None] + noise * rng.standard_normal(img.shape)
    return _calibrated(np.clip(np.rint(img), 0, 255).astype(np.uint8))


@pytest.mark.parametrize(("name", "contrast"), [("gaussian", 0.45), ("pseudo-voigt", 0.45),
                                                ("top hat", 0.7)])
def test_static_speckle_on_a_symmetric_line_is_not_an_all_tail_line(name, contrast):
    # false-alarm guard: a symmetric line of sigma 5 px under a bare plane's static
    # speckle (grain 2.5 px). The random asymmetry of its columns' speckle curves the
    # phase, and the fit puts all the light in a tail (k = 1, tau 2.5-3.7 px) with an
    # offset of 2.4-3.3 px, 7.6-21.6 jackknife sd from the symmetric centre (measured):
    # at k = 1 that offset goes as the cube root of the curvature, so its sd is no test
    # that there is a tail. The curvature held out block by block is under the threshold
    # (measured t 1.7-2.4 against 3.63): no tail, the centres those of the estimator
    # alone. On main baef1d6 these passed by its rule that no fit at k = 1 is a tail
    sig = 5.0
    profile = {
        "gaussian": lambda d: np.exp(-0.5 * (d / sig) ** 2),
        "pseudo-voigt": lambda d: (0.5 / (1 + (d / (1.18 * sig)) ** 2)
                                   + 0.5 * np.exp(-0.5 * (d / sig) ** 2)),
        "top hat": _top_hat(math.sqrt(12.0 * (sig**2 - (0.35 * sig) ** 2)), 0.35 * sig),
    }[name]
    xc = 55 + np.linspace(0, 1, 20)[:, None] + 0.02 * (np.arange(120) - 60)[None, :]
    f = _speckled_frames(profile, xc, contrast=contrast, grain=2.5, seed=3, nx=120)
    info = {}
    tail_offset = laser._tail_offset

    def spy(*a):
        off, i = tail_offset(*a)
        info.update(i)
        return off, i
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(laser, "_tail_offset", spy)
        new = laser.line_centres(f)
    old = laser.line_centres(f, tail=False)
    assert info["k"] > 0.99 and abs(info["mu"] - info["mu0"]) > 3.63 * info["sd"]  # the trap
    assert new.attrs["line_tail_offset_px"] == 0.0
    assert np.array_equal(new.values, old.values, equal_nan=True)


def test_held_out_t_is_students_t_with_neighbours_correlation():
    # exact: the mean over its standard error, the latter inflated by sqrt(1 + 2 rho) for
    # a positive lag-one correlation rho of the blocks' shares, none for a negative one,
    # 0 for shares that do not scatter
    alt = np.array([1.2, 0.8] * 8)                        # rho < 0: plain Student t
    assert laser._held_out_t(alt) == pytest.approx(1.0 / (np.std(alt, ddof=1) / 4.0), rel=1e-12)
    ramp = np.linspace(0.5, 1.5, 16)                      # neighbours alike: rho > 0
    d = ramp - ramp.mean()
    rho = np.sum(d[1:] * d[:-1]) / np.sum(d * d)
    assert rho > 0.5
    se = np.std(ramp, ddof=1) / 4.0 * math.sqrt(1 + 2 * rho)
    assert laser._held_out_t(ramp) == pytest.approx(1.0 / se, rel=1e-12)
    assert laser._held_out_t(np.ones(16)) == 0.0


def test_tail_share_is_one_on_the_models_own_phase_and_linear():
    # exact: the phase of the model itself, shifted by any mu, holds a share 1 of its
    # curvature; scaled by s its curvature holds s; a purely linear phase holds none
    w = np.linspace(0.02, 1.2, 40)
    wt = 1.0 / (0.05 + w)
    q = np.array([0.3, 0.6, 1.7])
    ph = laser._tail_phase(w, q[1], q[2])
    for mu in (0.0, -1.3):
        assert laser._tail_share(w, np.exp(1j * (ph - w * mu)), wt, q) == pytest.approx(1.0, abs=1e-12)
    assert laser._tail_share(w, np.exp(1j * 0.5 * ph), wt, q) == pytest.approx(0.5, abs=1e-12)
    assert laser._tail_share(w, np.exp(-1j * 0.8 * w), wt, q) == pytest.approx(0.0, abs=1e-12)
    # and the model's phase is the argument of (1 - k) + k / (1 + i w tau), k above 1 too
    for k in (0.3, 1.0, 1.7):
        z = (1 - k) + k / (1 + 1j * w * 1.7)
        assert np.allclose(laser._tail_phase(w, k, 1.7), np.unwrap(np.angle(z)), atol=1e-12)
