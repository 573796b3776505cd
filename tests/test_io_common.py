"""granimg.io: registry, shared DataArray helper, laziness, describe, fixtures."""

from __future__ import annotations

import hashlib
import json
import pickle
import warnings
from pathlib import Path

import numpy as np
import pytest

import granimg.io as gio
from granimg.errors import FootageError, UnknownFormatError
from granimg.io import _common, sequence, tiff, video
from granimg.io._common import FrameSource, default_chunk
from synthetic import writers

SHAPE = (6, 5, 9)  # non-square frames


def frames_u16(rng: np.random.Generator, shape=SHAPE, high=4096) -> np.ndarray:
    return rng.integers(0, high, shape, dtype=np.uint16)


def test_registry_lists_every_format():
    names = [r.name for r in gio.readers()]
    assert set(names) == {"tiff", "cine", "mraw", "video", "sequence"}
    assert names[-1] == "sequence"  # folders/globs are tried last
    for r in gio.readers():
        assert r.description


def test_unknown_extension_lists_formats(tmp_path):
    p = tmp_path / "run.xyz"
    p.write_bytes(b"data")
    with pytest.raises(UnknownFormatError, match=r"run\.xyz: unknown footage format '\.xyz'; registered: cine .*tiff"):
        gio.open_frames(p)


def test_unknown_format_name(tmp_path):
    p = tmp_path / "a.tif"
    writers.write_tiff_stack(p, np.zeros(SHAPE, np.uint8))
    with pytest.raises(UnknownFormatError, match="format='nope' is not a registered reader"):
        gio.open_frames(p, format="nope")


def test_missing_path(tmp_path):
    with pytest.raises(FootageError, match=r"missing\.cine: no such file or folder"):
        gio.open_frames(tmp_path / "missing.cine")


def test_forced_format_reads_misnamed_file(tmp_path, rng):
    a = frames_u16(rng)
    writers.write_tiff_stack(tmp_path / "a.tif", a)
    (tmp_path / "a.tif").rename(tmp_path / "a.dat")
    np.testing.assert_array_equal(gio.open_frames(tmp_path / "a.dat", format="tiff").values, a)


@pytest.mark.parametrize("fps", [0, -3.0, float("nan"), float("inf")])
def test_bad_fps_argument(tmp_path, fps):
    p = writers.write_tiff_stack(tmp_path / "a.tif", np.zeros(SHAPE, np.uint8))
    with pytest.raises(FootageError, match="must be a positive finite frame rate"):
        gio.open_frames(p, fps=fps)


def test_contract_coords_attrs(tmp_path, rng):
    a = frames_u16(rng)
    p = writers.write_tiff_stack(tmp_path / "a.tif", a, fps=500.0, exposure_s=1e-3)
    f = gio.open_frames(p, fps=1000.0)
    assert f.dims == ("t", "y", "x")
    assert f.dtype == np.uint16
    assert f.attrs["fps"] == 1000.0 and f.attrs["file_fps"] == 500.0
    assert f.attrs["exposure_s"] == 1e-3 and f.attrs["format"] == "tiff"
    assert f.attrs["source"] == str(p)
    for name in ("t", "frame", "y", "x"):
        assert {"units", "long_name"} <= set(f[name].attrs), name
    assert f["t"].attrs["units"] == "s"
    np.testing.assert_allclose(f["t"].values, np.arange(6) / 1000.0, rtol=0, atol=0)
    assert {"units", "long_name"} <= set(f.attrs)


def test_no_rate_gives_frame_index(tmp_path):
    p = writers.write_tiff_stack(tmp_path / "a.tif", np.zeros(SHAPE, np.uint8))
    f = gio.open_frames(p)
    assert "fps" not in f.attrs
    assert f["t"].attrs["units"] == "1"
    np.testing.assert_array_equal(f["t"].values, np.arange(6))


def test_default_chunk_size():
    assert default_chunk(512 * 512, 10_000) == _common.CHUNK_BYTES // (512 * 512)
    assert default_chunk(512 * 512, 10) == 10
    assert default_chunk(10, 100, chunks=7) == 7
    with pytest.raises(ValueError, match="chunks=0"):
        default_chunk(10, 100, chunks=0)


