"""Tests of granimg.lateral: footprints by differencing, tracked avalanches."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from scipy import ndimage

from granimg import lateral
from granimg.errors import MeasurementError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sweepcases import sweep_clip

MPP = 1.0e-3  # [m px-1]
FPS = 1000.0  # [s-1]


def _texture(rng: np.random.Generator, shape: tuple[int, int], sigma: float = 1.5) -> np.ndarray:
    """Unit-variance grain-like texture, correlation length ~ `sigma` px."""
    n = ndimage.gaussian_filter(rng.standard_normal(shape), sigma)
    return n / n.std()



def _calibrated(counts: np.ndarray) -> xr.DataArray:
    """Counts (t, y, x) as calibrated frames at MPP [m/px] and FPS [1/s], SI coordinates."""
    nt, ny, nx = counts.shape
    da = xr.DataArray(counts, dims=("t", "y", "x"),
                      coords={"t": np.arange(nt) / FPS, "y": np.arange(ny) * MPP,
                              "x": np.arange(nx) * MPP})
    for c, u in (("t", "s"), ("x", "m"), ("y", "m")):
        da[c].attrs["units"] = u
    da.attrs.update(m_per_px=MPP, fps=FPS, calibrated=1)
    return da

def _frames(blobs, *, ny=96, nx=160, nt=60, noise=2.0, seed=0, dtype=np.uint8,
            contrast=40.0, grain=1.5):
    """Calibrated analytic footage: a static texture, and elliptical avalanches whose own
    texture moves with them and is brighter by `contrast` counts; textures of
    correlation length ~ `grain` px.

    blobs: tuples (a_x, b_y, y_c, v_x [px frame-1], x_start, t_start [frame]) [px]
    Returns the frames and the true footprints (blob, t, y, x) (pixel centres inside).
    """
    rng = np.random.default_rng(seed)
    bg = 100 + 25 * _texture(rng, (ny, nx), grain)
    pad = 600
    moving = 100 + 25 * _texture(rng, (ny, nx + pad), grain)
    yy, xx = np.mgrid[0:ny, 0:nx]
    out = np.empty((nt, ny, nx))
    masks = np.zeros((len(blobs), nt, ny, nx), bool)
    for k in range(nt):
        f = bg.copy()
        for j, (a, b, yc, v, x0, t0) in enumerate(blobs):
            if k < t0:
                continue
            xc = x0 + v * (k - t0)
            m = ((xx - xc) / a) ** 2 + ((yy - yc) / b) ** 2 <= 1
            shift = round(v * (k - t0))
            tex = moving[:, pad - shift : pad - shift + nx]
            f[m] = tex[m] + contrast
            masks[j, k] = m
        out[k] = f + noise * rng.standard_normal((ny, nx))
    info = np.iinfo(dtype)
    out = np.clip(np.rint(out), info.min, info.max).astype(dtype)
    return _calibrated(out), masks


def _truth(mask: np.ndarray) -> dict[str, np.ndarray]:
    """Area [m2], length, width [m] of a footprint series (t, y, x)."""
    area = mask.sum((1, 2)) * MPP**2
    anyx, anyy = mask.any(1), mask.any(2)
    def extent(a):
        idx = np.arange(a.shape[1])
        lo = np.where(a.any(1), np.where(a, idx, 10**9).min(1), 0)
        hi = np.where(a.any(1), np.where(a, idx, -1).max(1), -1)
        return (hi - lo + 1) * MPP
    return {"area": area, "length": extent(anyx), "width": extent(anyy)}


def _match(res: xr.Dataset, mask: np.ndarray) -> int:
    """Index of the measured avalanche nearest (in y) to a true footprint."""
    t = np.flatnonzero(mask.any((1, 2)))
    cy = np.mean(np.nonzero(mask[t[len(t) // 2]])[0]) * MPP
    d = np.abs(res.centroid_y.isel(t=t[len(t) // 2]).values - cy)
    return int(np.nanargmin(d))


@pytest.fixture(params=["numpy", "dask"])
def backend(request):
    return request.param


# a fast avalanche (1 px/frame) and a slow one (0.4 px/frame), both in view all along;
# their tips are rounder (radius b**2 / a >= 8.5 px) than the opening that removes thrown
# grains (2 smooth_px + 1 = 15 px wide, see measure's Notes)
_TWO = ((30, 16, 70, 1.0, 50.0, 0), (24, 16, 24, 0.4, 120, 0))


def test_two_avalanches_sizes_and_identities(backend):
    da, masks = _frames(_TWO, nt=96, ny=100, nx=260)
    if backend == "dask":
        da = da.chunk(t=40)  # chunks that do not align with the blocks
    res = lateral.measure(da, bin_px=1)
    assert res.sizes["avalanche"] == 2  # kept apart: exactly one track per avalanche
    assert len(set(res.avalanche_id.values)) == 2
    for j in range(2):
        a = _match(res, masks[j])
        truth = _truth(masks[j])
        for var in ("area", "length", "width"):
            got, want = float(res[f"{var}_max"][a]), truth[var].max()
            # the issue's 2 % for the area; extents 2 % or 2 px: the rasterised ellipse's
            # extent (the truth here) jumps by 2 px from frame to frame
            tol = max(0.02 * want, 2 * MPP if var != "area" else 0.0)
            assert abs(got - want) <= tol + 1e-12, (j, var, got, want)
        mid = slice(8, 88)  # away from the ends, where the motion difference is shorter
        for var in ("area", "length", "width"):
            got, want = res[var][a].values[mid], truth[var][mid]
            # the issue's 5 % for the series in view, on average, and 8 % in any frame
            # (texture noise); plus 2 px for extents: the true (rasterised) ellipse's
            # extent jumps by 2 px from frame to frame
            px = 2 * MPP if var != "area" else 0.0
            err = np.maximum(np.abs(got - want) - px, 0) / want
            assert err.mean() <= 0.05 and err.max() <= 0.08, (j, var, err.mean(), err.max())
        # seen from the start (the slow one from frame 2: near the ends the motion
        # difference spans fewer frames, see measure's Notes)
        assert float(res.t_start[a]) <= 2.0 / FPS
        np.testing.assert_allclose(res.centroid_y[a].values[mid],
                                   np.mean(np.nonzero(masks[j][mid.start])[0]) * MPP,
                                   atol=MPP)  # the centroid to a pixel


def test_default_binning_keeps_sizes_within_a_bin(backend):
    da, masks = _frames(_TWO, nt=96, ny=100, nx=260, seed=5)
    if backend == "dask":
        da = da.chunk(t=32)
    res = lateral.measure(da)
    b = res.attrs["bin_px"]
    assert b == 2  # the texture's correlation radius, capped at 2
    for j in range(2):
        a = _match(res, masks[j])
        truth = _truth(masks[j])
        for var in ("length", "width"):
            # binned detection: an edge to about a bin, so the extent to two bins + 1 px
            assert abs(float(res[f"{var}_max"][a]) - truth[var].max()) <= (2 * b + 1) * MPP
        # area: a bin's width all around the perimeter of ~150-200 px is ~10 %
        np.testing.assert_allclose(float(res.area_max[a]), truth["area"].max(), rtol=0.12)


def test_avalanche_entering_and_leaving_the_view():
    # enters across the up-slope edge, leaves across the down-slope edge
    da, masks = _frames(((18, 12, 40, 3.0, -15.0, 0),), ny=80, nx=150, nt=70)
    res = lateral.measure(da, bin_px=1)
    assert res.sizes["avalanche"] == 1
    half = res.attrs["smooth_px"] // 2 + 1
    m = masks[0]
    touching = m[:, :, :half].any((1, 2)) | m[:, :, -half:].any((1, 2))
    iv = res.in_view[0].values
    # not in view while it crosses an edge (but for a frame or two where the opening
    # removes its thin part at the edge)
    crossing = m[:, :, 0].any(1) | m[:, :, -1].any(1)
    assert iv[crossing].sum() <= 2
    inside = ~touching & m.any((1, 2))
    inside[[0, -1]] = False  # one-sided motion differences there (see measure's Notes)
    assert inside.sum() > 20 and iv[inside].all()
    # seen while at least min_area_px of it is in view: t_start / t_end to a frame
    big = np.flatnonzero(m.sum((1, 2)) >= res.attrs["min_area_px"]) / FPS
    assert abs(float(res.t_start[0]) - big[0]) <= 1.0 / FPS + 1e-12  # + float round-off
    assert abs(float(res.t_end[0]) - big[-1]) <= 1.0 / FPS + 1e-12


def _stripe(seed: int, *, ny=120, nx=300, nt=60, rows=(40, 80), cols=(60, 240), v=2.0):
    """A flat-sided moving region: texture sliding down-slope at `v` px/frame inside the
    rectangle `rows` x `cols` (half-open, pixel indices), static texture outside, no
    brightness step. Its width is rows[1] - rows[0] px, its length cols[1] - cols[0]."""
    rng = np.random.default_rng(seed)
    bg = 100 + 25 * _texture(rng, (ny, nx))
    mov = 100 + 25 * _texture(rng, (ny, nx + 400))
    out = np.empty((nt, ny, nx))
    (y0, y1), (x0, x1) = rows, cols
    for k in range(nt):
        i, fr = divmod(v * k, 1.0)
        i = int(i)
        m = (1 - fr) * mov[:, 400 - i: 400 - i + nx] + fr * mov[:, 399 - i: 399 - i + nx]
        f = bg.copy()
        f[y0:y1, x0:x1] = m[y0:y1, x0:x1]
        out[k] = f + 2.0 * rng.standard_normal((ny, nx))
    return _calibrated(np.clip(np.rint(out), 0, 255).astype(np.uint8))


@pytest.mark.parametrize("seed", [0, 1])
def test_flat_sides_are_not_widened_by_their_noise(seed):
    # known answer: a 40 px wide, 180 px long flat-sided region. Its boundary jitters by
    # about a pixel along each side, and the bounding box of the mask takes the worst
    # excursion: +2 px in width before (rows 39..80 for 40..79); the flat-end estimate
    # (the first full line, moved out by the area beyond it) averages the bumps and dents.
    # The issue's 1 px, at the narrowest window (measured +0.4..+0.8 px over seeds 0-5;
    # wider windows spread the edge further: +1.2..+3.0 px at smooth_px 7)
    res = lateral.measure(_stripe(seed), smooth_px=3, bin_px=1)
    assert res.sizes["avalanche"] == 1
    assert abs(float(res.width_max[0]) - 40 * MPP) <= 1 * MPP
    assert abs(float(res.length_max[0]) - 180 * MPP) <= 1 * MPP


def _teardrop(xx, yy, x_front, y_c, half_width, length):
    """Pixels inside a teardrop (bool): an elliptic nose over the first 30 % of its
    `length` behind `x_front` [px] (widest, 2 `half_width`, where it ends), a straight
    taper to 0.35 of that at 85 %, and a rounded tail end; so its widest point is a
    corner, where the nose meets the straight flank."""
    eta = (x_front - xx) / length
    q = np.clip(eta / 0.3, 0, 1)
    taper = 1 - 0.65 * np.clip((eta - 0.3) / 0.7, 0, 1)
    r = np.clip((eta - 0.85) / 0.15, 0, 1)
    g = np.sqrt(q * (2 - q)) * taper * np.sqrt(np.clip(1 - r * r, 0, None))
    return (eta > 0) & (eta < 1) & (np.abs(yy - y_c) < half_width * g)


@pytest.mark.parametrize("shape", ["teardrop", "ellipse"])
def test_extreme_of_a_cornered_footprint_known_answer(shape):
    # known answer: the width of a pixel-centre mask from its projection (the chords
    # along x of each row), for a footprint whose widest point is a corner (a teardrop's
    # rounded nose meeting its straight flank) and, as the control, an ellipse (smooth).
    # The old fit of the squared chords assumed a smooth extreme; the corner's squared
    # chords grow quadratically, and their line reached 0 inside: the 80 px teardrop
    # read 2.9-3.0 px narrow (half width 40 px at 8 sub-pixel centres), the 180 px one of
    # the blind renderer's case 25 6.5 px (median per frame of its exact footprint).
    # Tolerance 0.5 px: the pixel-centre rasterising moves each flank's extreme by up to
    # half a pixel (the ellipse reads -0.34..0 px, as before; the teardrop now -0.34..0)
    yy, xx = np.mgrid[0:120, 0:220].astype(float)
    errors = []
    for f in (np.arange(8) + 0.5) / 8:
        y_c = 59.5 + f
        if shape == "teardrop":
            m = _teardrop(xx, yy, 190.3 + f, y_c, 40.0, 150.0)
        else:
            m = ((xx - 110.3 - f) / 75.0) ** 2 + ((yy - y_c) / 40.0) ** 2 < 1
        rows = m.sum(1)
        lo, hi = lateral._edge_spans([rows])
        errors.append(hi[0] - lo[0] - 80.0)
    assert np.max(np.abs(errors)) <= 0.5, errors


@pytest.mark.parametrize("seed", [0, 1])
def test_issue_teardrop_width_is_not_read_inside_its_corners(seed):
    # known answer: a rigid teardrop (80 px wide, 150 px long, its widest point a corner
    # where the elliptic nose meets the straight flank) whose texture moves with it at
    # 2 px/frame, in view all along, at the narrowest window (smooth_px 3, bin 1), as on
    # the blind renderer (tests/blindgen.py: its widths read ~5 % narrow, cases 25, 29, 3
    # -5.0..-5.1 %). The width's extreme fit assumed a smooth flank: per frame (median)
    # -2.9..-3.3 px, width_max -2.4..-3.0 px on the old code (seeds 0-3); now -0.78..+0.15
    # and -0.14..+0.95 px (frames whose flanks are too noisy for the convexity test keep
    # the smooth fit). Tolerances: the issue's 1 px per frame; 1.5 px at the maximum (the
    # issue's 1 px and the running median's upward pick of the frames' jitter)
    rng = np.random.default_rng(seed)
    ny, nx, nt, v = 110, 320, 70, 2.0
    bg = 100 + 25 * _texture(rng, (ny, nx))
    mov = 100 + 25 * _texture(rng, (ny, nx + 400))
    yy, xx = np.mgrid[0:ny, 0:nx].astype(float)
    out = np.empty((nt, ny, nx))
    for k in range(nt):
        m = _teardrop(xx, yy, 165.0 + v * k - 0.25, 54.7, 40.0, 150.0)
        sh = int(v * k)
        f = bg.copy()
        f[m] = mov[:, 400 - sh: 400 - sh + nx][m] + 30.0
        out[k] = f + 2.0 * rng.standard_normal((ny, nx))
    res = lateral.measure(_calibrated(np.clip(np.rint(out), 0, 255).astype(np.uint8)),
                          smooth_px=3, bin_px=1)
    assert res.sizes["avalanche"] == 1
    view = res.in_view[0].values.copy()
    view[:2] = view[-2:] = False  # the one-sided ends
    assert view.sum() >= 50
    per_frame = np.median(res.width[0].values[view]) / MPP - 80.0
    assert abs(per_frame) <= 1.0, per_frame
    assert abs(float(res.width_max[0]) / MPP - 80.0) <= 1.5, float(res.width_max[0]) / MPP

def test_maxima_come_from_the_frames_in_view():
    # known answer: a width of 80 while the footprint is in view (frames 10-49), and 81-82
    # while the frame's edge cuts it (as the extreme fit reads a cut shape, see _maxima):
    # the maximum is the in-view plateau's
    s = np.full((1, 60), 80.0)
    s[0, :10] = 82.0
    s[0, 50:] = 81.0
    view = np.zeros((1, 60), bool)
    view[0, 10:50] = True
    assert lateral._maxima(s, view)[0][0] == 80.0
    # fewer in-view frames than the running median's window: all frames count
    view[0, 18:50] = False
    assert lateral._maxima(s, view)[0][0] == 82.0


def test_maxima_at_the_clip_ends_are_flagged():
    # known answers: a footprint shrinking from the clip's first frame (the avalanche was
    # largest before the recording started), one growing to its last, and a plateau inside
    # the clip (rising and falling around it): only the first two maxima may lie outside
    t = np.arange(60, dtype=float)
    s = np.stack([100 - t, 40 + t, np.minimum(np.minimum(t, 59 - t), 20.0)])
    view = np.ones_like(s, dtype=bool)
    value, at_end = lateral._maxima(s, view)
    # (the 9-frame median of a ramp mirrored at its end is 2 frames in: 98 and 97)
    np.testing.assert_array_equal(value, [98.0, 97.0, 20.0])
    np.testing.assert_array_equal(at_end, [True, True, False])
    # in view only inside the clip: the in-view frames' top is not at the clip's end
    view[1, 50:] = False
    assert lateral._maxima(s, view)[1].tolist() == [True, False, False]


@pytest.mark.parametrize("seed", [0, 1])
def test_a_faint_body_is_measured_at_a_larger_scale(seed):
    # a fine texture (texture_scale 3) under noise: at smooth_px 3 the body's detection map
    # stands only ~2.3 thresholds above the static level, its edges fall under the
    # threshold in patches and the area reads 20-28 % low. measure() then measures the
    # video again at the next scale (5: binned by 2), where the body stands at ~3.6 (area
    # -1.9, -1.6 %). Noise 8.5 counts: at the 6 of before 2026-12-24 the body stood at 2.3
    # only because its own samples raised the threshold (20 % of the frame); without them
    # (_clipped_median_mad) it stands at 3.0 at smooth_px 3 and reads -2.4 / -1.7 %
    da, masks = _frames([(60, 30, 48, 1.0, 70, 0)], ny=96, nx=300, nt=100, noise=8.5,
                        contrast=0.0, grain=0.8, seed=seed)
    want = _truth(masks[0])["area"].max()
    fixed = lateral.measure(da, smooth_px=3)
    assert fixed.attrs["body_level"] < lateral._BODY_MIN          # the premise
    assert float(fixed.area_max[0]) < 0.95 * want                  # ... and what it costs
    res = lateral.measure(da)
    assert res.sizes["avalanche"] == 1
    assert res.attrs["smooth_px"] > 3 and res.attrs["body_level"] >= lateral._BODY_MIN
    # binned by 2, an edge is placed to about half a bin (1 px) all along the ~290 px
    # perimeter: ~5 % of the 5650 px2 area at worst, ~2.5 % typically; 3 %
    assert abs(float(res.area_max[0]) / want - 1) <= 0.03


def test_a_slow_avalanche_is_seen_at_the_long_lag():
    # texture stepping by one pixel every 12.5 frames (0.08 px/frame, as the bead preset's
    # grains) under noise: over the short lag (8 frames, the default) most pixels did not
    # move, and nothing is found; over 4 x 8 frames (lag_factors=(4,)) every pixel of the
    # region moved on both sides of t. Area measured +6.0 % (the steps smear the region
    # over the lag's displacement, ~2.5 px along its 80 px); tolerance 10 %
    da, masks = _frames([(40, 20, 48, 0.08, 80, 0)], ny=96, nx=200, nt=200, noise=2.0)
    assert lateral.measure(da, lag_factors=()).sizes["avalanche"] == 0   # the premise
    res = lateral.measure(da, lag_factors=(4,))
    assert res.sizes["avalanche"] == 1
    want = masks[0].sum(axis=(1, 2)).max() * MPP**2
    assert abs(float(res.area_max[0]) / want - 1) <= 0.10


def test_lag_factors_are_checked():
    da, _ = _frames([(20, 10, 48, 1.0, 60, 0)], ny=96, nx=200, nt=20)
    with pytest.raises(MeasurementError, match="lag_factors"):
        lateral.measure(da, lag_factors=(1,))
    assert lateral.measure(da).attrs["lag_factors"] == []
    assert lateral.measure(da, lag_factors=(4, 4)).attrs["lag_factors"] == [4]


def _lamp_samples(rng, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, v), (n, 4096) noise samples of two frames: u = 12 + 1.08 v (a lamp's gain on
    a texture of spread ~60 counts above a pedestal) plus Gaussian noise of 2 counts, 30 %
    of u's samples replaced (what moved)."""
    v = 100 + 60 * rng.standard_normal((n, 4096))
    u = 12 + 1.08 * v + 2 * rng.standard_normal(v.shape)
    moved = rng.random(v.shape) < 0.3
    u[moved] = 100 + 60 * rng.standard_normal(np.count_nonzero(moved))
    return u, v


