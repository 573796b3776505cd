"""Footage readers: every format opens to the same lazy ``(t, y, x)`` DataArray.

>>> import granimg.io as gio
>>> frames = gio.open_frames("run42.cine")          # doctest: +SKIP
>>> gio.describe("run42.cine")["fps"]               # doctest: +SKIP
90000.0
>>> [r.name for r in gio.readers()]                 # doctest: +SKIP
['cine', 'mraw', 'tiff', 'video', 'sequence']
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Literal

import xarray as xr

from granimg.errors import FootageError
from granimg.io import cine as _cine  # noqa: F401  (readers register on import)
from granimg.io import mraw as _mraw  # noqa: F401
from granimg.io import sequence as _sequence  # noqa: F401
from granimg.io import tiff as _tiff  # noqa: F401
from granimg.io import video as _video  # noqa: F401
from granimg.io._common import STANDARD_ATTRS
from granimg.io._registry import find_reader, readers, register

__all__ = ["describe", "open_frames", "readers", "register"]

FormatName = Literal["tiff", "cine", "mraw", "video", "sequence"]


def open_frames(
    path: str | Path,
    *,
    fps: float | None = None,
    chunks: int | None = None,
    allow_gaps: bool = False,
    scale: bool = False,
    format: FormatName | str | None = None,
) -> xr.DataArray:
    """Open footage lazily as frames ``(t, y, x)``.

    Parameters
    ----------
    path : str or Path
        A footage file (``.tif``, ``.cine``, ``.mraw`` (+ ``.cih``/``.cihx``), ``.avi``,
        ``.mp4``, ``.mov``), a folder of numbered images, or a glob of them.
    fps : float, optional
        Capture rate [s-1]; overrides the file's own rate (kept as ``attrs["file_fps"]``).
    chunks : int, optional
        Frames per dask chunk; default about 48 MB per chunk.
    allow_gaps : bool, default: False
        Image sequences only: accept missing frame numbers (``t`` follows the numbers).
    scale : bool, default: False
        Return float32 scaled from the black to the white level (the file's levels for
        .cine, 0 and 2**bit_depth - 1 otherwise) instead of raw counts.
    format : str, optional
        Reader name (see :func:`readers`) to use instead of guessing from the path.

    Returns
    -------
    DataArray, dims ("t", "y", "x")
        Dask-backed, chunked along ``t``; raw counts in the file's dtype. Coords ``t`` [s]
        (``(frame - frame[0]) / fps``; frame index when no rate is known), ``frame`` (the
        file's frame numbers, e.g. negative for pre-trigger .cine frames), ``y``, ``x``
        [px]. Attrs ``fps``, ``exposure_s`` (when known), ``bit_depth``, ``source``,
        ``format`` and camera metadata (scalars and strings). Attrs whose value is
        unknown are left out.

    Raises
    ------
    FootageError
        Missing, empty, truncated, corrupted or inconsistent footage (one line naming the
        file and the problem), raised here rather than when pixels are read.
    UnknownFormatError
        No reader for the path; the message lists the registered formats.

    Warns
    -----
    FootageWarning
        Videos without ``fps=`` (the container's rate is a playback rate), a container
        that claims more frames than it holds, a ``.mraw`` longer than its header says.
    """
    p = Path(path)
    if fps is not None and not (float(fps) > 0 and float(fps) < float("inf")):
        raise FootageError(f"{p}: fps={fps!r} must be a positive finite frame rate [s-1]")
    reader = find_reader(p, format=format)
    return reader.open(p, chunks=chunks, fps=None if fps is None else float(fps),
                       allow_gaps=allow_gaps, scale=scale)


def describe(path: str | Path, *, format: FormatName | str | None = None) -> dict[str, Any]:
    """What a reader sees in a footage file, without reading its pixels.

    Returns
    -------
    dict
        ``format``, ``n_frames``, ``shape`` (t, y, x), ``dtype``, ``fps`` [s-1] or None,
        ``duration_s`` [s] or None, ``bit_depth``, ``exposure_s`` [s] or None, ``source``,
        ``first_frame`` and ``metadata`` (the camera metadata attrs). A video's container
        rate is reported with ``metadata["fps_is_playback_rate"] = 1``.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames = open_frames(path, format=format)
    attrs = frames.attrs
    n = frames.sizes["t"]
    fps = attrs.get("fps")
    meta = {k: v for k, v in attrs.items() if k not in STANDARD_ATTRS}
    if caught:
        meta["warnings"] = "; ".join(str(w.message) for w in caught)
    return {
        "format": attrs.get("format"),
        "source": attrs.get("source"),
        "n_frames": int(n),
        "shape": tuple(int(s) for s in frames.shape),
        "dtype": str(frames.dtype),
        "fps": fps,
        "duration_s": n / fps if fps else None,
        "bit_depth": attrs.get("bit_depth"),
        "exposure_s": attrs.get("exposure_s"),
        "first_frame": int(frames["frame"].values[0]) if n else None,
        "metadata": meta,
    }

