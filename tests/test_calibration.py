"""Calibration: pixels to metres, orientation, experiment.toml."""

from __future__ import annotations

import dask.array as da
import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from granimg.calibration import Calibration, read_experiment
from granimg.errors import CalibrationError, ExperimentError

NY, NX = 5, 7  # non-square on purpose


def raw(n_t: int = 3, *, lazy: bool = False, fps: float | None = 500.0) -> xr.DataArray:
    data = np.arange(n_t * NY * NX, dtype=np.uint16).reshape(n_t, NY, NX)
    arr = da.from_array(data, chunks=(1, NY, NX)) if lazy else data
    attrs = {"source": "mem.tif"}
    if fps:
        attrs["fps"] = fps
    return xr.DataArray(
        arr, dims=("t", "y", "x"),
        coords={"y": np.arange(NY), "x": np.arange(NX), "frame": ("t", np.arange(n_t) + 10)},
        attrs=attrs,
    )


@pytest.mark.parametrize("lazy", [False, True])
@pytest.mark.parametrize(
    "downslope, expect",
    [
        # the raw pixel (row, col) that lands at calibrated (y index 0, x index 0) and at (0, 1)
        ("+x", ((0, 0), (0, 1))),
        ("-x", ((0, NX - 1), (0, NX - 2))),
        ("+y", ((0, 0), (1, 0))),
        ("-y", ((NY - 1, 0), (NY - 2, 0))),
    ],
)
def test_apply_orients_downslope_along_x(downslope, expect, lazy):
    cal = Calibration(fps=1000, m_per_px=2e-4, theta_deg=30, downslope=downslope)
    frames = raw(lazy=lazy)
    out = cal.apply(frames)
    assert out.dims == ("t", "y", "x")
    if lazy:
        assert isinstance(out.data, da.Array)  # still lazy
    img = frames.values[1]
    (r0, c0), (r1, c1) = expect
    assert out.values[1, 0, 0] == img[r0, c0]
    assert out.values[1, 0, 1] == img[r1, c1]
    n_down = NX if downslope[1] == "x" else NY
    assert out.sizes["x"] == n_down
    assert_allclose(out.x.values, np.arange(n_down) * 2e-4)
    assert out.x.attrs["units"] == "m" and out.y.attrs["units"] == "m" and out.t.attrs["units"] == "s"


def test_apply_times_from_frame_numbers_and_override():
    out = Calibration(fps=2000, m_per_px=1e-4, theta_deg=20).apply(raw())
    assert_allclose(out.t.values, [0, 0.5e-3, 1e-3])  # 1/2000 s a frame, from the first
    assert out.attrs["fps"] == pytest.approx(2000)
    out = Calibration(m_per_px=1e-4, theta_deg=20).apply(raw(fps=500))
    assert_allclose(out.t.values, [0, 2e-3, 4e-3])  # the file's own rate


def test_apply_without_any_rate_says_so():
    with pytest.raises(CalibrationError, match="mem.tif: the file gives no frame rate"):
        Calibration(m_per_px=1e-4, theta_deg=20).apply(raw(fps=None))


@settings(max_examples=25, deadline=None)
@given(
    scale=st.floats(1e-5, 1e-2),
    angle=st.floats(-np.pi, np.pi),
    tx=st.floats(-0.5, 0.5),
    ty=st.floats(-0.5, 0.5),
)
def test_homography_maps_known_points(scale, angle, tx, ty):
    # a similarity transform: image (col, row) -> plane (x, y)
    c, s = np.cos(angle), np.sin(angle)
    img = np.array([[0, 0], [100, 0], [0, 80], [100, 80], [37, 51]], float)
    plane = scale * img @ np.array([[c, s], [-s, c]]) + [tx, ty]
    cal = Calibration.from_points(img[:4], plane[:4], theta_deg=30)
    h = np.asarray(cal.homography)
    q = np.column_stack([img, np.ones(len(img))]) @ h.T
    # the fifth point was not used for the fit; 1e-7 of the field of view is OpenCV's
    # solver precision (it refines in single-precision steps), far below a pixel
    assert_allclose(q[:, :2] / q[:, 2:], plane, atol=1e-7 * scale * 130)
    assert cal.pixel_scale((81, 101)) == pytest.approx(scale, rel=1e-6)