def test_brightness_match_known_answer(rng):
    # u = 12 + 1.08 v (a lamp's gain on the scene above a pedestal) plus Gaussian noise of
    # 2 counts on 4096 samples of a texture spread ~60 counts, 30 % of them replaced
    # (what moved): the gain to 0.5 % (its scatter: 2 / 60 / sqrt(2867) ~ 0.06 %, and
    # the 3-sigma cut of the residuals biases the spread ratio by well under 0.5 %), the
    # offset to 1 count at the texture's level; identical rows give exactly (1, 0)
    u, v = _lamp_samples(rng, 3)
    gain, off = lateral._brightness_match(u, v)
    np.testing.assert_allclose(gain, 1.08, rtol=0.005)
    np.testing.assert_allclose(off + (gain - 1.08) * 100, 12, atol=1.0)
    same = np.rint(v).astype(np.uint8)
    gain, off = lateral._brightness_match(same, same)
    assert np.all(gain == 1.0) and np.all(off == 0.0)


def test_brightness_match_is_its_own_inverse(rng):
    # the long lag fits each pair of frames once and inverts the fit for the pair's other
    # frame (lateral._Detector._lag_fits): fitting v on u must give the inverse of u on v,
    # gain 1 / g and offset -c / g, to rounding (1e-9: the kept samples are the same
    # while the residuals' MAD is above the half-count floor, here ~2 counts)
    u, v = _lamp_samples(rng, 4)
    g, c = lateral._brightness_match(u, v)
    gi, ci = lateral._brightness_match(v, u)
    np.testing.assert_allclose(gi, 1 / g, rtol=1e-9)
    np.testing.assert_allclose(ci, -c / g, rtol=1e-9, atol=1e-9)


