"""granimg.stabilize: camera shake measured and taken out, steady footage left alone."""

from __future__ import annotations

import dask.array as dsa
import numpy as np
import pytest
import xarray as xr
from scipy import ndimage

from granimg import stabilize
from granimg.errors import MeasurementError


def _texture(rng, shape, corr=1.5):
    t = ndimage.gaussian_filter(rng.standard_normal(shape), corr)
    return 100.0 + 30.0 * t / t.std()


def _shaken(rng, shifts, *, shape=(96, 160), noise=2.0, moving=True):
    """Frames of a static texture moved by ``shifts`` (n, 2) [px] (y, x) by an exact
    band-limited (Fourier) shift, a patch whose texture changes every frame (a moving
    avalanche covering 15 % of the field) and read noise; uint8, dims (t, y, x)."""
    base = _texture(rng, shape)
    spec = np.fft.fft2(base)
    frames = []
    for dy, dx in shifts:
        f = np.real(np.fft.ifft2(ndimage.fourier_shift(spec, (dy, dx))))
        if moving:
            f[30:66, 40:100] = _texture(rng, (36, 60))
        frames.append(f + noise * rng.standard_normal(shape))
    a = np.clip(np.rint(frames), 0, 255).astype(np.uint8)
    n = len(a)
    return xr.DataArray(a, dims=("t", "y", "x"),
                        coords={"t": np.arange(n) / 1000.0, "y": np.arange(shape[0]) * 1e-4,
                                "x": np.arange(shape[1]) * 1e-4})


def test_known_shifts_are_recovered(rng):
    # a shift moves the scene by +shift; phase correlation plus one Lucas-Kanade step find
    # it to the noise floor: 0.05 px rms is ~2x what the generator's heavy noise gives
    true = np.vstack([[0.0, 0.0], rng.uniform(-1.5, 1.5, (19, 2))])
    got = stabilize.frame_shifts(_shaken(rng, true))
    assert got.dims == ("t", "axis") and list(got["axis"].values) == ["y", "x"]
    assert got.attrs["units"] == "px"
    err = got.values - true
    assert np.sqrt(np.mean(err**2)) <= 0.05
    assert np.abs(err).max() <= 0.15


def test_steady_footage_is_left_alone(rng):
    frames = _shaken(rng, np.zeros((12, 2)))
    out = stabilize.steadied(frames)
    assert out.attrs["steadied"] == 0 and out.attrs["shake_rms_px"] < 0.05
    np.testing.assert_array_equal(out.values, frames.values)


def test_a_slow_avalanche_over_most_of_the_field_is_not_shake(rng):
    # 70 % of the field creeps down-slope at 0.1 px per frame (a glass-bead avalanche):
    # relative to the first frame the estimate may be dragged along, but smoothly, and
    # shake is judged from the frame-to-frame steps
    n, shape = 40, (96, 160)
    base = _texture(rng, shape)
    spec = np.fft.fft2(base)
    frames = []
    for k in range(n):
        moved = np.real(np.fft.ifft2(ndimage.fourier_shift(spec, (0.0, 0.1 * k))))
        f = base.copy()
        f[:, :112] = moved[:, :112]
        frames.append(f + 2.0 * rng.standard_normal(shape))
    da = _shaken(rng, np.zeros((n, 2)), shape=shape).copy(
        data=np.clip(np.rint(frames), 0, 255).astype(np.uint8))
    out = stabilize.steadied(da)
    assert out.attrs["steadied"] == 0 and out.attrs["shake_rms_px"] < 0.05
    np.testing.assert_array_equal(out.values, da.values)


@pytest.mark.parametrize("lazy", [False, True])
def test_shaken_footage_is_steadied(rng, lazy):
    shifts = rng.normal(0.0, 0.4, (16, 2))
    shifts[0] = 0.0
    frames = _shaken(rng, shifts)
    if lazy:
        frames = frames.copy(data=dsa.from_array(frames.values, chunks=(5, -1, -1)))
    out = stabilize.steadied(frames)
    assert out.attrs["steadied"] == 1 and out.attrs["shake_rms_px"] > 0.3
    assert isinstance(out.data, dsa.Array) == lazy
    assert out.dtype == np.uint8 and out.dims == frames.dims
    static = (slice(8, 24), slice(8, -8))  # away from the moving patch and the borders
    before = np.diff(frames.values.astype(float), axis=0)[(slice(None),) + static].std()
    after = np.diff(out.values.astype(float), axis=0)[(slice(None),) + static].std()
    # the shake's change (~0.4 px x gradients of ~10 counts/px) dominates before; after,
    # what is left is the read noise of two frames, sqrt(2) x 2 counts, and rounding
    assert before > 3.0 * after
    assert after < 3.5


