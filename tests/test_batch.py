"""`granimg batch` on a LocalCluster: 8 videos, killed half way, resumed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

synthetic = pytest.importorskip("synthetic")

N_VIDEOS = 8


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("campaign")
    lines = []
    for i in range(N_VIDEOS):
        preset = "sand" if i % 2 == 0 else "beads"
        case = synthetic.make_case(preset, seed=100 + i, n_frames=120, laser=False)
        d = Path(synthetic.write_case(case, root / f"v{i}", format="tiff"))
        lines += ["[[video]]", f'footage = "{d.name}/frames.tif"',
                  f'experiment = "{d.name}/experiment.toml"', f'name = "v{i}-{preset}"']
    (root / "campaign.toml").write_text("\n".join(lines) + "\n")
    return root / "campaign.toml"


def _batch(campaign: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "granimg.cli", "batch", str(campaign), "--out", str(out),
         "--workers", "2", "--quiet", "--no-figures"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )


def _done(out: Path) -> dict[str, float]:
    return {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/summary.json")}


def test_batch_killed_half_way_resumes_without_redoing(campaign, tmp_path):
    out = tmp_path / "out"
    proc = _batch(campaign, out)
    deadline = time.monotonic() + 240
    while len(_done(out)) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, f"batch ended before it could be killed: {proc.communicate()[1].decode()[-2000:]}"
    os.killpg(proc.pid, signal.SIGKILL)  # a crash: scheduler, workers and all
    proc.wait()
    before = _done(out)
    assert 3 <= len(before) < N_VIDEOS

    rerun = _batch(campaign, out)
    _, err = rerun.communicate(timeout=300)
    assert rerun.returncode == 0, err.decode()[-3000:]
    after = _done(out)
    assert len(after) == N_VIDEOS
    # the videos finished before the kill were not analysed again
    assert {k: after[k] for k in before} == before
    assert not list(out.glob("*/.*.part")), "temporary files of the killed run are left"
    table = pd.read_csv(out / "campaign.csv")
    assert sorted(table["video"].unique()) == sorted(f"v{i}-{'sand' if i % 2 == 0 else 'beads'}"
                                                     for i in range(N_VIDEOS))
    for name in ("fig2_froude_vs_area", "fig4_particle_vs_front", "fig4_ratio"):
        assert (out / f"{name}.png").stat().st_size > 0


def test_batch_reports_a_failing_video_and_finishes_the_others(campaign, tmp_path):
    bad = campaign.parent / "broken.tif"
    bad.write_text("this is not a TIFF")
    text = campaign.read_text().split("[[video]]")
    c2 = campaign.parent / "with_broken.toml"
    first = "[[video]]" + text[1]
    c2.write_text(first + '[[video]]\nfootage = "broken.tif"\nexperiment = "v0/experiment.toml"\n')
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "granimg.cli", "batch", str(c2), "--out", str(out), "--workers", "1",
         "--no-figures"], capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 1
    assert "broken" in proc.stdout and "failed" in proc.stdout
    assert (out / "v0-sand" / "summary.json").exists()
    assert "broken.tif" in (out / "failures.json").read_text()


def test_batch_ctrl_c_is_one_line_and_resumes(campaign, tmp_path):
    # Ctrl-C in a terminal: SIGINT to the whole process group, workers included. On main each
    # worker died of it with its own traceback, and distributed logged every cancelled task
    out = tmp_path / "out"
    proc = _batch(campaign, out)
    deadline = time.monotonic() + 240
    while not _done(out) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, f"batch ended before Ctrl-C: {proc.communicate()[1].decode()[-2000:]}"
    os.killpg(proc.pid, signal.SIGINT)
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err.decode()[-3000:]
    assert stdout.decode() == ""
    assert err.decode() == "granimg: interrupted; finished outputs are kept, rerun to resume\n"
    before = _done(out)
    assert 1 <= len(before) < N_VIDEOS
    rerun = _batch(campaign, out)
    _, err = rerun.communicate(timeout=300)
    assert rerun.returncode == 0 and err.decode() == "", err.decode()[-3000:]
    after = _done(out)
    assert len(after) == N_VIDEOS and {k: after[k] for k in before} == before