def test_homography_warps_frames_onto_plane_grid():
    # plane x = col * 1e-3, plane y = row * 1e-3: the warp must reproduce the frame exactly
    img = np.array([[0, 0], [6, 0], [0, 4], [6, 4]], float)
    cal = Calibration.from_points(img, img * 1e-3, theta_deg=30, fps=100)
    frames = raw()
    out = cal.apply(frames)
    assert out.sizes == {"t": 3, "y": NY, "x": NX}
    assert_allclose(out.values, frames.values)
    assert_allclose(out.x.values, np.arange(NX) * 1e-3, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"m_per_px": -1e-4, "theta_deg": 30}, "m_per_px = -0.0001 must be a finite number > 0"),
        ({"m_per_px": 1e-4, "theta_deg": 95}, "theta_deg = 95 is outside 0-90"),
        ({"m_per_px": 1e-4, "theta_deg": 30, "downslope": "up"}, "downslope = 'up' is not one of"),
        ({"theta_deg": 30}, "m_per_px is missing"),
        ({"m_per_px": 1e-4, "theta_deg": 30, "fps": 0}, "fps = 0 must be"),
    ],
)
def test_bad_calibration_values(kwargs, match):
    with pytest.raises(CalibrationError, match=match):
        Calibration(**kwargs)


GOOD = """
[camera]
fps = 1000
m_per_px = 2.0e-4
downslope = "-y"
[incline]
theta_deg = 36.8
[material]
name = "sand"
[laser]
phi_deg = 15.0
line_row = 120
h_s = 1.2e-3
[centreline]
row = 256
"""


def test_read_experiment(tmp_path):
    p = tmp_path / "experiment.toml"
    p.write_text(GOOD)
    exp = read_experiment(p)
    assert exp.calibration == Calibration(fps=1000, m_per_px=2e-4, theta_deg=36.8, downslope="-y")
    assert exp.material == "sand"
    assert exp.laser.phi_deg == 15.0 and exp.laser.line_row == 120 and exp.laser.h_s == 1.2e-3
    assert exp.centreline_row == 256
    assert Calibration.from_toml(p) == exp.calibration


@pytest.mark.parametrize(
    "edit, match",
    [
        (("m_per_px = 2.0e-4", "m_per_px = -2.0e-4"), r"m_per_px = -0.0002 must be a finite number > 0"),
        (("theta_deg = 36.8", "theta_deg = 120"), "theta_deg = 120 is outside 0-90"),
        # the table is named with the key (on baef1d6: "fps = -1000 ..." alone)
        (("fps = 1000", "fps = -1000"), r": \[camera\] fps = -1000 must be a finite number > 0$"),
        (("fps = 1000", 'fps = "1 kHz"'), r": \[camera\] fps = '1 kHz' is not a number$"),
        (("m_per_px = 2.0e-4", 'm_per_px = "0.2 mm"'), r": \[camera\] m_per_px = '0.2 mm' is not a number$"),
        (('downslope = "-y"', 'downslope = "left"'), "downslope = 'left' is not one of"),
        (("m_per_px = 2.0e-4\n", ""), r"\[camera\] m_per_px is missing"),
        (("theta_deg = 36.8\n", ""), r"\[incline\] theta_deg is missing"),
        (("phi_deg = 15.0", "phi_deg = 0"), r"\[laser\] phi_deg = 0 is outside"),
        (("h_s = 1.2e-3", "h_s = -1.0"), "h_s = -1.0 must be"),
        (("row = 256", "row = -3"), r"\[centreline\] row = -3 must be a pixel index"),
        (("[centreline]", "[centerline]"), r"unknown table \[centerline\]"),
        (("fps = 1000", "fsp = 1000"), r"unknown key \[camera\] fsp"),
        (("[camera]", "[camera"), "not valid TOML"),
        (('name = "sand"', 'name = "sandd"'), r"\[material\] name: .*sandd"),
        (('name = "sand"', 'name = "sand"\nbeta = -1.0'), r"\[material\]: .*beta must be > 0"),
    ],
)
def test_bad_experiment_names_file_and_value(tmp_path, edit, match):
    p = tmp_path / "experiment.toml"
    p.write_text(GOOD.replace(*edit))
    with pytest.raises(ExperimentError, match=match) as info:
        read_experiment(p)
    assert str(p) in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_experiment_file(tmp_path):
    with pytest.raises(ExperimentError, match="no such experiment file"):
        read_experiment(tmp_path / "nope.toml")
