"""Do granimg's measurements generalise to footage it was not developed on?

The footage comes from ``tests/altgen.py``, a renderer written independently of the
project's generator (``synthetic/``): speckle texture instead of grains, a flowing region
that is brighter, darker or unchanged, lamp flicker, illumination gradients, defocus and
motion blur, JPEG compression, 12-bit counts above a black level, every down-slope axis.
Its kinematics and footprint are exact (see the module's docstring), so the public stages
are scored against a known answer:

* ``granimg.lateral.measure``: exactly one avalanche; area_max, length_max, width_max;
* ``granimg.spacetime.measure(frames, tracks=...)``: u_f, u_p, and the side of u_p/u_f vs 1;
* ``granimg.analyze``: the same numbers end to end, from raw frames;
* no avalanche -> nothing found.

Tolerances are generalisation targets, not what the code happens to reach today:

* u_f within 2 %: the front crosses ~500 px at ~3 px/frame over ~170 frames; a line fit
  to it is good to a few 0.1 %, so 2 % leaves room for a detector that places the front
  a few px off consistently, but not for locking onto another line.
* u_p within 5 %: streaks are shorter and noisier than the front (sand texture is overrun
  within ~150 frames; beads streaks cross the body), and the paper's own u_p scatter is
  several %. For beads the renderer also sets a floor: every grain the front passes
  stays in the body, so the bed's texture is squeezed 1 / (1 - u_p/u_f) = 3.3x into it
  and the body's speckle (~2 px) is point-sampled at ~0.6 px, i.e. aliased. The pattern
  then advances by whole pixels per frame, and any estimator reads u_p pulled towards an
  integer number of px/frame: the streak stage and a plain frame-to-frame
  cross-correlation of the body alike read -3.5 % at u_p = 2.07 px/frame (seed
  20261213), and over seeds 1-7 (u_p 1.97-2.07 px/frame) -3.4 to +1.6 %; with 7 px
  grains (squeezed to 2.1 px) -0.1 to +0.9 %.
* the side of u_p/u_f vs 1 always right: 1.4 (sand) and 0.7 (beads) are 30-40 % from 1.
* area/length/width within 5 %: the footprint is 85 px wide and 200 px long, so one pixel
  at each edge is 1-2.5 %; 5 % allows that plus an edge placed ~1 px off, not a missing
  interior or a blurred-out edge.

A stage that misses a target on a look is marked ``xfail(strict=True)`` with the cause;
the tolerance is not widened. The reasons state what the stage does wrong, measured
on this footage (seed SEED); the helper's report gives the suggested fixes.
"""

from __future__ import annotations

import functools
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import altgen
from sweepcases import sweep_clip, sweep_module

import granimg
from granimg import lateral, spacetime

TOL_UF = 0.02
TOL_UP = 0.05
TOL_SIZE = 0.05
N_FRAMES = 260          # fronts at ~2.9 px/frame, a realistic 0.29 m/s at 0.1 mm/px
SEED = 20261213

KINDS = ("sand", "beads")
LOOK_NAMES = tuple(k for k in altgen.LOOKS if k != "shaken")  # stages alone; see the end
SIZES = ("area_max", "length_max", "width_max")

# --------------------------------------------------------------- known failures (xfail)
# Measured on this footage (SEED) against the tree of 2026-12-14 ~05:00 UTC; each reason
# says what the stage does wrong and by how much.
XFAIL: dict[tuple[str, ...], str] = {}
# (none at present: the JPEG areas (-10/-11 %) and the defocused beads' width (+5.9 %)
# were fixed on 2026-12-14 by the lateral stage's larger scale for faint bodies and its
# maxima over the frames in view; on this seed every size is now within 1.6 %)


def _cases(what: str) -> list:
    out = []
    for look in LOOK_NAMES:
        for kind in KINDS:
            reason = XFAIL.get((look, kind, what))
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            out.append(pytest.param(look, kind, marks=marks, id=f"{look}-{kind}"))
    return out


def _size_cases() -> list:
    out = []
    for look in LOOK_NAMES:
        for kind in KINDS:
            for name in SIZES:
                reason = XFAIL.get((look, kind, name))
                marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
                out.append(pytest.param(look, kind, name, marks=marks,
                                        id=f"{look}-{kind}-{name}"))
    return out


def _shape(look: str) -> tuple[int, int]:
    """Non-square frames, long along the look's down-slope axis."""
    return (512, 128) if altgen.LOOKS[look].downslope[1] == "y" else (128, 512)


def _render(look: str, kind: str, *, avalanche: bool = True, n_frames: int = N_FRAMES):
    return altgen.render_alt(kind, seed=SEED, shape=_shape(look), n_frames=n_frames,
                             look=look, avalanche=avalanche)


@functools.cache
def _measured(look: str, kind: str):
    """(truth, lateral result, spacetime result) of one case; frames are not kept."""
    raw, cal, truth = _render(look, kind)
    frames = cal.apply(raw)
    tracks = lateral.measure(frames)
    speeds = spacetime.measure(frames, tracks=tracks)
    return truth, tracks, speeds


def _rel(measured: float, true: float) -> float:
    return abs(measured / true - 1.0)


