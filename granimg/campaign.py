"""One video from files to results, and a campaign of videos on dask.distributed.

:func:`analyze_file` is the unit of work: open footage, read experiment.toml, run
:func:`granimg.analyze`, write the results atomically. :func:`run_campaign` spreads the
videos of a ``campaign.toml`` over a dask.distributed cluster (a LocalCluster by default),
skips the videos already done (so a stopped batch resumes where it stopped), reports a
failing video without stopping the others, and collects one table across the campaign
with the paper's Fig. 2 and Fig. 4 analogues.

``campaign.toml``::

    experiment = "experiment.toml"      # default experiment for every video
    footage = ["runs/*.cine"]           # globs: one video a file
    laser = "{stem}_laser.cine"         # optional, per video; {stem} is the footage's stem
    reference = "bare_plane.cine"       # optional bare-plane laser frames

    [[video]]                           # and/or one table a video
    footage = "beads/run07.tif"
    experiment = "beads/experiment.toml"
    laser = "beads/run07_laser.tif"
    name = "beads-07"                   # output sub-folder; default: the footage's stem

Relative paths are relative to the campaign file.
"""

from __future__ import annotations

import contextlib
import glob
import json
import logging
import os
import tomllib
import traceback
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from granimg.errors import ExperimentError, FootageError, GranimgError, NoLaserLineError

__all__ = ["CampaignResult", "Video", "analyze_file", "fingerprint", "read_campaign", "run_campaign"]

CAMPAIGN_TABLE = "campaign.csv"
FAILURES = "failures.json"


@dataclass(frozen=True)
class Video:
    """One video of a campaign: its files and the name of its output folder."""

    footage: Path
    experiment: Path
    laser: Path | None = None
    reference: Path | None = None
    name: str = ""


