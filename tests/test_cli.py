"""`granimg analyze` as a user meets it: bad --out, one-line warnings, --quiet, short clips,
a laser view without its line; each error one line naming the file, before the work."""

from __future__ import annotations

import json
import os
import stat
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import tifffile
import xarray as xr

import granimg.pipeline
from granimg import cli
from granimg.campaign import analyze_file, run_campaign
from granimg.errors import FootageWarning, GranimgError, NoLaserLineError, OutputError
from granimg.output import atomic_path, prepare_out_dir

synthetic = pytest.importorskip("synthetic")


@pytest.fixture(scope="module")
def case(tmp_path_factory) -> Path:
    """A short synthetic sand clip (frames.tif, experiment.toml; no laser)."""
    c = synthetic.make_case("sand", seed=3, n_frames=60, laser=False)
    return Path(synthetic.write_case(c, tmp_path_factory.mktemp("case"), format="tiff"))


def _run(capsys, *argv) -> tuple[int, str, str]:
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _no_analysis(monkeypatch):
    """Make any analysis fail the test: the error must come before the work."""
    def boom(*a, **k):
        raise AssertionError("the analysis ran before the bad input was reported")
    monkeypatch.setattr(granimg.pipeline, "analyze", boom)


@pytest.mark.parametrize("where", ["file", "under_file"])
def test_out_that_is_a_file_is_one_line_before_the_analysis(case, tmp_path, capsys, monkeypatch,
                                                            where):
    # on main: FileExistsError / NotADirectoryError traceback from write_results, after the
    # whole analysis
    _no_analysis(monkeypatch)
    (tmp_path / "results").write_text("a file, not a folder")
    out = tmp_path / "results" if where == "file" else tmp_path / "results" / "run1"
    rc, stdout, err = _run(capsys, "analyze", case / "frames.tif", "-e", case / "experiment.toml",
                           "--out", out)
    assert rc == 2 and stdout == ""
    assert err.count("\n") == 1 and err.startswith(f"granimg: error: {out}: output folder ")


def test_read_only_out_is_an_output_error(tmp_path, monkeypatch):
    # root (the CI) may write in a 0555 folder, so the refusal is the OS's answer, simulated
    def refuse(*a, **k):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr("tempfile.mkstemp", refuse)
    with pytest.raises(OutputError, match=r"cannot write in the output folder: Permission denied$"):
        prepare_out_dir(tmp_path / "out")
    with (pytest.raises(OutputError, match=r"table.csv: cannot write: Permission denied$"),
          atomic_path(tmp_path / "table.csv")):
        pass
    assert issubclass(OutputError, GranimgError) and issubclass(OutputError, OSError)


def test_atomic_files_get_the_umask_mode_not_0600(tmp_path):
    # on main: every output was -rw------- (mkstemp's mode): a group could not read results
    mask = os.umask(0o022)
    os.umask(mask)
    with atomic_path(tmp_path / "a.csv") as tmp:
        tmp.write_text("x")
    with open(tmp_path / "plain.csv", "w") as f:  # what a plain write gives
        f.write("x")
    mode = stat.S_IMODE((tmp_path / "a.csv").stat().st_mode)
    assert mode == stat.S_IMODE((tmp_path / "plain.csv").stat().st_mode) == 0o666 & ~mask, oct(mode)


def test_atomic_path_onto_a_folder_is_an_output_error(tmp_path):
    (tmp_path / "results.nc").mkdir()
    with (pytest.raises(OutputError, match=r"results.nc: cannot write"),
          atomic_path(tmp_path / "results.nc") as tmp):
        tmp.write_text("x")
    assert [p.name for p in tmp_path.iterdir()] == ["results.nc"]  # no temporary left


def test_one_page_tiff_is_a_footage_error(case, tmp_path, capsys, monkeypatch):
    # on main: "no avalanche found", exit 0, an empty table written for a clip that cannot
    # hold one
    _no_analysis(monkeypatch)
    one = tmp_path / "one.tif"
    tifffile.imwrite(one, np.zeros((64, 64), np.uint8))
    rc, stdout, err = _run(capsys, "analyze", one, "-e", case / "experiment.toml", "--out",
                           tmp_path / "out")
    assert rc == 2 and stdout == ""
    assert err == (f"granimg: error: {one}: 1 frame; an avalanche is found by differencing "
                   "frames, so at least 2 are needed\n")
    assert not (tmp_path / "out" / "summary.json").exists()


def test_laser_view_without_a_line_names_the_file(case, tmp_path):
    # on main: "laser_frames: no laser line found ...": the argument's name, not the file
    dark = tmp_path / "dark_laser.tif"
    rng = np.random.default_rng(0)
    tifffile.imwrite(dark, (30 + rng.integers(0, 4, (60, 128, 1024))).astype(np.uint8))
    exp = tmp_path / "exp.toml"
    exp.write_text((case / "experiment.toml").read_text()
                   + "\n[laser]\nphi_deg = 15.0\nh_s = 1.2e-3\n")
    with pytest.raises(NoLaserLineError, match=rf"^{dark}: no laser line found in any of the 60 frames"):
        analyze_file(case / "frames.tif", exp, tmp_path / "out", laser=dark, figures=False)