# ------------------------------------------------------------------ the renderer itself
def test_footprint_truth_is_the_ellipse_when_inside():
    # known answer: an ellipse well inside the field has area pi a b, length 2a + delta,
    # width 2b; the quadrature's midpoint rule on the chords is good to < 1e-5
    st = altgen.footprint_stats(np.array([200.0]), c0=60.0, a=80.0, b=30.0, delta=0.0,
                                n_s=512, n_c=128)
    assert st["area"][0] == pytest.approx(math.pi * 80 * 30, rel=1e-5)
    assert st["length"][0] == pytest.approx(160.0, rel=1e-12)
    assert st["width"][0] == pytest.approx(60.0, rel=1e-3)   # node spacing 60/20001
    # the acceleration zone sweeps the ellipse forward: + 2 b delta (Minkowski sum)
    sw = altgen.footprint_stats(np.array([200.0]), c0=60.0, a=80.0, b=30.0, delta=6.0,
                                n_s=512, n_c=128)
    assert sw["area"][0] == pytest.approx(math.pi * 80 * 30 + 60 * 6, rel=1e-5)
    # half out of the field (centre on the edge at -0.5 px): half the area
    half = altgen.footprint_stats(np.array([-0.5]), c0=60.0, a=80.0, b=30.0, delta=0.0,
                                  n_s=512, n_c=128)
    assert half["area"][0] == pytest.approx(0.5 * math.pi * 80 * 30, rel=1e-5)


def test_bead_grains_move_at_u_p_inside_and_are_still_ahead():
    # a grain keeps its texture coordinate s - D(s - s_c(t)); follow it by solving for s
    # at each t: inside the body its speed must be u_p, ahead of the zone 0
    u_f, u_p, delta, h = 3.0, 2.1, 4.0, 100.0
    s_src = 150.0                                   # the grain's texture coordinate
    t = np.linspace(0.0, 150.0, 301)
    s_grid = np.linspace(0.0, 600.0, 60001)
    pos = []
    for ti in t:
        d = altgen.bead_displacement(s_grid - (u_f * ti - h - delta), np.array(h),
                                     u_f=u_f, u_p=u_p, delta=delta)
        pos.append(np.interp(s_src, s_grid - d, s_grid))
    pos = np.asarray(pos)
    v = np.gradient(pos, t)
    xi = pos - (u_f * t - h - delta)
    body = (xi < h - 1) & (xi > -h + 1)
    ahead = xi > h + delta + 1
    assert body.sum() > 50 and ahead.sum() > 50
    # tolerance: 1e-3 px/frame; D is linear in the body and 0 ahead, so only round-off
    # of the interpolation on the 0.01 px grid remains
    np.testing.assert_allclose(v[body], u_p, atol=1e-3)
    np.testing.assert_allclose(v[ahead], 0.0, atol=1e-3)


def test_render_matches_open_frames_contract():
    raw, cal, truth = altgen.render_alt("beads", seed=1, shape=(96, 40), n_frames=30,
                                        look="raw12")
    assert raw.dims == ("t", "y", "x") and raw.dtype == np.uint16
    assert raw.chunks is not None                    # dask-backed, like open_frames
    assert raw.shape == (30, 96, 40)                 # "-y": down-slope along the rows
    assert raw.attrs["bit_depth"] == 12 and int(raw.max()) <= 4095
    assert int(raw.min()) >= 0 and float(raw.mean()) > altgen.LOOKS["raw12"].black
    for c in ("t", "y", "x", "frame"):
        assert {"units", "long_name"} <= set(raw[c].attrs)
    assert raw.attrs["fps"] == 1000.0 and isinstance(raw.attrs["source"], str)
    frames = cal.apply(raw)
    assert frames.sizes["x"] == 96 and frames.sizes["y"] == 40
    assert 0 < truth["t_start"] < truth["t_end"] <= 29 / 1000.0
    assert 0 < truth["centreline_y"] < 40 * 1e-4


# ----------------------------------------------------------------------- lateral stage
@pytest.mark.parametrize(("look", "kind"), _cases("count"))
def test_exactly_one_avalanche_is_tracked(look, kind):
    _, tracks, _ = _measured(look, kind)
    assert tracks.sizes["avalanche"] == 1


@pytest.mark.parametrize(("look", "kind", "name"), _size_cases())
def test_footprint_size_at_its_maximum(look, kind, name):
    truth, tracks, _ = _measured(look, kind)
    assert tracks.sizes["avalanche"] >= 1
    got = float(tracks[name].isel(avalanche=0))
    assert _rel(got, truth[name]) < TOL_SIZE, f"{name}: {got:.4g} vs truth {truth[name]:.4g}"


# --------------------------------------------------------------------- space-time stage
@pytest.mark.parametrize(("look", "kind"), _cases("u_f"))
def test_front_speed(look, kind):
    truth, _, speeds = _measured(look, kind)
    assert speeds.sizes["avalanche"] >= 1
    got = float(speeds["u_f"].isel(avalanche=0))
    assert _rel(got, truth["u_f"]) < TOL_UF, f"u_f {got:.4g} vs truth {truth['u_f']:.4g}"


@pytest.mark.parametrize(("look", "kind"), _cases("u_p"))
def test_particle_speed(look, kind):
    truth, _, speeds = _measured(look, kind)
    assert speeds.sizes["avalanche"] >= 1
    got = float(speeds["u_p"].isel(avalanche=0))
    assert _rel(got, truth["u_p"]) < TOL_UP, f"u_p {got:.4g} vs truth {truth['u_p']:.4g}"


@pytest.mark.parametrize("look", LOOK_NAMES)
def test_speed_intervals_hold_the_truth(look):
    # The 95 % intervals are the resampled ones widened by the estimators' systematic
    # 0.3 % in quadrature (spacetime._SYSTEMATIC). The streaks' bootstrap alone gave sand
    # u_p +-0.02-0.16 % on this renderer, whose truth the streak stage reads +0.07 to
    # +0.27 % off (6 looks x seeds 0-2, 2026-12-24): no interval held it. Sand only: the
    # beads' u_p reads 1-3.4 % off here, this renderer's aliased bead texture (above)
    truth, _, speeds = _measured(look, "sand")
    for v in ("u_f", "u_p"):
        lo, hi = (float(speeds[f"{v}_{e}"].isel(avalanche=0)) for e in ("low", "high"))
        assert lo <= truth[v] <= hi, f"{v}: truth {truth[v]:.5g} outside [{lo:.5g}, {hi:.5g}]"