def read_campaign(path: str | Path) -> list[Video]:
    """The videos of a ``campaign.toml`` (see the module docstring).

    Raises
    ------
    ExperimentError
        Missing or bad file, a glob that matches nothing, a video without an experiment,
        a footage, experiment, laser or reference file that does not exist.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ExperimentError(f"{path}: no such campaign file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentError(f"{path}: not valid TOML: {exc}") from None
    root = path.parent
    unknown = set(doc) - {"experiment", "footage", "laser", "reference", "video"}
    if unknown:
        raise ExperimentError(f"{path}: unknown key(s) {sorted(unknown)}")

    def rel(p: str | None) -> Path | None:
        return None if p is None else (root / p if not os.path.isabs(p) else Path(p))

    default_exp = rel(doc.get("experiment"))
    videos: list[Video] = []
    patterns = doc.get("footage", [])
    if isinstance(patterns, str):
        patterns = [patterns]
    for pattern in patterns:
        matches = sorted(glob.glob(str(rel(pattern))))
        if not matches:
            raise ExperimentError(f"{path}: footage = {pattern!r} matches no file")
        for m in matches:
            videos.append(_video(Path(m), default_exp, doc.get("laser"), rel(doc.get("reference")),
                                 None, source=path))
    for i, entry in enumerate(doc.get("video", [])):
        if "footage" not in entry:
            raise ExperimentError(f"{path}: [[video]] number {i + 1} has no footage")
        exp = rel(entry.get("experiment")) or default_exp
        videos.append(_video(rel(entry["footage"]), exp, entry.get("laser"),
                             rel(entry.get("reference")) or rel(doc.get("reference")),
                             entry.get("name"), source=path, root=root))
    if not videos:
        raise ExperimentError(f"{path}: lists no footage (give footage = [...] or [[video]] tables)")
    # a file that is not there is a slip in the campaign: say so now, not after a cluster
    # has started and the other videos have run
    missing = list(dict.fromkeys(
        str(p) for v in videos for p in (v.footage, v.experiment, v.laser, v.reference)
        if p is not None and not p.exists()))
    if missing:
        more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        raise ExperimentError(f"{path}: no such file: {', '.join(missing[:3])}{more}")
    seen: dict[str, int] = {}
    out = []
    for v in videos:
        n = seen.get(v.name, 0)
        seen[v.name] = n + 1
        out.append(v if n == 0 else Video(v.footage, v.experiment, v.laser, v.reference, f"{v.name}-{n + 1}"))
    return out


def _video(footage: Path, exp: Path | None, laser: str | None, reference: Path | None,
           name: str | None, *, source: Path, root: Path | None = None) -> Video:
    if exp is None:
        raise ExperimentError(f"{source}: {footage} has no experiment (give experiment = ...)")
    lz = None
    if laser:
        lz_s = laser.replace("{stem}", footage.stem)
        lz = Path(lz_s) if os.path.isabs(lz_s) else (root or footage.parent) / lz_s
    return Video(footage=footage, experiment=exp, laser=lz, reference=reference,
                 name=name or footage.stem)


def fingerprint(path: Path | None) -> dict[str, Any] | None:
    """What identifies an input file for resuming: path, size and modification time."""
    if path is None:
        return None
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        return {"path": str(p)}
    return {"path": str(p.resolve()), "size": st.st_size, "mtime": st.st_mtime}


def analyze_file(
    footage: str | Path,
    experiment: str | Path,
    out_dir: str | Path,
    *,
    laser: str | Path | None = None,
    reference: str | Path | None = None,
    method: str = "radon",
    figures: bool = True,
    progress: bool = False,
) -> pd.DataFrame:
    """Analyse one video from files and write its results into `out_dir`.

    Parameters
    ----------
    footage : path
        Top-view footage in any format :func:`granimg.io.open_frames` reads.
    experiment : path
        Its ``experiment.toml``.
    out_dir : path
        Receives avalanches.csv, results.nc, summary.json and figures, atomically.
    laser, reference : path, optional
        Laser-sheet footage and bare-plane reference footage.
    method : {"radon", "hough"}
    figures : bool
    progress : bool
        A progress bar per stage on stderr (:func:`granimg.pipeline.analyze`).

    Returns
    -------
    DataFrame
        The per-avalanche table (DESIGN.md columns); empty (no row) when no avalanche is
        found.

    Raises
    ------
    ExperimentError
        A missing or bad experiment.toml.
    OutputError
        `out_dir` cannot be written (checked before the analysis).
    FootageError
        Footage that cannot be read, or of fewer than 2 frames.
    NoLaserLineError
        No laser line in the laser (or reference) footage; the message names the file.
    """
    from granimg.calibration import read_experiment
    from granimg.output import prepare_out_dir, result_table, write_results

    exp = read_experiment(experiment)
    prepare_out_dir(out_dir)  # a bad --out fails now, not after the analysis
    cal = exp.calibration
    # the warnings (FootageWarning: footage read or measured less well than it should be)
    # are kept in summary.json beside the numbers they qualify, and shown as usual
    try:
        with warnings.catch_warnings(record=True) as caught:
            frames, result = _open_and_analyze(footage, exp, laser, reference, method, progress)
    finally:
        for w in caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
    inputs = {
        "footage": fingerprint(Path(footage)),
        "experiment": fingerprint(Path(experiment)),
        "laser": fingerprint(Path(laser)) if laser else None,
        "reference": fingerprint(Path(reference)) if reference else None,
        "experiment_text": Path(experiment).read_text(encoding="utf-8"),
        "calibration": cal.as_dict(),
        "material": exp.material if isinstance(exp.material, str) else dict(exp.material),
        "method": method,
        "footage_attrs": {k: v for k, v in frames.attrs.items()},
    }
    write_results(result, out_dir, inputs=inputs, figures=figures,
                  warnings=list(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught)))
    return result_table(result)


def _open_and_analyze(footage, exp, laser, reference, method, progress=False):
    from granimg.io import open_frames
    from granimg.pipeline import analyze

    cal = exp.calibration
    frames = open_frames(footage, fps=cal.fps)
    if frames.sizes["t"] < 2:
        raise FootageError(f"{footage}: {frames.sizes['t']} frame; an avalanche is found by "
                           "differencing frames, so at least 2 are needed")
    row = exp.centreline_row
    if row is not None and cal.homography is None:
        across = "y" if cal.downslope in ("+x", "-x") else "x"  # raw rows or columns
        n = frames.sizes[across]
        if not 0 <= row < n:
            kind = "rows" if across == "y" else "columns"
            raise ExperimentError(f"{exp.source}: [centreline] row = {row} is outside the frames of "
                                  f"{footage} ({kind} 0..{n - 1} across the slope)")
    lcal = exp.laser.calibration if exp.laser and exp.laser.calibration else cal
    lz = open_frames(laser, fps=lcal.fps) if laser else None
    ref = open_frames(reference, fps=lcal.fps) if reference else None
    try:
        return frames, analyze(frames, exp, laser=lz, reference=ref, method=method,
                               progress=progress)
    except NoLaserLineError as exc:  # the stage names its argument; name the file
        msg = str(exc)
        for arg, path in (("laser_frames: ", laser), ("reference: ", reference)):
            if path is not None and msg.startswith(arg):
                raise type(exc)(f"{path}: {msg[len(arg):]}") from None
        raise


def _is_done(video: Video, out: Path, method: str = "radon") -> bool:
    """True if `out` holds a finished analysis of these very files by this method."""
    from granimg.output import read_summary

    summary = read_summary(out)
    if summary is None:
        return False
    inputs = summary.get("inputs", {})
    return (inputs.get("footage") == fingerprint(video.footage)
            and inputs.get("experiment") == fingerprint(video.experiment)
            and inputs.get("laser") == fingerprint(video.laser)
            and inputs.get("reference") == fingerprint(video.reference)
            and inputs.get("method", "radon") == method)


def _task(video: Video, out: str, method: str, figures: bool) -> dict[str, Any]:
    """Run on a worker: one video, never raising (its error is the result)."""
    import dask

    for stale in Path(out).glob(".*.part"):  # left by a run that was killed mid-write
        stale.unlink(missing_ok=True)
    # the worker is the parallelism; its warnings go back to the client, which shows them
    with dask.config.set(scheduler="synchronous"), warnings.catch_warnings(record=True) as caught:
        try:
            tab = analyze_file(video.footage, video.experiment, out, laser=video.laser,
                               reference=video.reference, method=method, figures=figures)
            return {"name": video.name, "ok": True, "table": tab.to_dict(orient="list"),
                    "warnings": list(dict.fromkeys(str(w.message) for w in caught))}
        except GranimgError as exc:
            return {"name": video.name, "ok": False, "error": f"{type(exc).__name__}: {exc}"}
        except Exception as exc:  # a bug, not bad input: keep the traceback for the report
            return {"name": video.name, "ok": False,
                    "error": f"{type(exc).__name__}: {exc}",
                    "traceback": traceback.format_exc(limit=8)}


@dataclass
class CampaignResult:
    """What a campaign run produced."""

    table: pd.DataFrame
    failures: list[dict[str, Any]]
    skipped: list[str]
    ran: list[str]


def run_campaign(
    videos: Iterable[Video],
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    n_workers: int = 2,
    method: str = "radon",
    figures: bool = True,
    progress: bool = True,
) -> CampaignResult:
    """Analyse many videos on dask.distributed; resumable.

    Parameters
    ----------
    videos : iterable of Video
    out_dir : path
        One sub-folder a video (its name), plus ``campaign.csv``, ``failures.json`` and
        the campaign figures.
    scheduler : str, optional
        Address of a running dask scheduler; by default a LocalCluster of `n_workers`
        single-threaded worker processes.
    n_workers : int, default: 2
    method : {"radon", "hough"}
    figures : bool
        Per-video figures (the campaign figures are always drawn).
    progress : bool
        A progress bar over videos.

    Returns
    -------
    CampaignResult
    """
    from granimg.output import prepare_out_dir

    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise GranimgError("granimg batch needs dask.distributed, which is not installed: "
                           "python -m pip install 'dask[distributed]'") from None

    out = prepare_out_dir(out_dir)
    videos = list(videos)
    todo = [v for v in videos if not _is_done(v, out / v.name, method)]
    skipped = [v.name for v in videos if v not in todo]
    failures: list[dict[str, Any]] = []
    ran: list[str] = []
    if todo:
        cluster = None
        if scheduler is None:
            # silence_logs: the workers' own log lines (a cancelled task on Ctrl-C...) are
            # no news to the user; a video that fails is reported from its result
            with _workers_ignore_sigint():
                cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(scheduler or cluster)
        stopped = False
        try:
            futures = [client.submit(_task, v, str(out / v.name), method, figures, pure=False,
                                     key=f"granimg-{v.name}") for v in todo]
            bar = _bar(len(futures), progress)
            try:
                for fut in as_completed(futures):
                    res = fut.result()
                    bar.update(1)
                    for w in res.get("warnings", []) if progress else []:
                        bar.write(f"granimg batch: {res['name']}: warning: {w}")
                    if res["ok"]:
                        ran.append(res["name"])
                    else:
                        failures.append({k: res[k] for k in ("name", "error", "traceback") if k in res})
                        bar.write(f"granimg batch: {res['name']} failed: {res['error']}")
            finally:  # before any message of a Ctrl-C, not after it
                bar.close()
        except KeyboardInterrupt:
            stopped = True
            raise
        finally:
            # a stopped batch (Ctrl-C) cancels the running videos: distributed logs each
            # cancelled task and each worker it has to kill, and as an error a gather of a
            # video it was told to forget ("Couldn't gather keys"); the user was told already
            with _quiet_logs("distributed", logging.CRITICAL if stopped else logging.ERROR):
                client.close()
                if cluster is not None:
                    cluster.close()
    table = collect(videos, out)
    from granimg.output import atomic_path

    with atomic_path(out / CAMPAIGN_TABLE) as tmp:
        table.to_csv(tmp, index=False, float_format="%.6g")
    with atomic_path(out / FAILURES) as tmp:
        tmp.write_text(json.dumps(failures, indent=1) + "\n", encoding="utf-8")
    if len(table):
        _campaign_figures(table, out)
    return CampaignResult(table=table, failures=failures, skipped=skipped, ran=ran)


def collect(videos: Iterable[Video], out: Path) -> pd.DataFrame:
    """One table across the finished videos of a campaign, with video and material."""
    from granimg.calibration import read_experiment

    parts = []
    for v in videos:
        csv = out / v.name / "avalanches.csv"
        if not (out / v.name / "summary.json").exists() or not csv.exists():
            continue
        tab = pd.read_csv(csv)
        exp = read_experiment(v.experiment)
        tab.insert(0, "video", v.name)
        tab.insert(1, "material", exp.material if isinstance(exp.material, str) else "custom")
        tab.insert(2, "theta_deg", exp.calibration.theta_deg)
        parts.append(tab)
    if not parts:
        return pd.DataFrame(columns=["video", "material", "theta_deg"])
    return pd.concat(parts, ignore_index=True)


def _campaign_figures(table: pd.DataFrame, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    from granimg.output import atomic_path
    from granimg.plots import campaign_figures

    for name, fig in campaign_figures(table).items():
        with atomic_path(out / f"{name}.png") as tmp:
            fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")


@contextlib.contextmanager
def _workers_ignore_sigint():
    """Start worker processes with Ctrl-C ignored (an ignored signal stays ignored in a child).

    Ctrl-C in a terminal goes to the whole process group: without this each worker dies of
    it on its own, with a traceback, while this process stops the cluster in order.
    """
    import signal

    try:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: signals are not ours to set
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _quiet_logs(name: str, level: int = logging.ERROR):
    """Only records of `level` and above from the logger `name` (and its children that
    set no level of their own) inside the block."""
    log = logging.getLogger(name)
    previous = log.level
    log.setLevel(level)
    try:
        yield
    finally:
        log.setLevel(previous)


def _bar(total: int, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="videos", unit="video", disable=not enabled)
