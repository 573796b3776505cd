"""Multipage TIFF stacks (tifffile), 8- and 16-bit, grey or colour.

Uncompressed stacks are memory-mapped: either the whole series is one contiguous block
(tifffile's ``series.dataoffset``, true for files tifffile writes) or each page is one
contiguous strip run (``page.is_contiguous``). Compressed stacks are decoded page by page,
per dask chunk, with tifffile. The frame rate comes from tifffile's shaped metadata
(``{"fps": ...}`` in the ImageDescription JSON) or ImageJ's ``finterval``. Colour pages
(RGB or RGBA, interleaved or planar) are read as grey: the ITU-R BT.601 luma
(:func:`granimg.io._common.luma`), as the image-sequence reader does.
"""

from __future__ import annotations

import contextlib
import functools
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import tifffile
import xarray as xr

from granimg.errors import FootageError
from granimg.io._common import (
    FrameSource,
    MappedFrames,
    check_span,
    decode_colour,
    decode_plain,
    luma,
    to_dataarray,
)
from granimg.io._registry import register

__all__ = ["TiffReader", "read_tiff_pages", "tiff_logged_errors"]


class _ErrorLog(logging.Handler):
    """Collects what tifffile logs at WARNING and above (it logs, rather than raises, on
    a broken IFD chain and then returns fewer pages)."""

    def __init__(self) -> None:
        super().__init__(level=logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


@contextlib.contextmanager
def tiff_logged_errors() -> Iterator[_ErrorLog]:
    """Capture tifffile's log records (and keep them off stderr) inside the block."""
    log = logging.getLogger("tifffile")
    handler = _ErrorLog()
    old = log.propagate
    log.addHandler(handler)
    log.propagate = False
    try:
        yield handler
    finally:
        log.removeHandler(handler)
        log.propagate = old


class TiffPages(FrameSource):
    """Compressed (or non-contiguous) TIFF pages decoded with tifffile, chunk by chunk."""

    def __init__(self, path: Path, shape: tuple[int, int, int], dtype: np.dtype,
                 sample_axis: int | None = None) -> None:
        self.path = Path(path)
        self.shape = shape
        self.dtype = np.dtype(dtype).newbyteorder("=")
        self.sample_axis = sample_axis  # axis of the colour samples in a page, or None (grey)

    def read(self, start: int, stop: int) -> np.ndarray:
        if stop <= start:
            return self._empty()
        block = read_tiff_pages(self.path, range(start, stop), colour=self.sample_axis is not None)
        if self.sample_axis is not None:
            block = luma(np.moveaxis(block, 1 + self.sample_axis, -1))
        if block.shape[1:] != self.shape[1:]:
            raise FootageError(f"{self.path}: pages {start}..{stop - 1} have shape {block.shape[1:]}, "
                               f"expected {self.shape[1:]}")
        return np.ascontiguousarray(block, dtype=self.dtype)


def read_tiff_pages(path: Path, pages: range | int, *, colour: bool = False) -> np.ndarray:
    """Decode ``pages`` of a TIFF; returns (k, ny, nx), or (k, ...) with the samples axis of
    colour pages. FootageError if tifffile fails."""
    try:
        with tiff_logged_errors():
            block = tifffile.imread(path, key=pages, maxworkers=1)
    except (tifffile.TiffFileError, OSError, ValueError, IndexError) as exc:
        raise FootageError(f"{path}: cannot decode TIFF page(s) {pages} ({exc})") from None
    if isinstance(pages, int) or block.ndim == (3 if colour else 2):
        block = block[np.newaxis]
    return block


def _frame_rate(tif: tifffile.TiffFile) -> tuple[float | None, dict[str, Any]]:
    """Rate [s-1] and extra scalar metadata from shaped or ImageJ metadata."""
    meta: dict[str, Any] = {}
    fps = None
    shaped = tif.shaped_metadata[0] if tif.is_shaped and tif.shaped_metadata else {}
    for k, v in shaped.items():
        if k not in ("shape", "axes") and isinstance(v, (int, float, str)) and not isinstance(v, bool):
            meta[k] = v
    if "fps" in meta:
        fps = float(meta.pop("fps"))
    ij = tif.imagej_metadata or {}
    if fps is None and ij.get("finterval"):
        fps = 1.0 / float(ij["finterval"])
    elif fps is None and ij.get("fps"):
        fps = float(ij["fps"])
    return (fps if fps and np.isfinite(fps) and fps > 0 else None), meta


def _inspect(tif: tifffile.TiffFile, path: Path, size: int) -> tuple[FrameSource, dict[str, Any]]:
    n_pages = len(tif.pages)
    if n_pages == 0:
        raise FootageError(f"{path}: TIFF holds no images")
    if len(tif.series) > 1:
        shapes = ", ".join(f"{s.shape} {s.dtype}" for s in tif.series[:3])
        raise FootageError(f"{path}: pages of different sizes or dtypes ({shapes}...); expected one stack "
                           "of equal grey frames")
    series = tif.series[0]
    page0 = tif.pages.first
    spp = int(page0.samplesperpixel)
    axes = series.axes
    shape = tuple(series.shape)
    sample_axis = None  # position of the samples axis within a page (0: planar, 2: interleaved)
    if spp in (3, 4) and "S" in axes and int(page0.photometric) == 2:  # RGB(A)
        page_axes = axes[-3:]
        if page_axes not in ("YXS", "SYX") or len(axes) > 4:
            raise FootageError(f"{path}: colour TIFF series with axes {axes!r}; expected pages of "
                               "ny x nx x samples")
        sample_axis = page_axes.index("S")
        shape = tuple(d for d, a in zip(shape, axes) if a != "S")
    elif spp != 1:
        raise FootageError(f"{path}: TIFF series of shape {series.shape} ({spp} samples per pixel, "
                           f"photometric {int(page0.photometric)}); expected grey or RGB(A) frames")
    if len(shape) == 2:
        shape = (1,) + shape
    if len(shape) != 3:
        raise FootageError(f"{path}: TIFF series of shape {series.shape} (axes {axes!r}); expected "
                           "one stack of frames (pages of ny x nx)")
    n, ny, nx = (int(s) for s in shape)
    if n != n_pages:
        raise FootageError(f"{path}: metadata says {n} frames but the file holds {n_pages} pages "
                           "(truncated?)")
    file_dtype = np.dtype(series.dtype).newbyteorder(tif.byteorder)  # tifffile reports native order
    frame_bytes = ny * nx * file_dtype.itemsize * (spp if sample_axis is not None else 1)
    decode = functools.partial(decode_plain, file_dtype=file_dtype.str)
    row_bytes = frame_bytes // ny  # uncompressed rows are stored whole, one after another
    info = {"bit_depth": int(page0.bitspersample), "n_pages": n_pages,
            "colour": "RGB, read as grey: 0.299 R + 0.587 G + 0.114 B (ITU-R BT.601)"
            if sample_axis is not None else "grey"}
    if sample_axis == 2:  # interleaved: mapped like grey pages, converted per chunk
        decode = functools.partial(decode_colour, file_dtype=file_dtype.str, channels=spp)
    elif sample_axis == 0:  # planar: tifffile assembles the planes
        return TiffPages(path, (n, ny, nx), file_dtype, sample_axis=0), info
    if series.dataoffset is not None:
        check_span(path, int(series.dataoffset), n * frame_bytes, size, f"pixel data of {n} frames")
        offsets = int(series.dataoffset) + frame_bytes * np.arange(n, dtype=np.int64)
        return MappedFrames(path, offsets, frame_bytes, (ny, nx), file_dtype, decode,
                            row_bytes=row_bytes), info
    offsets = np.empty(n, dtype=np.int64)
    mappable = True
    page_shape = (ny, nx) if sample_axis is None else (ny, nx, spp)
    for i, page in enumerate(tif.pages):
        if page.shape != page_shape or np.dtype(page.dtype).newbyteorder(tif.byteorder) != file_dtype:
            raise FootageError(f"{path}: page {i} is {page.shape} {page.dtype}, page 0 is "
                               f"{(ny, nx)} {file_dtype}")
        for off, cnt in zip(page.dataoffsets, page.databytecounts):
            check_span(path, int(off), int(cnt), size, f"page {i} data")
        contiguous = page.is_contiguous if page.compression == 1 else False
        if isinstance(contiguous, tuple):  # older tifffile: (offset, bytecount) or None
            contiguous, first, count = True, contiguous[0], contiguous[1]
        elif contiguous:
            first, count = page.dataoffsets[0], sum(page.databytecounts)
        if contiguous and count == frame_bytes:
            offsets[i] = first
        else:
            mappable = False
    if mappable:
        return MappedFrames(path, offsets, frame_bytes, (ny, nx), file_dtype, decode,
                            row_bytes=row_bytes), info
    return TiffPages(path, (n, ny, nx), file_dtype, sample_axis=sample_axis), info


class TiffReader:
    """Multipage TIFF (``.tif``, ``.tiff``)."""

    name = "tiff"
    extensions = (".tif", ".tiff")
    description = "multipage TIFF stack, 8/16-bit grey or RGB read as grey (memory-mapped when uncompressed)"

    def can_read(self, path: Path) -> bool:
        return path.suffix.lower() in self.extensions and path.is_file()

    def open(self, path: Path, *, chunks: int | None = None, fps: float | None = None,
             allow_gaps: bool = False, scale: bool = False) -> xr.DataArray:
        path = Path(path)
        size = path.stat().st_size
        if size == 0:
            raise FootageError(f"{path}: empty file (0 bytes)")
        with tiff_logged_errors() as log:
            try:
                with tifffile.TiffFile(path) as tif:
                    source, info = _inspect(tif, path, size)
                    file_fps, meta = _frame_rate(tif)
            except tifffile.TiffFileError as exc:
                raise FootageError(f"{path}: not a readable TIFF ({exc})") from None
        if log.messages:
            raise FootageError(f"{path}: truncated or corrupted TIFF ({log.messages[0]})")
        exposure = meta.pop("exposure_s", None)
        bit_depth = int(meta.pop("bit_depth", info["bit_depth"]))
        meta["tiff_colour"] = info["colour"]
        return to_dataarray(
            source,
            path=path,
            format=self.name,
            fps=fps or file_fps,
            file_fps=file_fps,
            bit_depth=bit_depth,
            exposure_s=float(exposure) if exposure is not None else None,
            chunks=chunks,
            scale=(0.0, float(2**bit_depth - 1)) if scale else None,
            metadata=meta,
        )


register(TiffReader())
