"""The synthetic generator: truth re-measured from the rendered pixels, determinism, formats.

The brute-force measurements here know the answer (where to look, which view to subtract);
they check that the pixels carry the truth, not that a measurement method works.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from scipy import ndimage

import synthetic
from granimg.calibration import read_experiment
from synthetic import SyntheticError, make_case, write_case
from synthetic.scene import FOOTPRINT


# ---------------------------------------------------------------------- cases (module scope)
@pytest.fixture(scope="module")
def sand():
    return make_case("sand", seed=3, n_frames=80)


@pytest.fixture(scope="module")
def beads():
    return make_case("beads", seed=4, n_frames=130)


def _mpp(case) -> float:
    return case.truth["camera"]["m_per_px"]


def _px(case, x_m: float) -> float:
    return x_m / _mpp(case)


# ---------------------------------------------------------------------- u_p from grains
def _shift_1d(a: np.ndarray, b: np.ndarray, guess: float, span: float = 2.0) -> float:
    """Sub-pixel displacement d (px, along the last axis) with b(x + d) = a(x): brute-force
    SSD over a fine grid of candidate shifts (cubic-spline resampling), parabola at the minimum."""
    cands = guess + np.arange(-span, span + 1e-9, 0.02)
    ssd = []
    for d in cands:
        moved = ndimage.shift(b, (0, -d), order=3, mode="nearest")
        ssd.append(float(((moved[:, 8:-8] - a[:, 8:-8]) ** 2).sum()))
    ssd = np.asarray(ssd)
    k = int(np.clip(np.argmin(ssd), 1, len(ssd) - 2))
    y0, y1, y2 = ssd[k - 1 : k + 2]
    return float(cands[k] + 0.02 * 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2))


@pytest.mark.parametrize("name, k0, lag", [("sand", 5, 40), ("beads", 5, 120)])
def test_surface_grains_move_at_u_p(name, k0, lag, sand, beads):
    case = {"sand": sand, "beads": beads}[name]
    av = case.truth["avalanches"][0]
    mpp = _mpp(case)
    fps = case.truth["camera"]["fps"]
    f = np.asarray(case.frames.values, dtype=float)
    row = int(round(_px(case, av["centreline_y"])))
    half = 6  # rows either side of the centreline
    kappa = av["nose_lag"] / av["half_width"] ** 2
    margin = 5 * mpp + kappa * (half * mpp) ** 2  # sprite half-size + blur, and the nose
    # grains inside the u_p window at frame k0 and still inside it at k0 + lag: they drift
    # by (u_p - u_f) lag / fps relative to the front
    drift = (av["u_p"] - av["u_f"]) * lag / fps
    lo = -av["window"] if "window" in av else av["u_p_window"][0]
    xi_lo, xi_hi = lo + margin + max(0.0, -drift), -margin - max(0.0, drift)
    xf0 = float(case.truth_ds.front_position.values[0, k0])
    c0, c1 = int(math.ceil(_px(case, xf0 + xi_lo))), int(math.floor(_px(case, xf0 + xi_hi)))
    assert c1 - c0 >= 8
    guess = av["u_p"] * lag / fps / mpp
    g = int(round(guess))
    a = f[k0, row - half : row + half + 1, c0 - 8 : c1 + 8]
    b = f[k0 + lag, row - half : row + half + 1, c0 - 8 + g : c1 + 8 + g]
    d = g + _shift_1d(a, b, guess - g)
    u = d * mpp * fps / lag
    # 1 %: the patch moves ~20 px (sand) / ~10 px (beads); the SSD's sub-pixel error and
    # the 1/16-px sprite phases are < 0.05 px
    assert u == pytest.approx(av["u_p"], rel=0.01)
    # and it is not the front speed (they differ by 30-40 %)
    assert abs(u - av["u_f"]) > 0.2 * av["u_f"]


# ---------------------------------------------------------------------- front position
def test_sand_front_is_where_grains_start_moving(sand):
    f = np.asarray(sand.frames.values, dtype=float)
    av = sand.truth["avalanches"][0]
    row = int(round(_px(sand, av["centreline_y"])))
    band = slice(row - 12, row + 13)
    for k in (10, 30, 50):
        diff = np.abs(f[k + 1, band] - f[k - 1, band]).mean(axis=0)
        xf = _px(sand, sand.truth_ds.front_position.values[0, k])
        body = diff[int(xf) - 40 : int(xf) - 5]
        moving = ndimage.uniform_filter1d(diff, 5) > 0.5 * np.median(body)
        # the leading edge of the moving body: walk down-slope from inside it to the first
        # gap of 3 still columns (thrown grains ahead of it are sparse in the 25-row band);
        # 3 px: grain radius + blur + the 2-frame motion
        c = int(xf) - 20
        while moving[c : c + 3].any():
            c += 1
        assert c - 1 == pytest.approx(xf, abs=3.0)


@pytest.mark.parametrize("name", ["sand", "beads"])
def test_nothing_changes_ahead_of_the_front_but_thrown_grains(name, sand, beads):
    # clean camera: ahead of the support and of the acceleration zone (plus 8 px: a sprite
    # and its blur reach 7 columns from a grain's centre) pixels are exactly constant from
    # frame to frame, except where sand throws grains ahead of its front; those are
    # overrun within 40 % of their 40-mm slide
    case = {"sand": sand, "beads": beads}[name]
    av = case.truth["avalanches"][0]
    f = np.asarray(case.frames.values)
    xf = case.truth_ds.front_position.values[0]
    thrown = 0
    for k in range(f.shape[0] - 1):
        ahead = int(math.ceil(_px(case, xf[k] + max(av["accel"], 0.21 * av["rise"])))) + 8
        far = int(math.ceil(_px(case, xf[k] + 0.017))) + 8
        thrown += int(np.count_nonzero(f[k + 1, :, ahead:] != f[k, :, ahead:]))
        assert not np.any(f[k + 1, :, far:] != f[k, :, far:])
    if name == "beads":
        assert thrown == 0
    else:
        assert thrown > 0


# ---------------------------------------------------------------------- laser line
def _centroids(img: np.ndarray, half: int = 4) -> np.ndarray:
    """Intensity centroid per row in a window of +-half px around the row's maximum."""
    peak = np.argmax(img, axis=1)
    cols = peak[:, None] + np.arange(-half, half + 1)[None, :]
    cols = np.clip(cols, 0, img.shape[1] - 1)
    w = np.take_along_axis(img, cols, axis=1)
    return (w * cols).sum(axis=1) / w.sum(axis=1)