@pytest.mark.parametrize(("look", "kind"), _cases("side"))
def test_side_of_u_p_over_u_f(look, kind):
    _, _, speeds = _measured(look, kind)
    assert speeds.sizes["avalanche"] >= 1
    ratio = float(speeds["u_p_over_u_f"].isel(avalanche=0))
    assert np.isfinite(ratio)
    assert (ratio > 1.0) == (kind == "sand"), f"u_p/u_f = {ratio:.3f} for {kind}"


@pytest.mark.parametrize(("look", "seed"), [("dark", 3), ("dark", 4), ("defocus", 1),
                                            ("defocus", 2), ("defocus", 4), ("defocus", 5)])
def test_front_speed_where_single_rows_barely_see_the_body(look, seed):
    # beads under a shadowed (dark) or blurred (defocus) flowing region: one row's motion
    # z-score stays near the noise in the body (the fraction of the band's rows that
    # moves is ~0.5 or ~0.01 where the band average saturates), and the rows' edge ran
    # along a streak at u_p: u_f read -15 to -30 % on dark 3, 4 and defocus 4, 5
    # (2026-12-14). On defocus 1 and 2 the band average's edge follows a streak too
    # (-30 %), and the rows' reads -10 % / -8 % depending on the sub-bands pooled: there
    # only the leading edge of all that moves is right. The front must still be the line
    # with static material ahead; same tolerance as above
    raw, cal, truth = altgen.render_alt("beads", seed=seed, shape=_shape(look),
                                        n_frames=N_FRAMES, look=look)
    frames = cal.apply(raw)
    speeds = spacetime.measure(frames, tracks=lateral.measure(frames))
    assert speeds.sizes["avalanche"] == 1
    got = float(speeds["u_f"].isel(avalanche=0))
    assert _rel(got, truth["u_f"]) < TOL_UF, f"u_f {got:.4g} vs truth {truth['u_f']:.4g}"


@pytest.mark.parametrize("kind", [
    pytest.param(k, marks=[pytest.mark.xfail(strict=True, reason=XFAIL[("fast", k, "u_p")])]
                 if ("fast", k, "u_p") in XFAIL else []) for k in KINDS])
def test_particle_speed_of_a_fast_front(kind):
    # 200 frames: the front crosses the field at 3.8 px/frame (0.38 m/s at 0.1 mm/px and
    # 1000 fps, well inside what the paper's set-up sees); same tolerance as above
    raw, cal, truth = _render("speckle", kind, n_frames=200)
    frames = cal.apply(raw)
    speeds = spacetime.measure(frames, tracks=lateral.measure(frames))
    assert speeds.sizes["avalanche"] >= 1
    assert _rel(float(speeds["u_f"].isel(avalanche=0)), truth["u_f"]) < TOL_UF
    got = float(speeds["u_p"].isel(avalanche=0))
    assert _rel(got, truth["u_p"]) < TOL_UP, f"u_p {got:.4g} vs truth {truth['u_p']:.4g}"


# --------------------------------------------------------------------------- no avalanche
@functools.cache
def _empty(look: str):
    """Calibrated frames of a scene without an avalanche, and their lateral result."""
    raw, cal, _ = _render(look, "sand", avalanche=False, n_frames=120)
    frames = cal.apply(raw)
    return frames, lateral.measure(frames)


# flicker (motion_only) and JPEG re-quantisation change static pixels from frame to frame;
# neither is an avalanche
@pytest.mark.parametrize("look", ["motion_only", "jpeg"])
def test_no_avalanche_lateral_finds_nothing(look):
    _, tracks = _empty(look)
    assert tracks.sizes["avalanche"] == 0


@pytest.mark.parametrize("look", [
    pytest.param(lk, marks=[pytest.mark.xfail(strict=True, reason=XFAIL[("empty", "spacetime")])]
                 if ("empty", "spacetime") in XFAIL else [])
    for lk in ("motion_only", "jpeg")])
def test_no_avalanche_spacetime_finds_nothing(look):
    frames, tracks = _empty(look)
    speeds = spacetime.measure(frames, tracks=tracks)
    assert speeds.sizes["avalanche"] == 0
    assert speeds.attrs.get("status") == "no avalanche"


# ------------------------------------------------------------------------------- pipeline
@pytest.mark.parametrize("kind", [
    pytest.param(k, marks=[pytest.mark.xfail(strict=True, reason=XFAIL[("analyze", k)])]
                 if ("analyze", k) in XFAIL else []) for k in KINDS])
def test_analyze_end_to_end(kind):
    look = "motion_only"          # no brightness cue, flicker: motion is all there is
    raw, cal, truth = _render(look, kind)   # same footage as the stage tests' motion_only
    res = granimg.analyze(raw, cal)
    assert res.sizes["avalanche"] == 1
    one = res.isel(avalanche=0)
    assert _rel(float(one["u_f"]), truth["u_f"]) < TOL_UF
    assert _rel(float(one["u_p"]), truth["u_p"]) < TOL_UP
    assert (float(one["u_p_over_u_f"]) > 1.0) == (kind == "sand")
    for name in SIZES:
        assert _rel(float(one[name]), truth[name]) < TOL_SIZE, name


