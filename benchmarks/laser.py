"""Benchmark: the laser stage (``granimg.laser.measure``) against the loader's raw rate.

Renders a synthetic sand case (``--frames`` frames of 512 x 1024, realistic noise: the
laser view and its bare-plane reference), writes it as uncompressed multipage TIFF
(memory-mapped by granimg.io), and one speckled case of the independent laser renderer
(``tests/altlaser.py``'s case ``--alt``, numpy-backed). Then, each in a fresh child
process and interleaved (one round of every job, ``--repeats`` rounds):

- baseline: the loader's raw streaming rate of the same laser frames -- every dask chunk
  computed and summed;
- ``laser.measure`` of the sand case (with its reference), by this tree's
  granimg/laser.py and, with ``--against REV``, by git revision REV's (the rest of
  granimg from this tree), on the same dask frames;
- the same on the altlaser case (``--inner`` calls per child, their median: one call
  is ~0.1 s).

Each figure is the median over the fresh children; each child reports its wall time,
its CPU time (all threads: on a shared machine the CPU per frame is steadier than the
wall-clock rate) and its peak RSS (VmHWM, the rendering's memory not counted). The
outputs of REV and of this tree are compared too ("identical": the SHA-1 of every
variable's values and of the attrs is the same). Beside the medians, the median over
the rounds of each round's ratio (the two trees run one after the other, at about the
same load) is printed.

Run::

    python benchmarks/laser.py [--frames 1000] [--repeats 3] [--against b9109b6]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# this folder holds a benchmarks/synthetic.py that would shadow the synthetic package
_HERE = Path(__file__).resolve().parent
ROOT = _HERE.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(ROOT / "tests"))

from benchmarks._common import module_at, peak_rss_mib, stream_sum


def _laser_module(rev: str):
    """granimg/laser.py of this tree ("") or of git revision `rev`, as a module."""
    if not rev:
        from granimg import laser

        return laser
    return module_at(rev, "granimg/laser.py")


def _digest(ds) -> str:
    """SHA-1 of every variable's values (and the attrs) of a Dataset."""
    import numpy as np

    h = hashlib.sha1()
    for name in sorted(ds.variables):
        h.update(name.encode())
        h.update(np.ascontiguousarray(ds[name].values).tobytes())
    h.update(repr(sorted((k, repr(v)) for k, v in ds.attrs.items())).encode())
    return h.hexdigest()


def _child(kind: str, folder: str, rev: str, inner: int) -> None:
    """Run one timed measurement and print a JSON line."""
    import warnings

    import granimg.io as gio
    from granimg.calibration import LaserSetup, read_experiment

    rss0 = peak_rss_mib()
    mod = _laser_module(rev) if kind != "sum" else None
    if kind == "alt":
        with open(Path(folder) / "alt.pkl", "rb") as fh:
            case = pickle.load(fh)
        frames, ref = case["frames"], case["reference"]
        setup = LaserSetup(phi_deg=case["phi_deg"])
    else:
        exp = read_experiment(Path(folder) / "experiment.toml")
        cal = exp.calibration
        raw = gio.open_frames(next(Path(folder).glob("laser.tif*")))
        frames = cal.apply(raw)
        ref = cal.apply(gio.open_frames(next(Path(folder).glob("reference.tif*"))))
        setup = LaserSetup(phi_deg=exp.laser.phi_deg)
        raw.data[:1].compute()  # dask's first-compute imports before the clock
    walls, cpus, digest = [], [], ""
    for _ in range(inner):
        t0, c0 = time.perf_counter(), time.process_time()
        if kind == "sum":
            stream_sum(raw.data)
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = mod.measure(frames, setup, reference=ref)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    if kind != "sum":
        digest = _digest(res)
    print(json.dumps({"s": statistics.median(walls), "cpu_s": statistics.median(cpus),
                      "n": int(frames.sizes["t"]), "ny": int(frames.sizes["y"]),
                      "nx": int(frames.sizes["x"]), "rss_mib": peak_rss_mib(),
                      "rss_imports_mib": rss0, "digest": digest,
                      "chunk": int(frames.data.chunks[0][0]) if hasattr(frames.data, "chunks")
                      else int(frames.sizes["t"])}))