@pytest.mark.parametrize("name", ["sand", "beads"])
def test_laser_peak_per_column_gives_the_line_shift(name, sand, beads):
    case = {"sand": sand, "beads": beads}[name]
    ambient = 0.08  # laser frames = line + 0.08 x top view (synthetic.laser.LaserView)
    lz = np.asarray(case.laser.values, dtype=float)
    top = np.asarray(case.frames.values, dtype=float)
    x_plane = case.truth["laser"]["x_plane_px"]
    # bare plane: the line sits at x_plane in every row (0.1 px: the dim plane texture
    # under the line, removed only by its row median, and rounding)
    ref = np.asarray(case.reference.values, dtype=float).mean(axis=0)
    np.testing.assert_allclose(
        _centroids(ref - np.median(ref, axis=1, keepdims=True)), x_plane, atol=0.1
    )
    worst = 0.0
    for k in range(0, lz.shape[0], 7):
        line = lz[k] - ambient * top[k]
        shift = _centroids(line) - x_plane
        truth = case.truth_ds.line_shift_px.values[k]
        worst = max(worst, float(np.abs(shift - truth).max()))
    # 0.1 px: counts are rounded (0.5 count on a ~80-count line) and the ambient is
    # subtracted from its own rounded counts
    assert worst < 0.1
    # the avalanche raises the line well beyond the static layer's shift
    assert case.truth_ds.line_shift_px.values.max() > case.truth["laser"]["static_shift_px"] + 1


