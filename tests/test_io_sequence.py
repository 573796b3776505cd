"""Numbered image sequences: natural sort, gaps, header checks, round trips."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
from hypothesis import given, settings
from hypothesis import strategies as st

import granimg.io as gio
from granimg.errors import FootageError
from granimg.io.sequence import first_gap, frame_number, sort_numbered
from synthetic import writers


@settings(max_examples=60, deadline=None)
@given(
    numbers=st.lists(st.integers(0, 10**6), min_size=1, max_size=40, unique=True),
    digits=st.integers(1, 8),
    prefix=st.sampled_from(["frame_", "run2_img", "", "cam-07-", "a1b2c"]),
    ext=st.sampled_from([".png", ".TIF", ".jpeg"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_natural_sort_by_last_number(numbers, digits, prefix, ext, seed):
    names = [Path(f"{prefix}{k:0{digits}d}{ext}") for k in numbers]
    shuffled = list(np.random.default_rng(seed).permutation(np.array(names, dtype=object)))
    paths, got = sort_numbered(shuffled)
    np.testing.assert_array_equal(got, sorted(numbers))
    assert [frame_number(p.name) for p in paths] == sorted(numbers)


@settings(max_examples=100, deadline=None)
@given(st.sets(st.integers(-50, 200), min_size=1, max_size=60))
def test_first_gap_is_smallest_missing_number(numbers):
    arr = np.array(sorted(numbers))
    missing = sorted(set(range(arr[0], arr[-1] + 1)) - numbers)
    assert first_gap(arr) == (missing[0] if missing else None)


@settings(max_examples=15, deadline=None)
@given(
    numbers=st.sets(st.integers(0, 30), min_size=2, max_size=8),
    fps=st.sampled_from([None, 100.0, 2500.0]),
)
def test_gaps_error_or_follow_numbers(tmp_path_factory, numbers, fps):
    folder = tmp_path_factory.mktemp("seq")
    nums = sorted(numbers)
    frames = (np.arange(len(nums), dtype=np.uint8)[:, None, None] * 7 + np.zeros((1, 3, 4), np.uint8))
    for k, img in zip(nums, frames):
        writers.write_sequence(folder, img[None], start=k, digits=3)
    gap = first_gap(np.array(nums))
    if gap is not None:
        with pytest.raises(FootageError, match=rf"missing frame {gap} "):
            gio.open_frames(folder, fps=fps)
    f = gio.open_frames(folder, fps=fps, allow_gaps=True)
    np.testing.assert_array_equal(f["frame"].values, nums)
    rel = np.array(nums) - nums[0]
    np.testing.assert_allclose(f["t"].values, rel / fps if fps else rel, rtol=1e-15)
    np.testing.assert_array_equal(f.values, frames)


@pytest.mark.parametrize(("ext", "dtype"), [("png", np.uint8), ("png", np.uint16), ("tif", np.uint16), ("bmp", np.uint8)])
def test_round_trip_lossless(tmp_path, rng, ext, dtype):
    a = rng.integers(0, np.iinfo(dtype).max, (5, 4, 7), dtype=dtype, endpoint=True)
    writers.write_sequence(tmp_path / "s", a, ext=ext, start=8, digits=2)  # 08, 09, 10, 11, 12: natural order
    f = gio.open_frames(tmp_path / "s", chunks=2, fps=50.0)
    assert f.attrs["format"] == "sequence" and f.dtype == dtype
    assert f.attrs["bit_depth"] == np.dtype(dtype).itemsize * 8
    np.testing.assert_array_equal(f["frame"].values, np.arange(8, 13))
    np.testing.assert_array_equal(f.values, a)


def test_jpeg_reads_close(tmp_path, rng):
    smooth = np.linspace(0, 200, 16 * 24).reshape(1, 16, 24).repeat(3, 0).astype(np.uint8)
    writers.write_sequence(tmp_path / "j", smooth, ext="jpg")
    f = gio.open_frames(tmp_path / "j")
    assert f.dtype == np.uint8 and f.shape == (3, 16, 24)
    # JPEG at quality 95 on a smooth ramp: a few counts of error at most
    assert np.abs(f.values.astype(int) - smooth).max() <= 4


def test_glob(tmp_path, rng):
    a = rng.integers(0, 255, (4, 3, 5), dtype=np.uint8)
    writers.write_sequence(tmp_path, a, prefix="cam1_")
    writers.write_sequence(tmp_path, a[::-1], prefix="cam2_")
    np.testing.assert_array_equal(gio.open_frames(tmp_path / "cam2_*.png").values, a[::-1])


def test_colour_images_become_grey(tmp_path, rng):
    # BT.601 luma rounded to the nearest count, as every reader does: a frame reads the
    # same from a colour PNG sequence as from a colour TIFF (OpenCV's own conversion
    # rounds its fixed-point weights differently: by a count on ~0.14 % of pixels)
    bgr = rng.integers(0, 255, (2, 4, 6, 3), dtype=np.uint8)
    for i, img in enumerate(bgr):
        cv2.imwrite(str(tmp_path / f"c_{i}.png"), img)
    f = gio.open_frames(tmp_path)
    b, g, r = (bgr[..., i].astype(float) for i in range(3))
    expected = np.rint(0.299 * r + 0.587 * g + 0.114 * b).astype(np.uint8)
    np.testing.assert_array_equal(f.values, expected)
    tifffile.imwrite(tmp_path / "rgb.tif", bgr[..., ::-1], photometric="rgb")
    np.testing.assert_array_equal(gio.open_frames(tmp_path / "rgb.tif").values, expected)


def test_empty_folder(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(FootageError, match=r"folder matches no image files"):
        gio.open_frames(tmp_path)


def test_glob_matching_nothing(tmp_path):
    with pytest.raises(FootageError, match=r"glob matches no image files"):
        gio.open_frames(tmp_path / "*.png")


def test_mismatched_sizes(tmp_path, rng):
    writers.write_sequence(tmp_path, rng.integers(0, 255, (2, 5, 9), dtype=np.uint8))
    writers.write_sequence(tmp_path, rng.integers(0, 255, (1, 5, 8), dtype=np.uint8), start=2)
    with pytest.raises(FootageError, match=r"frame_00002\.png: size 8x5 differs from the first frame's 9x5"):
        gio.open_frames(tmp_path)


def test_mismatched_dtypes(tmp_path, rng):
    writers.write_sequence(tmp_path, rng.integers(0, 255, (2, 5, 9), dtype=np.uint8))
    writers.write_sequence(tmp_path, rng.integers(0, 999, (1, 5, 9), dtype=np.uint16), start=2)
    with pytest.raises(FootageError, match=r"frame_00002\.png: dtype uint16 differs from the first frame's uint8"):
        gio.open_frames(tmp_path)


def test_missing_frame_named(tmp_path, rng):
    a = rng.integers(0, 255, (10, 3, 4), dtype=np.uint8)
    writers.write_sequence(tmp_path, a, start=1)
    (tmp_path / "frame_00004.png").unlink()
    (tmp_path / "frame_00007.png").unlink()
    with pytest.raises(FootageError, match=r"missing frame 4 \(numbers run 1\.\.10 with 2 missing"):
        gio.open_frames(tmp_path)


def test_mixed_types(tmp_path, rng):
    writers.write_sequence(tmp_path, rng.integers(0, 255, (2, 3, 4), dtype=np.uint8), ext="png")
    writers.write_sequence(tmp_path, rng.integers(0, 255, (1, 3, 4), dtype=np.uint8), ext="tif", start=5)
    with pytest.raises(FootageError, match=r"several types \(2 \.png, 1 \.tif\)"):
        gio.open_frames(tmp_path)


def test_duplicate_number(tmp_path, rng):
    a = rng.integers(0, 255, (2, 3, 4), dtype=np.uint8)
    writers.write_sequence(tmp_path, a, prefix="a_")
    writers.write_sequence(tmp_path, a[:1], prefix="b_", digits=2)
    with pytest.raises(FootageError, match=r"frame number 0 also used by"):
        gio.open_frames(tmp_path)


def test_unnumbered_name(tmp_path, rng):
    writers.write_sequence(tmp_path, rng.integers(0, 255, (2, 3, 4), dtype=np.uint8))
    cv2.imwrite(str(tmp_path / "background.png"), np.zeros((3, 4), np.uint8))
    with pytest.raises(FootageError, match=r"background\.png: file name has no frame number"):
        gio.open_frames(tmp_path)


def test_unreadable_image(tmp_path, rng):
    writers.write_sequence(tmp_path, rng.integers(0, 255, (2, 3, 4), dtype=np.uint8))
    (tmp_path / "frame_00002.png").write_text("not a png")
    with pytest.raises(FootageError, match=r"frame_00002\.png: not a readable image"):
        gio.open_frames(tmp_path)
