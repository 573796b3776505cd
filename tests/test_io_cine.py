"""Phantom .cine reader: the real camera file, round trips of every mode, bad headers."""

from __future__ import annotations

import hashlib
import json
import struct
from datetime import UTC, datetime

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage as ndi

import granimg.io as gio
from granimg.errors import FootageError
from granimg.io._common import unpack_10bit, unpack_12bit
from granimg.io.cine import CFA_PATTERNS, LINEARISE_10BIT, SETUP
from synthetic import writers


def _sha(frame: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(frame).astype(frame.dtype.newbyteorder("<")).tobytes()).hexdigest()


def test_real_cine_matches_reference(footage_dir):
    ref = json.loads((footage_dir / "reference.json").read_text())["cine_781"]
    f = gio.open_frames(footage_dir / "cine_781.cine")
    assert list(f.shape) == ref["shape"] and str(f.dtype) == ref["dtype"]
    assert f.attrs["fps"] == ref["frame_rate"]
    assert [_sha(x) for x in f.values] == ref["sha256_per_frame"]
    assert float(f.mean()) == pytest.approx(ref["mean"], rel=1e-12)  # float64 sum of 1e6 ints
    # FORMATS.md: FirstImageNo -5417, RealBPP 12, ShutterNs 10000
    np.testing.assert_array_equal(f["frame"].values, np.arange(-5417, -5417 + 15))
    assert f.attrs["bit_depth"] == 12
    assert f.attrs["exposure_s"] == pytest.approx(10e-6, rel=1e-12)
    # reference: 2019-02-26 23:17:26 + 0.5256290005054325 s (pims)
    assert f.attrs["trigger_time"].startswith("2019-02-26T23:17:26.525629")
    assert f.attrs["trigger_time"].endswith("Z")
    assert f.attrs["black_level"] == 64 and f.attrs["white_level"] == 4064


def test_real_cine_time_stamps(footage_dir):
    f = gio.open_frames(footage_dir / "cine_781.cine")
    # reference: first frame stamped 2019-02-26 23:17:25 + 0.9239562859293073 s
    first = datetime(2019, 2, 26, 23, 17, 25, tzinfo=UTC).timestamp() + 0.9239562859293073
    got = f.attrs["trigger_time_unix_s"] + float(f["time_from_trigger"][0])
    assert got == pytest.approx(first, abs=1e-6)  # float64 of ~1.5e9 s: ~2e-7 s resolution


def test_real_cine_scaled(footage_dir):
    f = gio.open_frames(footage_dir / "cine_781.cine", scale=True)
    raw = gio.open_frames(footage_dir / "cine_781.cine").values
    assert f.dtype == np.float32
    np.testing.assert_allclose(f.values, (raw - 64.0) / (4064.0 - 64.0), rtol=1e-6)  # float32


@pytest.mark.parametrize(
    ("dtype", "packing", "high"),
    [(np.uint8, None, 256), (np.uint16, None, 65536), (np.uint16, "12bit", 4096), (np.uint16, "10bit", None)],
)
def test_round_trip(tmp_path, rng, dtype, packing, high):
    shape = (7, 6, 10)  # non-square; 60 px: a multiple of 4 for packed 10-bit
    if packing == "10bit":
        a = LINEARISE_10BIT[rng.integers(0, 1024, shape)]
    else:
        a = rng.integers(0, high, shape).astype(dtype)
    p = writers.write_cine(tmp_path / "a.cine", a, fps=1234.5, packing=packing, first_image_no=-3,
                           exposure_s=2e-4)
    f = gio.open_frames(p, chunks=3)
    assert f.dtype == dtype
    np.testing.assert_array_equal(f.values, a)
    assert f.attrs["fps"] == 1234.5  # exact: dFrameRate, not the integer FrameRate
    assert f.attrs["frame_rate_int"] in (1234, 1235)
    np.testing.assert_array_equal(f["frame"].values, np.arange(-3, 4))
    assert f.attrs["bit_depth"] == (8 if dtype == np.uint8 else 12 if packing else 16)
    assert f.attrs["exposure_s"] == pytest.approx(2e-4, rel=1e-12)
    np.testing.assert_allclose(f["exposure"].values, 2e-4, rtol=0, atol=2.0**-33)  # rounded to 2**-32 s
    # TIME64 stamps: 2**-32 s resolution, float64 of ~1.6e9 s: ~1e-6 s overall
    np.testing.assert_allclose(f["time_from_trigger"].values, np.arange(-3, 4) / 1234.5, atol=2e-6)