def test_laser_truth_is_the_triangulation(sand):
    ds = sand.truth_ds
    tan_phi = math.tan(math.radians(sand.experiment["laser"]["phi_deg"]))
    np.testing.assert_allclose(
        ds.h_line.values, ds.line_shift_px.values * _mpp(sand) * tan_phi, rtol=1e-9
    )
    # the crest of the avalanche crosses the line: its highest point is h_m (1 %: frames
    # sample the passing crest at 1 ms)
    assert ds.h_line.values.max() == pytest.approx(sand.truth["h_m"], rel=0.01)
    # on the resting layer the line sits at the static shift
    assert ds.line_shift_px.values[:, 0] == pytest.approx(sand.truth["laser"]["static_shift_px"])


# ---------------------------------------------------------------------- truth consistency
@pytest.mark.parametrize("name", ["sand", "beads"])
def test_footprint_truth_matches_pixel_count_of_h(name, sand, beads):
    case = {"sand": sand, "beads": beads}[name]
    ds = case.truth_ds
    h_s, h_m = case.truth["h_s"], case.truth["h_m"]
    mpp = _mpp(case)
    for j, ts in enumerate(ds.t_snapshot.values):
        k = int(np.argmin(np.abs(ds.t.values - ts)))
        mask = ds.h_map.values[j] - h_s >= FOOTPRINT * (h_m - h_s)
        # 1 %: pixel-centre sampling of a boundary ~0.25 m long at 0.5 mm pixels
        assert mask.sum() * mpp**2 == pytest.approx(ds.area.values[0, k], rel=0.01)
        cols = np.flatnonzero(mask.any(axis=0))
        rows = np.flatnonzero(mask.any(axis=1))
        assert (cols[-1] - cols[0] + 1) * mpp == pytest.approx(ds.length.values[0, k], abs=2 * mpp)
        assert (rows[-1] - rows[0] + 1) * mpp == pytest.approx(ds.width.values[0, k], abs=2 * mpp)
        assert cols[-1] * mpp == pytest.approx(ds.front_position.values[0, k], abs=mpp)
    assert ds.h_map.values.max() <= h_m + 1e-12
    t = case.truth
    assert t["u_p_over_u_f"] == pytest.approx(t["u_p"] / t["u_f"])
    assert t["Fr_f"] == pytest.approx(
        t["u_f"] / math.sqrt(9.81 * h_s * math.cos(math.radians(t["theta_deg"])))
    )


def test_presets_hold_the_paper_numbers(sand, beads):
    for case, want in (
        (sand, (36.8, 1.2e-3, 2.5, 2.1, 1.4)),
        (beads, (24.3, 1.8e-3, 1.45, 0.55, 0.7)),
    ):
        t = case.truth
        got = (t["theta_deg"], t["h_s"], t["h_m_over_h_s"], t["Fr_f"], t["u_p_over_u_f"])
        np.testing.assert_allclose(got, want, rtol=1e-9)
        assert t["kinematics"] == "prescribed"
        fov_down = case.frames.sizes["x"] * _mpp(case)
        assert 0.46 <= fov_down <= 0.57  # the paper's Fig. 1 fields of view
    assert sand.frames.sizes["y"] != sand.frames.sizes["x"]


# ---------------------------------------------------------------------- determinism, options
def test_deterministic_by_seed():
    a = make_case("sand", seed=11, n_frames=12, shape=(64, 256))
    b = make_case("sand", seed=11, n_frames=12, shape=(64, 256))
    c = make_case("sand", seed=12, n_frames=12, shape=(64, 256))
    for name in ("frames", "laser", "reference"):
        np.testing.assert_array_equal(getattr(a, name).values, getattr(b, name).values)
    assert a.truth == b.truth
    xr.testing.assert_identical(a.truth_ds, b.truth_ds)
    assert not np.array_equal(a.frames.values, c.frames.values)


@pytest.mark.parametrize("downslope", ["-x", "+y", "-y"])
def test_orientation_is_undone_by_the_calibration(downslope):
    ref = make_case("beads", seed=5, n_frames=6, shape=(48, 160), laser=False)
    other = make_case(
        "beads",
        seed=5,
        n_frames=6,
        shape=(160, 48) if downslope[1] == "y" else (48, 160),
        downslope=downslope,
        laser=False,
    )
    assert other.experiment["camera"]["downslope"] == downslope
    a = ref.calibration.apply(ref.frames)
    b = other.calibration.apply(other.frames)
    np.testing.assert_array_equal(a.values, b.values)
    assert other.truth == {**ref.truth, "camera": {**ref.truth["camera"], "downslope": downslope}}


