"""``analyze``: footage to one table of avalanches, chaining the stages.

load → calibrate → steady (camera shake taken out when there is any) → lateral (regions,
tracks) → centreline → space-time velocities →
laser heights → physics (Fr_f, Fr_p, u_p/u_f, h_m/h_s, A_max) → theory beside it
(a/c+ at the measured h_m, predicted vs observed regime).

Every stage is a pure function of xarray objects; this module only wires them together
and assembles the DESIGN.md result table. Files are read and written by
:mod:`granimg.output` and the CLI, never here.
"""

from __future__ import annotations

import functools
import math
from typing import Literal

import numpy as np
import pandas as pd
import xarray as xr

from granimg import _lossy, _progress, lateral, physics, spacetime, stabilize
from granimg import laser as laser_stage
from granimg.calibration import Calibration, Experiment, LaserSetup
from granimg.errors import MeasurementError

__all__ = ["COLUMNS", "analyze", "table"]

COLUMNS = [
    "avalanche_id", "t_start", "t_end",
    "u_f", "u_f_low", "u_f_high", "u_p", "u_p_low", "u_p_high", "u_p_over_u_f",
    "h_s", "h_m", "h_m_over_h_s", "Fr_f", "Fr_p",
    "area_max", "A_max", "length_max", "width_max",
    "regime_observed", "a_over_c_plus", "regime_predicted",
]
"""The result columns of DESIGN.md, in order."""

_UNITS = {
    "avalanche_id": "1", "t_start": "s", "t_end": "s",
    "u_f": "m s-1", "u_f_low": "m s-1", "u_f_high": "m s-1",
    "u_p": "m s-1", "u_p_low": "m s-1", "u_p_high": "m s-1", "u_p_over_u_f": "1",
    "h_s": "m", "h_m": "m", "h_m_over_h_s": "1", "Fr_f": "1", "Fr_p": "1",
    "area_max": "m2", "A_max": "1", "length_max": "m", "width_max": "m",
    "regime_observed": "", "a_over_c_plus": "1", "regime_predicted": "",
}
_LONG = {
    "avalanche_id": "avalanche number", "t_start": "first frame with the avalanche in view",
    "t_end": "last frame with the avalanche in view", "u_f": "front speed",
    "u_f_low": "front speed, 95 % interval low", "u_f_high": "front speed, 95 % interval high",
    "u_p": "surface particle speed behind the front", "u_p_low": "particle speed, 95 % low",
    "u_p_high": "particle speed, 95 % high", "u_p_over_u_f": "particle to front speed ratio",
    "h_s": "static layer thickness", "h_m": "maximum avalanche height",
    "h_m_over_h_s": "relative avalanche height", "Fr_f": "front Froude number u_f/sqrt(g h_s cos θ)",
    "Fr_p": "particle Froude number u_p/sqrt(g h_s cos θ)", "area_max": "maximum area",
    "A_max": "maximum dimensionless area area/h_s²", "length_max": "maximum down-slope length",
    "width_max": "maximum cross-slope width",
    "regime_observed": "observed regime (shock: u_p > u_f, overturning)",
    "a_over_c_plus": "a(h_m)/c+(h_m) from the paper's theory",
    "regime_predicted": "predicted regime (shock where a > c+)",
}