def test_chunks_argument(tmp_path, rng):
    p = writers.write_tiff_stack(tmp_path / "a.tif", frames_u16(rng, (11, 5, 9)))
    assert gio.open_frames(p, chunks=4).chunks[0] == (4, 4, 3)


def test_scale_to_float(tmp_path, rng):
    a = frames_u16(rng, high=65536)
    f = gio.open_frames(writers.write_tiff_stack(tmp_path / "a.tif", a), scale=True)
    assert f.dtype == np.float32 and f.attrs["units"] == "1"
    np.testing.assert_allclose(f.values, a / 65535.0, rtol=1e-6)  # float32 rounding


class _Counter:
    """Counts FrameSource.read calls of every source class."""

    def __init__(self, monkeypatch):
        self.calls = 0
        for cls in (_common.MappedFrames, tiff.TiffPages, sequence.FileFrames, video.VideoFrames):
            monkeypatch.setattr(cls, "read", self._wrap(cls.read))

    def _wrap(self, fn):
        def read(src, start, stop):
            self.calls += 1
            return fn(src, start, stop)
        return read


def _all_formats(tmp_path: Path, a: np.ndarray) -> dict[str, tuple[Path, dict]]:
    a8 = (a % 256).astype(np.uint8)
    writers.write_sequence(tmp_path / "seq", a)
    return {
        "tiff": (writers.write_tiff_stack(tmp_path / "a.tif", a), {}),
        "tiff-zlib": (writers.write_tiff_stack(tmp_path / "z.tif", a, compression="zlib"), {}),
        "cine": (writers.write_cine(tmp_path / "a.cine", a, fps=100.0), {}),
        "cine-p12": (writers.write_cine(tmp_path / "p.cine", a, fps=100.0, packing="12bit"), {}),
        "mraw": (writers.write_mraw(tmp_path / "a.mraw", a, fps=100.0, bit=12), {}),
        "video": (writers.write_video(tmp_path / "a.avi", a8, fps=100.0), {"fps": 100.0}),
        "sequence": (tmp_path / "seq", {}),
    }


def test_open_and_build_reads_no_pixels(tmp_path, rng, monkeypatch):
    """Opening and composing lazy operations never calls a source's read; computing one
    frame reads exactly the one chunk that holds it."""
    a = frames_u16(rng, (12, 6, 8))
    cases = _all_formats(tmp_path, a)
    counter = _Counter(monkeypatch)
    for name, (path, kw) in cases.items():
        counter.calls = 0
        f = gio.open_frames(path, chunks=4, **kw)
        lazy = (f.astype("float32") - f.mean("t")).isel(t=5)
        _ = f.sum(("y", "x"))
        assert counter.calls == 0, name
        expected = a[5] if name != "video" else (a[5] % 256)
        np.testing.assert_array_equal(f.isel(t=5).values, expected, err_msg=name)
        assert counter.calls == 1, name
        assert lazy.shape == (6, 8)


def test_graph_pickles_small(tmp_path, rng):
    """Sources carry paths and offsets, never the pixels or a memmap: a dask graph for a
    file pickles to a few kB (it is shipped to dask.distributed workers)."""
    a = frames_u16(rng, (64, 64, 64))  # 512 kB of pixels
    for p in (writers.write_cine(tmp_path / "a.cine", a, fps=10.0), writers.write_tiff_stack(tmp_path / "a.tif", a)):
        f = gio.open_frames(p, chunks=8)
        assert len(pickle.dumps(f.data)) < 30_000
        np.testing.assert_array_equal(pickle.loads(pickle.dumps(f.data)).compute(), a)


class _Ramp(FrameSource):
    shape = (10, 2, 3)
    dtype = np.dtype(np.int64)

    def read(self, start, stop):
        return np.arange(start, stop)[:, None, None] * np.ones((1, 2, 3), np.int64)


