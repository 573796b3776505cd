"""Multipage TIFF reader: round trips, memory mapping, metadata, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import tifffile

import granimg.io as gio
from granimg.errors import FootageError
from granimg.io import _common, tiff
from synthetic import writers


def _source(frames):
    """The FrameSource behind a DataArray built by granimg.io (the dask graph's array)."""
    graph = frames.data.dask
    layer = graph.layers[frames.data.name]
    for v in layer.values():
        if isinstance(v, _common.FrameSource):
            return v
    for v in graph.values():
        if isinstance(v, _common.FrameSource):
            return v
    raise AssertionError("no FrameSource in the graph")


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_round_trip_memory_mapped(tmp_path, rng, dtype):
    a = rng.integers(0, np.iinfo(dtype).max, (7, 5, 9), dtype=dtype, endpoint=True)
    p = writers.write_tiff_stack(tmp_path / "a.tif", a, fps=250.0)
    f = gio.open_frames(p, chunks=3)
    assert isinstance(_source(f), _common.MappedFrames)
    assert f.dtype == dtype and f.attrs["bit_depth"] == np.dtype(dtype).itemsize * 8
    assert f.attrs["fps"] == 250.0
    np.testing.assert_array_equal(f.values, a)


def test_round_trip_compressed(tmp_path, rng):
    a = rng.integers(0, 4096, (5, 6, 4), dtype=np.uint16)
    f = gio.open_frames(writers.write_tiff_stack(tmp_path / "z.tif", a, compression="zlib"), chunks=2)
    assert isinstance(_source(f), tiff.TiffPages)
    np.testing.assert_array_equal(f.values, a)


def test_big_endian(tmp_path, rng):
    a = rng.integers(0, 65535, (4, 3, 5), dtype=np.uint16)
    tifffile.imwrite(tmp_path / "be.tif", a, byteorder=">", photometric="minisblack")
    f = gio.open_frames(tmp_path / "be.tif")
    assert f.dtype == np.dtype("=u2")
    np.testing.assert_array_equal(f.values, a)


def test_page_by_page_file_is_mapped_from_page_offsets(tmp_path, rng):
    """Pages appended one at a time (no shaped series offset) are mapped page by page."""
    a = rng.integers(0, 255, (4, 6, 5), dtype=np.uint8)
    with tifffile.TiffWriter(tmp_path / "pages.tif") as tw:
        for img in a:
            tw.write(img, photometric="minisblack", contiguous=False, metadata=None)
    f = gio.open_frames(tmp_path / "pages.tif", chunks=3)
    src = _source(f)
    assert isinstance(src, _common.MappedFrames) and src.shape == (4, 6, 5)
    np.testing.assert_array_equal(f.values, a)


def test_single_page(tmp_path, rng):
    a = rng.integers(0, 255, (1, 4, 7), dtype=np.uint8)
    tifffile.imwrite(tmp_path / "one.tif", a[0], photometric="minisblack")
    np.testing.assert_array_equal(gio.open_frames(tmp_path / "one.tif").values, a)


def test_imagej_frame_interval(tmp_path, rng):
    a = rng.integers(0, 255, (3, 4, 5), dtype=np.uint8)
    tifffile.imwrite(tmp_path / "ij.tif", a, imagej=True, metadata={"axes": "TYX", "finterval": 0.002})
    f = gio.open_frames(tmp_path / "ij.tif")
    assert f.attrs["fps"] == pytest.approx(500.0, rel=1e-12)
    np.testing.assert_array_equal(f.values, a)


def test_truncated_multipage(tmp_path, rng):
    p = writers.write_tiff_stack(tmp_path / "a.tif", rng.integers(0, 255, (8, 16, 16), dtype=np.uint8))
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(FootageError, match=r"a\.tif: .*(truncated|past the end|only \d+ bytes)"):
        gio.open_frames(p)


def test_truncated_compressed(tmp_path, rng):
    p = writers.write_tiff_stack(tmp_path / "z.tif", rng.integers(0, 255, (8, 16, 16), dtype=np.uint8),
                                 compression="zlib")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(FootageError, match=r"z\.tif: .*(truncated|corrupted|only \d+ bytes)"):
        gio.open_frames(p)


def test_text_file_named_tif(tmp_path):
    p = tmp_path / "notes.tif"
    p.write_text("these are my notes, not an image\n")
    with pytest.raises(FootageError, match=r"notes\.tif: not a readable TIFF"):
        gio.open_frames(p)


def test_zero_byte_tif(tmp_path):
    p = tmp_path / "empty.tif"
    p.write_bytes(b"")
    with pytest.raises(FootageError, match=r"empty\.tif: empty file"):
        gio.open_frames(p)


@pytest.mark.parametrize("layout", ["interleaved", "planar", "zlib", "rgba"])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_colour_tiff_read_as_luma(tmp_path, rng, layout, dtype):
    # RGB(A) stacks, mapped (interleaved) or decoded by tifffile (planar, compressed): grey
    # = 0.299 R + 0.587 G + 0.114 B rounded to the word (OpenCV's RGB2GRAY weights), so
    # within half a count of the float formula; alpha ignored
    spp = 4 if layout == "rgba" else 3
    rgb = rng.integers(0, np.iinfo(dtype).max, (3, 4, 5, spp)).astype(dtype)
    rgb[0, 0, 0, :3] = 77  # a grey pixel stays itself
    kw = {"photometric": "rgb"}
    data = rgb
    if layout == "planar":
        data, kw["planarconfig"] = np.moveaxis(rgb, -1, 1), "separate"
    elif layout == "zlib":
        kw["compression"] = "zlib"
    elif layout == "rgba":
        kw["extrasamples"] = ["unassalpha"]
    tifffile.imwrite(tmp_path / "rgb.tif", data, **kw)
    f = gio.open_frames(tmp_path / "rgb.tif")
    assert f.shape == (3, 4, 5) and f.dtype == dtype
    assert f.attrs["tiff_colour"].startswith("RGB")
    want = rgb[..., :3].astype(float) @ np.array([0.299, 0.587, 0.114])
    np.testing.assert_allclose(f.values, want, atol=0.5 + 1e-3)
    assert f.values[0, 0, 0] == 77
    if dtype == np.uint8 and layout == "interleaved":  # the same grey as OpenCV's
        import cv2

        np.testing.assert_allclose(f.values[1], cv2.cvtColor(rgb[1], cv2.COLOR_RGB2GRAY), atol=1)


def test_two_channel_tiff_rejected(tmp_path, rng):
    tifffile.imwrite(tmp_path / "ga.tif", rng.integers(0, 255, (2, 4, 5, 2), dtype=np.uint8),
                     photometric="minisblack", planarconfig="contig", extrasamples=["unassalpha"])
    with pytest.raises(FootageError, match=r"ga\.tif: .*2 samples per pixel.*expected grey or RGB"):
        gio.open_frames(tmp_path / "ga.tif")


def test_mismatched_pages(tmp_path, rng):
    with tifffile.TiffWriter(tmp_path / "mixed.tif") as tw:
        tw.write(rng.integers(0, 255, (4, 5), dtype=np.uint8), photometric="minisblack", metadata=None)
        tw.write(rng.integers(0, 255, (4, 6), dtype=np.uint8), photometric="minisblack", metadata=None)
    with pytest.raises(FootageError, match=r"mixed\.tif: pages of different sizes or dtypes"):
        gio.open_frames(tmp_path / "mixed.tif")