def test_long_lag_fits_once_per_video_give_the_same_maps(rng):
    # the per-video fits (lateral._Detector._lag_fits, blocks sharing a pair's fit, each
    # fit serving both frames of its pair) against fitting every frame's two pairs where
    # they are used (lateral._pair_fits inside _gradient_motion): the same texture-change
    # maps to float32 rounding of the inverted gain (1e-4 counts on maps of ~100 counts)
    n, lag = 40, 6
    base = 100 + 40 * rng.standard_normal((48, 64))
    gain = 1 + 0.05 * np.sin(np.arange(n))[:, None, None]  # flicker
    seq = (gain * base + 3 * rng.standard_normal((n, 48, 64))).astype(np.float32)
    seq[:, 10:30, 5:25] = (100 + 40 * rng.standard_normal((n, 20, 20))).astype(np.float32)
    samp = seq.reshape(n, -1)[:, ::3].astype(np.float32)
    det = lateral._Detector(bin=1, smooth=5, k_sigma=6.0, lag=2, n_int=1, min_area=1,
                            long=(lag,), n_frames=100)
    fits = {lag: det._lag_fits(samp, 30, lag)}  # the video's frames 30 .. 69
    again = det._lag_fits(samp, 30, lag)        # cached: the same arrays' values
    np.testing.assert_array_equal(again[0], fits[lag][0])
    got = lateral._gradient_motion(seq, 2, n - 4, (lag,), lateral._Scratch(), samp, fits).copy()
    want = lateral._gradient_motion(seq, 2, n - 4, (lag,), lateral._Scratch(), samp)
    np.testing.assert_allclose(got, want, atol=1e-4 * 100)
    assert want.max() > 10  # the premise: the moved patch is there


def test_box_frames_is_each_maps_own_box_filter(rng):
    # the long maps' box averages in one call over the block's maps stacked
    # (lateral._box_frames), the rows near each map's top and bottom edge refiltered from a
    # strip of their own map: the same values, to the bit, as one cv2.boxFilter a map
    # (OpenCV sums float32 boxes in float64, exactly), whether the cut reaches the maps'
    # edges (the window at the frame's edge) or not
    import cv2

    for s in (3, 5, 7, 11):
        r = s // 2
        maps = (4000 * rng.random((5, 40, 37))).astype(np.float32)
        for rows in (slice(0, 40), slice(r, 40 - r), slice(1, 25), slice(20, 40), slice(0, 3)):
            cut = (rows, slice(r, 37 - r))
            want = np.stack([cv2.boxFilter(x, cv2.CV_32F, (s, s))[cut] for x in maps])
            got = np.full_like(want, np.nan)
            lateral._box_frames(maps, s, cut, got, lateral._Scratch())
            np.testing.assert_array_equal(got, want)


def test_matched_texture_change_known_answer(rng):
    # lateral._texture_change with a brightness match: min(|D|, |dx D| + |dy D|) of D = F_i
    # - (g F_j + c) (forward differences, 0 across the last column and row), against the
    # formula in float64, on a view of 16-bit frames: to float32 rounding (4 ulp of the
    # largest |D|: D is formed in one float32 rounding, its differences in one more)
    seq = (3000 * rng.random((30, 50, 60))).astype(np.uint16)
    crop = seq[:, 5:45, 3:58]
    g, c = 1 + 0.05 * rng.standard_normal(10), 3 * rng.standard_normal(10)
    out = np.empty((10, 40, 55), np.float32)
    import cv2

    lateral._texture_change(crop, 4, 14, 8, out, cv2.CV_32F, lateral._Scratch(), "t", (g, c))
    f = crop.astype(np.float64)
    d = f[4:14] - (g[:, None, None] * f[12:22] + c[:, None, None])
    dx, dy = np.zeros_like(d), np.zeros_like(d)
    dx[:, :, :-1], dy[:, :-1] = np.diff(d, axis=2), np.diff(d, axis=1)
    want = np.minimum(np.abs(dx) + np.abs(dy), np.abs(d))
    np.testing.assert_allclose(out, want, rtol=0, atol=4 * np.spacing(np.float32(np.abs(d).max())))


def test_temporal_mean_from_another_mosaics_sums(rng):
    # the long lag's second temporal mean (the short maps', lateral._Detector._motion_maps)
    # takes the first's summed noise samples, separators, counts and medians (the same
    # unaveraged samples and separators): the same maps, levels and gaps, to the bit, as
    # summing them again
    det = lateral._Detector(bin=1, smooth=5, k_sigma=6.0, lag=2, n_int=1, min_area=1,
                            long=(8,), n_frames=100)
    d = rng.poisson(3.0, (12, 48, 64)).astype(np.uint16)
    d[:, 10:30, 20:40] += 9  # a moving region
    st = 2
    raw = lateral._sample(d, st).astype(np.int32)
    sep = lateral._median_rows(raw)
    tall, unit = lateral._box_mosaic(d, sep, 5, 6, 3, lateral._Scratch())
    other = tall.copy()
    other[:, 20:40, 10:50] += 7  # the combined maps: raised in a window
    first = det._temporal_mean(other, raw, sep, 1, 10, st, unit, "a")
    want = det._temporal_mean(tall, raw, sep, 1, 10, st, unit, "b")
    got = det._temporal_mean(tall, raw, sep, 1, 10, st, unit, "c", first[3])
    for a, b in ((got[0].c, want[0].c), (got[0].lev, want[0].lev), (got[0].gap, want[0].gap),
                 (got[1], want[1]), (got[2], want[2])):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0].c, want[0].c)  # the premise: two different mosaics


@pytest.mark.parametrize("case_id", [307, 292])
def test_issue_long_lag_of_a_flickering_clip(case_id):
    # sweep cases 307 (beads, 100 Hz flicker 0.1 at 500 fps, 12-bit) and 292 (the same at
    # 2000 fps). Flicker changes the light's gain on a textured surface, which the long
    # map's texture change sees as much as motion: its static level jumped 37-71 counts
    # from frame to frame on 307, whose blocks took the level and noise of their middle
    # frame, so that whole blocks read the window: area +80 %, length +55 %. On 292 the
    # still surface stood at 75 counts against one partner frame, 35 against the other,
    # so that with each frame's own level (a variant tried) the band just ahead of the
    # front and behind the tail, where one partner holds the avalanche, was taken: area
    # +13 %, length +11 %. The partners are now brought to the frame's brightness
    # (lateral._brightness_match): 307 +0.9 / -0.4 %, 292 +3.3 / +0.3 % (the short lag
    # alone: -0.1 / -0.4 %, +3.4 / -0.7 %). Tolerance 5 %: the short lag's scatter on them
    frames, truth = sweep_clip(case_id)
    res = lateral.measure(frames, lag_factors=(4,))
    assert res.sizes["avalanche"] == 1
    for k in ("area_max", "length_max"):
        assert abs(float(res[k][0]) / truth[k] - 1) <= 0.05, (k, float(res[k][0]) / truth[k] - 1)


@pytest.mark.parametrize("case_id", [211, 152])
def test_issue_long_lag_keeps_the_short_lags_bodies_level(case_id):
    # sweep cases 211 (sand, 2000 fps, flicker, blur, JPEG) and 152 (beads, 500 fps,
    # 3-subframe blur): the avalanche covers much of the view, and in the frames it
    # covers the short lag's maps take their separators' level from the quiet tiles
    # (lateral._Detector._uncover). With the long lag the copy of the short maps that
    # sets the bodies' level kept the avalanche's: bodies 2.52 -> 2.42 (211) and 2.61 ->
    # 2.38 (152) thresholds, under lateral._BODY_MIN, so the scale grew (5 -> 7 px,
    # length +10.0 %; 7 -> 11 px, area +13.2 %). Now the same level and scale as the
    # short lag alone, to rounding. At 7 px 152's combined maps missed the frames the
    # short maps show covered, and their threshold rose 3 x (area -34.5 %); such frames
    # are now covered in the combined mean maps too: 211 -4.1 / -1.5 %, 152 +3.3 / +3.3 %
    # (area / length; the short lag alone -4.3 / -0.0 %, +6.3 / +9.8 %). Tolerance 10 %:
    # the sweep's mark
    frames, truth = sweep_clip(case_id)
    res = lateral.measure(frames, lag_factors=(4,))
    short = lateral.measure(frames, lag_factors=())
    assert res.attrs["smooth_px"] == short.attrs["smooth_px"]
    assert res.attrs["body_level"] == pytest.approx(short.attrs["body_level"], rel=1e-12)
    assert res.sizes["avalanche"] == 1
    for k in ("area_max", "length_max"):
        assert abs(float(res[k][0]) / truth[k] - 1) <= 0.10, (k, float(res[k][0]) / truth[k] - 1)


