"""Benchmark: lateral measurement and laser-line extraction against the loader's raw rate.

Renders a synthetic sand case at 512 x 512 (top view, laser and reference), writes it as
uncompressed multipage TIFF (memory-mapped by granimg.io), then, in the same run and on
the same dask frames:

- baseline: the loader's raw streaming rate -- every chunk computed and summed;
- ``granimg.lateral.measure`` on the calibrated frames (default options, bin_px=1 and 4);
- ``granimg.laser.line_centres`` on the calibrated laser frames;
- "warm": the raw rate and lateral at defaults again, after one frame has been computed
  before the clock starts. A fresh process's first dask compute imports
  dask.distributed (~0.1 s, here about as long as streaming 400 cached frames), which
  the cold figures include; the warm ones are the steady streaming rates.

Each figure is the median of ``--repeats`` runs; each measurement runs in a fresh child
process, which reports its own peak RSS (so the rendering's memory does not count) and
its CPU time (all threads: on a shared machine the CPU per frame is steadier than the
wall-clock rate, which depends on what else runs).

Run::

    python benchmarks/lateral.py [--frames 1000] [--repeats 3] \
        [--lag-factors 4]

With ``--lag-factors`` the defaults' rows (cold and warm) are also run with
``lateral.measure(..., lag_factors=...)`` (the long lag), in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_RSS0 = 0.0

# this folder holds a benchmarks/synthetic.py that would shadow the synthetic package
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

from benchmarks._common import peak_rss_mib, stream_sum


def _child(kind: str, folder: str, extra: str) -> None:
    """Run one timed measurement and print a JSON line (seconds, frames, peak RSS)."""
    import numpy as np

    import granimg.io as gio
    from granimg import laser, lateral
    from granimg.calibration import read_experiment

    global _RSS0
    _RSS0 = peak_rss_mib()  # after the imports
    exp = read_experiment(Path(folder) / "experiment.toml")
    cal = exp.calibration
    name = "laser" if kind == "laser" else "frames"
    raw = gio.open_frames(next(Path(folder).glob(f"{name}.tif*")))
    frames = cal.apply(raw)
    if kind.endswith("-warm"):  # dask's first-compute imports before the clock
        kind = kind.removesuffix("-warm")
        raw.data[:1].compute()
    t0, c0 = time.perf_counter(), time.process_time()
    if kind == "sum":
        total = stream_sum(raw.data)
    elif kind == "lateral":
        opts = json.loads(extra) if extra else {}
        res = lateral.measure(frames, **opts)
        total = res.sizes["avalanche"]
    else:
        res = laser.line_centres(frames)
        total = int(np.isfinite(res.values).sum())
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    rss = peak_rss_mib()
    rss_before = _RSS0
    print(json.dumps({"s": dt, "cpu_s": cpu, "n": int(raw.sizes["t"]), "rss_mib": rss,
                      "workers": lateral._WORKERS,
                      "rss_imports_mib": rss_before, "out": total,
                      "chunk": int(raw.data.chunks[0][0])}))


def _run(kind: str, folder: Path, extra: str = "") -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", kind, str(folder), extra],
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--lag-factors", type=int, nargs="*", default=None,
                    help="also time lateral.measure with these lag_factors (e.g. 4)")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(*args.child)
        return
    import synthetic

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        case = synthetic.make_case("sand", seed=7, shape=(512, 512), n_frames=args.frames,
                                   noise="realistic")
        folder = synthetic.write_case(case, Path(tmp) / "case", format="tiff")
        print(f"rendered and wrote {args.frames} frames of 512x512 in "
              f"{time.perf_counter() - t0:.1f} s ({folder})")
        del case
        jobs = {
            "raw streaming (sum per chunk)": ("sum", ""),
            "lateral.measure (defaults)": ("lateral", ""),
            "lateral.measure (bin_px=1)": ("lateral", json.dumps({"bin_px": 1})),
            "lateral.measure (bin_px=4)": ("lateral", json.dumps({"bin_px": 4})),
            "laser.line_centres": ("laser", ""),
            "raw streaming, warm": ("sum-warm", ""),
            "lateral.measure (defaults), warm": ("lateral-warm", ""),
        }
        if args.lag_factors:
            lf = json.dumps({"lag_factors": args.lag_factors})
            name = f"lag_factors={tuple(args.lag_factors)}"
            jobs[f"lateral.measure ({name})"] = ("lateral", lf)
            jobs[f"lateral.measure ({name}), warm"] = ("lateral-warm", lf)
        results = {}
        for label, (kind, extra) in jobs.items():
            runs = [_run(kind, folder, extra) for _ in range(args.repeats)]
            fps = statistics.median(r["n"] / r["s"] for r in runs)
            rss = max(r["rss_mib"] for r in runs)
            cpu = statistics.median(1e6 * r["cpu_s"] / r["n"] for r in runs)
            results[label] = (fps, rss, runs[0], cpu)
            print(f"  {label}: {[round(r['n'] / r['s']) for r in runs]} frames/s, imports "
                  f"{runs[0]['rss_imports_mib']:.0f} MiB of RSS", flush=True)
        base = results["raw streaming (sum per chunk)"][0]
        warm = results["raw streaming, warm"][0]
        first = results["raw streaming (sum per chunk)"][2]
        print(f"\nmachine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; "
              f"median of {args.repeats} runs; dask chunk = {first['chunk']} frames; "
              f"lateral on {first['workers']} worker thread(s)")
        print(f"{'':34s} {'frames/s':>10s} {'x raw':>7s} {'CPU us/frame':>13s} {'peak RSS':>10s}"
              f"  (video: {args.frames * 512 * 512 / 2**20:.0f} MiB)")
        for label, (fps, rss, first, cpu) in results.items():
            ref = warm if label.endswith("warm") else base
            print(f"{label:34s} {fps:10.0f} {fps / ref:7.2f} {cpu:13.0f} {rss:8.0f} MiB"
                  + (f"   ({first['out']} avalanches)" if label.startswith("lateral") else ""))
        target = results["lateral.measure (defaults)"][0] / base
        print(f"\ntarget: lateral >= 0.3 x raw -> {'met' if target >= 0.3 else 'NOT met'} "
              f"({target:.2f}; warm, steady streaming: "
              f"{results['lateral.measure (defaults), warm'][0] / warm:.2f}; the warm rows are "
              "against the warm raw rate)")
        if args.lag_factors:
            cold = results[f"lateral.measure ({name})"][0] / base
            hot = results[f"lateral.measure ({name}), warm"][0] / warm
            print(f"with {name}: lateral >= 0.3 x raw -> {'met' if cold >= 0.3 else 'NOT met'} "
                  f"({cold:.2f}; warm {hot:.2f})")


if __name__ == "__main__":
    main()
