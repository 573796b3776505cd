"""Accuracy sweep: the whole analysis against synthetic truth over many recording set-ups.

    python benchmarks/accuracy.py [--quick] [--seeds 1]

Renders synthetic cases (``synthetic.make_case``) of both materials across what differs
between labs -- camera noise, flicker and shake, frame rate, the image axis pointing
down-slope, the file format, bit depth -- writes each as footage with its experiment.toml,
runs ``granimg.campaign.analyze_file`` on the files (as ``granimg analyze`` does) and
prints, per case, the relative errors [%] of u_f, u_p, h_s, h_m against the truth, of
area/length/width at their maxima against the moving region's truth (where grains move at
all) and, as ``*_fp``, against the footprint's (where the surface stands >= 10 % of the
avalanche's height above the static layer), whether the
observed regime is right, and the analysis time. Ends with the median and worst absolute
error of each quantity over the cases.

Not a test: the tolerances of the issues are asserted by tests/; this prints the figures
for the notes, on one machine, in one run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

import synthetic
from granimg.campaign import analyze_file
from granimg.demo import case_files

#: (label, preset, make_case options, write_case format)
CASES = [
    ("clean", "sand", {"noise": "clean"}, "tiff"),
    ("realistic", "sand", {"noise": "realistic"}, "tiff"),
    ("heavy+flicker+jitter", "sand", {"noise": "heavy", "flicker": True, "jitter": True}, "tiff"),
    ("500 fps", "sand", {"noise": "realistic", "fps": 500.0}, "tiff"),
    ("2000 fps", "sand", {"noise": "realistic", "fps": 2000.0, "n_frames": 800}, "tiff"),
    ("downslope -y", "sand", {"noise": "realistic", "downslope": "-y"}, "tiff"),
    ("12-bit cine", "sand", {"noise": "realistic", "bit_depth": 12}, "cine"),
    ("avi", "sand", {"noise": "realistic"}, "avi"),
    ("clean", "beads", {"noise": "clean"}, "tiff"),
    ("realistic", "beads", {"noise": "realistic"}, "tiff"),
    ("heavy+flicker+jitter", "beads", {"noise": "heavy", "flicker": True, "jitter": True}, "tiff"),
    ("downslope +y", "beads", {"noise": "realistic", "downslope": "+y"}, "tiff"),
    ("png sequence", "beads", {"noise": "realistic"}, "png-seq"),
]
QUICK = {0, 2, 8, 10}

SPEEDS = ("u_f", "u_p", "h_s", "h_m")
SIZES = (("area_max", "area_moving_max"), ("length_max", "length_moving_max"),
         ("width_max", "width_moving_max"))


def run_case(label: str, preset: str, options: dict, fmt: str, seed: int, folder: Path) -> dict:
    case = synthetic.make_case(preset, seed=seed, **options)
    files = case_files(synthetic.write_case(case, folder / "footage", format=fmt))
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. the AVI's playback-rate warning
        tab = analyze_file(files["frames"], files["experiment"], folder / "results",
                           laser=files.get("laser"), reference=files.get("reference"),
                           figures=False)
    wall = time.perf_counter() - t0
    truth = case.truth
    row = {"case": f"{preset} {label}", "rows": len(tab), "seconds": wall,
           "frames": case.frames.sizes["t"]}
    if not len(tab):
        return row
    r = tab.iloc[0]
    for name in SPEEDS:
        row[name] = 100 * (float(r[name]) / truth[name] - 1)
    for name, key in SIZES:
        row[name.removesuffix("_max")] = 100 * (float(r[name]) / truth[key] - 1)
        row[name.removesuffix("_max") + "_fp"] = 100 * (float(r[name]) / truth[name] - 1)
    expect = "shock" if truth["u_p_over_u_f"] > 1 else "continuous"
    row["regime"] = "ok" if r["regime_observed"] == expect else str(r["regime_observed"])
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="four cases only")
    ap.add_argument("--seeds", type=int, default=1, help="seeds per case")
    args = ap.parse_args()
    cases = [c for i, c in enumerate(CASES) if not args.quick or i in QUICK]
    cols = ("u_f", "u_p", "h_s", "h_m", "area", "length", "width", "area_fp", "length_fp",
            "width_fp")
    print(f"{'case':34s} rows " + " ".join(f"{c:>9s}" for c in cols) + "  regime   s  (errors in %)")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (label, preset, options, fmt) in enumerate(cases):
            for seed in range(args.seeds):
                row = run_case(label, preset, options, fmt, 100 + seed, Path(tmp) / f"{k}-{seed}")
                rows.append(row)
                vals = " ".join(f"{row[c]:+9.2f}" if c in row and np.isfinite(row[c]) else f"{'-':>9s}"
                                for c in cols)
                print(f"{row['case']:34s} {row['rows']:4d} {vals}  {row.get('regime', '-'):8s} "
                      f"{row['seconds']:4.0f}", flush=True)
    print("-" * 140)
    for c in cols:
        v = [abs(r[c]) for r in rows if c in r and np.isfinite(r[c])]
        if v:
            print(f"{c:9s} |error| median {statistics.median(v):5.2f} %, worst {max(v):5.2f} % "
                  f"over {len(v)} cases")
    wrong = [r["case"] for r in rows if r.get("regime", "ok") != "ok"]
    print(f"regime observed right in {len(rows) - len(wrong)} of {len(rows)}"
          + (f" (wrong: {', '.join(wrong)})" if wrong else ""))


if __name__ == "__main__":
    main()
