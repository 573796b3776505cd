"""Result writers: ``avalanches.csv``, ``results.nc``, ``summary.json`` and figures.

Every file is written to a temporary name in the output folder and moved into place with
:func:`os.replace`, so a reader (or a resumed batch) never sees half a file.
``summary.json`` is written last: its presence marks a finished analysis.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import tempfile
from collections.abc import Iterator, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import dask
import numpy as np
import pandas as pd
import xarray as xr

from granimg.errors import GranimgError, OutputError

__all__ = ["SUMMARY", "atomic_path", "prepare_out_dir", "read_summary", "result_table", "versions", "write_results"]

SUMMARY = "summary.json"


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()
"""Mode of the files written: what ``open(path, "w")`` would give (mkstemp's are 0600)."""


def prepare_out_dir(path: str | Path) -> Path:
    """Create the output folder `path` if missing and check that files can be written in it.

    Called before an analysis, so that a bad ``--out`` fails at once and not after the work.

    Raises
    ------
    OutputError
        A file (not a folder) stands at `path` or on its way, or the folder is read-only.
    """
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"{out}: output folder is a file; give a folder") from None
    except NotADirectoryError:
        raise OutputError(f"{out}: output folder lies under a file; give a folder") from None
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the output folder: {exc.strerror or exc}") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".granimg-write-test.", suffix=".part", dir=out)
    except OSError as exc:
        raise OutputError(f"{out}: cannot write in the output folder: {exc.strerror or exc}") from None
    os.close(fd)
    Path(probe).unlink(missing_ok=True)
    return out


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside `path` that replaces it only if the block succeeds.

    The file gets the mode a plain ``open(path, "w")`` would give it (0666 less the umask).

    Raises
    ------
    OutputError
        The folder cannot be created or written.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        try:
            yield tmp_path
            if tmp_path.exists():
                os.chmod(tmp_path, _FILE_MODE)
            os.replace(tmp_path, path)
        except GranimgError:
            raise
        except OSError as exc:  # disk full, a folder standing at `path`...
            raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from exc
    finally:
        tmp_path.unlink(missing_ok=True)


def result_table(result: xr.Dataset) -> pd.DataFrame:
    """The per-avalanche table (DESIGN.md columns) of an :func:`granimg.analyze` result."""
    from granimg.pipeline import COLUMNS

    cols = {"avalanche_id": np.asarray(result["avalanche_id"].values, dtype=int)}
    for c in COLUMNS[1:]:
        cols[c] = np.asarray(result[c].values) if c in result else np.full(len(cols["avalanche_id"]), np.nan)
    return pd.DataFrame(cols)[COLUMNS]


def versions() -> dict[str, str]:
    """Versions of granimg and the libraries that shape its numbers."""
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for name in ("granimg", "numpy", "scipy", "scikit-image", "opencv-python-headless",
                 "xarray", "dask", "tifffile", "av"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    if isinstance(value, Path):
        return str(value)
    return str(value)


def _split_per_avalanche(ds: xr.Dataset) -> xr.Dataset:
    """Store (avalanche, t, x) maps, NaN outside each avalanche's time, avalanche by avalanche.

    A long video with many avalanches would otherwise store n_avalanche x n_frames x n_x
    values (and overflow netCDF3's 32-bit variable size); each avalanche's map becomes
    ``<name>_<id>`` with its own time coordinate ``t_<name>_<id>`` over the frames it covers.
    """
    names = [n for n, v in ds.data_vars.items() if v.dims == ("avalanche", "t", "x")]
    if not names:
        return ds
    out = ds.drop_vars(names)
    ids = np.asarray(ds["avalanche_id"].values, dtype=int)
    for name in names:
        var = ds[name]
        # the frames each avalanche's map covers, for all of them in one pass (reduced
        # chunk by chunk when lazy); then only those rows are computed: never a whole
        # (n_frames, n_x) plane of padding, whose size grows with the video's length
        covered = np.asarray(np.isfinite(var).any("x").values)
        rows = [np.flatnonzero(c) for c in covered]
        picks = [slice(int(r[0]), int(r[-1]) + 1) if r.size and r[-1] - r[0] + 1 == r.size else r
                 for r in rows]
        maps = dask.compute(*[var.isel(avalanche=k, t=pick).data for k, pick in enumerate(picks)])
        for k, aid in enumerate(ids):
            tdim = f"t_{name}_{aid}"
            sub = np.asarray(maps[k]).astype(np.float32)
            out[f"{name}_{aid}"] = xr.DataArray(
                sub, dims=(tdim, "x"),
                coords={tdim: (tdim, np.asarray(ds["t"].values)[rows[k]], {"units": "s", "long_name": "time"})},
                attrs={**var.attrs, "avalanche_id": int(aid)},
            )
    return out


def _netcdf_ready(ds: xr.Dataset) -> xr.Dataset:
    """A copy that netCDF3 (scipy engine, no extra dependency) can store."""
    out = _split_per_avalanche(ds.copy())  # shallow: attrs are changed below, data shared
    # netCDF3 reads a dimension of length 0 as the record dimension, which breaks the file:
    # empty variables (no avalanche; no streak window) are left out and named in the attrs
    empty = [n for n, v in out.data_vars.items() if 0 in v.shape]
    out = out.drop_vars(empty)
    out = out.drop_vars([c for c in out.coords if 0 in out[c].shape])
    if "frame" in out.coords and "units" not in out["frame"].attrs:  # the reader's frame numbers
        out["frame"].attrs.update(units="1", long_name="frame number in the footage file")
    out.attrs["empty_variables_omitted"] = " ".join(empty)
    out.attrs["n_avalanches"] = int(ds.sizes.get("avalanche", 0))
    for name in list(out.variables):
        var = out[name]
        if var.dtype == bool:
            out[name] = var.astype("int8")
        elif var.dtype.kind in "iu" and var.dtype.itemsize > 4:
            out[name] = var.astype("int32") if name not in out.dims else var
        var = out[name]
        var.attrs = {k: _attr(v) for k, v in var.attrs.items() if v is not None}
        var.encoding = {}
    out.attrs = {k: _attr(v) for k, v in out.attrs.items() if v is not None}
    return out


def _attr(v: Any) -> Any:
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (int, float, str, np.number)):
        return v
    return json.dumps(_jsonable(v))