def analyze(
    frames: xr.DataArray,
    cal: Calibration | Experiment,
    laser: xr.DataArray | None = None,
    reference: xr.DataArray | None = None,
    *,
    laser_setup: LaserSetup | None = None,
    rheology=None,
    centreline_y: float | None = None,
    method: Literal["radon", "hough"] = "radon",
    alpha: float = 4.0 / 3.0,
    K: float = 1.0,
    progress: bool = False,
) -> xr.Dataset:
    """Measure every avalanche in a video.

    Parameters
    ----------
    frames : DataArray, dims ("t", "y", "x")
        Top-view footage, raw (then `cal` is applied) or already calibrated.
    cal : Calibration or Experiment
        The camera calibration, or a whole experiment.toml (calibration, material,
        laser set-up, centreline), see :func:`granimg.calibration.read_experiment`.
    laser, reference : DataArray, optional
        Laser-sheet frames and bare-plane reference frames (raw or calibrated). Need a
        laser set-up (from the experiment, or `laser_setup`).
    laser_setup : LaserSetup, optional
        Overrides the experiment's ``[laser]``.
    rheology : granimg.theory.Rheology, optional
        Material for the theory columns; by default the experiment's, else none (the
        theory columns are then NaN / "undetermined").
    centreline_y : float, optional
        Cross-slope position [m] of the centreline; by default the experiment's
        ``[centreline] row`` if any, else found from each avalanche's track.
    method : {"radon", "hough"}
        Line detector of the space-time stage.
    alpha, K : float
        Profile factor and earth-pressure coefficient of the theory (eq. 5).
    progress : bool
        Show a progress bar per stage on stderr (frames of the footage the stage has read:
        :mod:`granimg._progress`).

    Returns
    -------
    Dataset
        One entry per avalanche (dim ``avalanche``) with the DESIGN.md columns, the time
        series of the lateral stage (dims ``avalanche``, ``t``), the space-time plots and
        the laser heights when laser frames are given. ``attrs`` hold the calibration and
        how the lateral stage saw the footage (``lateral_smooth_px``,
        ``lateral_body_level``, ``lateral_noise_free``, ``lateral_codec_floor``: see
        :func:`granimg.lateral.measure`).
    """
    experiment = cal if isinstance(cal, Experiment) else None
    calibration = experiment.calibration if experiment else cal
    if not isinstance(calibration, Calibration):
        raise TypeError(f"cal must be a Calibration or an Experiment, got {type(cal).__name__}")
    limit_malloc_arenas()
    # a codec told from the pixels before steadying resamples them (see granimg._lossy)
    frames = stabilize.steadied(_lossy.marked(_calibrated(frames, calibration), stacklevel=2))
    if rheology is None and experiment is not None:
        rheology = experiment.rheology()
    setup = laser_setup or (experiment.laser if experiment else None)
    if centreline_y is None and experiment is not None and experiment.centreline_row is not None:
        centreline_y = calibration.across_to_m(experiment.centreline_row)

    n_t = int(frames.sizes["t"])
    with _progress.stage("lateral size", n_t, enabled=progress):
        tracks = lateral.measure(frames)
    release_memory()
    with _progress.stage("velocities", n_t, enabled=progress):
        speeds = spacetime.measure(frames, row=centreline_y, tracks=tracks, method=method)
    release_memory()

    heights = None
    if laser is not None:
        if setup is None:
            raise MeasurementError(
                "laser frames given but no laser set-up: add [laser] phi_deg to experiment.toml"
            )
        lcal = setup.calibration or calibration
        lframes = _calibrated(laser, lcal)
        ref = None if reference is None else _calibrated(reference, lcal)
        with _progress.stage("heights", int(lframes.sizes["t"]), enabled=progress):
            heights = laser_stage.measure(lframes, setup, reference=ref, h_s=setup.h_s,
                                          u_f=_first(speeds, "u_f"))
    elif setup is not None and setup.h_s is not None:
        heights = xr.Dataset({"h_s": setup.h_s})

    # the pieces of a track the space-time stage joined into one avalanche (a release
    # inside the view seen first as separate spots) joined in the lateral series too, so
    # that the table, results.nc and the figures read the whole avalanche
    tracks = _joined(tracks, speeds)
    tab = table(tracks, speeds, heights, theta_deg=calibration.theta_deg, rheology=rheology,
                alpha=alpha, K=K, g=calibration.g)
    return _result_dataset(tab, tracks, speeds, heights, calibration, frames)


def release_memory() -> None:
    """Give the memory freed by a stage back to the system (glibc's ``malloc_trim``).

    A stage's work arrays are freed when it returns, but glibc keeps the freed blocks of
    its per-thread arenas for reuse rather than unmapping them, so that the next stage
    would start on top of the last one's high-water mark (on a 4 GB video ~100 MB after
    the lateral stage, ~110-230 MB after the space-time stage). A no-op where the C
    library has no ``malloc_trim`` (macOS, Windows, musl)."""
    trim = _libc("malloc_trim")
    if trim is not None:
        trim(0)


#: glibc's ``mallopt`` parameter number of ``M_ARENA_MAX`` (malloc.h)
_M_ARENA_MAX = -8

#: malloc arenas the analysis' threads share (see :func:`limit_malloc_arenas`)
_MALLOC_ARENAS = 2