def test_issue_long_lag_keeps_the_short_lags_scale():
    # sweep case 34 (sand, 3-subframe blur, read noise 0.04, 12-bit, flicker): the
    # bodies stand under lateral._BODY_MIN at the texture's scale (3 px: 1.8 thresholds)
    # and at 5 px (2.0), so the video is measured at 7 px (3.1). The long map lifted the
    # bodies' level to 3.0 at 3 px, the scale stayed there, and in the clip's first
    # frames, where the long lag is cut short, the body broke: 2 tracks, one of 9
    # frames. The bodies' level is now the short lag's: the same scale, one track
    frames, truth = sweep_clip(34)
    res = lateral.measure(frames, lag_factors=(4,))
    short = lateral.measure(frames, lag_factors=())
    assert res.attrs["smooth_px"] == short.attrs["smooth_px"] == 7
    assert res.attrs["body_level"] == pytest.approx(short.attrs["body_level"], rel=1e-12)
    assert res.sizes["avalanche"] == 1
    assert abs(float(res.area_max[0]) / truth["area_max"] - 1) <= 0.10  # the sweep's mark


def test_a_given_scale_is_kept():
    da, _ = _frames([(60, 30, 48, 1.0, 70, 0)], ny=96, nx=300, nt=100, noise=6.0,
                    contrast=0.0, grain=0.8)
    assert lateral.measure(da, smooth_px=3).attrs["smooth_px"] == 3


def test_faint_and_brief_blocks_are_not_avalanches(monkeypatch):
    # a compressed video's artefacts on footage with no sensor noise (the maps' MAD is 0):
    # one 32 px block refined by up to 5 counts frame after frame for 40 frames, one
    # changed by 5 counts for 4 frames, both away from the avalanche. The blocks peak far
    # under the avalanche's body (lateral._PEAK_MIN) and the brief one lasts less than
    # the maxima's window (min_frames): one avalanche, its area as without the blocks
    # (the same 1 % tolerance as the clean single-avalanche tests)
    da, masks = _frames([(30, 15, 48, 1.0, 40, 0)], ny=96, nx=300, nt=100, noise=0.0)
    a = da.values.astype(int)
    rng = np.random.default_rng(1)
    a[20:60, 56:88, 240:272] += rng.integers(-5, 6, size=40)[:, None, None]
    a[70:74, 8:40, 190:222] += 5
    da = da.copy(data=np.clip(a, 0, 255).astype(np.uint8))
    res = lateral.measure(da)
    assert res.sizes["avalanche"] == 1
    true_area = masks[0].sum(axis=(1, 2)).max() * MPP**2
    assert float(res["area_max"][0]) == pytest.approx(true_area, rel=0.01)
    # the premise: without the two rules both blocks are found
    monkeypatch.setattr(lateral, "_PEAK_MIN", 0.0)
    assert lateral.measure(da, min_frames=1).sizes["avalanche"] == 3


def test_a_video_shorter_than_min_frames_keeps_its_avalanche():
    # 6 frames < min_frames (9): an avalanche seen in all of them is kept
    da, _ = _frames([(20, 10, 48, 1.0, 60, 0)], ny=96, nx=200, nt=6)
    res = lateral.measure(da)
    assert res.sizes["avalanche"] == 1


@pytest.mark.parametrize("blob", [
    (70, 35, 48, 1.0, 40, 0),     # up to 35 % of the frame (the frame's own MAD holds)
    (85, 42, 48, 1.0, 40, 0),     # 51 %
    (92, 47, 48, 1.0, 40, 0),     # 62 %
    (120, 50, 49.5, 0.5, 80, 0),  # 76-83 %, touching the top and bottom edges
    (88, 44, 48, 0.5, 110, 0),    # 55 % from the first frame to the last
], ids=["35%", "51%", "62%", "80%", "55%-throughout"])
@pytest.mark.parametrize("cue", ["motion", "both"])
def test_an_avalanche_covering_most_of_the_frame_is_found(blob, cue):
    # the static level and noise of a frame that the avalanche covers mostly come from its
    # quiet tiles (_static_median_mad): its own median and MAD are the avalanche's (before
    # 2026-12-24 nothing was found from ~45 % on). Tolerance 3 %: over seeds 0-2 of these
    # five clips the area reads +0.1 to +2.6 % large (at 35 % with the frame's own
    # threshold, inflated ~2.4x by the avalanche's pixels: +1.4 %); the same analytic
    # clips read +6.7 % at 11 % coverage and -1.1 % at 21 % before and after the change.
    # With cue "both" the background maps keep each frame's own level and noise (where
    # the avalanche has always been the background is unknown): the motion maps find it
    da, masks = _frames([blob], ny=100, nx=220, nt=120, noise=3.0)
    res = lateral.measure(da, cue=cue)
    assert res.sizes["avalanche"] == 1
    true_area = masks[0].sum(axis=(1, 2)).max() * MPP**2
    assert float(res["area_max"][0]) == pytest.approx(true_area, rel=0.03)


def test_static_level_of_a_mostly_covered_frame_comes_from_its_quiet_tiles(rng):
    # known answer: unit Gaussian noise about 10 (median 10, MAD 0.674) on a 64 x 64
    # sample grid; a frame keeps its own median and MAD (exactly) until an avalanche's
    # far higher values make its threshold stand > _CONTAMINATED quiet gaps above the
    # quiet level: then the quiet tiles' values, whatever the avalanche's own spread
    noise = 10 + rng.standard_normal((3, 64 * 64))
    grid = (64, 64)
    med, mad, covered = lateral._static_median_mad(noise.copy(), grid, 6.0, 0.5)
    want_med, want_mad = lateral._median_mad_rows(noise)
    np.testing.assert_array_equal(med, want_med)
    np.testing.assert_array_equal(mad, want_mad)
    assert not covered.any()
    covered = noise.reshape(3, 64, 64).copy()
    covered[:, :, :45] = 60 + 15 * rng.standard_normal((3, 64, 45))  # 70 % of the frame
    covered = covered.reshape(3, -1)
    own_med, _ = lateral._median_mad_rows(covered)
    assert (own_med > 20).all()  # the premise: the frame's own median is the avalanche's
    med, mad, flags = lateral._static_median_mad(covered, grid, 6.0, 0.5)
    assert flags.all()
    np.testing.assert_allclose(med, 10.0, atol=0.3)
    np.testing.assert_allclose(mad, 0.674, rtol=0.2)


def _partly_covered(rng, low: float, spread: float) -> np.ndarray:
    """Noise samples (3, 4096) of three frames' maps on a 64 x 64 grid: unit Gaussian
    noise about 10 (median 10, MAD 0.674), its first 26 columns (40 %) covered by an
    avalanche whose map is uniform over ``low .. low + spread``."""
    frame = 10 + rng.standard_normal((3, 64, 64))
    frame[:, :, :26] = low + spread * rng.random((3, 64, 26))
    return frame.reshape(3, -1)


def test_static_level_of_a_partly_covered_frame_leaves_the_avalanche_out(rng):
    # known answer: unit Gaussian noise about 10 (median 10, MAD 0.674) on a 64 x 64
    # sample grid, 40 % of it covered by an avalanche whose map stands 6-36 sigmas above
    # the static level (a body at 1-6 thresholds). Too little for the quiet tiles' test
    # (not `covered`), but its samples inflate the frame's own MAD 3x (2.0: the
    # threshold rises 3x, and a body under 3 thresholds falls under it); without them
    # the static majority's values. Tolerances: median 0.1 sigma, MAD 8 % (~3 standard
    # errors of a MAD of ~2400 samples; measured -1.7..+2.7 % on seed 0)
    samp = _partly_covered(rng, 16.0, 30.0)
    _, own_mad = lateral._median_mad_rows(samp)
    assert (own_mad > 1.5).all()  # the premise: the avalanche inflates the MAD
    med, mad, covered = lateral._static_median_mad(samp, (64, 64), 6.0, 0.5)
    assert not covered.any()
    np.testing.assert_allclose(med, 10.0, atol=0.1)
    np.testing.assert_allclose(mad, 0.674, rtol=0.08)


def test_static_level_of_a_frame_whose_avalanche_stays_under_its_threshold(rng):
    # known answer: unit Gaussian noise about 10 (median 10, MAD 0.674, threshold at 6
    # sigma 16.0) on a 64 x 64 sample grid, 40 % of it covered by an avalanche whose map
    # spreads from the static level to 12 above it (a body reaching down into the noise).
    # Its samples lift the frame's own threshold to ~23.4, above all of them: nothing to
    # leave out at k_sigma, and a body of 1-2 static thresholds fell under it. The upper
    # side of the samples spreads ~4x as far as the lower one (static noise: 1; the
    # motion maps' 1.1-1.3): clipped at 3 sigma the threshold falls to ~17.0 (the
    # avalanche's samples under 3 sigma stay in). Tolerance: the gap above the level
    # within 1.35x the noise's own (measured 1.15-1.19x on seed 0; was 2.2x)
    samp = _partly_covered(rng, 10.0, 12.0)
    g = 6.0 * lateral.MAD_TO_SIGMA
    own_med, own_mad = lateral._median_mad_rows(samp)
    assert (samp.max(axis=1) < own_med + g * own_mad).all()  # the premise
    med, mad, covered = lateral._static_median_mad(samp, (64, 64), 6.0, 0.5)
    assert not covered.any()
    assert (med + g * mad - 10.0 < 1.35 * g * 0.674).all()


def test_maxima_are_not_set_by_one_end_frame():
    # known answer: a plateau of 100 with one frame of 150 at either end. The 9-frame
    # running median is 100 everywhere, so its maximum is 100; repeating the end frame
    # (mode "nearest") made the last window's median 150
    s = np.full((2, 40), 100.0)
    s[0, -1] = 150.0
    s[1, 0] = 150.0
    view = np.ones_like(s, dtype=bool)
    np.testing.assert_array_equal(lateral._maxima(s, view)[0], [100.0, 100.0])
    # a real peak of 5 frames (a majority of the window) does set it
    s[0, 10:15] = 130.0
    assert lateral._maxima(s, view)[0][0] == 130.0


def test_output_units_and_names():
    da, _ = _frames(((15, 8, 40, 1.0, 30.0, 0),), ny=80, nx=130, nt=30)
    res = lateral.measure(da, h_s=1.2e-3)
    for name in ("area", "length", "width", "centroid_x", "centroid_y", "area_max",
                 "length_max", "width_max", "t_start", "t_end", "A_max", "in_view"):
        assert "units" in res[name].attrs and "long_name" in res[name].attrs, name
    assert res["area"].dims == ("avalanche", "t")
    assert res["avalanche_id"].attrs["units"] == "1"
    assert res["t"].attrs["units"] == "s"
    np.testing.assert_allclose(res.A_max.values, res.area_max.values / 1.2e-3**2)


