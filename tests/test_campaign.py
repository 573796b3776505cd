"""campaign.toml parsing and atomic outputs (the batch run itself: test_batch.py)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from granimg.campaign import read_campaign
from granimg.errors import ExperimentError
from granimg.output import atomic_path


def _touch(p: Path) -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(b"x")
    return p


def test_read_campaign_globs_and_tables(tmp_path):
    for name in ("b02.tif", "b01.tif", "a01.tif"):
        _touch(tmp_path / "runs" / name)
    _touch(tmp_path / "experiment.toml")
    _touch(tmp_path / "beads" / "exp.toml")
    for name in ("runs/b01_laser.tif", "runs/b02_laser.tif", "b01_laser.tif"):
        _touch(tmp_path / name)  # the files a campaign names must exist
    (tmp_path / "c.toml").write_text(
        'experiment = "experiment.toml"\nfootage = ["runs/b0?.tif"]\nlaser = "{stem}_laser.tif"\n'
        '[[video]]\nfootage = "runs/a01.tif"\nexperiment = "beads/exp.toml"\nname = "beads-1"\n'
        '[[video]]\nfootage = "runs/b01.tif"\n'
    )
    videos = read_campaign(tmp_path / "c.toml")
    assert [v.name for v in videos] == ["b01", "b02", "beads-1", "b01-2"]
    assert videos[0].experiment == tmp_path / "experiment.toml"
    assert videos[0].laser == tmp_path / "runs" / "b01_laser.tif"
    assert videos[2].experiment == tmp_path / "beads" / "exp.toml"
    assert videos[2].laser is None


@pytest.mark.parametrize(
    "text, match",
    [
        ('experiment = "e.toml"\nfootage = ["none*.tif"]\n', r"footage = 'none\*.tif' matches no file"),
        ('footage = ["a.tif"]\n', r"a.tif has no experiment"),
        ('experiment = "e.toml"\n', "lists no footage"),
        ('experiment = "e.toml"\n[[video]]\nexperiment = "e.toml"\n', r"\[\[video\]\] number 1 has no footage"),
        ('experment = "e.toml"\n', r"unknown key\(s\) \['experment'\]"),
        ('footage = [\n', "not valid TOML"),
    ],
)
def test_bad_campaign(tmp_path, text, match):
    _touch(tmp_path / "a.tif")
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(ExperimentError, match=match):
        read_campaign(p)


@pytest.mark.parametrize("key", ["footage", "experiment", "laser", "reference"])
def test_campaign_naming_a_missing_file_fails_before_running(tmp_path, key):
    # on main: accepted; the batch started a cluster, then reported the video as failed
    for name in ("a.tif", "e.toml", "a_laser.tif", "bare.tif"):
        _touch(tmp_path / name)
    entry = {"footage": "a.tif", "experiment": "e.toml", "laser": "a_laser.tif",
             "reference": "bare.tif"}
    entry[key] = "gone/missing.tif"
    p = tmp_path / "c.toml"
    p.write_text("[[video]]\n" + "".join(f'{k} = "{v}"\n' for k, v in entry.items()))
    with pytest.raises(ExperimentError, match=rf"^{p}: no such file: {tmp_path / 'gone' / 'missing.tif'}$"):
        read_campaign(p)


def test_missing_campaign(tmp_path):
    with pytest.raises(ExperimentError, match="no such campaign file"):
        read_campaign(tmp_path / "nope.toml")


def test_atomic_path_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out" / "table.csv"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("stopped half way")
    assert not target.exists()
    assert list(target.parent.iterdir()) == []  # the temporary file is gone too
    with atomic_path(target) as tmp:
        tmp.write_text("whole")
    assert target.read_text() == "whole"
    assert list(target.parent.iterdir()) == [target]


@pytest.mark.parametrize("lazy", [False, True])
def test_split_per_avalanche_keeps_each_maps_own_frames(lazy):
    """(avalanche, t, x) maps are stored per avalanche over the frames where they hold a
    value (a run, a run with a gap, none at all), values as they were, from numpy or
    lazily padded dask planes alike."""
    import dask.array as da
    import numpy as np
    import xarray as xr

    from granimg.output import _split_per_avalanche

    rng = np.random.default_rng(1)
    nt, nx = 40, 6
    m = np.full((3, nt, nx), np.nan, np.float32)
    m[0, 5:17] = rng.normal(size=(12, nx))
    m[1, 20:30] = rng.normal(size=(10, nx))
    m[1, 24, :] = np.nan                # a frame without a value inside the run
    m[1, 26, :3] = np.nan               # one partly valued: kept
    data = da.from_array(m, chunks=(1, 7, nx)) if lazy else m
    ds = xr.Dataset({"kymograph": (("avalanche", "t", "x"), data, {"units": "counts"})},
                    coords={"avalanche_id": ("avalanche", [4, 7, 9]), "t": np.arange(nt) * 1e-3})
    out = _split_per_avalanche(ds)
    for k, aid in enumerate([4, 7, 9]):
        rows = np.flatnonzero(np.isfinite(m[k]).any(axis=1))
        got = out[f"kymograph_{aid}"]
        assert got.dtype == np.float32 and got.attrs["avalanche_id"] == aid
        np.testing.assert_array_equal(got.values, m[k, rows])
        np.testing.assert_array_equal(got[f"t_kymograph_{aid}"].values, ds["t"].values[rows])
    assert out["kymograph_9"].shape == (0, nx)


def test_a_video_is_done_only_for_the_same_files_and_method(tmp_path):
    # on main: only footage and experiment were compared, so a rerun with --method hough, or
    # with a new laser or reference file, skipped the video as done
    import json

    from granimg.campaign import Video, _is_done, fingerprint

    files = {k: _touch(tmp_path / f"{k}.tif") for k in ("footage", "experiment", "laser", "reference")}
    video = Video(**files, name="v")
    out = tmp_path / "out" / "v"
    out.mkdir(parents=True)
    inputs = {k: fingerprint(p) for k, p in files.items()} | {"method": "radon"}
    (out / "summary.json").write_text(json.dumps({"inputs": inputs}))
    assert _is_done(video, out, "radon")
    assert not _is_done(video, out, "hough")
    os.utime(files["laser"], ns=(0, 10**9))  # a new laser file
    assert not _is_done(video, out, "radon")
    assert not _is_done(Video(files["footage"], files["experiment"], name="v"), out, "radon")
