"""Footage that went through a lossy inter-frame codec, told from its pixels alone.

A video decoded by ``open_frames`` records its codec (``attrs["codec"]``), but footage
often arrives without it: frames exported from an MP4 to a PNG or TIFF sequence, or an
array decoded elsewhere. The lateral stage needs to know (see ``lateral._PEAK_MIN``): an
inter-frame codec (H.264, HEVC, MPEG-4 part 2, VP9...) removes the sensor noise from the
static parts of most frames, which breaks the noise model of its threshold.

The mark such a codec leaves
----------------------------
An encoder codes a frame in aligned square blocks (4x4 to 16x16 px, on one grid from the
frame's corner) and copies the blocks that did not change from the reference frame,
exactly. So the pixels a frame leaves unchanged (temporal difference exactly zero) form
regions whose edges lie on the block grid. Sensor noise never leaves a textured run of
pixels unchanged; a noise-free render does, everywhere still, but the edges of its still
regions follow the scene, at any pixel. The test: in a few pairs of consecutive frames,
the runs of at least :data:`_MIN_RUN` unchanged pixels along rows and along columns that
hold some texture (the frame is not constant along them: saturated or black regions do
not count), their two ends (where they start, and where they stop), and the share of those
ends on one phase of a 4-px grid (the best of the four phases, along each axis apart; 4 px
divides every codec's block sizes). Ends on the same column in consecutive rows (one
vertical edge) count once: an edge is one piece of evidence, however long.

Measured (2026-12-25, 12 pairs, 133 clips: 68 raw, 65 coded): raw footage reads
0.25-0.31 where it has enough such ends to tell (noise-free renders of the three
generators: the project's, ``tests/altgen.py``, ``tests/blindgen.py``; 8-16 bit, binned,
clipped, black and white bands), up to 0.34 on a few tens of ends (which :data:`_Z_MIN`
rejects: the camera file ``beam.mraw`` in ``shared/footage``, 61 ends), and noisy
footage has almost none; coded footage reads 0.37-0.69 (libx264 crf 17-28, with and
without sensor noise) and 0.68-0.82 (FFmpeg's MPEG-4 encoder through cv2's mp4v and
XVID). That encoder, at cv2's quality, keeps the sensor noise of noisy footage (no
unchanged runs at all): then nothing is found, and the noise is there for the threshold
to measure.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import dask
import numpy as np
import xarray as xr

from granimg.errors import FootageWarning

__all__ = ["Evidence", "inferred", "interframe_evidence", "looks_interframe_lossy", "marked"]

#: the block grid's period [px] tested: every inter-frame codec's blocks (H.264 4x4 and
#: 8x8 transforms and 16x16 macroblocks, MPEG-4's 8x8 and 16x16, HEVC's and VP9's 4-64)
#: are multiples of it
_PERIOD = 4

#: shortest unchanged run counted [px]: a whole 16-px macroblock. In noisy coded footage
#: the blocks that are coded keep some pixels unchanged by chance, in short runs at any
#: phase; at 8 px they dilute the share (libx264 crf 28, blind case 10: 0.30 at 8 px,
#: 0.42 at 16 px, while noise-free raw renders read 0.26-0.31 either way)
_MIN_RUN = 16

#: consecutive frame pairs sampled, evenly over the clip
_N_PAIRS = 12

#: the share of the runs' ends on the grid's best phase above which the footage is taken
#: for coded (chance: 1 / _PERIOD = 0.25). Measured (2026-12-25, see the module notes): raw
#: footage at most 0.31 (noise-free blind renders, whose texture has a weak 4-px pattern
#: of its own), coded footage at least 0.37 (blind case 34 through libx264 crf 17: 80
#: frames, camera shake)
_SHARE_MIN = 0.35

#: and the share's excess must stand this many binomial standard deviations above chance,
#: so that a few runs (a clip with little unchanged texture) cannot decide
_Z_MIN = 6.0


class Evidence(NamedTuple):
    """What :func:`interframe_evidence` measured."""

    n_ends: int     # the textured unchanged runs' ends counted (vertical edges once)
    share: float    # the fraction on the best grid phase of each axis [1]
    z: float        # its excess over chance (1 / 4) [binomial standard deviations]
    phase: tuple[int, int]  # the best phase (y, x) [px mod 4]

    @property
    def lossy(self) -> bool:
        """Whether the evidence says lossy inter-frame (see :data:`_SHARE_MIN`)."""
        return self.share >= _SHARE_MIN and self.z >= _Z_MIN


def interframe_evidence(frames: xr.DataArray | np.ndarray, *,
                        n_pairs: int = _N_PAIRS) -> Evidence:
    """Evidence, from the pixels alone, that `frames` went through a lossy inter-frame codec.

    Parameters
    ----------
    frames : DataArray or ndarray, dims ("t", "y", "x")
        Footage (any dtype; lazy arrays are read at the sampled frames only: ``2 x
        n_pairs`` frames).
    n_pairs : int, default: 12
        Consecutive frame pairs sampled, evenly over the clip.

    Returns
    -------
    Evidence
        ``n_ends``, ``share`` [1], ``z`` [standard deviations], ``phase`` [px]; its
        ``lossy`` says the verdict. See the module notes.
    """
    n = int(frames.shape[0])
    if n < 2 or min(frames.shape[1:]) <= _MIN_RUN:
        return Evidence(0, 0.0, 0.0, (0, 0))
    first = np.unique(np.linspace(0, n - 2, min(int(n_pairs), n - 1)).round().astype(int))
    data = frames.data if isinstance(frames, xr.DataArray) else frames
    # each pair by a slice: a lazy loader then reads those two frames (an index array
    # would make dask read every chunk it touches whole: 12 chunks of ~48 MB)
    pairs = [data[k:k + 2] for k in first]
    if hasattr(data, "dask"):
        pairs = dask.compute(*pairs)
    return _evidence((p[0], p[1]) for p in map(np.asarray, pairs))


def _evidence(pairs) -> Evidence:
    """:class:`Evidence` from an iterable of consecutive frame pairs ``(f0, f1)``."""
    counts = np.zeros((2, _PERIOD))
    for f0, f1 in pairs:
        counts[0] += _run_ends(f0.T, f1.T)   # along y (runs down the columns)
        counts[1] += _run_ends(f0, f1)       # along x
    total = float(counts.sum())
    if total == 0:
        return Evidence(0, 0.0, 0.0, (0, 0))
    best = float(counts.max(axis=1).sum())
    p = 1.0 / _PERIOD
    z = (best - total * p) / np.sqrt(total * p * (1 - p))
    phase = (int(counts[0].argmax()), int(counts[1].argmax()))
    return Evidence(int(total), best / total, float(z), phase)


def looks_interframe_lossy(frames: xr.DataArray | np.ndarray) -> bool:
    """Whether the pixels of `frames` show a lossy inter-frame codec's block copies (see
    :func:`interframe_evidence`)."""
    return interframe_evidence(frames).lossy


def inferred(frames: xr.DataArray, *, stacklevel: int = 2) -> bool:
    """Whether footage without ``attrs["codec"]`` went through a lossy inter-frame codec:
    ``attrs["interframe_lossy"]`` (0 or 1, set by :func:`marked`) when present, else its
    pixels (:func:`interframe_evidence`), with a one-line FootageWarning naming the source
    when they show one (`stacklevel` as :func:`warnings.warn`'s, from the caller)."""
    if "interframe_lossy" in frames.attrs:
        return bool(frames.attrs["interframe_lossy"])
    ev = interframe_evidence(frames)
    if ev.lossy:
        warnings.warn(
            f"{frames.attrs.get('source', 'footage')}: no codec recorded, but the frames show a "
            f"lossy inter-frame codec's block copies ({ev.share:.0%} of the unchanged runs' "
            "ends on a 4-px grid): measured as coded footage (set attrs['codec'] to decide)",
            FootageWarning, stacklevel=stacklevel + 1)
    return ev.lossy


def marked(frames: xr.DataArray, *, stacklevel: int = 2) -> xr.DataArray:
    """`frames` with ``attrs["interframe_lossy"]`` (1 or 0: :func:`inferred`) when they
    carry no ``attrs["codec"]``, else `frames` themselves.

    For the pipeline to call before anything resamples the frames (``stabilize.steadied``
    takes out camera shake by interpolation, which leaves no pixel exactly unchanged and so
    erases the evidence), so that the lateral stage still knows.
    """
    if frames.attrs.get("codec") or "interframe_lossy" in frames.attrs:
        return frames
    return frames.assign_attrs(interframe_lossy=int(inferred(frames, stacklevel=stacklevel + 1)))


def _run_ends(a0: np.ndarray, a1: np.ndarray) -> np.ndarray:
    """Counts, by column mod :data:`_PERIOD`, of where the textured runs of at least
    :data:`_MIN_RUN` pixels that `a1` leaves unchanged from `a0` along its rows start and
    stop (the first pixel after the run); a vertical edge (the same column in consecutive
    rows) counts once. Runs touching the frame's left or right side are left out."""
    ny, nx = a1.shape
    same = np.zeros((ny, nx + 2), np.int8)
    same[:, 1:-1] = a1 == a0
    step = np.diff(same.ravel())
    # flat indices into `same`: a run starts at s + 1 and stops before e + 1
    s = np.flatnonzero(step == 1) + 1
    e = np.flatnonzero(step == -1) + 1
    row = s // (nx + 2)
    x0 = s % (nx + 2) - 1
    x1 = e % (nx + 2) - 1
    keep = (x1 - x0 >= _MIN_RUN) & (x0 > 0) & (x1 < nx)
    # texture: the frame changes somewhere along the run (cum[r, k]: changes before k)
    cum = np.zeros((ny, nx + 1), np.int32)
    np.cumsum(a1[:, 1:] != a1[:, :-1], axis=1, out=cum[:, 2:])
    keep &= cum[row, x1] > cum[row, x0 + 1]
    out = np.zeros(_PERIOD)
    for x in (x0[keep], x1[keep]):
        ends = np.zeros((ny + 1, nx + 1), bool)
        ends[row[keep] + 1, x] = True
        edge = ends[1:] & ~ends[:-1]      # the first row of each vertical edge
        out += np.bincount(np.nonzero(edge)[1] % _PERIOD, minlength=_PERIOD)
    return out
