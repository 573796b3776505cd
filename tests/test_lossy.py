"""granimg._lossy: footage from a lossy inter-frame codec told from its pixels alone, and
the lateral stage's use of it when the footage arrives without its codec's name (frames
exported from an MP4 to an image sequence, or decoded elsewhere).

The footage is the independent renderer's (``tests/altgen.py``) speckle look, small, or the
project generator's noise-free camera, coded in memory by PyAV's libx264
(``tests/blindgen.py``'s ``_h264``, as the blind renderer does) or written by cv2's MPEG-4
encoders and read back.
"""

from __future__ import annotations

import functools
import sys
import warnings
from pathlib import Path

import cv2
import dask.array as da
import numpy as np
import pytest
import xarray as xr

sys.path.insert(0, str(Path(__file__).resolve().parent))
import altgen
import blindgen

import granimg
from granimg import _lossy, lateral

SEED = 20261225
SHAPE = (96, 320)   # non-square; long down-slope
N_FRAMES = 90


@functools.cache
def _raw(kind: str = "sand", *, noise: bool = True) -> tuple:
    """(frames (t, y, x) ndarray, calibration, truth) of a small clip: the independent
    renderer's speckle look (shot and read noise), or noise-free: the project
    generator's ideal sensor (only rounding; no truth)."""
    if noise:
        raw, cal, truth = altgen.render_alt(kind, seed=SEED, shape=SHAPE, n_frames=N_FRAMES,
                                            look="speckle", chunks=None)
        return np.asarray(raw.values), cal, truth
    from synthetic.case import make_case

    case = make_case(kind, seed=SEED % 1000, noise="clean", laser=False, n_frames=N_FRAMES)
    return np.asarray(case.frames.values), case.calibration, None


def _cv2_coded(a: np.ndarray, fourcc: str, tmp_path) -> np.ndarray:
    """`a` written by cv2.VideoWriter with `fourcc`, decoded back by cv2."""
    path = str(tmp_path / f"clip-{fourcc}.avi")
    w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*fourcc), 100.0,
                        (a.shape[2], a.shape[1]), False)
    assert w.isOpened(), fourcc
    for f in a:
        w.write(f)
    w.release()
    cap = cv2.VideoCapture(path)
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        out.append(f[..., 0])
    return np.stack(out)


# ------------------------------------------------------------------ the detector alone


@pytest.mark.parametrize("noise", [True, False], ids=["noisy", "noise-free"])
@pytest.mark.parametrize("crf", [17, 23, 28])
def test_detects_h264(crf, noise):
    a, _, _ = _raw(noise=noise)
    ev = _lossy.interframe_evidence(blindgen._h264(a, crf))
    assert ev.lossy, ev
    assert ev.phase == (0, 0)   # the encoder's grid starts at the frame's corner


@pytest.mark.parametrize("fourcc", ["mp4v", "XVID"])
def test_detects_mpeg4(fourcc, tmp_path):
    a, _, _ = _raw(noise=False)
    ev = _lossy.interframe_evidence(_cv2_coded(a, fourcc, tmp_path))
    assert ev.lossy and ev.phase == (0, 0), ev


def test_detects_h264_cropped_and_flipped():
    # the grid moves with a crop and a flip (calibration turns frames down-slope): every
    # phase is tried
    a, _, _ = _raw()
    coded = blindgen._h264(a, 23)[:, 3:, ::-1][:, :, 2:]
    ev = _lossy.interframe_evidence(coded)
    assert ev.lossy, ev
    assert ev.phase == ((0 - 3) % 4, (SHAPE[1] - 1 - 2 + 1) % 4)


def _raw_variants():
    noisy, _, _ = _raw()
    clean, _, _ = _raw(noise=False)
    ny, nx = clean.shape[1] // 2 * 2, clean.shape[2] // 2 * 2
    binned = clean[:, :ny, :nx].astype(np.uint16).reshape(
        clean.shape[0], ny // 2, 2, nx // 2, 2).sum(axis=(2, 4))
    banded = clean.copy()
    banded[:, :30] = 0           # a black band
    banded[:, :, -40:] = 255     # a saturated one
    return {
        "noisy": noisy,
        "noise-free": clean,
        "noise-free 16 bit": clean.astype(np.uint16) * 257,
        "noise-free float": clean.astype(np.float32) / 255,
        "noise-free binned": binned,
        "noise-free clipped": np.minimum(clean, np.percentile(clean, 60)).astype(np.uint8),
        "noise-free bands": banded,
        "noisy jpeg (intra-only)": np.stack(
            [cv2.imdecode(cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 75])[1], 0)
             for f in noisy]),
        "still": np.repeat(clean[:1], 20, axis=0),
        "two frames": clean[:2],
    }


RAW_VARIANTS = ("noisy", "noise-free", "noise-free 16 bit", "noise-free float",
                "noise-free binned", "noise-free clipped", "noise-free bands",
                "noisy jpeg (intra-only)", "still", "two frames")


@pytest.mark.parametrize("name", RAW_VARIANTS)
def test_raw_footage_is_not_taken_for_coded(name):
    ev = _lossy.interframe_evidence(_raw_variants()[name])
    assert not ev.lossy, ev
    # a noise-free render leaves its still parts unchanged too: the runs are there, but
    # their ends fall on any pixel (measured 0.25-0.31 on three renderers; see _SHARE_MIN)
    if name in ("noise-free", "noise-free 16 bit", "noise-free float", "noise-free bands"):
        assert ev.n_ends > 200 and ev.share < _lossy._SHARE_MIN