def _warn_then_analyze(monkeypatch):
    real = granimg.pipeline.analyze

    def analyze(frames, *a, **k):
        warnings.warn("run.avi: the codec removed the sensor noise", FootageWarning, stacklevel=2)
        return real(frames, *a, **k)
    monkeypatch.setattr(granimg.pipeline, "analyze", analyze)


def test_warnings_are_one_line_and_kept_in_the_summary(case, tmp_path, capsys, monkeypatch):
    # on main: Python's two-line warning (the source file and line, then the code) and no
    # trace of it in summary.json
    _warn_then_analyze(monkeypatch)
    with warnings.catch_warnings():
        warnings.simplefilter("default", FootageWarning)
        rc, stdout, err = _run(capsys, "analyze", case / "frames.tif", "-e", case / "experiment.toml",
                               "--out", tmp_path / "out", "--no-figures")
    assert rc == 0, err
    assert err == "granimg: warning: run.avi: the codec removed the sensor noise\n"
    assert "results in" in stdout
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["warnings"] == ["FootageWarning: run.avi: the codec removed the sensor noise"]


def test_quiet_prints_nothing_but_errors(case, tmp_path, capsys, monkeypatch):
    _warn_then_analyze(monkeypatch)
    with warnings.catch_warnings():
        warnings.simplefilter("default", FootageWarning)
        rc, stdout, err = _run(capsys, "analyze", case / "frames.tif", "-e", case / "experiment.toml",
                               "--out", tmp_path / "out", "--quiet")
    assert rc == 0 and stdout == "" and err == ""
    for name in ("avalanches.csv", "results.nc", "summary.json", "spacetime.png", "lateral.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0, name
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["warnings"]
    # results.nc: physical coordinates, and units and a long name on everything (on main the
    # reader's frame numbers had neither)
    with xr.open_dataset(tmp_path / "out" / "results.nc", engine="scipy") as ds:
        assert ds["x"].attrs["units"] == "m" and ds["t"].attrs["units"] == "s"
        assert float(ds["x"][1] - ds["x"][0]) == pytest.approx(0.000546875, rel=1e-9)  # m_per_px
        bare = [n for n in ds.variables if not {"units", "long_name"} <= set(ds[n].attrs)]
        assert bare == [], bare
    # and the warning filter and display are the caller's again
    assert warnings.showwarning is not cli._no_warning


def test_batch_without_distributed_says_how_to_install_it(tmp_path, monkeypatch):
    # on main: ModuleNotFoundError traceback (a plain `pip install .` has no dask.distributed)
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(GranimgError, match=r"needs dask\.distributed.*pip install"):
        run_campaign([], tmp_path / "out")


def test_missing_file_in_analyze_is_one_line(case, tmp_path, capsys):
    rc, stdout, err = _run(capsys, "analyze", tmp_path / "nope.cine", "-e", case / "experiment.toml",
                           "--out", tmp_path / "out")
    assert rc == 2 and stdout == ""
    assert err == f"granimg: error: {tmp_path / 'nope.cine'}: no such file or folder\n"


def test_centreline_row_outside_the_frames_names_the_experiment(case, tmp_path, capsys, monkeypatch):
    # on main: "centreline y = 0.27 m is outside the frame (...)": neither file named
    _no_analysis(monkeypatch)
    exp = tmp_path / "exp.toml"
    exp.write_text((case / "experiment.toml").read_text() + "\n[centreline]\nrow = 500\n")
    rc, stdout, err = _run(capsys, "analyze", case / "frames.tif", "-e", exp, "--out", tmp_path / "out")
    assert rc == 2 and stdout == ""
    assert err == (f"granimg: error: {exp}: [centreline] row = 500 is outside the frames of "
                   f"{case / 'frames.tif'} (rows 0..127 across the slope)\n")


@pytest.mark.parametrize("command", [["theory", "--theta", "36.8"],
                                     ["simulate", "--theta", "36.8", "--h-s", "1e-3", "--out", "x.nc"]])
def test_unknown_material_is_one_line(capsys, command):
    # on main: KeyError traceback from Rheology.preset
    rc, stdout, err = _run(capsys, *command, "--material", "snad")
    assert rc == 2 and stdout == ""
    assert err == ("granimg: error: --material 'snad': unknown material preset 'snad'; expected "
                   "one of beads, glass_bead, glass_beads, sand\n")


def test_output_into_a_closed_pipe_is_quiet():
    # `granimg theory ... | head -1`: on main a BrokenPipeError traceback. The pipe's reading
    # end is closed before the command starts, so the first write fails every time
    import subprocess

    r, w = os.pipe()
    os.close(r)
    try:
        proc = subprocess.run([sys.executable, "-m", "granimg.cli", "theory", "--material", "sand",
                               "--theta", "36.8"], stdout=w, stderr=subprocess.PIPE, timeout=120,
                              check=False)
    finally:
        os.close(w)
    assert proc.stderr.decode() == "" and proc.returncode == 141


def test_python_dash_m_granimg_is_the_command():
    import subprocess

    proc = subprocess.run([sys.executable, "-m", "granimg", "--version"], capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 0 and proc.stdout.startswith("granimg "), proc.stderr