def write_results(
    result: xr.Dataset,
    out_dir: str | Path,
    *,
    inputs: Mapping[str, Any] | None = None,
    figures: bool = True,
    warnings: list[str] | None = None,
) -> dict[str, Path]:
    """Write an analysis into `out_dir`, atomically, file by file.

    Parameters
    ----------
    result : Dataset
        What :func:`granimg.analyze` returned.
    out_dir : str or Path
        Created if missing.
    inputs : mapping, optional
        What made the result (files, calibration, options), kept in summary.json.
    figures : bool, default: True
        Also draw the space-time, height-map and lateral figures (PNG).
    warnings : list of str, optional
        The warnings the analysis gave, kept in summary.json (``"warnings"``).

    Returns
    -------
    dict
        Name -> path of every file written.

    Raises
    ------
    OutputError
        `out_dir` is a file, read-only, or a file cannot be written in it.
    """
    out = prepare_out_dir(out_dir)
    written: dict[str, Path] = {}
    tab = result_table(result)
    with atomic_path(out / "avalanches.csv") as tmp:
        tab.to_csv(tmp, index=False, float_format="%.6g")
    written["avalanches.csv"] = out / "avalanches.csv"
    with atomic_path(out / "results.nc") as tmp:
        try:
            # split the per-avalanche maps before loading: their padding is lazy
            _netcdf_ready(result).load().to_netcdf(tmp, engine="scipy", format="NETCDF3_64BIT")
        except (ValueError, TypeError) as exc:
            raise GranimgError(f"{out / 'results.nc'}: cannot write the result: {exc}") from exc
    written["results.nc"] = out / "results.nc"
    if figures:
        written.update(_write_figures(result, out))
    summary = {
        "granimg": "analysis",
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "inputs": _jsonable(dict(inputs or {})),
        "versions": versions(),
        "footage": _jsonable({k: v for k, v in result.attrs.items()
                              if k in ("n_frames", "shake_rms_px", "steadied")
                              or k.startswith("lateral_")}),
        "n_avalanches": len(tab),
        # avalanches whose size maxima stand at the clip's first or last frames (lower bounds)
        "sizes_lower_bound": [int(i) for i in _lower_bound_ids(result)],
        "table": _jsonable(tab.to_dict(orient="records")),
        "warnings": list(warnings or []),
        "files": sorted(written),
    }
    with atomic_path(out / SUMMARY) as tmp:
        tmp.write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    written[SUMMARY] = out / SUMMARY
    return written


_MAX_FIGURES = 50
"""Space-time figures drawn per result at most (one per avalanche)."""


def _write_figures(result: xr.Dataset, out: Path) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    from granimg import plots

    made: dict[str, Path] = {}
    jobs = []
    n = result.sizes.get("avalanche", 0)
    if n:
        jobs.append(("spacetime.png", lambda: plots.spacetime_figure(result)))
        if n > 1:  # and one for each avalanche, named by its id
            ids = np.asarray(result["avalanche_id"].values).astype(int)
            for i in range(min(n, _MAX_FIGURES)):
                jobs.append((f"spacetime_{ids[i]}.png",
                             lambda i=i: plots.spacetime_figure(result, avalanche=i)))
        jobs.append(("lateral.png", lambda: plots.lateral_figure(result)))
    if "h_xy" in result or "h" in result:
        jobs.append(("height_map.png", lambda: plots.height_map_figure(result)))
    for name, make in jobs:
        fig = make()
        if fig is None:
            continue
        with atomic_path(out / name) as tmp:
            fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
        made[name] = out / name
    return made


def _lower_bound_ids(result: xr.Dataset) -> np.ndarray:
    """The ``avalanche_id`` of the avalanches whose lateral maxima may lie outside the clip
    (``max_at_clip_end``, see :func:`granimg.lateral.measure`); empty without it."""
    if "max_at_clip_end" not in result or "avalanche_id" not in result.coords:
        return np.zeros(0, dtype=int)
    flag = np.asarray(result["max_at_clip_end"].values)
    ids = np.asarray(result["avalanche_id"].values)
    return ids[flag.astype(bool) & np.isfinite(flag.astype(float))]


def read_summary(out_dir: str | Path) -> dict[str, Any] | None:
    """The summary.json of a finished analysis in `out_dir`, or None."""
    p = Path(out_dir) / SUMMARY
    if not p.exists():
        return None
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