def test_project_generator_clean_is_not_taken_for_coded():
    from synthetic.case import make_case

    for preset in ("sand", "beads"):
        case = make_case(preset, noise="clean", laser=False, n_frames=60)
        ev = _lossy.interframe_evidence(case.frames)
        assert not ev.lossy and ev.n_ends > 100, (preset, ev)


def test_real_camera_files_are_not_taken_for_coded(footage_dir):
    for name in ("cine_781.cine", "beam.mraw"):
        ev = _lossy.interframe_evidence(granimg.open_frames(footage_dir / name))
        assert not ev.lossy, (name, ev)


def test_reads_only_the_sampled_frames():
    # a few frames, not a pass over the video: 2 x n_pairs frames of a lazy array
    a, _, _ = _raw()
    read: list[int] = []

    def frame(block_info=None):
        read.append(block_info[None]["array-location"][0][0])
        return a[block_info[None]["array-location"][0][0]][None]

    lazy = da.map_blocks(frame, dtype=a.dtype, chunks=((1,) * len(a), a.shape[1], a.shape[2]))
    ev = _lossy.interframe_evidence(xr.DataArray(lazy, dims=("t", "y", "x")), n_pairs=5)
    assert not ev.lossy
    assert len(read) == 10 and len(set(read)) == 10


# --------------------------------------------------------------------- in the lateral stage


def test_the_codec_attr_still_decides():
    a, _, _ = _raw()
    coded = xr.DataArray(blindgen._h264(a, 23), dims=("t", "y", "x"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # no inference, so no warning
        assert not lateral._interframe_lossy(coded.assign_attrs(codec="rawvideo"))
        assert lateral._interframe_lossy(
            xr.DataArray(a, dims=("t", "y", "x"), attrs={"codec": "h264"}))
    with pytest.warns(granimg.FootageWarning, match=r"^clip\.png: no codec recorded, but"):
        assert lateral._interframe_lossy(coded.assign_attrs(source="clip.png"))


#: area / length / width within 8 % of the truth: the lateral stage's own bound on coded
#: footage (its FootageWarning: the threshold at 0.3 of the bodies' level reads sizes up to
#: ~8 % large; measured -0.4 to +8 % on this renderer, see lateral._PEAK_MIN)
TOL_CODED = 0.08


@pytest.mark.parametrize("kind", ["sand", "beads"])
def test_issue_h264_footage_without_codec_name_sizes(kind):
    # H.264 (libx264 crf 23) decoded without its codec's name (an exported image
    # sequence): the sizes are those the name gives. Before 2026-12-25 the codec went
    # unseen and the threshold sat at its floor under the codec's refreshed blocks: area /
    # length / width read +19.9 / +16.1 / +10.2 % (sand), +22.7 / +16.4 / +9.5 % (beads);
    # now +5.9 / +3.0 / +3.3 % and +3.5 / +0.9 / +2.0 %, as with attrs["codec"] = "h264"
    raw, cal, truth = altgen.render_alt(kind, seed=20261213, shape=(128, 512), n_frames=260,
                                        look="speckle", chunks=None)
    coded = raw.copy(data=blindgen._h264(np.asarray(raw.values), 23))
    coded.attrs["source"] = "frames/*.png"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = lateral.measure(cal.apply(coded))
    said = [str(w.message) for w in caught if "no codec recorded" in str(w.message)]
    assert len(said) == 1 and said[0].startswith("frames/*.png: ") and "\n" not in said[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", granimg.FootageWarning)
        named = lateral.measure(cal.apply(coded.assign_attrs(codec="h264")))
    assert got.attrs["codec_floor"] == named.attrs["codec_floor"] > 0.5
    for name in ("area_max", "length_max", "width_max"):
        value = float(got[name].isel(avalanche=0))
        assert value == float(named[name].isel(avalanche=0)), name
        assert abs(value / truth[name] - 1) < TOL_CODED, f"{name} {value:.4g} vs {truth[name]:.4g}"


def test_marked_records_the_verdict_once():
    a, _, _ = _raw()
    raw = xr.DataArray(a, dims=("t", "y", "x"))
    assert raw.attrs == {}
    assert _lossy.marked(raw).attrs["interframe_lossy"] == 0
    named = raw.assign_attrs(codec="h264")
    assert _lossy.marked(named) is named                 # the name decides: nothing added
    coded = xr.DataArray(blindgen._h264(a, 23), dims=("t", "y", "x"))
    with pytest.warns(granimg.FootageWarning, match="no codec recorded"):
        once = _lossy.marked(coded)
    assert once.attrs["interframe_lossy"] == 1 and "interframe_lossy" not in coded.attrs
    with warnings.catch_warnings():
        warnings.simplefilter("error")                    # told once, not again
        assert lateral._interframe_lossy(once)


def test_issue_h264_shaken_footage_without_codec_name_analyze():
    # a shaken camera: analyze steadies the frames first, by interpolation, which leaves no
    # pixel exactly unchanged; the codec is told from the frames as they came. Before
    # 2026-12-25 (even with the detector inside the lateral stage) it went unseen here
    raw, cal, _ = altgen.render_alt("sand", seed=SEED, shape=(128, 512), n_frames=200,
                                    look="shaken", chunks=None)
    coded = raw.copy(data=blindgen._h264(np.asarray(raw.values), 23))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = granimg.analyze(coded, cal)
    assert sum("no codec recorded" in str(w.message) for w in caught) == 1
    assert res.attrs["steadied"] == 1 and res.attrs["lateral_codec_floor"] > 0.5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", granimg.FootageWarning)
        named = granimg.analyze(coded.assign_attrs(codec="h264"), cal)
    for name in ("area_max", "length_max", "width_max", "u_f", "u_p"):
        assert float(res[name][0]) == float(named[name][0]), name