def test_a_fast_avalanche_does_not_win_the_phase_correlation(rng):
    # the middle 40 % of the field moves 4 px (a fast sand avalanche's texture, 3x the
    # contrast of the rest) while the camera shakes by (0.3, -0.2) px: a whole-frame phase
    # correlation (whose window weighs the middle most) peaked at the avalanche and ended
    # as "no estimate"; the tiles' peaks vote, and the static field, seen through more of
    # them, wins. 0.1 px: the avalanche's contrasted borders still pull the least squares
    # by ~0.05 px (measured 0.009, 0.060), twice the noise floor of the test above
    shape = (96, 160)
    base = _texture(rng, shape)
    av = 3.0 * (_texture(rng, shape) - 100.0) + 100.0
    spec, spec_av = np.fft.fft2(base), np.fft.fft2(av)

    def frame(dy, dx, shift_av):
        f = np.real(np.fft.ifft2(ndimage.fourier_shift(spec, (dy, dx))))
        a = np.real(np.fft.ifft2(ndimage.fourier_shift(spec_av, (dy, dx + shift_av))))
        f[:, 48:112] = a[:, 48:112]
        return f + 2.0 * rng.standard_normal(shape)

    ref = stabilize._Reference(frame(0.0, 0.0, 0.0).astype(np.float32))
    got = ref.shift(frame(0.3, -0.2, 4.0))
    np.testing.assert_allclose(got, [0.3, -0.2], atol=0.1)


def test_shifts_stay_off_an_avalanche_that_grows_over_the_field(rng):
    # a region creeping down-slope at 0.05-0.2 px per frame spreads from 10 % to 60 % of
    # the field over 120 frames while the camera shakes 0.3 px rms: the shake's fast part
    # (what steadied undoes) is recovered to 0.05 px rms and 0.15 px at worst (measured
    # 0.025 and 0.036: the biweight leaves the displaced texture out)
    n, shape = 120, (96, 192)
    base = _texture(rng, shape)
    spec = np.fft.fft2(base)
    shake = rng.normal(0.0, 0.3, (n, 2))
    shake[0] = 0.0
    speed = np.linspace(0.05, 0.2, shape[1])[None, :]          # px per frame, by column
    frames = []
    for k in range(n):
        dy, dx = shake[k]
        f = np.real(np.fft.ifft2(ndimage.fourier_shift(spec, (dy, dx))))
        edge = int(shape[1] * (0.1 + 0.5 * k / (n - 1)))      # the region grows down-slope
        for j0 in range(0, edge, 16):                           # strips, each at its speed
            j1 = min(j0 + 16, edge)
            s = float(speed[0, j0]) * k
            m = np.real(np.fft.ifft2(ndimage.fourier_shift(spec, (dy, dx + s))))
            f[:, j0:j1] = m[:, j0:j1]
        frames.append(f + 2.0 * rng.standard_normal(shape))
    da = _shaken(rng, np.zeros((n, 2)), shape=shape).copy(
        data=np.clip(np.rint(frames), 0, 255).astype(np.uint8))
    got = stabilize.frame_shifts(da).values
    err = stabilize._fast_part(got) - stabilize._fast_part(shake)
    assert np.sqrt(np.mean(err**2)) <= 0.05 and np.abs(err).max() <= 0.15, (
        np.sqrt(np.mean(err**2)), np.abs(err).max())


@pytest.mark.parametrize(("preset", "options"), [
    ("sand", {"noise": "realistic", "n_frames": 600}),
    ("beads", {"noise": "heavy", "flicker": True, "fps": 500.0, "n_frames": 600}),
])
def test_generator_shake_end_to_end(tmp_path, preset, options):
    # the synthetic camera shakes 0.3 px rms: the lateral stage used to break the
    # avalanche into pieces (sand area -34 %, three tracks; beads: no speed at all);
    # steadied, one avalanche and the issue's speeds under heavy noise, flicker and jitter
    # (u_f 2 %, u_p 3 %; measured 0.0-0.2 % and 0.1-0.3 % over seeds 1-3)
    synthetic = pytest.importorskip("synthetic")
    from granimg.campaign import analyze_file
    from granimg.demo import case_files

    case = synthetic.make_case(preset, seed=100, laser=False, jitter=True, **options)
    files = case_files(synthetic.write_case(case, tmp_path / "case", format="tiff"))
    tab = analyze_file(files["frames"], files["experiment"], tmp_path / "out", figures=False)
    assert len(tab) == 1
    r = tab.iloc[0]
    assert r["u_f"] == pytest.approx(case.truth["u_f"], rel=0.02)
    assert r["u_p"] == pytest.approx(case.truth["u_p"], rel=0.03)
    assert r["regime_observed"] == ("shock" if preset == "sand" else "continuous")
    summary = (tmp_path / "out" / "summary.json").read_text()
    assert '"steadied": 1' in summary


