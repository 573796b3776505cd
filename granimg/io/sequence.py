"""Numbered image sequences: a folder or a glob of TIFF, PNG, BMP or JPEG files.

Files are sorted by the number in their name (the last run of digits, so ``run2_frame_10``
is frame 10 and comes after ``run2_frame_9``). Numbers must be consecutive: a gap raises
FootageError naming the first missing number unless ``allow_gaps=True``, in which case
the ``frame`` coordinate holds the numbers and ``t`` follows them. At open time every
file's header (not its pixels) is read to check that sizes and dtypes agree. Colour images
are converted to grey when read, with the BT.601 luma every reader uses
(:func:`granimg.io._common.luma`), so that a frame reads the same from any format.
"""

from __future__ import annotations

import glob as _glob
import re
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import tifffile
import xarray as xr
from PIL import Image, UnidentifiedImageError

from granimg.errors import FootageError
from granimg.io._common import FrameSource, luma, to_dataarray
from granimg.io._registry import is_glob, register
from granimg.io.tiff import read_tiff_pages, tiff_logged_errors

__all__ = ["SequenceReader", "first_gap", "frame_number", "list_sequence", "sort_numbered"]

IMAGE_EXTENSIONS = (".tif", ".tiff", ".png", ".bmp", ".jpg", ".jpeg")
_DIGITS = re.compile(r"(\d+)")

#: PIL mode -> (dtype, colour) for the header check
_MODES = {
    "L": (np.uint8, False),
    "P": (np.uint8, True),
    "RGB": (np.uint8, True),
    "RGBA": (np.uint8, True),
    "LA": (np.uint8, True),
    "I;16": (np.uint16, False),
    "I;16B": (np.uint16, False),
    "I;16L": (np.uint16, False),
    "I;16N": (np.uint16, False),
}


def frame_number(name: str) -> int | None:
    """The frame number in a file name: the last run of digits in its stem, or None."""
    found = _DIGITS.findall(Path(name).stem)
    return int(found[-1]) if found else None


def sort_numbered(paths: list[Path]) -> tuple[list[Path], np.ndarray]:
    """Sort files by their frame number (natural sort); returns paths and numbers.

    Raises FootageError if a name has no number or two files share one.
    """
    numbered = []
    for p in paths:
        k = frame_number(p.name)
        if k is None:
            raise FootageError(f"{p}: file name has no frame number")
        numbered.append((k, p))
    numbered.sort(key=lambda kp: kp[0])
    numbers = np.array([k for k, _ in numbered], dtype=np.int64)
    if len(numbers) > 1:
        dup = np.flatnonzero(np.diff(numbers) == 0)
        if len(dup):
            i = dup[0]
            raise FootageError(f"{numbered[i + 1][1]}: frame number {numbers[i]} also used by "
                               f"{numbered[i][1].name}")
    return [p for _, p in numbered], numbers


def first_gap(numbers: np.ndarray) -> int | None:
    """The smallest missing number between ``numbers.min()`` and ``numbers.max()`` (sorted input)."""
    if len(numbers) < 2:
        return None
    jump = np.flatnonzero(np.diff(numbers) > 1)
    return int(numbers[jump[0]] + 1) if len(jump) else None


def list_sequence(path: Path) -> list[Path]:
    """Image files of a folder or glob, all of one extension (FootageError otherwise)."""
    if is_glob(path):
        files = [Path(f) for f in _glob.glob(str(path)) if Path(f).is_file()]
        where = f"{path}: glob"
    else:
        files = [f for f in path.iterdir() if f.is_file() and not f.name.startswith(".")]
        where = f"{path}: folder"
    images = [f for f in files if f.suffix.lower() in IMAGE_EXTENSIONS]
    if not images:
        raise FootageError(f"{where} matches no image files ({', '.join(IMAGE_EXTENSIONS)})")
    exts = Counter(_canonical_ext(f) for f in images)
    if len(exts) > 1:
        listed = ", ".join(f"{n} {e}" for e, n in exts.most_common())
        raise FootageError(f"{where} holds images of several types ({listed}); pass a glob such as "
                           f"'{path if is_glob(path) else path / '*'}{exts.most_common(1)[0][0]}'")
    return images


def _canonical_ext(p: Path) -> str:
    e = p.suffix.lower()
    return {".tiff": ".tif", ".jpeg": ".jpg"}.get(e, e)