def limit_malloc_arenas(n: int = _MALLOC_ARENAS) -> bool:
    """Let the threads of this process share at most `n` glibc malloc arenas
    (``mallopt(M_ARENA_MAX, n)``; glibc's default is 8 per core). Returns whether the
    C library took it (False where it has no ``mallopt``: macOS, Windows, musl).

    The stages' worker threads (lateral's block workers and reader, the space-time
    stage's sub-bands) each allocate and free large numpy buffers; with an arena per
    thread the freed blocks are kept apart and fragment, and the peak RSS grows with the
    video's length and scatters from run to run: on ``benchmarks/pipeline.py``'s 4 GB
    video (2026-12-24, 2 cores) 779-1036 MiB over five runs of the same input, the peak
    inside the space-time stage (913-924 MiB sampled), against 615-658 MiB with 2 arenas
    and 591 MiB in the benchmark, at the same rate (0.28x the bare streaming rate).
    It changes only how the process allocates, never a result; it applies to the arenas
    created after the call (once per process is enough)."""
    mallopt = _libc("mallopt")
    return bool(mallopt is not None and mallopt(_M_ARENA_MAX, int(n)))


@functools.cache
def _libc(name: str):
    """The C library's function `name` (from the symbols already loaded into the
    process), or None where there is none."""
    import ctypes

    try:
        return getattr(ctypes.CDLL(None), name)
    except (OSError, AttributeError, TypeError):
        return None


def _calibrated(frames: xr.DataArray, cal: Calibration) -> xr.DataArray:
    return frames if frames.attrs.get("calibrated") else cal.apply(frames)