@pytest.mark.parametrize("kind", ["sand", "beads"])
def test_analyze_steadies_a_shaken_camera(kind):
    # white sub-pixel shake (0.3 px rms each axis) with flicker: the stages alone break the
    # avalanche into pieces; analyze finds the shake, steadies the frames and measures as
    # on steady footage, to the same tolerances
    raw, cal, truth = _render("shaken", kind)
    res = granimg.analyze(raw, cal)
    assert res.attrs["steadied"] == 1 and res.attrs["shake_rms_px"] > 0.2
    assert res.sizes["avalanche"] == 1
    one = res.isel(avalanche=0)
    assert _rel(float(one["u_f"]), truth["u_f"]) < TOL_UF
    assert _rel(float(one["u_p"]), truth["u_p"]) < TOL_UP
    assert (float(one["u_p_over_u_f"]) > 1.0) == (kind == "sand")



# ------------------------------------------------------------- H.264 (MP4) footage
# H.264 (libx264) leaves static pixels exactly unchanged in most frames, so the maps' MAD
# is 0 and the threshold sits at its floor, and it refines blocks now and then by a few
# counts, also in a halo around and behind the avalanche. Before 2026-12-22 the lateral
# stage found 124 (sand) and 140 (beads) stationary "avalanches" beside the real one at crf
# 23, whose area read +24.5 / +19.2 %, and two in a clip with no avalanche at crf 18 and
# 28, to which the space-time stage gave velocities. The blocks peak at 0.03-0.5 of the
# video's body level and last a few frames (lateral._PEAK_MIN, min_frames, codec_floor).


def _h264(kind: str, tmp_path, *, crf: int = 23, avalanche: bool = True,
          n_frames: int = N_FRAMES) -> tuple:
    """The speckle look (seed SEED) written as H.264 MP4 by PyAV, read back by open_frames."""
    import av

    raw, cal, truth = _render("speckle", kind, avalanche=avalanche, n_frames=n_frames)
    a = np.asarray(raw.values)
    path = tmp_path / f"{kind}-{crf}.mp4"
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=1000)
        s.width, s.height, s.pix_fmt = a.shape[2], a.shape[1], "yuv420p"
        s.options = {"crf": str(crf), "threads": "1"}   # one thread: the same bits everywhere
        for f in a:
            rgb = np.repeat(f[..., None], 3, axis=-1).astype(np.uint8)
            for p in s.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return granimg.open_frames(path, fps=1000.0), cal, truth


@pytest.mark.parametrize("kind", KINDS)
def test_h264_footage_has_one_avalanche(kind, tmp_path):
    frames, cal, _ = _h264(kind, tmp_path)
    # the codec removed the sensor noise: the user is told
    with pytest.warns(granimg.FootageWarning, match="h264 codec removed the sensor noise"):
        tracks = lateral.measure(cal.apply(frames))
    assert tracks.sizes["avalanche"] == 1
    assert tracks.attrs["noise_free"] > 0.5


def test_no_codec_warning_on_uncompressed_footage():
    # the same look, uncompressed: its noise is measured (no floor), and noise-free
    # footage that no codec touched is not warned about either
    raw, cal, _ = _render("speckle", "sand", n_frames=60)
    with warnings.catch_warnings():
        warnings.simplefilter("error", granimg.FootageWarning)
        tracks = lateral.measure(cal.apply(raw))
        assert tracks.attrs["noise_free"] < 0.5 and tracks.attrs["codec_floor"] == 0.5
        clean = cal.apply(raw).copy(data=np.full(raw.shape, 100, np.uint8))
        assert lateral.measure(clean).attrs["noise_free"] == 1.0


@pytest.mark.parametrize("kind", KINDS)
def test_h264_footage_sizes(kind, tmp_path):
    # measured with the threshold at 0.3 of the bodies' level (codec_floor): sand +4.8 /
    # +1.5 / +1.6 %, beads +1.3 / -0.0 / +2.1 % (area, length, width; 2026-12-22); the
    # tolerance is this file's
    frames, cal, truth = _h264(kind, tmp_path)
    with pytest.warns(granimg.FootageWarning):
        tracks = lateral.measure(cal.apply(frames))
    assert tracks.attrs["codec_floor"] > 0.5
    for name in SIZES:
        got = float(tracks[name].isel(avalanche=0))
        assert _rel(got, truth[name]) < TOL_SIZE, f"{name} {got:.4g} vs {truth[name]:.4g}"


@pytest.mark.parametrize("crf", [18, 28])
def test_h264_footage_without_avalanche_finds_nothing(crf, tmp_path):
    # the clips where the old code found two stationary blocks and gave them velocities
    frames, cal, _ = _h264("sand", tmp_path, crf=crf, avalanche=False, n_frames=120)
    calibrated = cal.apply(frames)
    with warnings.catch_warnings():  # crf 28 removes the noise (see the next test)
        warnings.simplefilter("ignore", granimg.FootageWarning)
        tracks = lateral.measure(calibrated)
    assert tracks.sizes["avalanche"] == 0
    assert spacetime.measure(calibrated, tracks=tracks).attrs.get("status") == "no avalanche"


def test_h264_footage_speeds(tmp_path):
    # the space-time stage reads the band's motion, which the blocks' refinement barely
    # touches
    frames, cal, truth = _h264("sand", tmp_path)
    calibrated = cal.apply(frames)
    with pytest.warns(granimg.FootageWarning):
        tracks = lateral.measure(calibrated)
    speeds = spacetime.measure(calibrated, tracks=tracks)
    assert speeds.sizes["avalanche"] == 1
    assert _rel(float(speeds["u_f"].isel(avalanche=0)), truth["u_f"]) < TOL_UF
    assert _rel(float(speeds["u_p"].isel(avalanche=0)), truth["u_p"]) < TOL_UP