def test_noise_bit_depth_flicker_jitter():
    clean = make_case("sand", seed=6, n_frames=8, shape=(64, 256), laser=False)
    noisy = make_case(
        "sand",
        seed=6,
        n_frames=8,
        shape=(64, 256),
        laser=False,
        noise="heavy",
        bit_depth=12,
        flicker=True,
        jitter=True,
    )
    f = np.asarray(noisy.frames.values)
    assert f.dtype == np.uint16 and f.max() <= 4095 and f.max() > 1000
    assert noisy.frames.attrs["bit_depth"] == 12
    # the same scene: 12-bit counts are ~16x the 8-bit ones (to within noise and flicker)
    ratio = f.astype(float).mean() / np.asarray(clean.frames.values, float).mean()
    assert 14 < ratio < 19
    ds = noisy.truth_ds
    assert ds.flicker_gain.std() > 0.005 and np.abs(ds.jitter_x_px).max() > 0.05
    # static parts of a clean case are exactly constant; heavy noise is not
    assert np.array_equal(clean.frames.values[0, :, :20], clean.frames.values[1, :, :20])
    assert not np.array_equal(f[0, :, :20], f[1, :, :20])


def test_no_avalanche_is_static():
    case = make_case("sand", seed=7, n_frames=5, shape=(40, 120), no_avalanche=True)
    f = np.asarray(case.frames.values)
    assert (f == f[0]).all()
    assert case.truth["u_f"] is None and case.truth["avalanches"] == []
    lz = np.asarray(case.laser.values)
    assert (lz == lz[0]).all()


def test_several_avalanches_and_widening():
    case = make_case("beads", seed=8, n_frames=20, n_avalanches=2, widening=True, laser=False)
    t = case.truth
    assert t["n_avalanches"] == 2 and [a["id"] for a in t["avalanches"]] == [0, 1]
    a0, a1 = t["avalanches"]
    assert abs(a0["centreline_y"] - a1["centreline_y"]) > a0["half_width"] + a1["half_width"]
    assert a0["u_f"] != a1["u_f"]
    w = case.truth_ds.width.values
    assert (np.diff(w, axis=1) > 0).all()  # both widen every frame
    assert case.truth_ds.sizes["avalanche"] == 2


def test_experiment_toml_holds_only_what_an_experimenter_knows(tmp_path, sand):
    out = write_case(sand, tmp_path / "case")
    exp = read_experiment(out / "experiment.toml")
    assert exp.calibration.m_per_px == pytest.approx(_mpp(sand))
    assert exp.laser.phi_deg == 15.0 and exp.laser.h_s is None
    assert "h_s" not in (out / "experiment.toml").read_text()
    truth = json.loads((out / "truth.json").read_text())
    assert truth["u_p"] == sand.truth["u_p"] and "u_p" in truth["definitions"]
    ds = xr.open_dataset(out / "truth.nc", engine="scipy")
    np.testing.assert_allclose(ds.front_position.values, sand.truth_ds.front_position.values)
    ds.close()
    for v in sand.truth_ds.variables.values():
        assert "units" in v.attrs and "long_name" in v.attrs


# ---------------------------------------------------------------------- formats
@pytest.fixture(scope="module")
def small():
    return make_case("sand", seed=9, n_frames=6, shape=(48, 128))


@pytest.mark.parametrize("fmt", ["tiff", "tiff-seq", "png-seq", "avi", "cine"])
def test_every_format_opens_to_identical_pixels(fmt, small, tmp_path):
    gio = pytest.importorskip("granimg.io")
    out = write_case(small, tmp_path / fmt, format=fmt)
    names = {p.stem for p in out.iterdir()}
    assert {"frames", "laser", "reference", "experiment", "truth"} <= names
    path = next(p for p in out.iterdir() if p.stem == "frames")
    kw = {"fps": 1000.0} if fmt == "avi" else {}
    frames = gio.open_frames(path, **kw)
    # lossless formats: identical counts (AVI is FFV1, lossless)
    np.testing.assert_array_equal(frames.values, small.frames.values)
    assert frames.dims == small.frames.dims