@pytest.mark.parametrize("key", [np.s_[2:7], np.s_[::3], np.s_[-1], np.s_[8:2:-2], np.s_[5:5], np.s_[1:4, 1, ::2]])
def test_frame_source_indexing(key):
    full = _Ramp().read(0, 10)
    np.testing.assert_array_equal(_Ramp()[key], full[key])


def test_describe(tmp_path, rng):
    p = writers.write_cine(tmp_path / "a.cine", frames_u16(rng), fps=2000.0, first_image_no=-2, exposure_s=1e-4)
    d = gio.describe(p)
    assert d["format"] == "cine" and d["n_frames"] == 6 and d["shape"] == (6, 5, 9)
    assert d["dtype"] == "uint16" and d["fps"] == 2000.0 and d["bit_depth"] == 16
    assert d["duration_s"] == pytest.approx(6 / 2000.0, rel=1e-12)
    assert d["exposure_s"] == pytest.approx(1e-4, rel=1e-9)  # stored as integer ns
    assert d["first_frame"] == -2
    assert d["metadata"]["first_image_no"] == -2
    json.dumps(d)  # the CLI prints it


def test_describe_video_notes_playback_rate(tmp_path, rng):
    p = writers.write_video(tmp_path / "a.avi", rng.integers(0, 255, SHAPE, dtype=np.uint8), fps=25.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = gio.describe(p)
    assert d["metadata"]["fps_is_playback_rate"] == 1
    assert "playback rate" in d["metadata"]["warnings"]


def _sha(frame: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(frame).astype(frame.dtype.newbyteorder("<")).tobytes()).hexdigest()


def test_committed_fixtures_match_manifest(fixtures_dir):
    """Every committed fixture opens to the frames its manifest records (made by
    fixtures/make_fixtures.py)."""
    manifest_path = fixtures_dir / "io" / "manifest.json"
    if not manifest_path.exists():
        pytest.skip("fixtures/io not built (python fixtures/make_fixtures.py)")
    manifest = json.loads(manifest_path.read_text())
    assert manifest
    for name, entry in manifest.items():
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            f = gio.open_frames(fixtures_dir / "io" / entry["path"], **entry.get("open", {}))
        assert f.attrs["format"] == entry["format"], name
        assert list(f.shape) == entry["shape"] and str(f.dtype) == entry["dtype"], name
        assert [int(v) for v in f["frame"].values] == entry["frame"], name
        if entry.get("fps"):
            assert f.attrs["fps"] == entry["fps"], name
        values = f.values
        assert [_sha(x) for x in values] == entry["sha256_per_frame"], name


_ROW_KEYS = [np.s_[1:3], np.s_[0:1], np.s_[-2:], np.s_[2], np.s_[-1], np.s_[3:3], np.s_[4:1],
             np.s_[:], np.s_[::2], np.s_[1:4, ::-2]]


def _band_cases(tmp_path: Path, rng: np.random.Generator) -> dict[str, tuple[Path, dict]]:
    """Every reader and layout whose frames are memory-mapped, and a decoded one."""
    import tifffile

    a = frames_u16(rng, (7, 6, 8))
    cases = _all_formats(tmp_path, a)
    rgb = rng.integers(0, 256, (5, 6, 8, 3), dtype=np.uint8)
    tifffile.imwrite(tmp_path / "rgb.tif", rgb, photometric="rgb")
    with tifffile.TiffWriter(tmp_path / "pages.tif") as tw:  # page by page: per-page offsets
        for img in (a % 256).astype(np.uint8):
            tw.write(img, photometric="minisblack", contiguous=False, metadata=None)
    cases.update({
        "tiff-rgb": (tmp_path / "rgb.tif", {}),
        "tiff-pages": (tmp_path / "pages.tif", {}),
        "cine-u8": (writers.write_cine(tmp_path / "u8.cine", (a % 256).astype(np.uint8), fps=10.0), {}),
        "cine-rgb": (writers.write_cine(tmp_path / "rgb.cine", rgb, fps=10.0), {}),
        "mraw-8": (writers.write_mraw(tmp_path / "b8.mraw", (a % 256).astype(np.uint8), fps=10.0, bit=8), {}),
        "mraw-16": (writers.write_mraw(tmp_path / "b16.mraw", a, fps=10.0, bit=16), {}),
    })
    return cases


@pytest.mark.parametrize("rows", _ROW_KEYS, ids=str)
def test_band_of_rows_reads_as_the_whole_frames_cut(tmp_path, rng, rows):
    """A band of rows (what the space-time stage reads) is the whole frames' band, from
    every reader, through the source and through dask, for any run of frames."""
    for name, (path, kw) in _band_cases(tmp_path, rng).items():
        f = gio.open_frames(path, chunks=3, **kw)
        whole = f.values
        key = rows if isinstance(rows, tuple) else (rows,)
        for kt in (np.s_[1:6], np.s_[2], np.s_[::2], np.s_[-1]):
            expected = whole[(kt,) + key]
            got = f.data[(kt,) + key].compute()
            np.testing.assert_array_equal(got, expected, err_msg=f"{name} {kt} {rows}")
            assert got.dtype == whole.dtype, name


def test_band_of_rows_reads_only_the_band(tmp_path, rng, monkeypatch):
    """Memory-mapped frames read a band of rows without reading whole frames, and return
    a copy (the map is let go); a bottom-up cine's band is its stored rows, flipped."""
    cases = _band_cases(tmp_path, rng)
    whole_reads = []
    real = _common.MappedFrames.read
    monkeypatch.setattr(_common.MappedFrames, "read",
                        lambda src, a, b: whole_reads.append(src.path) or real(src, a, b))
    for name in ("tiff", "tiff-rgb", "tiff-pages", "cine", "cine-u8", "cine-rgb", "cine-p12",
                 "mraw", "mraw-8", "mraw-16"):
        path, kw = cases[name]
        f = gio.open_frames(path, chunks=3, **kw)
        whole_reads.clear()
        band = f.data[:, 2:5, :].compute()
        one = f.data[4, 3, :].compute()
        assert whole_reads == [], name
        src = next(v for v in f.data.dask.values() if isinstance(v, _common.MappedFrames))
        block = src[1:3, 2:4]
        assert block.base is None or not isinstance(block.base, np.memmap), name
        whole_reads.clear()
        np.testing.assert_array_equal(band, f.values[:, 2:5], err_msg=name)
        np.testing.assert_array_equal(one, f.values[4, 3], err_msg=name)


def test_committed_fixtures_band_of_rows(fixtures_dir):
    """The committed fixtures (incl. packed 10- and 12-bit cine, bottom-up cine, videos)
    read a band of rows as their whole frames' band."""
    manifest_path = fixtures_dir / "io" / "manifest.json"
    if not manifest_path.exists():
        pytest.skip("fixtures/io not built (python fixtures/make_fixtures.py)")
    for name, entry in json.loads(manifest_path.read_text()).items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f = gio.open_frames(fixtures_dir / "io" / entry["path"], chunks=3, **entry.get("open", {}))
        whole = f.values
        ny = whole.shape[1]
        for rows in (np.s_[1:4], np.s_[ny // 2], np.s_[ny - 3:]):
            np.testing.assert_array_equal(f.data[:, rows, :].compute(), whole[:, rows, :], err_msg=name)


def test_band_of_rows_of_a_file_truncated_after_opening(tmp_path, rng):
    """A file cut short after it was opened: a band read past its end raises FootageError,
    as a whole-frame read does."""
    a = frames_u16(rng, (6, 8, 10))
    p = writers.write_cine(tmp_path / "a.cine", a, fps=10.0)
    f = gio.open_frames(p, chunks=2)
    with open(p, "r+b") as fh:
        fh.truncate(p.stat().st_size - 200)
    np.testing.assert_array_equal(f.data[:2, 1:3].compute(), a[:2, 1:3])  # before the cut
    with pytest.raises(FootageError, match="file changed since it was opened"):
        f.data[4:, 1:3].compute()
    with pytest.raises(FootageError, match="file changed since it was opened"):
        f.data[4:].compute()