def test_rows_are_flipped_from_bottom_up(tmp_path):
    a = np.arange(3 * 4 * 5, dtype=np.uint16).reshape(3, 4, 5)
    p = writers.write_cine(tmp_path / "a.cine", a, fps=10.0)
    data = p.read_bytes()
    # the last image's pixels are the file's last 40 bytes; its first stored row is its bottom row
    np.testing.assert_array_equal(np.frombuffer(data, "<u2", count=5, offset=len(data) - 40), a[2, 3])
    np.testing.assert_array_equal(gio.open_frames(p).values, a)


def test_trigger_time_round_trip(tmp_path, rng):
    trig = datetime(2024, 5, 17, 8, 30, 12, 250000, tzinfo=UTC)
    p = writers.write_cine(tmp_path / "a.cine", rng.integers(0, 255, (2, 4, 4), dtype=np.uint8), fps=5.0,
                           trigger_time=trig)
    f = gio.open_frames(p)
    assert f.attrs["trigger_time"] == "2024-05-17T08:30:12.250000000Z"
    assert f.attrs["trigger_time_unix_s"] == pytest.approx(trig.timestamp(), abs=1e-9)


def test_scale_uses_setup_levels(tmp_path, rng):
    a = rng.integers(100, 4000, (3, 4, 6), dtype=np.uint16)
    p = writers.write_cine(tmp_path / "a.cine", a, fps=10.0, bit_depth=12, black_level=100, white_level=4000)
    f = gio.open_frames(p, scale=True)
    np.testing.assert_allclose(f.values, (a - 100.0) / 3900.0, rtol=1e-6)  # float32


def test_linearisation_table_shape():
    lut = LINEARISE_10BIT
    assert lut.shape == (1024,) and lut.dtype == np.uint16
    assert np.all(np.diff(lut.astype(int)) >= 0)  # monotone
    assert lut[0] == 2 and lut[64] == 64 and lut[1014] == 4064  # black 64, white 4064 of 12-bit
    assert np.all(lut[1015:] == 4095)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 5), st.integers(1, 12), st.integers(0, 2**32 - 1))
def test_unpack_inverts_pack(k, quads, seed):
    rng = np.random.default_rng(seed)
    v12 = rng.integers(0, 4096, (k, 4 * quads), dtype=np.uint16)
    np.testing.assert_array_equal(unpack_12bit(writers.pack_12bit(v12), 4 * quads), v12)
    v10 = rng.integers(0, 1024, (k, 4 * quads), dtype=np.uint16)
    np.testing.assert_array_equal(unpack_10bit(writers.pack_10bit(v10), 4 * quads), v10)


def test_unpack_12bit_bit_order():
    # FORMATS.md: p0 = b0 << 4 | b1 >> 4, p1 = (b1 & 0x0F) << 8 | b2
    raw = np.array([[0x12, 0x34, 0x56]], np.uint8)
    np.testing.assert_array_equal(unpack_12bit(raw, 2), [[0x123, 0x456]])


def test_10bit_writer_rejects_values_off_the_table(tmp_path):
    with pytest.raises(ValueError, match="not in the 10-bit linearisation table"):
        writers.write_cine(tmp_path / "a.cine", np.full((1, 2, 4), 3, np.uint16), fps=1.0, packing="10bit")


# ---- bad input ---------------------------------------------------------------------------

@pytest.fixture
def cine_file(tmp_path, rng):
    return writers.write_cine(tmp_path / "a.cine", rng.integers(0, 4096, (4, 8, 12), dtype=np.uint16), fps=100.0)