def test_twelve_bit_cine_round_trip(tmp_path):
    gio = pytest.importorskip("granimg.io")
    case = make_case("beads", seed=10, n_frames=4, shape=(40, 96), bit_depth=12, laser=False)
    out = write_case(case, tmp_path / "c12", format="cine")
    frames = gio.open_frames(out / "frames.cine")
    np.testing.assert_array_equal(frames.values, case.frames.values)
    assert frames.attrs["bit_depth"] == 12


# ---------------------------------------------------------------------- errors
def test_bad_options_raise_synthetic_errors(tmp_path, small):
    with pytest.raises(SyntheticError, match="preset='gravel': unknown"):
        make_case("gravel")
    with pytest.raises(SyntheticError, match="noise='loud'"):
        make_case("sand", noise="loud", n_frames=2, shape=(32, 64))
    with pytest.raises(SyntheticError, match="shape=.*>= 32 px"):
        make_case("sand", shape=(8, 64))
    with pytest.raises(SyntheticError, match="bit_depth=10"):
        make_case("sand", bit_depth=10)
    with pytest.raises(SyntheticError, match="downslope='x'"):
        make_case("sand", downslope="x")
    with pytest.raises(SyntheticError, match="n_frames=1"):
        make_case("sand", n_frames=1)
    with pytest.raises(SyntheticError, match="format='gif'"):
        write_case(small, tmp_path / "g", format="gif")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(SyntheticError, match="exists and is not an empty folder"):
        write_case(small, tmp_path / "full")
    assert isinstance(SyntheticError("x"), ValueError)


def test_public_api():
    assert set(synthetic.PRESETS) >= {"sand", "beads"}
    assert callable(synthetic.make_case) and callable(synthetic.write_case)
    assert Path(synthetic.__file__).parent.name == "synthetic"


# ---------------------------------------------------------------------- committed fixtures
@pytest.mark.parametrize("name", ["sand", "beads"])
def test_committed_fixtures_are_current(name, fixtures_dir):
    """fixtures/cases/<name> is what synthetic.fixtures.CASES renders now (rebuild with
    ``python fixtures/make_fixtures.py`` after changing the generator)."""
    import tifffile

    from synthetic.fixtures import CASES

    folder = fixtures_dir / "cases" / name
    manifest = json.loads((fixtures_dir / "cases" / "manifest.json").read_text())
    opts = dict(CASES[name])
    assert manifest[name] == {**opts, "shape": list(opts["shape"])}
    case = make_case(opts.pop("preset"), **opts)
    assert json.loads((folder / "truth.json").read_text()) == json.loads(json.dumps(case.truth))
    np.testing.assert_array_equal(tifffile.imread(folder / "frames.tif"), case.frames.values)
    np.testing.assert_array_equal(tifffile.imread(folder / "laser.tif"), case.laser.values)
    assert sum(f.stat().st_size for f in (fixtures_dir / "cases").rglob("*") if f.is_file()) < 5e6


# ---------------------------------------------------------------------- solver kinematics
def test_solver_driven_case():
    case = make_case(
        "sand", seed=13, n_frames=40, shape=(64, 256), laser=False, kinematics="solver"
    )
    t, ds = case.truth, case.truth_ds
    assert t["kinematics"] == "solver" and "solver" in t["kinematics_note"]
    # u_f is the least-squares slope of the run's front over the video
    slope = np.polyfit(ds.t.values, ds.front_position.values[0], 1)[0]
    assert t["u_f"] == pytest.approx(slope, rel=1e-9)
    assert t["u_f"] > 0 and t["u_p"] > 0 and t["h_m"] > t["h_s"] and t["area_max"] > 0
    # the pixels follow the run: nothing moves ahead of its front (sand throws a few grains
    # only just ahead), and the body behind it moves
    f = np.asarray(case.frames.values, dtype=float)
    mpp = _mpp(case)
    k = 20
    xf = ds.front_position.values[0, k] / mpp
    d = np.abs(f[k + 1] - f[k - 1]).mean(axis=0)
    assert d[int(xf) - 15 : int(xf) - 2].mean() > 5 * (d[int(xf) + 40 :].mean() + 1e-3)
    with pytest.raises(SyntheticError, match="widening=True and enter=True need kinematics"):
        make_case("sand", kinematics="solver", widening=True)
    with pytest.raises(SyntheticError, match="kinematics='fluid'"):
        make_case("sand", kinematics="fluid")