def _header(p: Path) -> tuple[tuple[int, int], np.dtype, bool, int]:
    """(ny, nx), dtype, colour, bits of one image file, from its header only."""
    if _canonical_ext(p) == ".tif":
        try:
            with tiff_logged_errors(), tifffile.TiffFile(p) as tif:
                page = tif.pages.first
                if len(tif.pages) != 1:
                    raise FootageError(f"{p}: holds {len(tif.pages)} pages; a sequence needs one image per file")
                colour = page.samplesperpixel > 1
                return tuple(page.shape[:2]), np.dtype(page.dtype).newbyteorder("="), colour, int(page.bitspersample)
        except tifffile.TiffFileError as exc:
            raise FootageError(f"{p}: not a readable TIFF ({exc})") from None
    try:
        with Image.open(p) as im:
            mode, (nx, ny) = im.mode, im.size
            bits = im.info.get("bits")
    except (UnidentifiedImageError, OSError) as exc:
        raise FootageError(f"{p}: not a readable image ({exc})") from None
    if mode not in _MODES:
        raise FootageError(f"{p}: image mode {mode!r} not supported (expected 8/16-bit grey or 8-bit colour)")
    dtype, colour = _MODES[mode]
    return (ny, nx), np.dtype(dtype), colour, int(bits or np.dtype(dtype).itemsize * 8)


def _decode(p: Path, colour: bool) -> np.ndarray:
    """Pixels of one image file, (ny, nx), grey."""
    if _canonical_ext(p) == ".tif":
        img = read_tiff_pages(p, 0)[0]
    else:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise FootageError(f"{p}: cannot decode image")
    if img.ndim == 3:
        # the same luma as every other reader's colour frames (tifffile gives RGB(A),
        # OpenCV BGR(A)): a frame reads the same from a PNG as from a TIFF
        img = luma(img, order="rgb" if _canonical_ext(p) == ".tif" else "bgr")
    return img


class FileFrames(FrameSource):
    """One image file per frame, decoded when a chunk is read."""

    def __init__(self, files: list[Path], frame_shape: tuple[int, int], dtype: np.dtype,
                 colour: bool) -> None:
        self.files = [Path(f) for f in files]
        self.shape = (len(files), int(frame_shape[0]), int(frame_shape[1]))
        self.dtype = np.dtype(dtype)
        self.colour = colour

    def read(self, start: int, stop: int) -> np.ndarray:
        out = np.empty((max(stop - start, 0),) + self.shape[1:], dtype=self.dtype)
        for i, f in enumerate(self.files[start:stop]):
            img = _decode(f, self.colour)
            if img.shape != self.shape[1:] or img.dtype != self.dtype:
                raise FootageError(f"{f}: decoded as {img.shape} {img.dtype}, expected "
                                   f"{self.shape[1:]} {self.dtype} (file changed since opening?)")
            out[i] = img
        return out


class SequenceReader:
    """A folder or glob of numbered images."""

    name = "sequence"
    extensions: tuple[str, ...] = ()
    description = "folder or glob of numbered TIFF/PNG/BMP/JPEG images, one frame per file"

    def can_read(self, path: Path) -> bool:
        return is_glob(path) or path.is_dir()

    def open(self, path: Path, *, chunks: int | None = None, fps: float | None = None,
             allow_gaps: bool = False, scale: bool = False) -> xr.DataArray:
        path = Path(path)
        files, numbers = sort_numbered(list_sequence(path))
        gap = first_gap(numbers)
        if gap is not None and not allow_gaps:
            raise FootageError(f"{path}: missing frame {gap} (numbers run {numbers[0]}..{numbers[-1]} "
                               f"with {numbers[-1] - numbers[0] + 1 - len(numbers)} missing; "
                               "allow_gaps=True to accept)")
        shape0, dtype0, colour0, bits0 = _header(files[0])
        for f in files[1:]:
            shape, dtype, _colour, _ = _header(f)
            if shape != shape0:
                raise FootageError(f"{f}: size {shape[1]}x{shape[0]} differs from the first frame's "
                                   f"{shape0[1]}x{shape0[0]} ({files[0].name})")
            if dtype != dtype0:
                raise FootageError(f"{f}: dtype {dtype} differs from the first frame's {dtype0} ({files[0].name})")
        source = FileFrames(files, shape0, dtype0, colour0)
        return to_dataarray(
            source,
            path=path,
            format=self.name,
            fps=fps,
            frame_numbers=numbers,
            bit_depth=bits0,
            chunks=chunks,
            scale=(0.0, float(2**bits0 - 1)) if scale else None,
            metadata={"n_files": len(files), "file_type": _canonical_ext(files[0]).lstrip(".")},
        )


register(SequenceReader())