@pytest.mark.parametrize("packing", ["10bit", "12bit"])
def test_packed_data_with_bicompression_zero(tmp_path, rng, packing):
    # packed pixels behind biCompression 0: the annotation's image size (exactly 10 or 12
    # bits per pixel) tells how they are stored, as the established readers infer it
    a = (LINEARISE_10BIT[rng.integers(0, 1024, (3, 6, 10))] if packing == "10bit"
         else rng.integers(0, 4096, (3, 6, 10)).astype(np.uint16))
    p = writers.write_cine(tmp_path / "a.cine", a, fps=100.0, packing=packing)
    _patch(p, 44 + 16, "<I", 0)  # biCompression
    f = gio.open_frames(p)
    np.testing.assert_array_equal(f.values, a)
    assert f.attrs["cine_compression"] == ("packed 10-bit" if packing == "10bit" else "packed 12-bit")


def _patch(path, offset, fmt, value):
    data = bytearray(path.read_bytes())
    struct.pack_into(fmt, data, offset, value)
    path.write_bytes(bytes(data))


def test_zero_byte(tmp_path):
    (tmp_path / "e.cine").write_bytes(b"")
    with pytest.raises(FootageError, match=r"e\.cine: empty file \(0 bytes\)"):
        gio.open_frames(tmp_path / "e.cine")


def test_shorter_than_header(tmp_path):
    (tmp_path / "s.cine").write_bytes(b"CI" + bytes(20))
    with pytest.raises(FootageError, match=r"s\.cine: 22 bytes, too short for the 44-byte cine file header"):
        gio.open_frames(tmp_path / "s.cine")


def test_truncated_pixels(cine_file):
    data = cine_file.read_bytes()
    cine_file.write_bytes(data[:-50])
    with pytest.raises(FootageError, match=r"a\.cine: image 3 pixels end at byte \d+, past the end of the file"):
        gio.open_frames(cine_file)


def test_truncated_headers(cine_file):
    cine_file.write_bytes(cine_file.read_bytes()[:2000])
    with pytest.raises(FootageError, match=r"a\.cine: offset table of 4 images spans bytes .* only 2000 bytes"):
        gio.open_frames(cine_file)


def test_not_a_cine(tmp_path):
    (tmp_path / "x.cine").write_bytes(b"RIFF" + bytes(100))
    with pytest.raises(FootageError, match=r"x\.cine: not a Phantom cine file"):
        gio.open_frames(tmp_path / "x.cine")


def test_offset_table_past_end(cine_file):
    _patch(cine_file, 32, "<I", 10**9)  # OffImageOffsets
    with pytest.raises(FootageError, match=r"offset table of 4 images spans bytes 1000000000\.\..*truncated or corrupted"):
        gio.open_frames(cine_file)


def test_image_offset_past_end(cine_file):
    off_table = struct.unpack_from("<I", cine_file.read_bytes(), 32)[0]
    _patch(cine_file, off_table + 8 * 2, "<q", 5 * 10**9)
    with pytest.raises(FootageError, match=r"image 2 offset 5000000000 points past the end of the file"):
        gio.open_frames(cine_file)


def test_huge_image_size_in_header(cine_file):
    """A corrupted biWidth must not make the reader map gigabytes."""
    _patch(cine_file, 44 + 4, "<i", 65536)
    with pytest.raises(FootageError, match=r"image 0 holds 192 bytes, a 65536x8 image needs 1048576"):
        gio.open_frames(cine_file)


def test_setup_past_end(cine_file):
    _patch(cine_file, 28, "<I", 10**8)  # OffSetup
    with pytest.raises(FootageError, match=r"SETUP spans bytes 100000000\.\."):
        gio.open_frames(cine_file)


def test_corrupted_tagged_block(cine_file):
    setup = 84
    length = struct.unpack_from("<H", cine_file.read_bytes(), setup + SETUP["Length"])[0]
    _patch(cine_file, setup + length, "<I", 10**6)
    with pytest.raises(FootageError, match=r"tagged block at byte \d+ claims 1000000 bytes"):
        gio.open_frames(cine_file)


