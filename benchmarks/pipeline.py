"""End-to-end analysis of a large synthetic video in bounded memory.

Renders a synthetic video at 512 x 512 (uint8) frame by frame into a multipage TIFF of the
requested size in a temporary folder: sand avalanches passing down one lane in sequence,
one entering every 1.6 s (:func:`synthetic.long.write_passages`). Then, each in its own
process so that peak memory is measured separately:

- the bare streaming rate: ``open_frames`` and a sum over every chunk (zero-copy views of
  the memory-mapped file);
- the whole analysis: ``granimg.campaign.analyze_file`` (lateral, space-time, physics,
  writers), frames/s and peak RSS;
- the table against the rendered passages: one row each, u_f and u_p errors.

Prints medians over ``--repeat`` runs and the ratio analysis / bare (target >= 0.2x,
peak RSS < 1 GB). The libraries are imported before the clock in both modes, including
the two that the first dask compute (distributed) and reading experiment.toml
(granimg.theory, scipy.optimize) would import inside it. Measured 2026-12-22 at 4 GB on
a loaded 2-core machine: inside the clock they added 0.75 s (median of 6 interleaved
pairs; 0.14-1.33 s) to a 5 s bare run, which flattered the ratio; ``--cold-imports``
measures as before.

    python benchmarks/pipeline.py --gb 4 --repeat 1
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path


def make_video(folder: Path, gb: float, *, seed: int = 7) -> tuple[Path, Path, int, list]:
    from synthetic.long import write_passages

    n_total = int(gb * 1e9 // (512 * 512))
    big = folder / "big.tif"
    t0 = time.perf_counter()
    # sand avalanches down one lane, one entering every 1.6 s and crossing the 10 cm
    # field in ~0.7 s: separate avalanches in sequence, each running over the layer the
    # previous one left (rendered frame by frame, never the whole video in memory)
    info = write_passages("sand", big, n_frames=n_total, period_s=1.6, m_per_px=2e-4, seed=seed)
    print(f"wrote {big.name}: {n_total} frames 512x512 uint8, {big.stat().st_size / 1e9:.2f} GB, "
          f"{len(info['passages'])} avalanches, in {time.perf_counter() - t0:.0f} s")
    exp = folder / "experiment.toml"
    exp.write_text(info["experiment_toml"])
    return big, exp, n_total, info["passages"]


_CHILD = textwrap.dedent(
    """
    import json, sys, threading, time
    import psutil
    # peak RSS sampled every 10 ms (ru_maxrss would carry the parent's peak across exec)
    peak = [0]
    me = psutil.Process()
    def sample():
        while True:
            peak[0] = max(peak[0], me.memory_info().rss)
            time.sleep(0.01)
    threading.Thread(target=sample, daemon=True).start()
    mode, video, experiment, out, cold = sys.argv[1:6]
    # the libraries are imported before the clock starts, in both modes (~1-2 s: as long
    # as streaming thousands of cached frames); among them distributed, which dask
    # imports at the first compute of any scheduler (to look for a client), and
    # granimg.theory (scipy.optimize), which reading experiment.toml imports.
    # --cold-imports leaves those two inside the clock (as measured before 2026-12-22)
    import dask.array, xarray, granimg.io, granimg.campaign, granimg.pipeline  # noqa: F401
    if cold != "1":
        import granimg.theory  # noqa: F401
        try:
            import distributed  # noqa: F401
        except ImportError:
            pass
    from granimg.io import open_frames
    from granimg.campaign import analyze_file
    t0 = time.perf_counter()
    if mode == "bare":
        frames = open_frames(video)
        total = 0
        for block in frames.data.to_delayed().ravel():
            total += int(block.compute(scheduler="synchronous").sum(dtype="uint64"))
        n = frames.sizes["t"]
    else:
        tab = analyze_file(video, experiment, out, figures=False)
        n = open_frames(video).sizes["t"]
    dt = time.perf_counter() - t0
    peak[0] = max(peak[0], me.memory_info().rss)
    print(json.dumps({"seconds": dt, "frames": n, "peak_rss": peak[0]}))
    """
)


def run(mode: str, video: Path, experiment: Path, out: Path, *, cold: bool = False) -> dict:
    proc = subprocess.run([sys.executable, "-c", _CHILD, mode, str(video), str(experiment), str(out),
                           "1" if cold else "0"], capture_output=True, text=True, check=False)
    if proc.returncode:
        sys.exit(f"{mode} run failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gb", type=float, default=4.0, help="size of the video [GB]")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--dir", type=Path, default=None, help="temporary folder (default: system)")
    ap.add_argument("--cold-imports", action="store_true",
                    help="import distributed and granimg.theory inside the clock, as the first "
                         "compute and read_experiment do (the measurement before 2026-12-22)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        tmp = Path(tmp)
        video, experiment, n, passages = make_video(tmp, args.gb)
        bare, full = [], []
        for i in range(args.repeat):
            bare.append(run("bare", video, experiment, tmp / f"out{i}", cold=args.cold_imports))
            full.append(run("analyze", video, experiment, tmp / f"out{i}", cold=args.cold_imports))
        fps_bare = statistics.median(r["frames"] / r["seconds"] for r in bare)
        fps_full = statistics.median(r["frames"] / r["seconds"] for r in full)
        rss_bare = max(r["peak_rss"] for r in bare) / 2**20
        rss_full = max(r["peak_rss"] for r in full) / 2**20
        print(f"frames: {n} (512x512 uint8), repeats: {args.repeat}")
        print(f"bare streaming (open_frames + sum): {fps_bare:8.0f} frames/s  peak RSS {rss_bare:6.0f} MiB")
        print(f"whole analysis (analyze_file):      {fps_full:8.0f} frames/s  peak RSS {rss_full:6.0f} MiB")
        print(f"ratio analysis/bare: {fps_full / fps_bare:.3f}  (target >= 0.2; peak RSS target < 1024 MiB)")
        _compare(tmp / "out0" / "avalanches.csv", passages)


def _compare(csv: Path, passages: list[dict]) -> None:
    """Rows found against the passages rendered, and the speeds' errors."""
    import numpy as np
    import pandas as pd

    tab = pd.read_csv(csv)
    print(f"avalanches: {len(tab)} rows for {len(passages)} rendered")
    for p in passages:
        near = tab[(tab.t_start - p["t_start"]).abs() < 0.1]
        if not len(near):
            print(f"  t = {p['t_start']:.2f} s: not found")
            continue
        r = near.iloc[0]
        e_f = 100 * (r.u_f / p["u_f"] - 1)
        e_p = 100 * (r.u_p / p["u_p"] - 1)
        print(f"  t = {p['t_start']:.2f} s: u_f {r.u_f:.4f} m/s ({e_f:+.2f} %), "
              f"u_p {r.u_p:.4f} m/s ({e_p:+.2f} %)" if np.isfinite(e_f) else
              f"  t = {p['t_start']:.2f} s: found, no speeds")

if __name__ == "__main__":
    main()