def test_no_avalanche_gives_empty_table(backend):
    da, _ = _frames((), nt=40, ny=70, nx=110, noise=3.0, seed=3)
    if backend == "dask":
        da = da.chunk(t=16)
    res = lateral.measure(da, h_s=1e-3)
    assert res.sizes["avalanche"] == 0
    assert res["area_max"].shape == (0,)
    assert res["A_max"].shape == (0,)


def test_flicker_does_not_create_avalanches():
    # a global brightness change of +-10 counts frame to frame is not an avalanche
    da, _ = _frames((), nt=40, ny=70, nx=110, seed=4)
    flick = 10 * np.sin(np.arange(40))[:, None, None]
    da = da.copy(data=np.clip(da.values + flick, 0, 255).astype(np.uint8))
    assert lateral.measure(da).sizes["avalanche"] == 0


def test_uint16_and_float_frames_agree():
    da, masks = _frames(((30, 14, 40, 1.0, 60.0, 0),), ny=80, nx=180, nt=40, dtype=np.uint16)
    a16 = lateral.measure(da, bin_px=1).area_max.values
    af = lateral.measure(da.astype(np.float32), bin_px=1).area_max.values
    want = _truth(masks[0])["area"].max()
    np.testing.assert_allclose(a16, want, rtol=0.03)  # 2 % + the running-median maximum's noise
    np.testing.assert_allclose(af, a16, rtol=1e-6)  # the dtype does not matter


def test_uint8_integer_maps_equal_the_float_maps():
    # 8-bit frames are analysed in integer arithmetic (box sums in uint16 half units, the
    # medians of integers ending in .5); the same frames as float32 take the float path.
    # Both are exact sums of the same integers, so the result must be identical
    da, _ = _frames(_TWO, nt=60, ny=100, nx=260, seed=2)
    a8 = lateral.measure(da, bin_px=1)
    af = lateral.measure(da.astype(np.float32), bin_px=1)
    assert a8.sizes["avalanche"] == 2
    xr.testing.assert_identical(a8, af)


def test_threads_and_chunks_do_not_change_the_result(monkeypatch):
    # blocks analysed two at a time, and dask chunks (13 frames) that cut through the
    # blocks (32) and their context frames, against one thread on in-memory frames: the
    # tracker must see the same footprints in the same order
    da, _ = _frames(_TWO, nt=80, ny=100, nx=260, seed=4)
    ref = lateral.measure(da, bin_px=1)
    monkeypatch.setattr(lateral, "_WORKERS", 1)
    one = lateral.measure(da.chunk(t=13), bin_px=1)
    assert ref.sizes["avalanche"] == 2
    xr.testing.assert_identical(ref, one)


@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_median_of_three_known_answer(rng, n):
    # each frame's median with its neighbours' maps (the block's first and last frames:
    # their own map, the median of it twice and its neighbour's), against np.median of
    # the three stacked maps: exact (a median of three is one of them); the pads 0
    period, pad, n_x = 12, 3, 9
    level = np.zeros((n * period + pad, n_x), np.float32)
    tiles = level[: n * period].reshape(n, period, n_x)[:, pad:]
    tiles[...] = rng.standard_normal(tiles.shape)
    got = lateral._median_of_three(level, n, period, lateral._Scratch())
    k = np.arange(n)
    own = np.where((k == 0) | (k == n - 1))[0]
    want = np.median(np.stack([tiles[np.maximum(k - 1, 0)], tiles, tiles[np.minimum(k + 1, n - 1)]]),
                     axis=0)
    want[own] = tiles[own]
    got_tiles = got[: n * period].reshape(n, period, n_x)
    np.testing.assert_array_equal(got_tiles[:, pad:], want)
    assert not got_tiles[:, :pad].any() and not got[n * period :].any()


@pytest.mark.parametrize("shape", [(1, 7), (34, 4096), (3, 1), (0, 5)])
def test_row_counts_known_answer(rng, shape):
    # True values per row, exactly as np.count_nonzero(axis=1), also of a strided view
    flags = rng.random(shape) < 0.3
    np.testing.assert_array_equal(lateral._row_counts(flags), np.count_nonzero(flags, axis=1))
    wide = rng.random((shape[0], 2 * shape[1])) < 0.6
    np.testing.assert_array_equal(lateral._row_counts(wide[:, ::2]),
                                  np.count_nonzero(wide[:, ::2], axis=1))


def test_difference_medians_of_integers_are_exact(rng):
    # rows whose middle differences are 0 (counted) and rows with a flicker offset
    # (sorted), against np.median of the differences formed in int
    u = rng.integers(90, 110, (40, 501)).astype(np.uint8)
    v = u.copy()
    noisy = rng.integers(-2, 3, u.shape)
    v = np.clip(v.astype(int) + noisy, 0, 255).astype(np.uint8)
    v[::3] += 7  # a brightness step: the median of those rows is -7 or so
    want = np.median(u.astype(int) - v.astype(int), axis=1)
    np.testing.assert_array_equal(lateral._difference_medians(u, v), want)


def test_noise_medians_are_exact_on_ties(rng):
    # difference maps of clean footage are mostly 0 (numpy's introselect slows ~20x on
    # such ties); the keyed partition must still give numpy's median exactly, for even
    # and odd counts, integers and floats
    a = (rng.integers(1, 50, (6, 4096)) * (rng.random((6, 4096)) < 0.1)).astype(np.uint16)
    for x in (a, a[:, :4095], a.astype(np.int32) - 7, a.astype(np.float32) - 2.5,
              a[:, :64].astype(np.int32), a.astype(np.float64) / 3):
        np.testing.assert_array_equal(lateral._median_rows(x), np.median(x, axis=1))


