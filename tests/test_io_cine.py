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

import granimg.io as gio
from granimg.errors import FootageError
from granimg.io._common import unpack_10bit, unpack_12bit
from granimg.io.cine import LINEARISE_10BIT, SETUP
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
    with pytest.raises(FootageError, match=r"Compression=1 \(JPEG or raw Bayer\) is not supported"):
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