def _run(kind: str, folder: Path, rev: str, inner: int) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", kind, str(folder), rev or "-",
                          str(inner)], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--against", default="b9109b6",
                    help="git revision of the baseline granimg/laser.py ('none': no baseline)")
    ap.add_argument("--alt", type=int, default=103, help="tests/altlaser.py case id")
    ap.add_argument("--inner", type=int, default=5, help="calls per child on the altlaser case")
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        kind, folder, rev, inner = args.child
        _child(kind, folder, "" if rev == "-" else rev, int(inner))
        return
    import altlaser

    import synthetic

    rev = "" if args.against.lower() == "none" else args.against
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        case = synthetic.make_case("sand", seed=5, shape=(512, 1024), n_frames=args.frames,
                                   noise="realistic")
        folder = synthetic.write_case(case, Path(tmp) / "case", format="tiff")
        del case
        frames, ref, _, p = altlaser.case(args.alt)
        with open(folder / "alt.pkl", "wb") as fh:
            pickle.dump({"frames": frames, "reference": ref,
                         "phi_deg": p["scene"]["phi_deg"]}, fh)
        look = p["look"]
        print(f"rendered and wrote {args.frames} frames of 512 x 1024 (sand, realistic) in "
              f"{time.perf_counter() - t0:.1f} s; altlaser case {args.alt}: "
              f"{frames.sizes['t']} x {frames.sizes['y']} x {frames.sizes['x']}, "
              f"{look['profile']} line of {look['width_px']:.1f} px, speckle "
              f"{look['speckle']:.2f}, {look['bits']} bits")
        jobs = {"raw streaming (sum per chunk)": ("sum", "", 1),
                "laser.measure (this tree)": ("sand", "", 1)}
        if rev:
            jobs[f"laser.measure ({rev})"] = ("sand", rev, 1)
        jobs["altlaser: laser.measure (this tree)"] = ("alt", "", args.inner)
        if rev:
            jobs[f"altlaser: laser.measure ({rev})"] = ("alt", rev, args.inner)
        runs: dict[str, list[dict]] = {k: [] for k in jobs}
        load = [os.getloadavg()[0]]
        for _ in range(args.repeats):  # interleaved: a round of every job at a time
            for label, (kind, r, inner) in jobs.items():
                runs[label].append(_run(kind, folder, r, inner))
            load.append(os.getloadavg()[0])
        print(f"\nmachine: {os.cpu_count()} cores, load average {min(load):.1f}-{max(load):.1f}; "
              f"median of {args.repeats} fresh runs; dask chunk = "
              f"{runs['raw streaming (sum per chunk)'][0]['chunk']} frames")
        print(f"{'':38s} {'frames/s':>9s} {'x raw':>6s} {'wall s':>7s} {'CPU s':>7s} "
              f"{'CPU ms/frame':>12s} {'peak RSS':>9s}")
        med = {}
        for label, rs in runs.items():
            wall = statistics.median(r["s"] for r in rs)
            cpu = statistics.median(r["cpu_s"] for r in rs)
            n = rs[0]["n"]
            med[label] = (wall, cpu)
            raw = "" if label.startswith("altlaser") else \
                f"{(n / wall) / (n / statistics.median(r['s'] for r in runs['raw streaming (sum per chunk)'])):6.3f}"
            print(f"{label:38s} {n / wall:9.0f} {raw:>6s} {wall:7.3f} {cpu:7.3f} "
                  f"{1e3 * cpu / n:12.2f} {max(r['rss_mib'] for r in rs):7.0f} MiB")
        if rev:
            for pre in ("", "altlaser: "):
                a, b = med[f"{pre}laser.measure (this tree)"], med[f"{pre}laser.measure ({rev})"]
                da = {r["digest"] for r in runs[f"{pre}laser.measure (this tree)"]}
                db = {r["digest"] for r in runs[f"{pre}laser.measure ({rev})"]}
                # each round's pair (run one after the other, at about the same load)
                ra, rb = runs[f"{pre}laser.measure (this tree)"], runs[f"{pre}laser.measure ({rev})"]
                pw = statistics.median(y["s"] / x["s"] for x, y in zip(ra, rb))
                pc = statistics.median(y["cpu_s"] / x["cpu_s"] for x, y in zip(ra, rb))
                print(f"{pre or 'sand: '}this tree against {rev}: {b[0] / a[0]:.2f}x faster "
                      f"(wall), {b[1] / a[1]:.2f}x (CPU); median of the rounds' pair ratios "
                      f"{pw:.2f}x (wall), {pc:.2f}x (CPU); outputs "
                      f"{'identical' if da == db and len(da) == 1 else 'DIFFERENT'}")


if __name__ == "__main__":
    main()
