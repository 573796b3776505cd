"""Benchmark of granimg.spacetime (issue 5). Prints medians of repeats and ratios.

1. A 2000 x 512 space-time plot -> u_f and u_p (front_speed + particle_speed) in < 0.3 s;
   with ``--against REV`` also the same plot through granimg/spacetime.py of git revision
   REV (default: dff72ff, before the speed-up), interleaved in the same run: the ratio.
2. Centreline extraction (kymograph, and the band's rows measure() uses) streamed from a
   TIFF file through granimg.io.open_frames, against the loader's raw streaming rate
   (summing the same dask frames chunk by chunk, in the same run): >= 0.5x.
3. A whole 512 x 512 video measured (spacetime.measure with a given centreline, and with
   the lateral stage's tracks): frames per second, and against REV.
4. With ``--video F --experiment E``: spacetime.measure(frames, tracks=lateral.measure(
   frames)) on that footage (tracks cached in ``--tracks`` so that the lateral stage is
   not timed), against REV: seconds, frames/s, per avalanche.

Run:  python benchmarks/spacetime.py [--frames 600]
          [--against dff72ff | --against none] [--video big.tif --experiment exp.toml]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import xarray as xr

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import granimg.spacetime as st
from benchmarks._common import module_at
from granimg.io import open_frames


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def paired_times(fns: dict, repeats: int) -> dict:
    """Median time of each function, the functions interleaved repeat by repeat (so that
    the machine's load, shared by several users, weighs on all of them alike)."""
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def load_revision(rev: str | None):
    """granimg/spacetime.py of git revision `rev` as a module (None when unavailable)."""
    if not rev or rev.lower() == "none":
        return None
    try:
        return module_at(rev, "granimg/spacetime.py")
    except (OSError, subprocess.CalledProcessError) as exc:
        print(f"(baseline {rev} unavailable: {exc})")
        return None


def analytic_plot(nt: int = 2000, nx: int = 512, u_f: float = 0.2, u_p: float = 0.28,
                  fps: float = 1000.0, mpp: float = 1e-3, seed: int = 0) -> xr.DataArray:
    """Static texture ahead of a front, texture moving at u_p behind it, noise."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)

    def texture(n):
        f = ndimage.gaussian_filter1d(rng.normal(size=n * 16), 32.0)
        f /= f.std()
        xs = np.arange(n * 16) / 16
        return lambda x: np.interp(x, xs, f)

    s, m = texture(nx + 10), texture(40 * nx)
    b, v = u_f / fps / mpp, u_p / fps / mpp
    t, x = np.arange(nt)[:, None], np.arange(nx)[None, :]
    xf = -10 + b * t
    body = (x < xf) & (x > xf - 150)
    k = np.where(body, 1.3 + 0.3 * m(x - v * t + 20 * nx), 1.0 + 0.3 * s(x))
    k = k + 0.05 * rng.normal(size=k.shape)
    return xr.DataArray(k.astype(np.float32), dims=("t", "x"),
                        coords={"t": np.arange(nt) / fps, "x": np.arange(nx) * mpp})


def errors(res, u_f, u_p, i=None) -> str:
    get = (lambda v: float(res[v])) if i is None else (lambda v: float(res[v][i]))
    return f"u_f err {get('u_f') / u_f - 1:+.4f}, u_p err {get('u_p') / u_p - 1:+.4f}"


def bench_plot(base, repeats: int) -> None:
    kymo = analytic_plot()
    for method in ("radon", "hough"):
        fns = {"new": lambda m=method: st.particle_speed(kymo, front=st.front_speed(kymo, method=m))}
        if base is not None:
            fns["base"] = lambda m=method: base.particle_speed(kymo, front=base.front_speed(kymo, method=m))
        for fn in fns.values():
            fn()                                             # warm (imports, caches)
        tm = paired_times(fns, repeats)
        f = st.front_speed(kymo, method=method)
        p = st.particle_speed(kymo, front=f)
        line = (f"[1] 2000x512 plot, {method}: u_f + u_p in {tm['new'] * 1e3:.0f} ms (median of "
                f"{repeats}; target < 300 ms); {errors(p.assign(u_f=f.u_f), 0.2, 0.28)}")
        if base is not None:
            fb = base.front_speed(kymo, method=method)
            pb = base.particle_speed(kymo, front=fb)
            line += (f"\n    baseline: {tm['base'] * 1e3:.0f} ms, {errors(pb.assign(u_f=fb.u_f), 0.2, 0.28)}"
                     f"; speed-up {tm['base'] / tm['new']:.2f}x")
        print(line)
    tf = median_time(lambda: st.front_speed(kymo), repeats)
    fr = st.front_speed(kymo)
    tp = median_time(lambda: st.particle_speed(kymo, front=fr), repeats)
    print(f"    of which front_speed {tf * 1e3:.0f} ms, particle_speed {tp * 1e3:.0f} ms")


def bench_video(base, n: int, repeats: int) -> None:
    import synthetic

    t0 = time.perf_counter()
    case = synthetic.make_case("sand", seed=0, n_frames=n, shape=(512, 512), laser=False)
    print(f"(rendered a {n} x 512 x 512 sand case in {time.perf_counter() - t0:.1f} s)")
    with tempfile.TemporaryDirectory() as tmp:
        path = synthetic.write_case(case, Path(tmp) / "case", format="tiff")
        tif = next(Path(path).rglob("*.tif*"))
        cal = case.calibration
        av = case.truth["avalanches"][0]

        def frames():
            return cal.apply(open_frames(tif))

        def raw_sum():
            f = open_frames(tif)
            total = 0.0
            for blk in f.data.to_delayed().ravel():  # chunk by chunk, like the extraction
                total += float(np.asarray(blk.compute(), dtype=np.float64).sum())
            return total

        raw_sum()
        t_raw = median_time(raw_sum, repeats)
        t_kymo = median_time(lambda: st.kymograph(frames(), y=av["centreline_y"]), repeats)
        band = st._default_band(frames(), av["width_max"])
        t_slab = median_time(lambda: st._kymographs(frames(), [av["centreline_y"]], band=band,
                                                    slabs=True), repeats)
        print(f"[2] streaming {n} frames 512x512 from TIFF: raw chunk-sum {n / t_raw:.0f} fr/s; "
              f"kymograph {n / t_kymo:.0f} fr/s ({t_raw / t_kymo:.2f}x raw); band rows as "
              f"measure() reads them {n / t_slab:.0f} fr/s ({t_raw / t_slab:.2f}x raw); target >= 0.5x")

        runs = {"new": st} if base is None else {"new": st, "base": base}
        tm = paired_times({k: (lambda m=m: m.measure(frames(), row=av["centreline_y"]))
                           for k, m in runs.items()}, 3)
        res = st.measure(frames(), row=av["centreline_y"])
        line = (f"[3] measure(frames, row=...) on {n} frames 512x512: {tm['new']:.2f} s = "
                f"{n / tm['new']:.0f} frames/s; {errors(res, av['u_f'], av['u_p'], 0)}")
        if base is not None:
            line += f"; baseline {tm['base']:.2f} s, speed-up {tm['base'] / tm['new']:.2f}x"
        print(line)
        try:
            from granimg import lateral

            t0 = time.perf_counter()
            tracks = lateral.measure(frames())
            t_lat = time.perf_counter() - t0
        except Exception as exc:  # the lateral stage is another engineer's; report, go on
            print(f"    (lateral stage unavailable: {exc})")
            return
        tm = paired_times({k: (lambda m=m: m.measure(frames(), tracks=tracks))
                           for k, m in runs.items()}, 3)
        line = (f"    measure(frames, tracks=lateral) {tm['new']:.2f} s = {n / tm['new']:.0f} "
                f"frames/s (+ lateral.measure itself {t_lat:.2f} s)")
        if base is not None:
            line += f"; baseline {tm['base']:.2f} s, speed-up {tm['base'] / tm['new']:.2f}x"
        print(line)
        print("    OpenPIV (not run here): ~12-30 ms per frame pair on this machine per the issue, "
              f"i.e. {1 / 0.030:.0f}-{1 / 0.012:.0f} pairs/s")


def bench_footage(base, video: str, experiment: str, tracks_path: str | None, repeats: int) -> None:
    import granimg

    exp = granimg.read_experiment(experiment)

    def frames():
        return exp.calibration.apply(open_frames(video))

    if tracks_path and Path(tracks_path).exists():
        tracks = xr.load_dataset(tracks_path)
    else:
        from granimg import lateral

        t0 = time.perf_counter()
        tracks = lateral.measure(frames())
        print(f"(lateral.measure: {time.perf_counter() - t0:.1f} s; not part of the figures below)")
        if tracks_path:
            tracks.to_netcdf(tracks_path)
            tracks = xr.load_dataset(tracks_path)
    runs = {"new": st} if base is None else {"new": st, "base": base}
    tm = paired_times({k: (lambda m=m: m.measure(frames(), tracks=tracks)) for k, m in runs.items()},
                      repeats)
    res = st.measure(frames(), tracks=tracks)
    n, n_av = frames().sizes["t"], res.sizes["avalanche"]
    found = int(np.isfinite(res["u_f"].values).sum())
    line = (f"[4] {Path(video).name}: measure(frames, tracks=...) {tm['new']:.2f} s = "
            f"{n / tm['new']:.0f} frames/s, {tm['new'] / max(n_av, 1):.2f} s per avalanche "
            f"({n_av} avalanches, {found} with a front; median of {repeats})")
    if base is not None:
        rb = base.measure(frames(), tracks=tracks)
        same = np.allclose(rb["u_f"].values, res["u_f"].values, rtol=5e-3, equal_nan=True)
        line += (f"\n    baseline {tm['base']:.2f} s = {n / tm['base']:.0f} frames/s; speed-up "
                 f"{tm['base'] / tm['new']:.2f}x; u_f new {np.round(res['u_f'].values, 5)} vs "
                 f"baseline {np.round(rb['u_f'].values, 5)} (within 0.5 %: {same}); u_p new "
                 f"{np.round(res['u_p'].values, 5)} vs {np.round(rb['u_p'].values, 5)}")
    print(line)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=600, help="frames of the 512 x 512 video")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--against", default="dff72ff",
                    help="git revision of the baseline granimg/spacetime.py ('none': no baseline)")
    ap.add_argument("--video", help="footage for [4] (open_frames)")
    ap.add_argument("--experiment", help="experiment.toml of --video")
    ap.add_argument("--tracks", help="netCDF cache of lateral.measure for --video")
    ap.add_argument("--only", choices=["plot", "video", "footage"], help="run one part")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f}")
    base = load_revision(args.against)
    if base is not None:
        print(f"baseline: granimg/spacetime.py of {args.against}, interleaved with the current one")
    if args.only in (None, "plot"):
        bench_plot(base, args.repeats)
    if args.only in (None, "video"):
        bench_video(base, args.frames, args.repeats)
    if args.video and args.only in (None, "footage"):
        bench_footage(base, args.video, args.experiment, args.tracks, min(args.repeats, 3))
    print(f"(load average at the end {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
