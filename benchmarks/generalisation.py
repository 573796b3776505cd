"""The stages on the independent renderer (tests/altgen.py) over many seeds.

``tests/test_generalisation.py`` scores one seed of each look; a stage can pass there and
fail on the next seed. This renders, for every seed given, every look but "shaken" (the
stages alone, no steadying) and both materials, runs ``lateral.measure`` and
``spacetime.measure(frames, tracks=...)``, and prints per case the number of avalanches
found and the relative errors [%] of u_f, u_p, area_max, length_max and width_max
against the renderer's exact truth; then, per quantity, the median and worst absolute
error over the cases (and over the cases without JPEG compression, the known miss of
the sizes).

Not a test: the tolerances are asserted by tests/; this prints the figures for the notes.

    python benchmarks/generalisation.py [--seeds 1 2 3 4 5 6 7 20261213] [--frames 260]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import altgen

from granimg import lateral, spacetime

QUANTITIES = (("u_f", "u_f"), ("u_p", "u_p"), ("area_max", "area"), ("length_max", "length"),
              ("width_max", "width"))


def one_case(kind: str, look: str, seed: int, n_frames: int) -> dict:
    shape = (512, 128) if altgen.LOOKS[look].downslope[1] == "y" else (128, 512)
    raw, cal, truth = altgen.render_alt(kind, seed=seed, shape=shape, n_frames=n_frames,
                                        look=look)
    frames = cal.apply(raw).compute()
    t0 = time.perf_counter()
    tracks = lateral.measure(frames)
    speeds = spacetime.measure(frames, tracks=tracks)
    row = {"seed": seed, "look": look, "kind": kind, "n": tracks.sizes["avalanche"],
           "seconds": time.perf_counter() - t0}
    for name, _ in QUANTITIES:
        src = speeds if name.startswith("u_") else tracks
        ok = src.sizes["avalanche"] > 0
        row[name] = 100.0 * (float(src[name].isel(avalanche=0)) / truth[name] - 1.0) if ok else float("nan")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6, 7, 20261213])
    ap.add_argument("--frames", type=int, default=260)
    args = ap.parse_args()
    looks = [k for k in altgen.LOOKS if k != "shaken"]
    rows = []
    print(f"{'seed':>9s} {'look':12s} {'kind':6s}  n " + " ".join(f"{lab:>7s}" for _, lab in QUANTITIES)
          + "   (errors in %)")
    for seed in args.seeds:
        for look in looks:
            for kind in ("sand", "beads"):
                r = one_case(kind, look, seed, args.frames)
                rows.append(r)
                print(f"{seed:>9d} {look:12s} {kind:6s} {r['n']:2d} "
                      + " ".join(f"{r[name]:+7.2f}" for name, _ in QUANTITIES), flush=True)
    print("-" * 80)
    for name, lab in QUANTITIES:
        for label, sel in (("all", rows), ("no JPEG", [r for r in rows if r["look"] != "jpeg"])):
            err = [abs(r[name]) for r in sel if r[name] == r[name]]
            missing = len(sel) - len(err)
            if err:
                print(f"{lab:7s} |error| over {label:8s} ({len(err):3d} cases): median "
                      f"{statistics.median(err):5.2f} %, worst {max(err):6.2f} %"
                      + (f"; {missing} without a value" if missing else ""))
    wrong = [r for r in rows if r["n"] != 1]
    print(f"cases with other than one avalanche: {len(wrong)} of {len(rows)}")


if __name__ == "__main__":
    main()