def _first(ds: xr.Dataset, name: str) -> float | None:
    if name not in ds or ds.sizes.get("avalanche", 0) == 0:
        return None
    v = np.asarray(ds[name].values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    return float(v[0]) if v.size else None


def _joined(tracks: xr.Dataset, speeds: xr.Dataset) -> xr.Dataset:
    """`tracks` with the pieces the space-time stage joined into one avalanche (its
    ``track_ids``) joined by :func:`granimg.lateral.join`; unchanged without them (or when
    already joined)."""
    if (tracks is None or "track_ids" not in speeds or tracks.sizes.get("avalanche", 0) == 0
            or "x_min" not in tracks or "track_ids" in tracks):   # none, or joined already
        return tracks
    return lateral.join(tracks, speeds["track_ids"])


def _per_avalanche(ds: xr.Dataset | None, names: list[str]) -> pd.DataFrame:
    """Per-avalanche scalars of a stage's Dataset as a frame indexed by avalanche_id."""
    if ds is None or ds.sizes.get("avalanche", 0) == 0:
        return pd.DataFrame(columns=names, index=pd.Index([], name="avalanche_id"))
    ids = np.asarray(ds["avalanche_id"].values if "avalanche_id" in ds.coords else ds["avalanche"].values)
    cols = {n: np.asarray(ds[n].values) for n in names if n in ds and ds[n].dims == ("avalanche",)}
    return pd.DataFrame(cols, index=pd.Index(ids.astype(int), name="avalanche_id"))


def table(
    tracks: xr.Dataset,
    speeds: xr.Dataset,
    heights: xr.Dataset | None,
    *,
    theta_deg: float,
    rheology=None,
    alpha: float = 4.0 / 3.0,
    K: float = 1.0,
    g: float = 9.81,
) -> pd.DataFrame:
    """The DESIGN.md table from the outputs of the lateral, space-time and laser stages.

    Rows are the avalanches the lateral stage tracked (or, without tracks, those the
    space-time stage found), joined on ``avalanche_id``. The track pieces the space-time
    stage took for one avalanche (its ``track_ids``) are one row, under the id the
    space-time stage gave it, with the sizes, times and series of all its pieces
    (:func:`granimg.lateral.join`). ``h_s`` and ``h_m`` come from the laser stage: its
    per-avalanche values when it has them, else its single value for all.
    """
    tracks = _joined(tracks, speeds)
    lat = _per_avalanche(tracks, ["t_start", "t_end", "area_max", "length_max", "width_max"])
    vel = _per_avalanche(
        speeds, ["u_f", "u_f_low", "u_f_high", "u_p", "u_p_low", "u_p_high", "t_start", "t_end"]
    )
    tab = pd.merge(lat, vel, left_index=True, right_index=True, how="outer", suffixes=("", "_st"))
    for c in ("t_start", "t_end"):
        if f"{c}_st" in tab:
            tab[c] = tab[c].fillna(tab.pop(f"{c}_st")) if c in tab else tab.pop(f"{c}_st")
    tab = _avalanches_only(tab.reset_index())
    n = len(tab)
    h_s = h_m = np.full(n, np.nan)
    if heights is not None:
        per = _per_avalanche(heights, ["h_s", "h_m"])
        if len(per):
            per = per.reindex(tab["avalanche_id"].to_numpy())
            h_s = per["h_s"].to_numpy(float) if "h_s" in per else h_s
            h_m = per["h_m"].to_numpy(float) if "h_m" in per else h_m
        else:
            h_s = np.full(n, _scalar(heights, "h_s"))
            h_m = np.full(n, _scalar(heights, "h_m"))
    tab["h_s"], tab["h_m"] = h_s, h_m
    tab = physics.derived_columns(tab, theta_deg=theta_deg, rheology=rheology, alpha=alpha, K=K, g=g)
    for c in COLUMNS:
        if c not in tab:
            tab[c] = np.nan
    tab["avalanche_id"] = tab["avalanche_id"].astype(int)
    return tab[COLUMNS].sort_values("avalanche_id").reset_index(drop=True)


def _avalanches_only(tab: pd.DataFrame) -> pd.DataFrame:
    """Rows that are avalanches: measured by the space-time stage, or apart from those.

    The lateral stage also tracks small pieces that move during an avalanche's passage
    (grains thrown ahead of a sand front, a flank that parts for a few frames). A track the
    space-time stage did not measure is kept only when no measured avalanche is in view at
    the same time (a separate avalanche too short to measure still gets its row, with NaN
    speeds) and it was seen robustly (a non-zero running-median area).
    """
    if not len(tab) or "u_f" not in tab:
        return tab
    measured = np.isfinite(tab["u_f"].to_numpy(float))
    t0 = tab["t_start"].to_numpy(float)
    t1 = tab["t_end"].to_numpy(float)
    keep = measured.copy()
    for i in np.flatnonzero(~measured):
        overlaps = measured & (t0 <= t1[i]) & (t1 >= t0[i])
        area = float(tab["area_max"].iloc[i]) if "area_max" in tab else np.nan
        keep[i] = not overlaps.any() and not (np.isfinite(area) and area <= 0)
    return tab[keep].reset_index(drop=True)


def _scalar(ds: xr.Dataset, name: str) -> float:
    if name not in ds:
        return math.nan
    v = np.asarray(ds[name].values, dtype=float)
    return float(v) if v.size == 1 else math.nan


def _result_dataset(
    tab: pd.DataFrame,
    tracks: xr.Dataset,
    speeds: xr.Dataset,
    heights: xr.Dataset | None,
    cal: Calibration,
    frames: xr.DataArray,
) -> xr.Dataset:
    """The table as variables along ``avalanche``, beside the stages' arrays."""
    ids = tab["avalanche_id"].to_numpy(int)
    data = {}
    for c in COLUMNS[1:]:
        values = tab[c].to_numpy()
        if values.dtype == object:
            values = values.astype(str)
        data[c] = xr.Variable(("avalanche",), values, {"units": _UNITS[c], "long_name": _LONG[c]})
    ds = xr.Dataset(data, coords={"avalanche_id": ("avalanche", ids)})
    ds["avalanche_id"].attrs.update(units="1", long_name=_LONG["avalanche_id"])

    def extra(stage: xr.Dataset | None, prefix: str = "") -> None:
        if stage is None:
            return
        names = [name for name, var in stage.data_vars.items()
                 if name not in ds and var.ndim > 0]
        # the variables along avalanche reindexed onto the table's ids together (one
        # alignment for the stage, not one per variable) and added in one update
        along = [name for name in names if "avalanche" in stage[name].dims]
        if along:
            sid = np.asarray(stage["avalanche_id"].values).astype(int)
            moved = (stage[along].assign_coords(avalanche=sid).reindex(avalanche=ids)
                     .drop_vars("avalanche"))
        ds.update({prefix + name: moved[name] if name in along else stage[name]
                   for name in names})
    extra(tracks)
    extra(speeds)
    extra(heights)
    ds.attrs.update(
        {f"calibration_{k}": str(v) if v is not None else "none" for k, v in cal.as_dict().items()}
    )
    ds.attrs.update(
        source=str(frames.attrs.get("source", "")),
        format=str(frames.attrs.get("format", "")),
        n_frames=int(frames.sizes["t"]),
        shake_rms_px=float(frames.attrs.get("shake_rms_px", float("nan"))),
        steadied=int(frames.attrs.get("steadied", 0)),
    )
    # how the lateral stage saw the footage (see lateral.measure): its scale, the bodies'
    # level above the threshold, noise-free frames and the codec's threshold floor
    for k in ("smooth_px", "body_level", "noise_free", "codec_floor"):
        if k in tracks.attrs:
            ds.attrs[f"lateral_{k}"] = float(tracks.attrs[k])
    return ds
