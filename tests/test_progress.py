"""Progress bars of the analysis' stages (granimg._progress): frames read from the footage."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import tifffile

from granimg import _progress, cli
from granimg.io import open_frames


@pytest.fixture
def tiff(tmp_path):
    """A 40-frame multipage TIFF, read in chunks of 8 frames."""
    path = tmp_path / "clip.tif"
    tifffile.imwrite(path, np.random.default_rng(0).integers(0, 255, (40, 16, 24), np.uint8))
    return open_frames(path, fps=1000.0, chunks=8)


def test_a_stage_counts_the_frames_its_loader_reads(tiff, capsys):
    with _progress.stage("lateral size", 40):
        bar = _progress._bar
        tiff[:16].values
        assert bar.n == 16
        tiff[:, 3:5].values            # a band of rows: its frames count too
        assert bar.n == 40             # clamped: a stage may read a frame twice
    assert _progress._bar is None      # closed, and the next read moves nothing
    tiff.values
    err = capsys.readouterr().err
    assert "lateral size" in err and "40/40" in err


def test_a_stage_ends_full_when_the_frames_were_in_memory(capsys):
    with _progress.stage("velocities", 25):
        pass                           # nothing read through a loader
    assert "25/25" in capsys.readouterr().err


def test_no_bar_when_disabled_and_reads_cost_nothing(tiff, capsys):
    with _progress.stage("heights", 40, enabled=False):
        assert _progress._bar is None
        tiff.values
    assert capsys.readouterr().err == ""


def test_reads_from_another_thread_move_the_bar(tiff):
    # the lateral stage reads its next chunk in a background thread
    with _progress.stage("lateral size", 40, enabled=True):
        bar = _progress._bar
        th = [threading.Thread(target=lambda s=s: tiff[s:s + 8].values) for s in range(0, 40, 8)]
        for t in th:
            t.start()
        for t in th:
            t.join()
        assert bar.n == 40


def test_bars_only_on_a_terminal(tmp_path):
    class Tty:
        def isatty(self):
            return True

    assert cli._interactive(Tty())
    with open(tmp_path / "log", "w") as f:   # a log file or a pipe: no redraws in it
        assert not cli._interactive(f)
    assert not cli._interactive(object())


def test_analyze_shows_a_bar_per_stage_only_when_asked(tmp_path, capsys):
    synthetic = pytest.importorskip("synthetic")
    from granimg.campaign import analyze_file

    c = synthetic.make_case("sand", seed=3, n_frames=60, laser=False)
    case = synthetic.write_case(c, tmp_path / "case", format="tiff")
    analyze_file(case / "frames.tif", case / "experiment.toml", tmp_path / "quiet", figures=False)
    assert capsys.readouterr().err == ""
    analyze_file(case / "frames.tif", case / "experiment.toml", tmp_path / "shown", figures=False,
                 progress=True)
    err = capsys.readouterr().err
    for name in ("lateral size", "velocities"):
        assert f"{name}: 100%" in err and "60/60" in err, err
