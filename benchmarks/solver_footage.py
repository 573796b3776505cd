"""The stages on the project generator's solver-driven footage, over seeds.

``synthetic.make_case(..., kinematics="solver")`` renders an avalanche whose height and
surface speed come from the embedded Saint-Venant solver (granimg.solver) instead of the
prescribed kinematics of the presets: the front is no longer a rigid shape, the surface
speed varies behind it (sand u_p/u_f ~ 0.46, beads ~ 0.19 in the generator's truth), and
the bump's front face can be a bright, low-texture band. This prints per clip the number
of avalanches found and the relative errors [%] of u_f, u_p, area_max, length_max and
width_max against the generator's truth, then the median and worst |error| per quantity.

Read the truths with their definitions (``case.truth["definitions"]``): u_f is the slope
of the solver's front position; u_p is the surface speed averaged over the 15-20 mm just
behind that front, where the speed still rises (the streak stage measures the body's
streaks further back, so u_p reads +15 % (sand) and +110 % (beads) by definition more
than by error); sizes are the solver's h-footprint (h - h_s >= 10 % of the bump), much of
which barely moves on beads.

Not a test: the u_f tolerances of the issue are asserted by tests/test_spacetime.py on two
of these clips; this prints the figures for the notes.

    python benchmarks/solver_footage.py [--seeds 100 101 102] [--noise clean realistic heavy]
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import synthetic
from granimg import lateral, spacetime

QUANTITIES = ("u_f", "u_p", "area_max", "length_max", "width_max")


def one_clip(kind: str, noise: str, seed: int) -> dict:
    case = synthetic.make_case(kind, seed=seed, noise=noise, laser=False, kinematics="solver")
    frames = case.calibration.apply(case.frames).compute()
    tracks = lateral.measure(frames)
    speeds = spacetime.measure(frames, tracks=tracks)
    row = {"kind": kind, "noise": noise, "seed": seed, "n": speeds.sizes["avalanche"]}
    for q in QUANTITIES:
        src = speeds if q.startswith("u_") else tracks
        ok = src.sizes["avalanche"] > 0
        row[q] = 100.0 * (float(src[q].isel(avalanche=0)) / case.truth[q] - 1.0) if ok else float("nan")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102])
    ap.add_argument("--noise", nargs="+", default=["clean", "realistic", "heavy"])
    args = ap.parse_args()
    rows = []
    print(f"{'kind':6s}{'noise':10s}{'seed':>5s}{'n':>3s}" + "".join(f"{q:>12s}" for q in QUANTITIES)
          + "   (errors in %)")
    for kind in ("sand", "beads"):
        for noise in args.noise:
            for seed in args.seeds:
                r = one_clip(kind, noise, seed)
                rows.append(r)
                print(f"{kind:6s}{noise:10s}{seed:5d}{r['n']:3d}"
                      + "".join(f"{r[q]:+12.2f}" for q in QUANTITIES), flush=True)
    print("-" * 86)
    for q in QUANTITIES:
        for kind in ("sand", "beads"):
            e = [abs(r[q]) for r in rows if r["kind"] == kind and r[q] == r[q]]
            if e:
                print(f"{q:11s} {kind:5s} |error| median {statistics.median(e):6.2f} %, "
                      f"worst {max(e):6.2f} % over {len(e)} clips")


if __name__ == "__main__":
    main()