def _displacement(a: np.ndarray, b: np.ndarray, *, sigma: float = 1.5) -> np.ndarray:
    """(dy, dx) [px] by which image b is displaced from image a: Gauss-Newton on smoothed
    images with cubic-spline resampling (Lucas-Kanade), gains equalised first."""
    a = ndimage.gaussian_filter(a, sigma)
    b = ndimage.gaussian_filter(b, sigma)
    b = b * (a.mean() / b.mean())
    gy, gx = np.gradient(a)
    inner = (slice(6, -6), slice(6, -6))
    gy, gx = gy[inner], gx[inner]
    m = np.array([[(gy * gy).sum(), (gy * gx).sum()], [(gy * gx).sum(), (gx * gx).sum()]])
    d = np.zeros(2)
    for _ in range(8):
        e = (ndimage.shift(b, (-d[0], -d[1]), order=3, mode="nearest") - a)[inner]
        d = d - np.linalg.solve(m, np.array([(gy * e).sum(), (gx * e).sum()]))
    return d


def test_jitter_and_flicker_are_what_the_truth_says():
    case = make_case(
        "sand", seed=14, n_frames=8, shape=(64, 256), laser=False, jitter=True, flicker=True
    )
    ds = case.truth_ds
    f = np.asarray(case.frames.values, dtype=float)
    xf = ds.front_position.values[0].max() / _mpp(case)
    static = (slice(8, -8), slice(int(xf) + 25, -8))  # the resting layer far ahead of the front
    for k in range(1, 8):
        dy, dx = _displacement(f[0][static], f[k][static])
        # 0.1 px: the estimator itself is off by ~0.04 px on a pure cv2 bicubic shift
        # (spline vs bicubic resampling), plus 8-bit rounding
        assert dx == pytest.approx(ds.jitter_x_px.values[k] - ds.jitter_x_px.values[0], abs=0.1)
        assert dy == pytest.approx(ds.jitter_y_px.values[k] - ds.jitter_y_px.values[0], abs=0.1)
        # the global gain: mean counts of the resting layer scale with it (0.5 %: rounding
        # and the jitter moving texture across the window edges)
        ratio = f[k][static].mean() / f[0][static].mean()
        gain = ds.flicker_gain.values[k] / ds.flicker_gain.values[0]
        assert ratio == pytest.approx(gain, rel=0.005)


def test_fluctuating_grains_keep_the_mean_speed():
    rigid = make_case("sand", seed=15, n_frames=41, shape=(64, 512), laser=False)
    agitated = make_case(
        "sand", seed=15, n_frames=41, shape=(64, 512), laser=False, fluctuation=0.15
    )
    assert (
        agitated.truth["fluctuation"] == 0.15
        and "mean speed" in agitated.truth["definitions"]["u_p"]
    )
    assert agitated.truth["u_p"] == rigid.truth["u_p"]
    f = np.asarray(agitated.frames.values, dtype=float)
    g = np.asarray(rigid.frames.values, dtype=float)
    assert not np.array_equal(f[-1], g[-1])  # the grains do not move as one
    far = int(rigid.truth_ds.front_position.values[0, -1] / _mpp(rigid)) + 20
    np.testing.assert_array_equal(f[:, :, far:], g[:, :, far:])  # the same resting layer
    with pytest.raises(SyntheticError, match="fluctuation=0.9"):
        make_case("sand", fluctuation=0.9)


