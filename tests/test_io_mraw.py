"""Photron .mraw reader: the real camera file, round trips, bad headers."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest

import granimg.io as gio
from granimg.errors import FootageError, FootageWarning
from synthetic import writers


def _sha(frame: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(frame).astype(frame.dtype.newbyteorder("<")).tobytes()).hexdigest()


def test_real_mraw_matches_reference(footage_dir):
    ref = json.loads((footage_dir / "reference.json").read_text())["beam"]
    f = gio.open_frames(footage_dir / "beam.mraw")
    assert list(f.shape) == ref["shape"] and str(f.dtype) == ref["dtype"]
    assert [_sha(x) for x in f.values] == ref["sha256_per_frame"]
    assert f.attrs["fps"] == ref["Record Rate(fps)"]
    assert f.attrs["exposure_s"] == pytest.approx(1 / ref["Shutter Speed(s)"], rel=1e-12)
    assert f.attrs["bit_depth"] == ref["EffectiveBit Depth"] and f.attrs["color_bit"] == ref["Color Bit"]
    assert int(f.max()) == ref["max"] and int(f.min()) == ref["min"]


def test_open_by_header_path(footage_dir, tmp_path):
    for name in ("beam.mraw", "beam.cihx"):
        shutil.copy(footage_dir / name, tmp_path / name)
    a = gio.open_frames(tmp_path / "beam.cihx")
    assert a.attrs["format"] == "mraw" and a.shape == (4, 80, 1024)


@pytest.mark.parametrize("header", ["cihx", "cih"])
@pytest.mark.parametrize("bit", [8, 12, 16])
def test_round_trip(tmp_path, rng, bit, header):
    dtype = np.uint8 if bit == 8 else np.uint16
    a = rng.integers(0, 2**bit, (5, 6, 10)).astype(dtype)  # non-square
    p = writers.write_mraw(tmp_path / "r.mraw", a, fps=20000, bit=bit, header=header, start_frame=-2,
                           exposure_s=1e-5, effective_bit=min(bit, 12))
    f = gio.open_frames(p, chunks=2)
    assert f.dtype == dtype and f.attrs["header"].endswith("." + header)
    np.testing.assert_array_equal(f.values, a)
    assert f.attrs["fps"] == 20000.0
    assert f.attrs["exposure_s"] == pytest.approx(1e-5, rel=1e-9)  # written as integer ns / 1/s
    assert f.attrs["bit_depth"] == min(bit, 12)
    np.testing.assert_array_equal(f["frame"].values, np.arange(-2, 3))


def test_packed_file_size(tmp_path, rng):
    a = rng.integers(0, 4096, (3, 4, 6), dtype=np.uint16)
    p = writers.write_mraw(tmp_path / "p.mraw", a, fps=1000, bit=12)
    assert p.stat().st_size == 3 * 4 * 6 * 3 // 2  # 2 pixels in 3 bytes, no header or padding


@pytest.fixture
def mraw_file(tmp_path, rng):
    return writers.write_mraw(tmp_path / "m.mraw", rng.integers(0, 4096, (4, 6, 8), dtype=np.uint16),
                              fps=5000, header="cih")


def test_missing_header(mraw_file):
    mraw_file.with_suffix(".cih").unlink()
    with pytest.raises(FootageError, match=r"m\.mraw: no \.cih or \.cihx header beside the \.mraw"):
        gio.open_frames(mraw_file)


def test_missing_mraw(mraw_file):
    mraw_file.unlink()
    with pytest.raises(FootageError, match=r"m\.cih: no \.mraw file beside the header"):
        gio.open_frames(mraw_file.with_suffix(".cih"))


def test_truncated(mraw_file):
    mraw_file.write_bytes(mraw_file.read_bytes()[:-10])
    with pytest.raises(FootageError, match=r"m\.mraw: 4 frames of 8x6 at 16 bits spans bytes 0\.\.384 but the file has only 374"):
        gio.open_frames(mraw_file)


def _edit_cih(path, old, new):
    cih = path.with_suffix(".cih")
    cih.write_text(cih.read_text().replace(old, new))


def test_bad_number(mraw_file):
    _edit_cih(mraw_file, "Image Width : 8", "Image Width : eight")
    with pytest.raises(FootageError, match=r"m\.cih: Image Width = 'eight' is not a number"):
        gio.open_frames(mraw_file)


def test_missing_field(mraw_file):
    _edit_cih(mraw_file, "Total Frame : 4", "")
    with pytest.raises(FootageError, match=r"m\.cih: header gives frames = None"):
        gio.open_frames(mraw_file)


def test_colour_rejected(mraw_file):
    _edit_cih(mraw_file, "Color Type : Mono", "Color Type : Color")
    with pytest.raises(FootageError, match=r"colour type 'Color'; only mono"):
        gio.open_frames(mraw_file)


def test_colour_cihx_rejected(tmp_path, rng):
    # the XML header's imageDataInfo/colorInfo/type: one line naming the header
    p = writers.write_mraw(tmp_path / "c.mraw", rng.integers(0, 9, (1, 2, 2), dtype=np.uint16), fps=10)
    cihx = p.with_suffix(".cihx")
    raw = cihx.read_bytes()
    assert b"<type>Mono</type>" in raw
    cihx.write_bytes(raw.replace(b"<type>Mono</type>", b"<type>Color</type>"))
    with pytest.raises(FootageError, match=r"c\.cihx: colour type 'Color'; only mono MRAW is supported") as err:
        gio.open_frames(p)
    assert "\n" not in str(err.value)


def test_unsupported_bits(mraw_file):
    _edit_cih(mraw_file, "Color Bit : 16", "Color Bit : 10")
    with pytest.raises(FootageError, match=r"Color Bit = 10; supported: 8, 12 \(packed\), 16"):
        gio.open_frames(mraw_file)


def test_cihx_without_xml(tmp_path, rng):
    p = writers.write_mraw(tmp_path / "x.mraw", rng.integers(0, 9, (1, 2, 2), dtype=np.uint16), fps=10)
    p.with_suffix(".cihx").write_bytes(b"!!! no xml here")
    with pytest.raises(FootageError, match=r"x\.cihx: no <cih> XML document"):
        gio.open_frames(p)


def test_header_size_that_does_not_match_the_mraw(mraw_file):
    # on main: read without a word, every frame sheared by the wrong row count (4 frames of
    # 8x5 taken from a file of 4 frames of 8x6)
    _edit_cih(mraw_file, "Image Height : 6", "Image Height : 5")
    with pytest.raises(FootageError, match=r"m\.mraw: 384 bytes is not a whole number of the frames "
                                           r"of m\.cih \(8x5 at 16 bits, 80 bytes each\): the header "
                                           r"does not match this \.mraw$"):
        gio.open_frames(mraw_file)


def test_mraw_longer_than_its_header_says(mraw_file):
    # on main: the fourth frame was dropped silently
    _edit_cih(mraw_file, "Total Frame : 4", "Total Frame : 3")
    with pytest.warns(FootageWarning, match=r"m\.mraw: holds 4 frames but m\.cih gives Total Frame 3; "
                                            r"only the first 3 are read"):
        f = gio.open_frames(mraw_file)
    assert f.sizes["t"] == 3
