"""Progress of the analysis' stages, counted in frames read from the footage.

Every file-backed loader reads its frames through :meth:`granimg.io._common.FrameSource.
__getitem__`, which calls :func:`advance` with the number of frames it read. While a
:func:`stage` is open, those frames move its bar; otherwise :func:`advance` does nothing
(one attribute test), so a stage never needs to know whether anyone is watching. Frames
already in memory (numpy-backed footage) are not read through a loader: the stage's bar
then jumps to its end when the stage is done.

A stage may read a frame more than once (the lateral stage's blocks overlap by their
lag; the space-time stage reads one band per avalanche), so the count is clamped to the
stage's total: the bar shows how far through the video the stage is, not exact work.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from collections.abc import Iterator

__all__ = ["advance", "stage"]

_lock = threading.Lock()
_bar = None  # the open stage's tqdm bar, or None


@contextlib.contextmanager
def stage(desc: str, total: int, *, enabled: bool = True) -> Iterator[None]:
    """A progress bar of `total` frames labelled `desc` while the block runs.

    Parameters
    ----------
    desc : str
        The stage's name, e.g. ``"lateral size"``.
    total : int
        Frames of the footage the stage goes through.
    enabled : bool
        False: no bar, nothing printed (``--quiet``, batch workers, the library's default).
    """
    global _bar
    if not enabled or total <= 0:
        yield
        return
    from tqdm.auto import tqdm

    bar = tqdm(total=int(total), desc=desc, unit="frame", file=sys.stderr, mininterval=0.5,
               leave=True, dynamic_ncols=True)
    with _lock:
        previous, _bar = _bar, bar
    try:
        yield
        with _lock:
            bar.update(bar.total - bar.n)  # what was in memory, or read less than once
    finally:
        with _lock:
            _bar = previous
        bar.close()


def advance(n: int) -> None:
    """`n` more frames read from the footage (called by the loaders, from any thread)."""
    if _bar is None:
        return
    with _lock:
        bar = _bar
        if bar is not None:
            step = min(int(n), bar.total - bar.n)
            if step > 0:
                bar.update(step)