def test_avalanches_entering_the_view_start_later():
    case = make_case(
        "sand", seed=16, n_frames=120, shape=(64, 512), laser=False, enter=True, n_avalanches=2
    )
    a0, a1 = case.truth["avalanches"]
    assert 0 < a0["t_start"] < a1["t_start"]  # kept apart in time as well as across
    f = np.asarray(case.frames.values)
    mpp, fps = _mpp(case), case.truth["camera"]["fps"]
    for av in (a0, a1):
        row = int(round(av["centreline_y"] / mpp))
        band = f[:, row - 4 : row + 5, :10]
        first = int(np.argmax(np.any(band != band[0], axis=(1, 2))))
        # changes reach the first columns at most a sprite (7 px) before the footprint
        assert first / fps == pytest.approx(av["t_start"], abs=8 * mpp / av["u_f"] + 2 / fps)


def test_an_entering_avalanche_brings_its_grains_into_view():
    # grains flow into the view from the plane up-slope of it: behind the front of an
    # entering avalanche the surface is as textured as the resting layer (the renderer
    # used to leave a bare strip there, as wide as the u_p window -- no texture, so no
    # visible motion: the lateral stage saw nothing for ~80 frames); the sand front is
    # ~20 px into the view at frame 58. 0.5: between the bare strip's 0.35 (grains at its
    # edges only) and a textured surface's ~1
    case = make_case("sand", seed=2, n_frames=80, enter=True, laser=False)
    f = np.asarray(case.frames.values, dtype=float)
    av = case.truth["avalanches"][0]
    mpp = _mpp(case)
    row = int(round(av["centreline_y"] / mpp))
    front = int(case.truth_ds.front_position.values[0, 58] / mpp)
    assert front >= 12
    inside = f[58, row - 8 : row + 9, 1 : front - 4]
    bed = f[58, row - 8 : row + 9, front + 40 : front + 80]
    assert inside.std() > 0.5 * bed.std(), (inside.std(), bed.std())


def test_passages_stream_one_avalanche_after_another(tmp_path):
    from granimg.io import open_frames
    from synthetic.long import write_passages

    path = tmp_path / "long.tif"
    info = write_passages("sand", path, n_frames=400, period_s=0.7, shape=(48, 128),
                          m_per_px=4e-4, seed=5)
    assert not list(tmp_path.glob(".*.part"))  # renamed into place when complete
    frames = open_frames(path)
    assert frames.shape == (400, 48, 128) and frames.dtype == np.uint8
    (p0,) = info["passages"]  # the second would enter at 0.02 + 0.7 s > 0.399 s
    assert p0["t_start"] == pytest.approx(0.05 * 0.399)
    f = np.asarray(frames.values, dtype=float)
    mpp, fps = 4e-4, info["experiment"]["camera"]["fps"]
    band = f[:, 20:28, :10]
    first = int(np.argmax(np.any(band != band[0], axis=(1, 2))))
    # as in make_case(enter=True): changes reach the first columns at most a sprite
    # (7 px) before the front, and the front is in view within a frame and a grain
    assert first / fps == pytest.approx(p0["t_start"], abs=8 * mpp / p0["u_f"] + 2 / fps)
    assert _calibration_of(info["experiment_toml"], tmp_path).fps == fps
    with pytest.raises(SyntheticError, match="period_s=0.3.*overlap"):
        write_passages("sand", path, n_frames=400, period_s=0.3, shape=(48, 128), m_per_px=4e-4)


def _calibration_of(text: str, folder: Path):
    (folder / "experiment.toml").write_text(text)
    return read_experiment(folder / "experiment.toml").calibration


@pytest.mark.parametrize("n_frames", [2000])
def test_laser_line_stays_in_view_of_a_long_video(n_frames):
    # on a long video the front has left the view by 80 % of it; the sheet was placed to
    # meet the crest there, outside the frame (sand, 2000 frames: x_plane 1031 px of 1024,
    # laser frames of the dark level only)
    c = synthetic.make_case("sand", seed=0, n_frames=n_frames)
    nd = c.laser.shape[-1]
    lv = c.truth["laser"]
    assert 16 <= lv["x_plane_px"] <= nd - 16
    assert float(c.laser.max()) > 5 * float(np.median(c.laser.values[0]))  # the line is drawn