def test_h264_footage_analyze(tmp_path):
    # end to end: one avalanche with its speeds, and summary.json says how the lateral
    # stage saw the footage (the codec's floor, the noise-free frames)
    from granimg.output import read_summary, write_results

    frames, cal, truth = _h264("sand", tmp_path)
    with pytest.warns(granimg.FootageWarning):
        res = granimg.analyze(frames, cal)
    assert res.sizes["avalanche"] == 1
    assert _rel(float(res["u_f"].isel(avalanche=0)), truth["u_f"]) < TOL_UF
    write_results(res, tmp_path / "out", figures=False)
    footage = read_summary(tmp_path / "out")["footage"]
    assert footage["lateral_codec_floor"] > 0.5 and footage["lateral_noise_free"] > 0.5


# ------------------------------------------------- randomized sweep: cut and cropped clips
# A randomized sweep of this renderer (benchmarks/sweep.py, ids 0-399: material, look
# parameters, frame rate, scale, clip length and start, a window of the view, every
# down-slope axis; 2026-12-24) found gross space-time failures in 68 of 400 cases: the
# front on a streak at u_p in 32 (u_f -30 % beads, +40 % sand), u_f NaN in 11. The clips
# below are three causes of them; u_f within 3 %: the fixed code reads them within
# 1.5 %, a streak taken for the front is 30-40 % off (u_p/u_f is 0.7 or 1.4), so 3 %
# tells one from the other with twice the error seen, and a NaN fails it.
TOL_CUT = 0.03


def _cut_clip(kind: str, seed: int, look: altgen.Look, *, n_s: int, n_c: int, n_frames: int,
              fps: float, m_per_px: float, t: slice = slice(None), s: slice = slice(None),
              c: slice = slice(None)):
    """Calibrated frames of one altgen avalanche cut to the frames `t` and to a window of
    the view (`s` down-slope, `c` across, calibrated px), coords from 0 as a cropped
    recording's; and the truth."""
    shape = (n_c, n_s) if look.downslope[1] == "x" else (n_s, n_c)
    raw, cal, truth = altgen.render_alt(kind, seed=seed, shape=shape, n_frames=n_frames,
                                        fps=fps, m_per_px=m_per_px, look=look)
    fr = cal.apply(raw).isel(t=t, x=s, y=c)
    fr = fr.assign_coords(x=np.arange(fr.sizes["x"]) * m_per_px,
                          y=np.arange(fr.sizes["y"]) * m_per_px)
    fr["x"].attrs.update(units="m", long_name="down-slope distance")
    fr["y"].attrs.update(units="m", long_name="cross-slope distance")
    return fr.compute(), truth


def _front_of(frames) -> tuple[float, float]:
    speeds = spacetime.measure(frames, tracks=lateral.measure(frames))
    assert speeds.sizes["avalanche"] == 1
    return float(speeds["u_f"][0]), float(speeds["u_p_over_u_f"][0])


def test_issue_front_after_it_left_the_view():
    # beads, the clip starting mid-passage and running on after the front has left the
    # view (sweep case 89): the dense edge of the frames after it ran along the drops
    # at streaks of the body still passing, and the line through them at the grains'
    # speed: u_f -30.2 %, regime wrong. No edge points after the moving body has reached
    # the down-slope end of the view (spacetime._front_in_view)
    look = altgen.Look(grain_px=3.4, flow_gain=0.7, flow_contrast=0.92, gradient=0.36,
                       subframes=3, bit_depth=12, read_noise=0.02, downslope="-x")
    frames, truth = _cut_clip("beads", 575777, look, n_s=467, n_c=121, n_frames=353,
                              fps=2000.0, m_per_px=3.6e-4, t=slice(147, None))
    u_f, ratio = _front_of(frames)
    assert _rel(u_f, truth["u_f"]) < TOL_CUT, f"u_f {u_f:.4g} vs truth {truth['u_f']:.4g}"
    assert ratio < 1.0


@pytest.mark.parametrize(("kind", "seed", "look", "geometry"), [
    # sand under a defocused, motion-blurred, flickering lamp, the clip starting with
    # the avalanche in view (sweep case 9): u_f +40.2 % (= u_p). Was a strict xfail
    # (2026-12-24): with the track's centre 0.4 px off, both the band rows' line (+39 %)
    # and the plot's (+1.4 %, ahead / behind 0.65: grains thrown ahead) were rejected
    # and pass 1's coarse line was used (+5.98 %); the plot's line, which stays within
    # the narrow band behind that line (spacetime._near_behind), now refines it: +1.4 %
    pytest.param("sand", 870249,
                 altgen.Look(grain_px=3.1, flow_gain=1.15, flow_contrast=1.03, gradient=0.37,
                             flicker=0.05, blur_px=1.5, subframes=3, read_noise=0.04,
                             downslope="-y"),
                 dict(n_s=259, n_c=69, n_frames=118, fps=2000.0, m_per_px=5.7e-5,
                      t=slice(17, None)), id="sand-defocus"),
    # beads, defocused and JPEG-compressed (sweep case 33, its look as drawn: rounded to
    # two digits the old code happened to read it right): u_f -29.8 % (= u_p)
    pytest.param("beads", 443642,
                 altgen.Look(grain_px=3.7978283049138035, flow_gain=0.85,
                             flow_contrast=0.953268762332909, gradient=0.14364932824412532,
                             blur_px=1.5, subframes=3, jpeg_quality=75, read_noise=0.02,
                             downslope="-x"),
                 dict(n_s=353, n_c=103, n_frames=142, fps=1000.0, m_per_px=5.5e-5),
                 id="beads-jpeg"),
])
def test_issue_front_on_a_bright_streak(kind, seed, look, geometry):
    # a level above the body's median (spacetime._straightest_level) gave the straighter
    # edge: that of a bright streak, a material line, straighter than the front's
    # grain-scale wander. A line at the grains' speed is searched again at the median
    # level (spacetime._streak_like)
    frames, truth = _cut_clip(kind, seed, look, **geometry)
    u_f, ratio = _front_of(frames)
    assert _rel(u_f, truth["u_f"]) < TOL_CUT, f"u_f {u_f:.4g} vs truth {truth['u_f']:.4g}"
    assert (ratio > 1.0) == (kind == "sand")