def test_unsupported_compression(cine_file):
    _patch(cine_file, 4, "<H", 1)  # JPEG cine
    with pytest.raises(FootageError, match=r"a\.cine: cine Compression=1 \(JPEG\) is not supported"):
        gio.open_frames(cine_file)


def test_unknown_bit_count_rejected(cine_file):
    _patch(cine_file, 44 + 14, "<H", 32)  # biBitCount
    with pytest.raises(FootageError, match=r"biBitCount=32; expected 8/16 \(grey\) or 24/48 \(colour\)"):
        gio.open_frames(cine_file)


def test_grey_images_too_small_for_colour_rejected(cine_file):
    _patch(cine_file, 44 + 14, "<H", 48)  # a 16-bit grey file claiming 48-bit colour
    with pytest.raises(FootageError, match=r"image 0 holds 192 bytes, a 12x8 image needs 576"):
        gio.open_frames(cine_file)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_colour_cine_reads_as_luma(tmp_path, rng, dtype):
    # biBitCount 24/48: B, G, R words bottom-up; read as grey 0.299 R + 0.587 G + 0.114 B
    # rounded to the word (exact to 0.5 count; float32 weights keep B = G = R exactly)
    top = 255 if dtype == np.uint8 else 4095
    rgb = rng.integers(0, top + 1, (3, 5, 7, 3)).astype(dtype)
    rgb[0, 0, 0] = (top, 0, 0)        # pure red, green, blue, and a grey pixel
    rgb[0, 0, 1] = (0, top, 0)
    rgb[0, 0, 2] = (0, 0, top)
    rgb[0, 0, 3] = (77, 77, 77)
    p = writers.write_cine(tmp_path / "c.cine", rgb, fps=2000.0, bit_depth=8 if dtype == np.uint8 else 12)
    assert struct.unpack_from("<H", p.read_bytes(), 44 + 14)[0] == 24 * np.dtype(dtype).itemsize
    f = gio.open_frames(p)
    assert f.shape == (3, 5, 7) and f.dtype == dtype
    assert f.attrs["bit_depth"] == (8 if dtype == np.uint8 else 12)
    assert "BGR" in f.attrs["cine_colour"]
    want = rgb.astype(float) @ np.array([0.299, 0.587, 0.114])
    np.testing.assert_allclose(f.values, want, atol=0.5 + 1e-3)
    assert list(f.values[0, 0, :4]) == [round(0.299 * top), round(0.587 * top), round(0.114 * top), 77]


def test_colour_cine_packed_is_refused(tmp_path):
    p = writers.write_cine(tmp_path / "c.cine", np.zeros((1, 2, 4, 3), np.uint8), fps=1.0)
    raw = bytearray(p.read_bytes())
    struct.pack_into("<I", raw, 44 + 16, 256)  # biCompression: packed 10-bit
    p.write_bytes(bytes(raw))
    with pytest.raises(FootageError, match=r"c\.cine: colour \(biBitCount=24\) with biCompression=256"):
        gio.open_frames(p)


# ---- raw Bayer (file header Compression = 2) -----------------------------------------------

#: SETUP CFA code -> a 2x2 pattern to mosaic the test scene through (VRI codes 1, 2 name two
#: phases each; the reader does not depend on the phase, so either serves)
_CFA_MOSAIC = {1: "GBRG", 2: "BGGR", 3: "GBRG", 4: "RGGB", 5: "GRBG", 6: "BGGR"}