def test_noise_statistics_from_sorted_rows_are_exact(rng):
    # the clipping's MAD is picked from the sorted rows by a search
    # (lateral._deviation_ranks), not by sorting the deviations: the very values of the
    # sort (exact equality: they are the same float64 differences), on integer rows with
    # many ties and on float rows, any kept count and rank; and the integer samples'
    # median and MAD from the sorted rows (lateral._sorted_median_mad) are
    # _median_mad_rows's, to the bit; the rows' counts under a value (lateral._sorted_count)
    # are numpy's searchsorted
    for trial in range(40):
        n, k = int(rng.integers(1, 6)), int(rng.integers(1, 700))
        x = rng.normal(20, 6, (n, k))
        x[:, : k // 3] += 40 * (trial % 2)  # an avalanche's samples above the static ones
        x = np.rint(x).clip(0).astype(np.uint16) if trial % 3 else x.astype(np.float32)
        s = np.sort(x, axis=1).astype(np.float64)
        kept = rng.integers(1, k + 1, n)
        med = 0.5 * (s[np.arange(n), (kept - 1) // 2] + s[np.arange(n), kept // 2])
        dev = np.abs(s - med[:, None])
        dev[np.arange(k)[None, :] >= kept[:, None]] = np.inf
        dev.sort(axis=1)
        ranks = (rng.integers(0, kept), (kept - 1) // 2, kept - 1)
        got = lateral._deviation_ranks(s, med, kept, ranks)
        for t, g in zip(ranks, got):
            np.testing.assert_array_equal(g, dev[np.arange(n), t])
        v = med + rng.normal(0, 3, n).round()  # (on values and between them)
        for right in (False, True):
            want = [np.searchsorted(r, q, "right" if right else "left") for r, q in zip(s, v)]
            np.testing.assert_array_equal(lateral._sorted_count(s, v, right=right), want)
        if x.dtype.kind == "u":
            for a, b in zip(lateral._sorted_median_mad(np.sort(x, axis=1)),
                            lateral._median_mad_rows(x)):
                np.testing.assert_array_equal(a, b)


def test_noise_statistics_in_the_rows_own_dtype_are_exact(rng):
    # the sorted rows are searched in their own dtype (no float64 copy) and integer rows'
    # counts come from one search of their keys (lateral._row_keys): the same values as
    # numpy's searchsorted and as the float64 rows' searches, to the bit, for thresholds
    # on values, between them, outside the rows' range, infinite and NaN (no sample is
    # under NaN), and for uint8 / uint16 / int32 / uint32 rows. Exact: any difference fails
    for trial in range(60):
        n, k = int(rng.integers(1, 40)), int(rng.integers(1, 700))
        dtype = (np.uint8, np.uint16, np.int32, np.uint32)[trial % 4]
        top = {np.uint8: 255, np.uint16: 40000, np.int32: 10**6, np.uint32: 4 * 10**9}[dtype]
        base = 0 if dtype is not np.uint32 else top - 10**5  # large values, small range
        x = (base + rng.integers(0, min(top - base, 60 + 300 * (trial % 3)), (n, k))
             * (rng.random((n, k)) < 0.7)).astype(dtype)
        s = np.sort(x, axis=1)
        keys = lateral._row_keys(s)
        assert keys is not None and np.all(np.diff(keys.flat.astype(np.int64)) >= 0)
        v = np.concatenate([s[:, 0] - 1.0, s[:, -1] + 1.0]).reshape(2, n)
        v = np.vstack([v, rng.choice(s.ravel(), (2, n)).astype(float)
                       + [[0.0], [0.5]]]).astype(np.float64)
        v[rng.integers(0, 4), rng.integers(0, n)] = rng.choice([np.inf, -np.inf, np.nan])
        for vv in v:
            for right in (False, True):
                want = [0 if np.isnan(q) else np.searchsorted(r, q, "right" if right else "left")
                        for r, q in zip(s.astype(np.float64), vv)]
                for kk in (keys, None):
                    got = lateral._sorted_count(s, vv, right=right, keys=kk)
                    np.testing.assert_array_equal(got, want)
        kept = rng.integers(1, k + 1, n)
        f = s.astype(np.float64)
        med = 0.5 * (f[np.arange(n), (kept - 1) // 2] + f[np.arange(n), kept // 2])
        ranks = ((kept - 1) // 2, kept // 2)
        want = lateral._deviation_ranks(f, med, kept, ranks)
        for kk in (keys, None):
            for a, b in zip(lateral._deviation_ranks(s, med, kept, ranks, keys=kk), want):
                np.testing.assert_array_equal(a, b)
        if dtype in (np.uint8, np.uint16):
            for a, b in zip(lateral._sorted_median_mad(s, keys=keys), lateral._median_mad_rows(x)):
                np.testing.assert_array_equal(a, b)
        floor = np.full(n, 0.5)
        for a, b in zip(lateral._clipped_median_mad(s, med, 0.5 + 0 * med, 3.0, floor, keys=keys),
                        lateral._clipped_median_mad(f, med, 0.5 + 0 * med, 3.0, floor)):
            np.testing.assert_array_equal(a, b)
    assert lateral._row_keys(np.zeros((2, 3), np.float32)) is None
    assert lateral._row_keys(np.zeros((2, 3), np.int64)) is None


def _every_round_match(u, v, rounds=None):
    """lateral._brightness_match as it was before 2026-12-24: every row through all
    `rounds` (default _MATCH_ROUNDS) rounds, its own median and MAD per pair (the
    residuals' median, MAD and cut in float32, as now)."""
    u, v = lateral._match_samples(u), lateral._match_samples(v)
    (mu, su), (mv, sv) = lateral._median_mad_rows(u), lateral._median_mad_rows(v)
    gain = np.where((su > 0) & (sv > 0), su / np.where(sv > 0, sv, 1.0), 1.0)
    off = mu - gain * mv
    for _ in range(lateral._MATCH_ROUNDS if rounds is None else rounds):
        res = (u - gain[:, None] * v - off[:, None]).astype(np.float32)
        rm, mad = lateral._median_mad_rows(res)
        keep = (np.abs(res - rm.astype(np.float32)[:, None])
                <= (3.0 * np.maximum(1.4826 * mad, 0.5)).astype(np.float32)[:, None])
        n = np.maximum(keep.sum(axis=1), 1)
        mean_u, mean_v = (u * keep).sum(axis=1) / n, (v * keep).sum(axis=1) / n
        var_u = (((u - mean_u[:, None]) ** 2) * keep).sum(axis=1)
        var_v = (((v - mean_v[:, None]) ** 2) * keep).sum(axis=1)
        gain = np.where((var_u > 0) & (var_v > 0),
                        np.sqrt(var_u / np.where(var_v > 0, var_v, 1.0)), 1.0)
        off = mean_u - gain * mean_v
    return gain, off


def test_brightness_match_with_each_frames_statistics(rng):
    # the long lag takes each frame's median and MAD once per video
    # (lateral._Detector._match_stats) and stops fitting rows whose kept samples no longer
    # change: the same fits, to the bit, as fitting each pair from scratch; and the
    # per-video statistics are those of the frames' own samples
    u, v = _lamp_samples(rng, 6)
    u[:, :1500] += 80  # a bright avalanche over a third of the samples: more rounds needed
    stats = tuple(lateral._median_mad_rows(lateral._match_samples(x)) for x in (u, v))
    want = _every_round_match(u, v)
    # the premise: some rows still move in the last round, others stopped before it
    last = _every_round_match(u, v, lateral._MATCH_ROUNDS - 1)[0] != want[0]
    assert last.any() and not last.all()
    for got in (lateral._brightness_match(u, v, stats=stats), lateral._brightness_match(u, v)):
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
    det = lateral._Detector(bin=1, smooth=5, k_sigma=6.0, lag=2, n_int=1, min_area=1,
                            long=(4,), n_frames=50)
    frames = np.array([12, 10, 12, 11])
    med, mad = det._match_stats(v, 10, frames)  # v's rows are the video's frames 10..15
    want = lateral._median_mad_rows(lateral._match_samples(v[frames - 10]))
    np.testing.assert_array_equal(med, want[0])
    np.testing.assert_array_equal(mad, want[1])


def test_cue_both_also_finds_the_avalanche():
    da, masks = _frames(((30, 14, 40, 1.0, 60.0, 0),), ny=80, nx=180, nt=40)
    both = lateral.measure(da, cue="both", bin_px=1)
    motion = lateral.measure(da, bin_px=1)
    assert both.sizes["avalanche"] == motion.sizes["avalanche"] == 1
    # the background difference adds texture that differs from the static background
    # (here also where the avalanche was at frame 0, which no frame shows static): more,
    # never less, than the moving region
    assert float(both.area_max[0]) >= float(motion.area_max[0])
    want = _truth(masks[0])["area"].max()
    assert want <= float(both.area_max[0]) <= 1.3 * want


def test_uncalibrated_frames_raise():
    da, _ = _frames((), nt=5, ny=20, nx=30)
    raw = da.drop_vars(["x", "y"])
    with pytest.raises(MeasurementError, match="no 'y' coordinate; calibrate"):
        lateral.measure(raw)
    with pytest.raises(MeasurementError, match=r"dims \('t', 'y', 'x'\)"):
        lateral.measure(da.transpose("y", "x", "t"))
    bad = da.assign_coords(x=np.arange(30) * 2e-3)
    with pytest.raises(MeasurementError, match="same spacing"):
        lateral.measure(bad)


def test_bad_options_raise():
    da, _ = _frames((), nt=5, ny=20, nx=30)
    with pytest.raises(MeasurementError, match="h_s = -1"):
        lateral.measure(da, h_s=-1)
    with pytest.raises(MeasurementError, match="k_sigma = 0"):
        lateral.measure(da, k_sigma=0)
    with pytest.raises(MeasurementError, match="block = 0"):
        lateral.measure(da, block=0)
    with pytest.raises(MeasurementError, match="cue = 'colour'"):
        lateral.measure(da, cue="colour")
    with pytest.raises(MeasurementError, match="bin_px = 0"):
        lateral.measure(da, bin_px=0)
    with pytest.raises(MeasurementError, match="n_integrate = -1"):
        lateral.measure(da, n_integrate=-1)


def test_robust_threshold_ignores_a_minority_of_signal(rng):
    noise = rng.normal(0, 1, 100_000)
    signal = np.concatenate([noise, np.full(30_000, 50.0)])
    # 1.4826 MAD of a Gaussian is its sigma (to ~1 % with 1e5 samples)
    assert abs(lateral.robust_threshold(noise, 6.0) - 6.0) < 0.2
    # 23 % of the values at 50 sigma move the median and MAD a little (to ~9 sigma here),
    # a mean + 6 std threshold would move to ~ 20 sigma
    assert lateral.robust_threshold(signal, 6.0) < 10.0
    assert signal.mean() + 6 * signal.std() > 20.0


def test_texture_scale_follows_grain_size(rng):
    small = lateral.texture_scale(_texture(rng, (128, 160), sigma=1.0))
    large = lateral.texture_scale(_texture(rng, (128, 160), sigma=3.0))
    assert 3 <= small < large <= 15


# ---------------------------------------------------------------------------- synthetic
synthetic = pytest.importorskip("synthetic")


@pytest.fixture(scope="module")
def sand_cases():
    """The sand preset (one avalanche, and two side by side), clean camera, top view only."""
    return {n: synthetic.make_case("sand", seed=3, n_avalanches=n, laser=False) for n in (1, 2)}


def _nearest(res: xr.Dataset, y_c: float) -> int:
    return int(np.nanargmin(np.abs(np.nanmean(res.centroid_y.values, axis=1) - y_c)))


def _moving_errors(res: xr.Dataset, case) -> dict[str, float]:
    """Relative errors of area_max, length_max, width_max against the generator's MOVING
    region (where u_s > 0: what differencing sees; its ``area_max`` is an h-footprint)."""
    av = case.truth["avalanches"][0]
    return {k: float(res[f"{k}_max"][0]) / av[f"{k}_moving_max"] - 1
            for k in ("area", "length", "width")}


def test_synthetic_sand_sizes_against_truth(sand_cases):
    case = sand_cases[1]
    frames = case.calibration.apply(case.frames)
    res = lateral.measure(frames, h_s=case.truth["h_s"])
    assert res.sizes["avalanche"] == 1
    mpp = frames.attrs["m_per_px"]
    err = _moving_errors(res, case)
    av = case.truth["avalanches"][0]
    # width: the issue's 2 % (and a pixel)
    assert abs(err["width"]) * av["width_moving_max"] <= max(0.02 * av["width_moving_max"], mpp)
    # area and length: the slow tail (u_s -> 0 as a raised cosine over ~110 px; the last
    # ~15 px move < 0.03 px/frame, < 0.25 px over the lag) is under the noise-set
    # threshold, so both come out short (seed 3: -7.1 %, -5.1 %; with lag_factors=(4,)
    # -5.6 %, -2.3 %: the tail's end creeps at a few thousandths of a px/frame); bounded
    # here so that a regression fails; the issue's 2 % is the xfail below
    assert -0.09 <= err["area"] <= 0.02 and -0.06 <= err["length"] <= 0.02, err
    np.testing.assert_allclose(float(res.A_max[0]), float(res.area_max[0]) / case.truth["h_s"] ** 2)
    # the series in view (away from the video's ends): against the moving area per frame,
    # the same tail loss (seed 3: mean 8.7 %, max 12 %)
    area = res.area[0].values
    want = case.truth_ds["area_moving"].values[0]
    ok = res.in_view[0].values & (want > 0)
    ok[:9] = ok[-9:] = False
    assert ok.sum() > 200
    rel = area[ok] / want[ok] - 1
    assert np.mean(np.abs(rel)) <= 0.10 and np.max(np.abs(rel)) <= 0.14


@pytest.mark.xfail(strict=True, reason="slow tail (u_s < ~0.03 px/frame) under the "
                   "threshold: area -7 %, length -5 % against the moving region (with "
                   "lag_factors=(4,): -5.6 %, -2.3 %)")
def test_synthetic_sand_area_and_length_within_two_percent(sand_cases):
    case = sand_cases[1]
    res = lateral.measure(case.calibration.apply(case.frames))
    err = _moving_errors(res, case)
    assert abs(err["area"]) <= 0.02 and abs(err["length"]) <= 0.02, err


def test_synthetic_two_avalanches_kept_apart(sand_cases):
    case = sand_cases[2]
    frames = case.calibration.apply(case.frames)
    res = lateral.measure(frames)
    assert res.sizes["avalanche"] == 2
    found = set()
    for av in case.truth["avalanches"]:
        a = _nearest(res, av["centreline_y"])
        found.add(a)
        # the centreline to a pixel: what the space-time stage builds on
        cy = np.nanmedian(res.centroid_y[a].values)
        assert abs(cy - av["centreline_y"]) <= frames.attrs["m_per_px"]
        assert float(res.t_start[a]) <= av["t_start"] + 2e-3
        # the moving region, less its slow tail (see test_synthetic_sand_sizes_against_truth)
        assert abs(float(res.area_max[a]) / av["area_moving_max"] - 1) <= 0.12
    assert found == {0, 1}


def test_synthetic_no_avalanche_is_an_empty_table():
    case = synthetic.make_case("beads", seed=4, no_avalanche=True, laser=False, n_frames=80,
                               noise="realistic")
    res = lateral.measure(case.calibration.apply(case.frames), h_s=1.8e-3)
    assert res.sizes["avalanche"] == 0
    assert res["A_max"].shape == (0,)


def test_lateral_figure():
    from matplotlib.figure import Figure

    from granimg.plots import lateral_figure

    da, _ = _frames(_TWO, nt=40, ny=100, nx=260)
    fig = lateral_figure(lateral.measure(da, h_s=1e-3))
    assert isinstance(fig, Figure)
    axes = fig.get_axes()
    assert [a.get_ylabel() for a in axes] == ["area [cm$^2$]", "length, down-slope [cm]",
                                              "width, across [cm]"]
    assert len(axes[0].get_legend().get_texts()) == 2  # one entry per avalanche
    empty = lateral.measure(_frames((), nt=20)[0])
    assert isinstance(lateral_figure(empty), Figure)
    with pytest.raises(MeasurementError, match="lateral_figure: result has no area"):
        lateral_figure(xr.Dataset())


@pytest.mark.parametrize("seed", [2, 3])
def test_generator_avalanche_entering_the_view_is_one_track(seed):
    # a sand avalanche of the generator enters across the up-slope edge at frame ~14: one
    # track (the renderer used to leave its body bare while it entered, and the stage
    # split it into 5), starting when min_area_px of its moving region is in view, to
    # within the three-frame difference's lag (8 frames: motion is seen up to a lag early
    # or late at the edge; measured 5 and 6 frames)
    case = synthetic.make_case("sand", seed=seed, n_frames=200, enter=True, laser=False)
    frames = case.calibration.apply(case.frames)
    res = lateral.measure(frames)
    assert res.sizes["avalanche"] == 1
    mpp, fps = case.truth["camera"]["m_per_px"], case.truth["camera"]["fps"]
    area = case.truth_ds["area_moving"].values[0]
    first = int(np.argmax(area >= res.attrs["min_area_px"] * mpp**2))
    assert first > 0
    assert abs(float(res.t_start[0]) * fps - first) <= res.attrs["lag"]
    assert float(res.t_end[0]) == pytest.approx(float(frames.t[-1]))


@pytest.mark.xfail(strict=True, reason=(
    "issue #6, open: on gradual edges (the sand's tail, the slow beads' margins) the edge "
    "follows the noise-set threshold; realistic vs clean, same scene: area -8.5 % (sand), "
    "-11.7 % (beads). The long lag (lag_factors=(4,), not the default: see "
    "test_camera_noise_with_the_long_lag) passes. See the notes in the test."))
@pytest.mark.parametrize("preset", ["sand", "beads"])
def test_camera_noise_does_not_change_the_size(preset):
    # The same scene (seed 101) at clean and realistic camera noise should measure the same
    # (2 % area and width, 3 % length). With the short lag alone (2026-12-24, seeds 0, 1,
    # 100, 101): realistic vs clean area -6.4..-8.5 % (sand), -8.2..-11.7 % (beads);
    # lengths -5.5..-8.9 %: on a gradual edge (a speed ramp) the core starts further in
    # when the threshold is higher. The long lag's map (lag_factors=(4,), see the next
    # test) stands the slow parts higher above the noise. Earlier, a hysteresis growth to 2 sigma
    # brought these to -0.8..-2.4 % but moved sharp edges out on the independent renderer
    # (area median 0.97 -> 1.32 %) and cost 1.7x the CPU
    import synthetic

    res = {}
    for noise in ("clean", "realistic"):
        case = synthetic.make_case(preset, seed=101, noise=noise, laser=False)
        res[noise] = lateral.measure(case.calibration.apply(case.frames))
        assert res[noise].sizes["avalanche"] == 1
    for var, tol in (("area", 0.02), ("length", 0.03), ("width", 0.02)):
        clean, noisy = (float(res[k][f"{var}_max"][0]) for k in ("clean", "realistic"))
        assert abs(noisy / clean - 1) <= tol, (var, noisy / clean - 1)


@pytest.mark.parametrize("preset", ["sand", "beads"])
def test_camera_noise_with_the_long_lag(preset):
    # the previous test's scene and tolerances (2 % area and width, 3 % length) with the
    # long lag's map (lag_factors=(4,)). Measured (2026-12-24, realistic vs clean, seeds 0,
    # 1, 100, 101, the partners brought to each frame's brightness): area +0.6..+2.5 %
    # (sand), +1.5..+2.2 % (beads), lengths +0.3..+2.6 %, widths -0.0..+1.9 % (seed 101:
    # sand +0.6 / +0.8 / +1.7 %, beads +1.5 / +1.7 / +1.9 %); with the short lag alone
    # -6.4..-8.5 % and -8.2..-11.7 % area
    import synthetic

    res = {}
    for noise in ("clean", "realistic"):
        case = synthetic.make_case(preset, seed=101, noise=noise, laser=False)
        res[noise] = lateral.measure(case.calibration.apply(case.frames), lag_factors=(4,))
        assert res[noise].sizes["avalanche"] == 1
    for var, tol in (("area", 0.02), ("length", 0.03), ("width", 0.02)):
        clean, noisy = (float(res[k][f"{var}_max"][0]) for k in ("clean", "realistic"))
        assert abs(noisy / clean - 1) <= tol, (var, noisy / clean - 1)


@pytest.mark.parametrize("seed", [1, 2])
def test_issue_fast_front_is_not_lengthened_by_the_temporal_mean(seed):
    # known answer: a 121 px long ellipse at 6 px/frame (smooth_px 3, bin 1). The
    # detection map is the mean of frames t-1..t+1, which holds the front 6 px further on
    # and the tail 6 px further back; its core was forced into the footprint, so every
    # frame read +7.5..+10.9 px long (median over the frames in view, seeds 0-3; length_max
    # +10.0..+11.6 px, area +5.8..+8.1 %). The forced core is now also where the median
    # of the three frames' own maps stands above its noise (lateral._SURE_NOISE): median
    # 0.0..+0.7 px, length_max +0.3..+1.0 px, area +1.0..+1.8 % (seeds 0-3). Tolerances:
    # 0.5 px per frame (the sub-pixel edge), the issue's 1 px at the maximum, 3 % area (the
    # texture's ragged half-contrast edge: -1.5 % without any forced core)
    da, masks = _frames([(60, 25, 48, 6.0, -65, 0)], ny=96, nx=300, nt=70, seed=seed)
    truth = _truth(masks[0])
    res = lateral.measure(da, smooth_px=3, bin_px=1)
    assert res.sizes["avalanche"] == 1
    view = res.in_view[0].values.copy()
    view[:2] = view[-2:] = False  # the one-sided ends
    assert view.sum() >= 25
    per_frame = (res.length[0].values[view] - truth["length"][view]) / MPP
    assert abs(np.median(per_frame)) <= 0.5, np.median(per_frame)
    assert abs(float(res.length_max[0]) - truth["length"].max()) <= 1 * MPP
    area = res.area[0].values[view] / truth["area"][view] - 1
    assert abs(np.median(area)) <= 0.03, np.median(area)


def _fading_body(fragments):
    """Component rows (lateral._components' (k, 8) tables) of a 100 x 50 px body moving
    +2 px/frame down-slope for 40 frames; in the frames of `fragments` {frame: [(x0, x1)
    in the body's own coordinates, ...]} only those parts of it are seen."""
    tables = []
    for i in range(40):
        x = 2.0 * i
        parts = fragments.get(i, [(0.0, 100.0)])
        rows = [[(b - a) * 50.0, x + a, x + b, 10.0, 60.0, x + 0.5 * (a + b), 35.0, 9.0]
                for a, b in parts]
        tables.append(np.array(rows))
    return tables


def test_tracks_streamed_block_by_block_are_those_of_the_final_floor():
    # lateral._tracks tracks each block as it comes in, at the floor of the bodies' level
    # so far, and again at the final floor when that keeps or drops another footprint:
    # the tracks must be those of tracking every frame at the final floor, whatever the
    # floors along the way. Two bodies, one faint (peak 2) and one bright (peak 9), and
    # noise pieces (peak 1) in some frames; blocks of 8 frames. Exact
    bright = _fading_body({15: [(70.0, 100.0)], 16: [(0.0, 60.0), (75.0, 100.0)]})
    faint = _fading_body({})
    tables = []
    for i, (a, b) in enumerate(zip(bright, faint)):
        b = b.copy()
        b[:, [3, 4, 6]] += 80.0
        b[:, 7] = 2.0
        rows = [a, b] if i % 5 else [a]
        if i % 7 == 3:
            rows.append(np.array([[20.0, 300.0, 305.0, 200.0, 204.0, 302.0, 202.0, 1.0]]))
        tables.append(np.vstack(rows))
    tables[20:24] = [np.zeros((0, 8))] * 4

    def plain(final):
        tracker = lateral._Tracker(max_gap=5)
        for i, comps in enumerate(tables):
            tracker.update(i, comps[comps[:, 7] >= final])
        return tracker.finish(min_frames=1)

    blocks = [tables[k : k + 8] for k in range(0, len(tables), 8)]
    for floors in ([0.0] * 6, [np.inf, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.5, 1.5, 3.0, 1.5, 1.5],
                   [9.5, 9.5, 2.0, 2.0, 2.0, 0.0], [1.5] * 6, [0.0, 0.0, 0.0, 0.0, 0.0, 9.5]):
        got = lateral._tracks(iter(blocks), iter(floors).__next__, max_gap=5).finish(min_frames=1)
        want = plain(floors[-1])
        assert [t.id for t in got] == [t.id for t in want], floors
        for g, w in zip(got, want):
            assert list(g.rows) == list(w.rows)
            assert all(np.array_equal(g.rows[k], w.rows[k]) for k in g.rows)
    assert len(plain(0.0)) == 8 and len(plain(1.5)) == 2 and len(plain(9.5)) == 0


def test_a_fading_body_stays_one_track():
    # sweep case 329 (beads, flicker 0.1, read noise 0.04: bodies at 2.2 thresholds): in
    # the frames where the light dims the body falls under the threshold and only pieces
    # of it are seen (a 27 px piece at its front, then a rear piece beside a front one).
    # The tracker moved its prediction with the pieces' centroid (a jump of ~+80 px in a
    # frame) and kept only the last piece's box, so the rear piece of the next frame, and
    # the body's return, opened a new track: four tracks for one avalanche. The predicted
    # box is now the union of the track's last max_gap + 1 frames' boxes, moved by the
    # median of its centroid's steps: one track, in every frame. Known answer, exact
    tables = _fading_body({15: [(70.0, 100.0)], 16: [(0.0, 60.0), (75.0, 100.0)],
                           30: [(85.0, 100.0)], 31: [(80.0, 100.0)], 32: [(0.0, 40.0)]})
    tracker = lateral._Tracker(max_gap=5)
    for i, comps in enumerate(tables):
        tracker.update(i, comps)
    tracks = tracker.finish(min_frames=9)
    assert len(tracks) == 1
    assert sorted(tracks[0].rows) == list(range(40))


def test_two_bodies_side_by_side_stay_two_tracks():
    # the union of a track's recent boxes must not take a neighbour: two bodies 30 px
    # apart across the slope, both moving +2 px/frame, one fading in frames 15-16
    tables = []
    for i, (a, b) in enumerate(zip(_fading_body({15: [(70.0, 100.0)], 16: [(0.0, 40.0)]}),
                                   _fading_body({}))):
        b = b.copy()
        b[:, [3, 4, 6]] += 80.0  # 30 px beyond the first's far side
        tables.append(np.vstack([a, b]))
    tracker = lateral._Tracker(max_gap=5)
    for i, comps in enumerate(tables):
        tracker.update(i, comps)
    tracks = tracker.finish(min_frames=9)
    assert len(tracks) == 2
    assert [sorted(t.rows) for t in tracks] == [list(range(40))] * 2
    assert all(np.all([t.rows[k][3] == t.rows[0][3] for k in t.rows]) for t in tracks)


def test_issue_fading_body_of_sweep_case_is_one_track():
    # sweep case 329 itself (see test_a_fading_body_stays_one_track): 4 tracks before,
    # now 1; its sizes were within 3 % in its largest track and still are (tolerance 5 %:
    # the sweep's beads scatter, p90 of |area| ~5 %)
    frames, truth = sweep_clip(329)
    res = lateral.measure(frames)
    assert res.sizes["avalanche"] == 1
    for k in ("area_max", "length_max", "width_max"):
        assert abs(float(res[k][0]) / truth[k] - 1) <= 0.05, (k, float(res[k][0]) / truth[k] - 1)


def _defocused_speckle(blur_px: float, *, seed: int = 0, grain_px: float = 2.0):
    """Known answer for defocus: the independent renderer's speckle texture
    (``altgen.speckle_texture``, mean 80 counts, static) with an ellipse (a = 80, b = 45 px)
    inside which a texture of its own translates at 1.5 px/frame, the frames blurred by a
    Gaussian of sd `blur_px` [px] (defocus) and then given 2 counts of sensor noise; uint8.
    Returns the frames and the true footprints (t, y, x)."""
    import altgen

    ny, nx, nt, a, b, v, pad = 120, 320, 60, 80, 45, 1.5, 200
    rng = np.random.default_rng(seed)
    bg = 80 * altgen.speckle_texture((ny, nx), grain_px=grain_px, rng=rng)
    tex = 80 * altgen.speckle_texture((ny, nx + pad), grain_px=grain_px, rng=rng)
    yy, xx = np.mgrid[0:ny, 0:nx]
    out = np.empty((nt, ny, nx))
    masks = np.zeros((nt, ny, nx), bool)
    for k in range(nt):
        m = ((xx - 70 - v * k) / a) ** 2 + ((yy - ny / 2) / b) ** 2 <= 1
        shift = round(v * k)
        f = bg.astype(np.float64)
        f[m] = tex[:, pad - shift : pad - shift + nx][m]
        if blur_px > 0:
            f = ndimage.gaussian_filter(f, blur_px)
        out[k] = f + 2.0 * rng.standard_normal((ny, nx))
        masks[k] = m
    da = _calibrated(np.clip(np.rint(out), 0, 255).astype(np.uint8))
    return da, masks


_DEFOCUS_OUT = ("issue #6, open: defocus moves the footprint's edge out. This scene on "
                "c396c84, seeds 0-5: area_max +0.4..+0.7 % sharp, +2.5..+3.3 % at 1 px, "
                "+2.6..+3.5 % at 1.5 px (the sweep's sand at 1.5 px: +2.8 % median). See the "
                "notes in the test")


@pytest.mark.parametrize("blur_px", [
    0.0,
    pytest.param(1.0, marks=pytest.mark.xfail(strict=True, reason=_DEFOCUS_OUT)),
    pytest.param(1.5, marks=pytest.mark.xfail(strict=True, reason=_DEFOCUS_OUT)),
])
def test_issue_defocus_does_not_enlarge_the_footprint(blur_px):
    # Known answer: a texture translating inside a known ellipse, the frames blurred before
    # the noise (_defocused_speckle); area_max within the issue's 2 % of the true largest
    # area (the ellipse's pixel count, which varies by 1.6 % from frame to frame with its
    # sub-pixel position), as the sweep scores it. Measured on c396c84
    # (seed 0): +0.57 % sharp (smooth_px 3), +2.76 % at 1 px (smooth_px 5), +2.65 % at 1.5
    # px (7). At a fixed scale the blur alone adds +1.2..+1.5 % (smooth_px 3 / 5 / 7: sharp
    # +0.5 / +1.5 / +0.7 %, 1.5 px +1.7 / +3.0 / +2.0 %, seeds 0-7), and texture_scale
    # reads the blurred texture as coarser (3 -> 5-7 px). Why (the edge test's statistic,
    # lv / half the local core mean, averaged by distance to the true edge, seeds 0-3): the
    # blur acts on the frames before the |difference|, so the box average is no longer
    # linear in the moving fraction near the edge. That mean crosses 1 at +0.15 px sharp
    # and +1.05 px at 1.5 px of blur (smooth_px 3, bin 1); +0.4 and +0.95 px at smooth_px 7
    # (bin 2: the binning is itself such a blur). The footprint follows it by less (its
    # fraction of pixels in, summed across the edge, +0.13 -> +0.40 px at 3, +0.29 -> +0.53
    # px at 7): its holes and inward jitter grow too.
    frames, masks = _defocused_speckle(blur_px)
    res = lateral.measure(frames)
    assert res.sizes["avalanche"] == 1
    truth = masks.sum((1, 2))[2:-2].max() * MPP**2
    err = float(res.area_max[0]) / truth - 1
    assert abs(err) <= 0.02, err


_CROSS_CORE = ("issue #6, open: at a 3-px window the footprint's core is eroded by OpenCV's "
               "3 x 3 MORPH_ELLIPSE, a cross that reaches 0.71 px along the diagonals, so on "
               "diagonal edges the core (forced into the footprint) comes within the edge "
               "ramp: +1.08..+1.63 % here. A disc fixes it (branch binabs-disc: -0.35..+0.45 "
               "%) but takes 0.35 points more off the sweep's already small sharp bead areas "
               "(within 2 %: 99 -> 86 of 124), whose own under-read it then no longer offsets. "
               "The disc for the edge's core only, the body's level as before (branch "
               "edge-split): +0.08..+0.47 % here (seeds 0-2), but sharp beads 100 -> 93 of "
               "125 and the project generator's sand width_max -1.40 -> -2.75 % (its slow "
               "lateral rim; bound 2 %)")


@pytest.mark.parametrize("seed", [
    pytest.param(s, marks=pytest.mark.xfail(strict=True, reason=_CROSS_CORE)) for s in (0, 1, 2)])
def test_issue_coarse_scale_edge_on_sharp_speckle(seed):
    # Known answer: the sharp (blur 0) defocus scene with grains of 4 px, for which the
    # stage picks smooth_px 5 and bins by 2 (a 3-binned-px window). Each frame's area
    # against the ellipse's pixel count, median over the frames in view, within 0.8 %:
    # 0.8 % of this ellipse's area is a mean edge offset of 0.22 px over its perimeter
    # (~408 px), about a tenth of a binned pixel; the same clips read -0.12..+0.44 %
    # (area_max) with the binning forced off (bin_px=1, 5 px window). On 7f8af94, seeds 0,
    # 1, 2: +1.33, +1.56, +1.63 % (seeds 0-5: +1.08..+1.63 %). Not the binning before the
    # |difference| (issue #6's hypothesis): differencing at full resolution and binning
    # the differences reads +1.56 % (mean of seeds 0-5, against +1.44 %). The cause is the
    # core's erosion kernel (see _CROSS_CORE): with a digital disc these read +0.11, +0.08,
    # +0.45 %.
    frames, masks = _defocused_speckle(0.0, seed=seed, grain_px=4.0)
    res = lateral.measure(frames)
    assert res.sizes["avalanche"] == 1
    assert (res.attrs["smooth_px"], res.attrs["bin_px"]) == (5, 2)
    truth = masks.sum((1, 2)) * MPP**2
    err = float(np.median(res.area.values[0, 5:-5] / truth[5:-5])) - 1
    assert abs(err) <= 0.008, err


def test_opencv_pool_is_serial_while_the_workers_run_and_restored_after(monkeypatch):
    # the stage's two workers keep the cores busy; OpenCV's own pool is down to one
    # thread while they run (while any block in the process runs: a counter, since
    # blocks may run at once in several threads) and back to its count after
    import threading

    import cv2

    before = cv2.getNumThreads()
    inside, release = threading.Event(), threading.Event()
    seen = []

    def other():
        with lateral._opencv_serial():
            inside.set()
            release.wait(10)

    th = threading.Thread(target=other)
    th.start()
    assert inside.wait(10)
    with lateral._opencv_serial():
        seen.append(cv2.getNumThreads())
    seen.append(cv2.getNumThreads())  # the other block still runs
    release.set()
    th.join(10)
    assert seen == [1, 1]
    assert cv2.getNumThreads() == before
    # and the stage itself: serial in its workers, the count as it found it after
    frames = _calibrated(np.random.default_rng(0).integers(90, 110, (40, 48, 64), dtype=np.uint8))
    in_pass = []
    real = lateral._Detector.process

    def spy(self, *args):
        in_pass.append(cv2.getNumThreads())
        return real(self, *args)

    monkeypatch.setattr(lateral._Detector, "process", spy)
    monkeypatch.setattr(lateral, "_WORKERS", 2)
    assert lateral.measure(frames).sizes["avalanche"] == 0
    assert in_pass and set(in_pass) == {1}
    assert cv2.getNumThreads() == before