def _assert_front_of_sweep_case(case_id: int, tol: float) -> None:
    """Sweep case `case_id`'s u_f within `tol` of the truth, and the side of u_p / u_f
    that of its material (sand > 1, beads < 1)."""
    sweep = sweep_module()
    p = sweep.draw(case_id)
    frames, truth = sweep.render(p)
    u_f, ratio = _front_of(frames)
    assert _rel(u_f, truth["u_f"]) < tol, f"u_f {u_f:.4g} vs truth {truth['u_f']:.4g}"
    assert (ratio > 1.0) == (p["kind"] == "sand")


def _assert_one_track_of_its_size(frames, truth) -> None:
    """One track, its area_max within 10 % (the sweep's "size off" mark)."""
    tracks = lateral.measure(frames)
    assert tracks.sizes["avalanche"] == 1
    assert _rel(float(tracks["area_max"][0]), truth["area_max"]) < 0.10


@pytest.mark.parametrize("case_id", [34, 25])
def test_issue_faint_noisy_body_is_one_avalanche(case_id):
    # sweep cases 34 (sand, read noise 0.04, 3-subframe blur, 500 fps) and 25 (beads, the
    # same): the bodies still stood under lateral._BODY_MIN after one larger scale and
    # broke into 7 and 9 tracks, the largest 88 % and 76 % small. A second larger scale:
    # one track each, area -4.3 % and -1.8 % (tolerance 10 %, the sweep's "size off"
    # mark: a fragment is off by 70-90 %). The clip and its truth as the sweep draws them
    _assert_one_track_of_its_size(*sweep_clip(case_id))


@pytest.mark.parametrize("case_id", [73, 256, 110])
def test_issue_large_avalanche_is_one_track(case_id):
    # sweep cases 73 (beads, 3-subframe blur, flicker 0.1), 256 (sand, read noise 0.04)
    # and 110 (beads, defocused): the avalanche spans the view's width and covers 25-45 %
    # of the frame in mid-passage. Its samples inflated the frame's MAD (the threshold
    # 2-6x that of the noise alone) while too little of the frame was covered for the
    # quiet tiles' test, the body fell under the threshold for 10-20 frames and the track
    # broke: 3, 2 and 2 tracks, the largest -1.2, -78 and -3.6 % (the sweep's "spurious").
    # The static level and noise now leave out the samples above the threshold
    # (lateral._clipped_median_mad): one track each, area +0.3, +3.4, -3.6 %. Tolerance
    # 10 %, the sweep's "size off" mark (a fragment is off by 30-90 %)
    _assert_one_track_of_its_size(*sweep_clip(case_id))


@pytest.mark.parametrize("case_id", [41, 100, 97])
def test_issue_faint_body_of_a_short_clip_is_seen(case_id):
    # sweep cases 41 (beads, the clip ending before the avalanche leaves: its front in
    # view 60 frames), 100 (beads, 54 frames) and 97 (sand, starting mid-passage, 40
    # frames), blurred or noisy: the moving body is a third of the space-time plot, so
    # it pulled the plot's median and MAD of the motion energies 2-3 times above the
    # still bed's, the body's z-scores fell under 5 but for its strongest streaks, and
    # the front line followed one: u_f -30.6, -31.0 and -37.4 % (u_f = u_p, regime
    # wrong on both bead clips). The centre band's indicator is now scored against the
    # still background's own peak (spacetime._still_level_sigma): -0.4, -0.3, -1.0 %.
    # u_f within TOL_CUT; the side of u_p / u_f as the material's
    _assert_front_of_sweep_case(case_id, TOL_CUT)


@pytest.mark.parametrize("case_id", [43, 109])
def test_issue_rough_line_that_crosses_the_front(case_id):
    # sweep cases 43 and 109 (beads, the front in view 57 and 38 frames): the band rows'
    # lines were right (u_f +1.0, -0.6 %) but the rows barely saw the body
    # (spacetime._rows_line_ok), the plot found no line or one with moving grains ahead,
    # and pass 1's rough line replaced them: it runs along a streak at the grains'
    # speed, ahead of the front early in the clip and behind it late, with static
    # material ahead on average (the plot's indicator ahead / behind 0.26, 0.37) but not
    # in its later stretches (0.00, 0.045 and 202 in the thirds of 43, 0.043, 0.51 and 0.46 in
    # those of 109, the test's bound 0.45): u_f -39.9 and -32.8 %, regime wrong.
    # A replacement line needs static material ahead in every stretch of the clip
    # (spacetime._static_ahead). u_f within TOL_CUT; the side of u_p / u_f as beads'
    _assert_front_of_sweep_case(case_id, TOL_CUT)