def _bayer_scene(n, ny, nx, top):
    """(n, ny, nx, 3) R, G, B: regions of uniform colour, asymmetric (a bright block at the
    top left that moves one column a frame, a dim bar at the bottom right), in the ratio of
    a raw sensor under white light (R, G, B gains 0.55, 1, 0.8)."""
    gains = np.array([0.55, 1.0, 0.8])
    rgb = np.empty((n, ny, nx, 3))
    for i in range(n):
        s = np.full((ny, nx), 0.30)
        s[: ny // 2 - 1, i : i + nx // 2 - 1] = 0.95
        s[-3:, -5:-1] = 0.10
        rgb[i] = s[..., None] * gains * top
    return rgb


def _binomial(mosaic):
    """Independent reference: [1 2 1]/4 along rows then columns, mirrored borders."""
    k = np.array([1.0, 2.0, 1.0]) / 4
    m = mosaic.astype(np.float64)
    return ndi.correlate1d(ndi.correlate1d(m, k, axis=1, mode="mirror"), k, axis=2, mode="mirror")


def test_bayer_mosaic_sites():
    # the writer's mosaic: the named colour at each site of the top-left 2x2 block
    rgb = np.zeros((1, 4, 4, 3), np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 10, 20, 30  # R, G, B
    for name, want in {"RGGB": [[10, 20], [20, 30]], "GBRG": [[20, 30], [10, 20]],
                       "GRBG": [[20, 10], [30, 20]], "BGGR": [[30, 20], [20, 10]]}.items():
        m = writers.bayer_mosaic(rgb, name)
        np.testing.assert_array_equal(m[0, :2, :2], want)
        np.testing.assert_array_equal(m[0, 2:, 2:], want)  # period 2


@pytest.mark.parametrize("cfa", sorted(_CFA_MOSAIC))
@pytest.mark.parametrize(("dtype", "packing", "shape"), [
    (np.uint16, None, (12, 16)), (np.uint8, None, (11, 15)),  # odd: the flip moves the phase
    (np.uint16, "12bit", (12, 16)), (np.uint16, "10bit", (12, 16)),
])
def test_raw_bayer_reads_as_grey(tmp_path, cfa, dtype, packing, shape):
    n, (ny, nx) = 4, shape
    top = 255 if dtype == np.uint8 else 4000
    rgb = np.rint(_bayer_scene(n, ny, nx, top))
    if packing == "10bit":  # counts the packed 10-bit table can hold
        rgb = LINEARISE_10BIT[np.abs(LINEARISE_10BIT[None, :].astype(float) - rgb.reshape(-1, 1)).argmin(1)].reshape(rgb.shape)
    rgb = rgb.astype(dtype)
    mosaic = writers.bayer_mosaic(rgb, _CFA_MOSAIC[cfa])
    p = writers.write_cine(tmp_path / "b.cine", mosaic, fps=2500.0, cfa=cfa, packing=packing,
                           first_image_no=-2, exposure_s=1e-4)
    assert struct.unpack_from("<H", p.read_bytes(), 4)[0] == 2  # Compression: raw Bayer
    f = gio.open_frames(p, chunks=3)
    assert f.shape == (n, ny, nx) and f.dtype == dtype
    got = f.values.astype(float)
    # the whole frame, borders included, against an independent binomial filter of the
    # top-down mosaic (a bottom-up or mirrored read fails it): to 0.5 count, the rounding
    np.testing.assert_allclose(got, _binomial(mosaic), rtol=0, atol=0.5)
    # physics: inside each uniform region the grey is R/4 + G/2 + B/4 of its colour,
    # whatever the pattern (exact to the rounding of the output, 0.5 count)
    grey = rgb.astype(float) @ np.array([0.25, 0.5, 0.25])
    flat = np.ones_like(got, bool)
    for i in range(n):
        for c in range(3):
            v = rgb[i, ..., c].astype(float)
            flat[i] &= (ndi.maximum_filter(v, 3, mode="mirror") == ndi.minimum_filter(v, 3, mode="mirror"))
    assert flat.sum() > 0.4 * flat.size
    np.testing.assert_allclose(got[flat], grey[flat], rtol=0, atol=0.5)
    assert got[0, 1, 1] > 2 * got[0, -2, -2]  # the bright block is at the top left
    # the pattern from SETUP, and the rest as for grey cines
    assert f.attrs["cine_cfa"] == cfa
    assert CFA_PATTERNS[cfa] in f.attrs["cine_colour"] and "R/4 + G/2 + B/4" in f.attrs["cine_colour"]
    assert f.attrs["fps"] == 2500.0
    np.testing.assert_array_equal(f["frame"].values, np.arange(-2, n - 2))
    np.testing.assert_allclose(f["time_from_trigger"].values, np.arange(-2, n - 2) / 2500.0, atol=2e-6)
    assert f.attrs["exposure_s"] == pytest.approx(1e-4, rel=1e-12)
    assert f.attrs["bit_depth"] == (8 if dtype == np.uint8 else 12 if packing else 16)


def test_raw_bayer_lazy_bands_and_chunks(tmp_path, rng):
    mosaic = rng.integers(0, 4096, (5, 10, 12)).astype(np.uint16)
    p = writers.write_cine(tmp_path / "b.cine", mosaic, fps=100.0, cfa=4, bit_depth=12)
    whole = gio.open_frames(p).values
    np.testing.assert_array_equal(gio.open_frames(p, chunks=2).values, whole)
    f = gio.open_frames(p, chunks=2)
    # a band of rows needs the rows beside it: the same as cut from whole frames
    np.testing.assert_array_equal(f[:, 3:6].values, whole[:, 3:6])
    np.testing.assert_array_equal(f[1:4, 0].values, whole[1:4, 0])
    np.testing.assert_allclose(whole, _binomial(mosaic), rtol=0, atol=0.5)
    s = gio.open_frames(p, scale=True)  # levels of the SETUP, as for grey
    np.testing.assert_allclose(s.values, whole / 4095.0, rtol=1e-6)


def test_raw_bayer_uniform_mosaic_is_exact(tmp_path):
    # a grey scene (R = G = B) through any pattern is a uniform mosaic: read back exactly
    p = writers.write_cine(tmp_path / "g.cine", np.full((2, 6, 8), 1234, np.uint16), fps=10.0, cfa=3)
    np.testing.assert_array_equal(gio.open_frames(p).values, 1234)


@pytest.fixture
def bayer_file(tmp_path, rng):
    return writers.write_cine(tmp_path / "b.cine", rng.integers(0, 4096, (3, 8, 10)).astype(np.uint16),
                              fps=100.0, cfa=3)


@pytest.mark.parametrize(("cfa", "message"), [
    (7, r"b\.cine: raw Bayer cine \(Compression=2\) with CFA=7 \(not a known colour filter array"),
    (0, r"b\.cine: raw Bayer cine \(Compression=2\) with CFA=0 \(a grey sensor"),
    (0x00010003, r"b\.cine: raw Bayer cine \(Compression=2\) with CFA=65539 \(not a known"),
    (0x80000002, r"b\.cine: CFA=0x80000002 flags grey heads in a multi-head colour image"),
])
def test_raw_bayer_bad_cfa(bayer_file, cfa, message):
    _patch(bayer_file, 84 + SETUP["CFA"], "<I", cfa)
    with pytest.raises(FootageError, match=message) as err:
        gio.open_frames(bayer_file)
    assert "\n" not in str(err.value)


def test_raw_bayer_setup_without_cfa(bayer_file):
    _patch(bayer_file, 84 + SETUP["Length"], "<H", SETUP["CFA"])  # SETUP ends where CFA starts
    with pytest.raises(FootageError, match=r"b\.cine: raw Bayer cine .* ends before its CFA field at 0x328"):
        gio.open_frames(bayer_file)


def test_raw_bayer_colour_words_refused(tmp_path):
    p = writers.write_cine(tmp_path / "c.cine", np.zeros((1, 2, 4, 3), np.uint8), fps=1.0)
    _patch(p, 4, "<H", 2)  # Compression 2 on 24-bit B, G, R words
    with pytest.raises(FootageError, match=r"c\.cine: raw Bayer cine \(Compression=2\) with biBitCount=24"):
        gio.open_frames(p)


def test_bayer_grey_against_demosaicing():
    """Why the raw Bayer grey is the binomial mean, not OpenCV's demosaicing: on a colour
    scene of discs (the figures of granimg.io.cine's docstring and docs/methods.md), its rms
    error against its grey R/4 + G/2 + B/4 is within 25 % of demosaicing's against BT.601
    with the right phase (measured 15-17 % more: the blur of the 3x3 kernel), and less than
    half of demosaicing's with the phase one row off (measured 0.21-0.41 of it). The scene is
    seeded: the figures are exact, the margins are for the choice, not for scatter."""
    import cv2

    from granimg.io.cine import bayer_grey

    rng = np.random.default_rng(1)
    ny, nx = 256, 320
    rgb = np.zeros((ny, nx, 3))
    rgb[:] = (0.30, 0.35, 0.25)
    yy, xx = np.mgrid[:ny, :nx]
    for _ in range(120):
        cy, cx, r = rng.uniform(0, ny), rng.uniform(0, nx), rng.uniform(3, 9)
        col = rng.uniform(0.4, 1.0) * np.array([1.0, 0.9, 0.7]) * rng.uniform(0.8, 1.2, 3)
        rgb[(yy - cy) ** 2 + (xx - cx) ** 2 < r**2] = col
    # OpenCV names a pattern by its second row's second and third pixels: usual RGGB is
    # its BayerBG (checked here too: the right code gives the smaller error)
    cv_code = {"RGGB": cv2.COLOR_BayerBG2GRAY, "GBRG": cv2.COLOR_BayerGR2GRAY,
               "GRBG": cv2.COLOR_BayerGB2GRAY, "BGGR": cv2.COLOR_BayerRG2GRAY}
    row_shift = {"RGGB": "GBRG", "GBRG": "RGGB", "GRBG": "BGGR", "BGGR": "GRBG"}
    inner = (slice(4, -4), slice(4, -4))
    for psf in (0.6, 1.0):
        img = np.clip(np.stack([ndi.gaussian_filter(rgb[..., c], psf) for c in range(3)], -1) * 3000, 0, 4095)
        mosaic = {name: np.rint(writers.bayer_mosaic(img, name)[0]).astype(np.uint16) for name in cv_code}
        for name, m in mosaic.items():
            def rms(a, want):
                return float(np.sqrt(np.mean((a.astype(float)[inner] - want[inner]) ** 2)))

            binomial = rms(bayer_grey(m[None])[0], img @ [0.25, 0.5, 0.25])
            right = rms(cv2.cvtColor(m, cv_code[name]), img @ [0.299, 0.587, 0.114])
            wrong = rms(cv2.cvtColor(m, cv_code[row_shift[name]]), img @ [0.299, 0.587, 0.114])
            assert binomial <= 1.25 * right, (psf, name, binomial, right)
            assert binomial <= 0.5 * wrong, (psf, name, binomial, wrong)


@pytest.mark.parametrize(("cfa", "pix_fmt"), [(3, "bayer_gbrg16le"), (4, "bayer_rggb16le")])
def test_raw_bayer_writer_read_by_ffmpeg(tmp_path, rng, cfa, pix_fmt):
    """The writer's raw Bayer cines as an independent reader sees them: FFmpeg's cine
    demuxer (through PyAV) takes Compression 2 and the CFA code at SETUP + 0x328 to its
    Bayer pixel formats (3 -> GBRG, 4 -> RGGB) and returns the top-down mosaic, scaled from
    RealBPP (12) to 16 bits (so the top 12 bits are the counts, exactly)."""
    import av  # a dependency of granimg (the video reader)

    mosaic = rng.integers(0, 4096, (3, 6, 8)).astype(np.uint16)
    p = writers.write_cine(tmp_path / "b.cine", mosaic, fps=100.0, cfa=cfa, bit_depth=12)
    with av.open(str(p)) as container:
        frames = [fr for fr in container.decode(video=0)]
    assert [fr.format.name for fr in frames] == [pix_fmt] * 3
    np.testing.assert_array_equal(np.stack([fr.to_ndarray() for fr in frames]) >> 4, mosaic)
