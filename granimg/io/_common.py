"""The one helper every reader hands its decoded frames to.

A reader parses its file's header, checks it, and describes where the pixels are as a
:class:`FrameSource` (an object with ``shape``, ``dtype`` and ``read(start, stop)``).
:func:`to_dataarray` wraps any source into the lazy ``(t, y, x)`` DataArray of the public
contract: dask-backed, chunked along ``t``, with the ``t``/``frame``/``y``/``x`` coordinates
and the attrs every stage relies on. No reader builds a DataArray itself.

Sources hold paths and numbers, never open files or memory maps, so a dask graph pickles
small and runs on dask.distributed workers; each ``read`` maps (or opens) the file anew.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import dask
import dask.array as da
import numpy as np
import xarray as xr

from granimg import _progress
from granimg.errors import FootageError

__all__ = [
    "FrameSource",
    "MappedFrames",
    "check_span",
    "decode_plain",
    "default_chunk",
    "scale_levels",
    "to_dataarray",
    "unpack_10bit",
    "unpack_12bit",
]

#: target size of one dask chunk [bytes]: big enough to amortise per-task overhead, small
#: enough that a few chunks in flight on 2 workers stay well under 300 MB
CHUNK_BYTES = 48 * 2**20

#: attrs of the public contract; everything else a reader adds is camera metadata
STANDARD_ATTRS = ("fps", "exposure_s", "bit_depth", "source", "format", "units", "long_name")


class FrameSource:
    """Lazily readable frames, shape ``(n, ny, nx)``; subclasses implement ``read``.

    Indexing (``source[a:b, ys, xs]``) is what :func:`dask.array.from_array` calls; it
    reads frames ``a..b`` only, and of them only rows ``ys`` when ``ys`` is a run of rows
    (a slice of step 1, or one row): see :meth:`read_rows`.
    """

    shape: tuple[int, int, int]
    dtype: np.dtype

    @property
    def ndim(self) -> int:
        return 3

    def read(self, start: int, stop: int) -> np.ndarray:
        """Frames ``start..stop-1`` as a C-contiguous array ``(stop - start, ny, nx)``."""
        raise NotImplementedError

    def read_rows(self, start: int, stop: int, r0: int, r1: int) -> np.ndarray:
        """Rows ``r0..r1-1`` of frames ``start..stop-1``, ``(stop - start, r1 - r0, nx)``.

        By default the whole frames are read and cut; sources that can reach a band of
        rows in the file (uncompressed frames: :class:`MappedFrames`) read only its bytes.
        """
        return self.read(start, stop)[:, r0:r1]

    def __getitem__(self, key: Any) -> np.ndarray:
        if not isinstance(key, tuple):
            key = (key,)
        key = key + (slice(None),) * (3 - len(key))
        kt, rest = key[0], key[1:]
        n = self.shape[0]
        one = isinstance(kt, (int, np.integer))
        if one:
            i = int(kt) + n if kt < 0 else int(kt)
            if not 0 <= i < n:
                raise IndexError(f"frame index {kt} out of range for {n} frames")
            idx = range(i, i + 1)
        else:
            idx = range(*kt.indices(n))
            if len(idx) == 0:
                return self._empty()[(slice(None),) + rest]
        lo, hi = min(idx), max(idx) + 1
        band = _row_run(rest[0], self.shape[1])
        if band is None:
            block = self.read(lo, hi)
        else:  # a run of rows (a space-time band): only those rows are read
            r0, r1, rows = band
            rest = (rows,) + rest[1:]
            block = (self.read_rows(lo, hi, r0, r1) if r1 > r0 else
                     np.empty((hi - lo, 0, self.shape[2]), dtype=self.dtype))
        _progress.advance(hi - lo)
        if one:
            return block[(0,) + rest]
        if idx.step != 1:
            block = block[np.asarray(idx) - lo]
        return block[(slice(None),) + rest]

    def _empty(self) -> np.ndarray:
        return np.empty((0,) + tuple(self.shape[1:]), dtype=self.dtype)


def _row_run(key: Any, ny: int) -> tuple[int, int, Any] | None:
    """``(r0, r1, rows)`` when the row index `key` picks a run of rows ``r0..r1-1`` short
    of the whole frame (``rows`` then indexes the band as `key` indexed the frame), else
    None."""
    if isinstance(key, (int, np.integer)):
        r = int(key) + ny if key < 0 else int(key)
        if not 0 <= r < ny:
            raise IndexError(f"row index {key} out of range for {ny} rows")
        return r, r + 1, 0
    if isinstance(key, slice) and key.step in (None, 1):
        r0, r1, _ = key.indices(ny)
        r1 = max(r0, r1)
        if (r0, r1) != (0, ny):
            return r0, r1, slice(None)
    return None


Decoder = Callable[[np.ndarray, tuple[int, int]], np.ndarray]


def decode_plain(raw: np.ndarray, frame_shape: tuple[int, int], *, file_dtype: str,
                 bottom_up: bool = False) -> np.ndarray:
    """Uncompressed pixels: ``raw`` (n, nbytes) uint8 -> (n, ny, nx) in native byte order."""
    ny, nx = frame_shape
    dt = np.dtype(file_dtype)
    frames = raw[:, : ny * nx * dt.itemsize].view(dt).reshape(raw.shape[0], ny, nx)
    if bottom_up:
        frames = frames[:, ::-1, :]
    return np.ascontiguousarray(frames, dtype=dt.newbyteorder("="))


#: weights of the R, G, B channels in the grey value of a colour frame (ITU-R BT.601 luma,
#: as OpenCV's ``COLOR_RGB2GRAY``)
LUMA_RGB = (0.299, 0.587, 0.114)


def luma(pixels: np.ndarray, *, order: str = "rgb") -> np.ndarray:
    """Grey frames from colour ones: ``pixels`` (..., c >= 3) -> (...) of the same dtype.

    The BT.601 weights :data:`LUMA_RGB` (``order`` "rgb", or "bgr" for B, G, R words) in
    float32, rounded to the nearest count; a fourth (alpha) channel is ignored. A grey
    pixel (R = G = B) stays exactly itself.
    """
    w = np.asarray(LUMA_RGB if order == "rgb" else LUMA_RGB[::-1], dtype=np.float32)
    grey = pixels[..., :3].astype(np.float32) @ w
    return np.rint(grey, out=grey).astype(np.dtype(pixels.dtype).newbyteorder("="))


def decode_colour(raw: np.ndarray, frame_shape: tuple[int, int], *, file_dtype: str,
                  channels: int = 3, order: str = "rgb", bottom_up: bool = False) -> np.ndarray:
    """Uncompressed interleaved colour pixels ``raw`` (n, nbytes) -> grey (n, ny, nx) (:func:`luma`)."""
    ny, nx = frame_shape
    dt = np.dtype(file_dtype)
    px = raw[:, : ny * nx * channels * dt.itemsize].view(dt).reshape(raw.shape[0], ny, nx, channels)
    if bottom_up:
        px = px[:, ::-1]
    return luma(px, order=order)


class MappedFrames(FrameSource):
    """Frames at known byte offsets of one file, read through a :class:`numpy.memmap`.

    Parameters
    ----------
    path : Path
        The file.
    offsets : array of int, shape (n,)
        Byte offset of each frame's pixel data.
    nbytes : int
        Bytes of one frame's stored pixel data.
    frame_shape : (ny, nx)
        Decoded frame size [px].
    dtype : numpy dtype
        Decoded dtype.
    decode : callable
        ``decode(raw, frame_shape)`` turns ``raw`` (k, nbytes) uint8 into (k, ny, nx);
        must be picklable (a module-level function or a :func:`functools.partial` of one).
    row_bytes : int, optional
        Bytes of one stored row, when each row is stored whole, one after another, and
        `decode` turns the bytes of any run of rows into those rows (``frame_shape``
        then the run's): a band of rows is then read alone (:meth:`read_rows`), not the
        whole frames. None: bands are cut from whole frames.
    bottom_up : bool, default: False
        The rows are stored last row first (and `decode` flips them): row ``r`` is the
        stored row ``ny - 1 - r``.

    Whole frames of a contiguous run are returned as a view of the map when the decoder
    needs no copy (the cheapest streaming); a band of rows is read into memory of its own
    by positioned reads, one a frame (:func:`_read_at`).
    """

    def __init__(self, path: Path, offsets: np.ndarray, nbytes: int,
                 frame_shape: tuple[int, int], dtype: np.dtype, decode: Decoder, *,
                 row_bytes: int | None = None, bottom_up: bool = False) -> None:
        self.path = Path(path)
        self.offsets = np.asarray(offsets, dtype=np.int64)
        self.nbytes = int(nbytes)
        self.shape = (len(self.offsets), int(frame_shape[0]), int(frame_shape[1]))
        self.dtype = np.dtype(dtype).newbyteorder("=")
        self.decode = decode
        if row_bytes is not None and not 0 < int(row_bytes) * self.shape[1] <= self.nbytes:
            raise ValueError(f"row_bytes={row_bytes!r}: {self.shape[1]} rows do not fit in "
                             f"{self.nbytes} bytes a frame")
        self.row_bytes = None if row_bytes is None else int(row_bytes)
        self.bottom_up = bool(bottom_up)
        steps = np.diff(self.offsets)
        #: a constant stride lets one strided view cover any run of frames
        self.stride = int(steps[0]) if len(steps) and np.all(steps == steps[0]) and steps[0] >= self.nbytes else None

    def read(self, start: int, stop: int) -> np.ndarray:
        if stop <= start:
            return self._empty()
        try:
            mm = np.memmap(self.path, dtype=np.uint8, mode="r")
        except (OSError, ValueError) as exc:
            raise FootageError(f"{self.path}: cannot map the file ({exc})") from None
        offs = self.offsets[start:stop]
        end = int(offs.max()) + self.nbytes
        if end > mm.size:
            raise FootageError(
                f"{self.path}: frame data ends at byte {end} but the file now has {mm.size} bytes "
                "(file changed since it was opened?)"
            )
        k = stop - start
        if self.stride is not None or k == 1:
            stride = self.stride if self.stride is not None else self.nbytes
            raw = np.ndarray((k, self.nbytes), dtype=np.uint8, buffer=mm, offset=int(offs[0]),
                             strides=(stride, 1))
        else:
            raw = np.stack([mm[o : o + self.nbytes] for o in offs])
        out = self.decode(raw, self.shape[1:])
        del raw, mm
        return out

    def read_rows(self, start: int, stop: int, r0: int, r1: int) -> np.ndarray:
        if self.row_bytes is None or stop <= start:
            return np.array(self.read(start, stop)[:, r0:r1])  # a copy: the map is let go
        ny = self.shape[1]
        f0 = ny - r1 if self.bottom_up else r0  # the first stored row of the band
        raw = np.empty((stop - start, (r1 - r0) * self.row_bytes), dtype=np.uint8)
        _read_at(self.path, self.offsets[start:stop] + f0 * self.row_bytes, raw)
        return self.decode(raw, (r1 - r0, self.shape[2]))


def _read_at(path: Path, offsets: np.ndarray, out: np.ndarray) -> None:
    """Fill each row of `out` (k, nbytes) uint8 with the file's bytes from ``offsets[i]``.

    One positioned read a row: a band of rows is a few kB of each frame, which reads ~5x
    faster this way than copied out of a fresh memory map (192 frames x 41 rows of 512
    px: 1.1-1.6 ms against 7.3 ms, the map's page faults bringing in the frame around
    the band) and leaves no file pages mapped."""
    try:
        fh = open(path, "rb", buffering=0)
    except OSError as exc:
        raise FootageError(f"{path}: cannot open the file ({exc})") from None
    with fh:
        fd = fh.fileno()
        preadv = getattr(os, "preadv", None)
        for off, row in zip(offsets.tolist(), out):
            if preadv is not None:
                got = preadv(fd, [row], off)
            else:  # no positioned vector read on this platform
                fh.seek(off)
                got = fh.readinto(row)
            if got != row.size:
                raise FootageError(
                    f"{path}: frame data ends at byte {off + row.size} but the file now has "
                    f"{os.fstat(fd).st_size} bytes (file changed since it was opened?)"
                )


def unpack_12bit(raw: np.ndarray, n_pixels: int) -> np.ndarray:
    """Packed 12-bit, 2 pixels in 3 bytes, most significant bits first:
    ``p0 = b0 << 4 | b1 >> 4``, ``p1 = (b1 & 0x0F) << 8 | b2``.

    ``raw`` (k, >= 3 n_pixels / 2) uint8 -> (k, n_pixels) uint16; ``n_pixels`` even.
    """
    k = raw.shape[0]
    b = raw[:, : n_pixels * 3 // 2].reshape(k, -1, 3)
    out = np.empty((k, n_pixels // 2, 2), dtype=np.uint16)
    b1 = b[..., 1].astype(np.uint16)
    out[..., 0] = (b[..., 0].astype(np.uint16) << 4) | (b1 >> 4)
    out[..., 1] = ((b1 & 0x0F) << 8) | b[..., 2]
    return out.reshape(k, n_pixels)


def unpack_10bit(raw: np.ndarray, n_pixels: int) -> np.ndarray:
    """Packed 10-bit, 4 pixels in 5 bytes, most significant bits first.

    ``raw`` (k, >= 5 n_pixels / 4) uint8 -> (k, n_pixels) uint16 codes 0..1023;
    ``n_pixels`` a multiple of 4.
    """
    k = raw.shape[0]
    b = raw[:, : n_pixels * 5 // 4].reshape(k, -1, 5).astype(np.uint16)
    out = np.empty((k, n_pixels // 4, 4), dtype=np.uint16)
    out[..., 0] = (b[..., 0] << 2) | (b[..., 1] >> 6)
    out[..., 1] = ((b[..., 1] & 0x3F) << 4) | (b[..., 2] >> 4)
    out[..., 2] = ((b[..., 2] & 0x0F) << 6) | (b[..., 3] >> 2)
    out[..., 3] = ((b[..., 3] & 0x03) << 8) | b[..., 4]
    return out.reshape(k, n_pixels)


def check_span(path: Path, offset: int, nbytes: int, size: int, what: str) -> None:
    """Raise FootageError unless ``offset .. offset + nbytes`` lies inside a file of ``size``."""
    if offset < 0 or nbytes < 0 or offset + nbytes > size:
        raise FootageError(
            f"{path}: {what} spans bytes {offset}..{offset + nbytes} but the file has only "
            f"{size} bytes (truncated or corrupted header)"
        )


def default_chunk(frame_nbytes: int, n_frames: int, chunks: int | None = None) -> int:
    """Frames per dask chunk: ``chunks`` if given, else about :data:`CHUNK_BYTES` per chunk."""
    if chunks is not None:
        if int(chunks) < 1:
            raise ValueError(f"chunks={chunks!r}: frames per chunk must be >= 1")
        return int(min(int(chunks), max(n_frames, 1)))
    return int(min(max(1, CHUNK_BYTES // max(frame_nbytes, 1)), max(n_frames, 1)))


def scale_levels(block: np.ndarray, black: float, white: float) -> np.ndarray:
    """``(raw - black) / (white - black)`` as float32 (0 at black, 1 at white)."""
    return ((block.astype(np.float32) - np.float32(black)) / np.float32(white - black))


def _clean_attrs(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """Drop None values and turn numpy scalars into Python ones (netCDF/JSON friendly)."""
    out: dict[str, Any] = {}
    for k, v in attrs.items():
        if v is None:
            continue
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, bool):
            v = int(v)
        if not isinstance(v, (int, float, str)):
            raise TypeError(f"attr {k!r}={v!r} is not a JSON-friendly scalar")
        out[k] = v
    return out


def to_dataarray(
    source: FrameSource,
    *,
    path: Path,
    format: str,
    fps: float | None,
    file_fps: float | None = None,
    frame_numbers: np.ndarray | None = None,
    bit_depth: int | None = None,
    exposure_s: float | None = None,
    chunks: int | None = None,
    scale: tuple[float, float] | None = None,
    metadata: Mapping[str, Any] | None = None,
    extra_coords: Mapping[str, tuple[np.ndarray, Mapping[str, str]]] | None = None,
) -> xr.DataArray:
    """Wrap a frame source into the lazy footage DataArray of the public contract.

    Parameters
    ----------
    source : FrameSource
        Pixels, shape (n, ny, nx); nothing is read here.
    path : Path
        The file or folder (``attrs["source"]``).
    format : str
        Reader name (``attrs["format"]``).
    fps : float or None
        Frame rate used for ``t`` [s-1]: the caller's override, else the file's rate.
    file_fps : float or None
        The file's own rate [s-1], kept as ``attrs["file_fps"]`` when it differs from ``fps``.
    frame_numbers : array of int, shape (n,), optional
        The file's frame numbers (``frame`` coord); default ``0..n-1``.
    bit_depth : int, optional
        Bits actually used per pixel.
    exposure_s : float, optional
        Exposure time [s].
    chunks : int, optional
        Frames per dask chunk (default: about 48 MB per chunk).
    scale : (black, white), optional
        Return float32 ``(raw - black) / (white - black)`` instead of raw counts.
    metadata : mapping, optional
        Camera metadata (JSON-friendly scalars/strings) added to attrs.
    extra_coords : mapping name -> (values (n,), attrs), optional
        Per-frame coordinates along ``t`` (e.g. a camera's time stamps, exposures).

    Returns
    -------
    DataArray, dims ("t", "y", "x")
        Dask-backed, chunked along ``t``. Coords: ``t`` [s] = (frame - frame[0]) / fps
        (frame index, unit "1", when no rate is known), ``frame`` (int, along t),
        ``y``, ``x`` pixel indices [px].
    """
    n, ny, nx = source.shape
    frame_numbers = np.arange(n, dtype=np.int64) if frame_numbers is None else np.asarray(frame_numbers, dtype=np.int64)
    if frame_numbers.shape != (n,):
        raise ValueError(f"{path}: {len(frame_numbers)} frame numbers for {n} frames")
    step = default_chunk(ny * nx * source.dtype.itemsize, n, chunks)
    try:
        st = os.stat(path)
        stamp = (st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = None
    name = "granimg-" + dask.base.tokenize(str(path), stamp, format, source.shape, str(source.dtype), step, frame_numbers[:1], n)
    data = da.from_array(source, chunks=(step, ny, nx), name=name, meta=np.empty((0, 0, 0), source.dtype))
    units, long_name = "counts", "raw intensity"
    if scale is not None:
        black, white = scale
        data = data.map_blocks(scale_levels, black, white, dtype=np.float32)
        units, long_name = "1", "intensity scaled from black to white level"
    rel = (frame_numbers - frame_numbers[0]).astype(np.float64) if n else np.zeros(0)
    if fps:
        t = xr.Variable("t", rel / float(fps), attrs={"units": "s", "long_name": "time"})
    else:
        t = xr.Variable("t", rel, attrs={"units": "1", "long_name": "frame index (no frame rate known)"})
    coords = {
        "t": t,
        "frame": xr.Variable("t", frame_numbers, attrs={"units": "1", "long_name": "frame number in the file"}),
        "y": xr.Variable("y", np.arange(ny), attrs={"units": "px", "long_name": "pixel row"}),
        "x": xr.Variable("x", np.arange(nx), attrs={"units": "px", "long_name": "pixel column"}),
    }
    for cname, (values, cattrs) in (extra_coords or {}).items():
        coords[cname] = xr.Variable("t", np.asarray(values), attrs=dict(cattrs))
    attrs: dict[str, Any] = {
        "units": units,
        "long_name": long_name,
        "fps": float(fps) if fps else None,
        "exposure_s": exposure_s,
        "bit_depth": bit_depth,
        "source": str(path),
        "format": format,
    }
    if file_fps and (not fps or float(file_fps) != float(fps)):
        attrs["file_fps"] = float(file_fps)
    for k, v in (metadata or {}).items():
        attrs.setdefault(k, v)
    return xr.DataArray(data, dims=("t", "y", "x"), coords=coords, attrs=_clean_attrs(attrs), name="frames")