@pytest.mark.parametrize("case_id", [21, 81])
def test_issue_radon_line_that_crosses_the_front(case_id):
    # sweep cases 21 and 81 (sand, the front in view 56 and 40 frames): the band rows'
    # edge points lay on the front (their robust line +2.2, -0.7 %), but the Radon slope
    # of the ridge image followed a streak's drop across it: u_f +10.1, +28.0 %, and the
    # line passed the rows' tests (spacetime._rows_line_ok). In the first third of the
    # clip it had the moving body ahead (the plot's indicator ahead / behind 0.83, 1.30,
    # the bound 0.45). A rows' line needs static material ahead in every stretch of the
    # clip (spacetime._static_ahead), else the robust line through its points replaces
    # it where that has: +2.2, -0.7 %. u_f within 5 % (the sweep's "u_f off" mark: the
    # streak lines were 10-28 % off), the side of u_p / u_f as sand's
    _assert_front_of_sweep_case(case_id, 0.05)


def test_issue_line_behind_a_streak_where_both_were_seen():
    # sweep case 50 (beads, 56 frames, a window across, flicker 0.1): the band rows'
    # line along a streak (u_f -28.5 %, seen in the clip's last 30 frames) was rejected;
    # the plot's line (-0.9 %, static ahead) was not taken because, the two lines
    # extrapolated over the whole plot, it did not lead the streak's, and pass 1's
    # coarse line was used: -10.2 %. The lines are compared where both were seen
    # (spacetime._front_leads), and the plot's line refines the coarse one
    # (spacetime._near_behind): -0.85 %. u_f within TOL_CUT, the side of u_p / u_f as
    # beads'
    _assert_front_of_sweep_case(50, TOL_CUT)


@pytest.mark.parametrize("case_id", [193, 189, 115, 169])
def test_issue_every_candidate_line_at_the_grains_speed(case_id):
    # sweep cases 193 (beads, 97 frames), 189 (sand, 69 frames, defocused), 115 (beads,
    # flicker 0.1, JPEG) and 169 (beads, 3-subframe blur): the motion indicator sees
    # little of the body but its strongest streaks, and every line searched on it (the
    # band rows', the plot's, pass 1's rough one) ran along a streak: u_f -28.4, +39.9,
    # -31.2, -29.3 % (= u_p; 169's u_p NaN behind it), regimes wrong. The columns'
    # arrivals (spacetime._arrival_line: each column's first change from its still
    # state, which no streak inside the body moves) lie on the front's line: -0.41,
    # -0.12, -0.40, -0.44 %, taken where the front line moves with the grains or has no
    # u_p behind it (spacetime._arrival_instead). u_f within TOL_CUT; the side of
    # u_p / u_f as its material's
    _assert_front_of_sweep_case(case_id, TOL_CUT)


def test_issue_front_line_ahead_of_all_change():
    # sweep case 178 (beads, the clip ending early, defocused, 3-subframe blur): the band
    # rows' line (u_f -23.5 %, no u_p behind it) lay ahead of the columns' arrivals, with
    # unchanged columns on both sides of it, and so was not led by the arrivals' line
    # (-0.02 %). A line with no change behind it is no front
    # (spacetime._unchanged_ahead): the arrivals' line replaces it. u_f within TOL_CUT;
    # the side of u_p / u_f as beads'
    _assert_front_of_sweep_case(178, TOL_CUT)


_SAND_FRONT_LEFT = {
    # sweep case: (u_f of main 4acf013, what its arrivals' line reads, what was measured)
    294: "+5.1 % at 4acf013, +10.5 % since the plot's line replaces a rows' line with "
         "the body ahead (the true front's own line has moving grains ahead in its last "
         "third, 0.64: every line clean ahead is too fast); arrivals' line itself +12.6 % "
         "(thrown grains' early arrivals)",
    356: "-7.5 %; arrivals' line +1.4 %, not leading it; unchanged columns ahead (0.0)",
}


@pytest.mark.parametrize("case_id", [
    pytest.param(c, marks=[pytest.mark.xfail(strict=True, raises=AssertionError,
                                             reason=f"issue 5, sweep case {c}: u_f {r}")])
    for c, r in _SAND_FRONT_LEFT.items()] + [291, 101, 375, 196, 266, 213, 261])