def test_bad_input(rng):
    frames = _shaken(rng, np.zeros((3, 2)))
    with pytest.raises(MeasurementError, match="stabilize: expected frames with dims"):
        stabilize.steadied(frames.transpose("y", "t", "x"))
    with pytest.raises(MeasurementError, match="too small to align"):
        stabilize.frame_shifts(frames.isel(y=slice(0, 20)))
    # too small or too short to tell shake: left as they are, not an error
    for few in (frames.isel(y=slice(0, 20)), frames.isel(t=slice(0, 2))):
        out = stabilize.steadied(few)
        assert out.attrs["steadied"] == 0 and np.isnan(out.attrs["shake_rms_px"])
        np.testing.assert_array_equal(out.values, few.values)
    with pytest.raises(MeasurementError, match="min_shake_px"):
        stabilize.steadied(frames, min_shake_px=float("nan"))
    with pytest.raises(MeasurementError, match="no frames"):
        stabilize.steadied(frames.isel(t=slice(0, 0)))


def _bilinear(f, dy, dx):
    """`f` sampled at ``(y + dy, x + dx)`` by linear interpolation (what a renderer or a
    camera's own processing may do): a fraction ``u`` of a pixel blurs by ``u (1 - u)`` px2."""
    import cv2

    m = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(f.astype(np.float32), m, (f.shape[1], f.shape[0]),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REFLECT)


def test_issue_a_blur_that_changes_with_the_shake_is_evened_out(rng):
    # footage shaken 0.4 px rms and resampled by linear interpolation: each frame's texture
    # is blurred by u (1 - u) px2 for its fraction u of a pixel (0 to 0.25 px2 per axis),
    # so two registered frames still differ at every edge. Steadied, the static field of
    # a lag-8 difference must be as quiet as that of the same footage with a still camera
    # (the noise of two frames, sqrt(2) x 2 counts, and rounding) to 15 % (the frames are
    # brought to the blurriest's sharpness, which smooths their noise too: measured 0.91x
    # on a texture of 0.7 px correlation; 1.85x when only the shift was undone)
    n, shape = 40, (96, 160)
    base = _texture(rng, shape, corr=0.7)
    shifts = rng.normal(0.0, 0.4, (n, 2))
    shifts[0] = 0.0

    def video(sh):
        fr = [_bilinear(base, dy, dx) + 2.0 * rng.standard_normal(shape) for dy, dx in sh]
        return _shaken(rng, np.zeros((n, 2)), shape=shape).copy(
            data=np.clip(np.rint(fr), 0, 255).astype(np.uint8))

    still, shaken = video(np.zeros((n, 2))), stabilize.steadied(video(shifts))
    assert shaken.attrs["steadied"] == 1
    inner = (slice(None), slice(12, -12), slice(12, -12))

    def quiet(v):
        d = v.values[8:].astype(float) - v.values[:-8].astype(float)
        return d[inner].std()

    assert quiet(shaken) <= 1.15 * quiet(still), (quiet(shaken), quiet(still))


def test_the_extra_blur_of_a_frame_is_measured(rng):
    # the blur is fitted beside the shift as the variance of the kernel [v/2, 1 - v, v/2]
    # along each axis: frames blurred by that kernel, shifted or not, or sharper than the
    # reference (negative), read their variances to 0.03 px2 under 2 counts of read noise
    # on a contrast of 30 (measured within 0.025: the noise of the second derivatives).
    # The reference is noise-free here: its own noise would sit in both the residual and
    # the derivatives the fit is made on (a bias common to every frame of a video, which
    # the evening out of the blur, relative, does not see)
    shape = (96, 160)
    base = _texture(rng, shape, corr=1.0).astype(np.float32)
    def noisy(f):
        return (f + 2.0 * rng.standard_normal(shape)).astype(np.float32)

    def moved(f, dy, dx):
        return np.real(np.fft.ifft2(ndimage.fourier_shift(np.fft.fft2(f), (dy, dx)))).astype(np.float32)

    ref = stabilize._Reference(base)
    for (vy, vx), (dy, dx) in [((0.4, 0.1), (0.0, 0.0)), ((0.2, 0.3), (0.3, -0.4)),
                               ((0.0, 0.0), (-1.2, 0.7))]:
        d, v = ref.align(noisy(moved(stabilize._blurred(base, vx, vy), dy, dx)))
        np.testing.assert_allclose(d, [dy, dx], atol=0.05)
        np.testing.assert_allclose(v, [vy, vx], atol=0.03)
    d, v = stabilize._Reference(stabilize._blurred(base, 0.2, 0.3)).align(noisy(base))
    np.testing.assert_allclose(v, [-0.3, -0.2], atol=0.03)
