"""Frames streamed as numpy blocks along time, one dask chunk at a time."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import numpy as np
import xarray as xr

__all__ = ["time_chunks"]


def time_chunks(frames: xr.DataArray) -> Iterator[np.ndarray]:
    """The frames' data as numpy blocks along ``t`` (dims first), dask chunk by dask
    chunk; numpy-backed frames as one block."""
    data = frames.data
    chunks = getattr(data, "chunks", None)
    if chunks is None:
        yield np.asarray(data)
        return
    bounds = np.cumsum((0,) + tuple(chunks[0]))
    for a, b in itertools.pairwise(bounds):
        yield np.asarray(data[a:b].compute())