def test_issue_sand_front_of_sweep_case(case_id):
    # the nine sand u_f failures left on the 400-case sweep of main 4acf013 (2026-12-24,
    # benchmarks/sweep.py --n 400): the band rows' or the plot's line, not at the grains'
    # speed, 5-34 % off. 291 (+13.6 %: the arrivals' line +0.3 %, the line with the body
    # ahead in its first third, 0.79 by lasting change) read +3.6 % since the pooled
    # sub-bands' edges are their speed's area edges (spacetime._area_edge), no longer an
    # xfail, and +0.0 % since an aliased body speed pools no sub-bands (uf13,
    # test_spacetime.py::test_issue_fast_coarse_sand_front_with_aliased_body_speed). 101 (+6.3 %: the
    # arrivals' line -1.3 %, not leading it) reads -1.0 % since pass 1 keeps a rough line
    # of 8-15 frames inside the view (spacetime._ROUGH_MIN_FRAMES, was 16): its first try,
    # against the plot's median and MAD, now gives one (9 frames), where only the second,
    # against the background's peak, gave one (42 frames) and the front searched about it
    # read +6.3 %; no longer an xfail, a side effect, and its interval is +-15 % wide.
    # 375 (-17.8 %: the arrivals' line -0.7 %, the line with the body on both sides in two
    # thirds, 0.84-0.93 by lasting change) reads -1.0 % since the plot's own line replaces
    # a rows' line with the moving body ahead in most thirds where the plot's has clearly
    # less (spacetime._PLOT_CLEARER, made for case 272's band rows); no longer an xfail.
    # 196 (-33.7 %: the line with more motion ahead than behind in two thirds, 1.42 and
    # 1.35, the arrivals' line refused by thrown grains) and 266 (+19.2 %: 3.46 in its
    # first third) read -0.4 and +2.3 % since the line through the columns' persistent
    # arrivals (spacetime._persistent_line: the first frame from which a column keeps
    # moving for most of 16 px of front travel, which a thrown grain does not do) replaces
    # a line with at least as much motion ahead as behind in some third, where their
    # intervals of u_f are apart (spacetime._persistent_instead); no longer xfails.
    # 213 (-13.1 %: the plot's line, ahead / behind 0 / 6.6e-5, taken over the band
    # rows' line, -0.8 %, that the plot's indicator, 0 on both its sides in every third,
    # refused as 0 is not below 1.5 x 0) reads +3.9 % (interval -19.9..+27.8 %, the
    # sub-bands now pooled) since the verdicts are taken against the still background's
    # peak where the plot's statistics see no motion behind the line
    # (spacetime._blind: the body fills most of the plot); no longer an xfail.
    # 261 (-8.5 %: the arrivals' line -6.4 %) reads +0.8 % since the lateral stage reads
    # a cornered flank's extreme (lateral._edge_spans, 2026-12-25), and the space-time
    # band follows the track's extents; a side effect, no longer an xfail.
    # Of the three left (now two), none has a line with as much motion ahead as behind: the
    # persistent line reads 261 -1.4 % and 356 +3.6 % (their intervals overlap the
    # taken lines': -8.5 % +-7.4, -7.5 % +-32), 294 +12.6 % (the blurred grains thrown
    # ahead keep their columns moving).
    # Tried (uf5, not kept): taking the arrivals' line where the front
    # has the body on both sides by the columns' lasting change (changed for 8 frames on,
    # ahead / behind >= 0.75 in some third) fixed 196, 291, 375 on the sweep with nothing
    # else moved, but the project's sand preset's right fronts (150-frame clip, seeds
    # 0-15) read 0.52-0.97 there too, and its arrivals' lines -20 / +27 %. u_f within
    # 5 % (the sweep's "u_f off" mark); the side of u_p / u_f as sand's
    _assert_front_of_sweep_case(case_id, 0.05)


def test_issue_pooled_edges_after_the_front_left():
    # sweep case 396 (beads, the clip starting mid-passage, its front in view 22 frames
    # before it leaves): the band's own edge ended when the body reached the end of the
    # view (spacetime._front_in_view), but the sub-bands pooled, whose speed is too faint
    # to tell that, kept edge points for 8 frames more at the view's end, and the pooled
    # line ran at the grains' speed: u_f -33.3 %, regime wrong. The pooled points are
    # kept in the band's frames with its front in view only: +2.6 % (the band's own edge
    # +0.6 %). u_f within 5 % (the sweep's "u_f off" mark; a line at the grains' speed
    # is 30 % off), the side of u_p / u_f as beads'
    _assert_front_of_sweep_case(396, 0.05)


def test_issue_clip_mostly_avalanche():
    # sand, the clip cut to 117 frames and a window in which the body fills most of the
    # space-time plot (sweep case 37): pass 1's statistics (the plot's median and MAD)
    # were the body's, its z-scores near 0, and no front was found: u_f NaN. The
    # background's own peak (spacetime._background_sigma) is tried when no front is
    # found so. Was a strict xfail (2026-12-24): the front was right only for band widths
    # of 61-67 px, and the lateral stage's second larger scale had moved the track's
    # width out of that window (u_f +26.9 %); with the centre band's indicator against
    # the still peak every width of 21-87 px reads -3.6..+4.0 % (the 16 px a quarter of
    # a narrower track would give: +15.2 %), and with the threshold that leaves the
    # avalanche's own samples out (lateral._clipped_median_mad) the track's band reads
    # -0.42 %
    look = altgen.Look(grain_px=1.95, flow_gain=1.3, flow_contrast=0.79, gradient=0.18,
                       flicker=0.05, blur_px=1.5, subframes=3, read_noise=0.005,
                       downslope="+y")
    frames, truth = _cut_clip("sand", 704153, look, n_s=260, n_c=99, n_frames=244,
                              fps=2000.0, m_per_px=2.14e-4, t=slice(31, 148),
                              s=slice(7, 210))
    u_f, ratio = _front_of(frames)
    assert _rel(u_f, truth["u_f"]) < TOL_CUT, f"u_f {u_f:.4g} vs truth {truth['u_f']:.4g}"
    assert ratio > 1.0


@pytest.mark.parametrize("case_id", [134, 22, 341])
def test_issue_avalanche_under_its_inflated_threshold_is_one_track(case_id):
    # sweep cases 134 (beads, a 63 px strip the avalanche fills across, 3-subframe blur),
    # 22 (beads, read noise 0.04, 3-subframe blur) and 341 (beads, JPEG q75, flow contrast
    # 0.64): ~40 % covered in mid-passage, the avalanche's map spreads from the static
    # level upward and lifts the frame's threshold 3-4x, above all of its own samples, so
    # that leaving out the samples above the threshold removes none, the body fell under
    # it and the track broke: 2 tracks each, areas -2.4, -13.7, -16.0 %. Such frames
    # (the samples' upper side spread > lateral._SKEW x the lower one) are now clipped at
    # lateral._SKEW_CLIP sigmas: one track each, areas -3.2, -1.2, -1.5 %. Tolerance
    # 10 %, the sweep's "size off" mark (a fragment is off by 30-90 %)
    _assert_one_track_of_its_size(*sweep_clip(case_id))
