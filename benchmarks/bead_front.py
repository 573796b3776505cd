"""Scatter of the front speed over seeds of a preset's clip (the bead preset by default).

The bead preset's default clip (400 frames at 1000 fps, 0.61 mm/px) is the hard case for
u_f: the front moves 0.114 px/frame and crosses ~46 px, and its edge wanders with the
grains that start moving one by one ahead of it. Four seeds (``tests/test_spacetime.py``)
cannot tell one scatter from another; this prints, for seeds ``--first`` ..
``--first + --seeds - 1``, the relative error of ``spacetime.measure(frames,
tracks=lateral.measure(frames))``'s u_f against the truth, then the mean, sd, rms and
median absolute error over them. ``--noise heavy`` (the camera preset of
``synthetic.make_case``) for the heavy-noise clip, e.g. ``--noise heavy --first 100
--seeds 3``. ``--frames N`` renders N frames instead of the preset's 400 (the front then
crosses ~0.114 N px): how the scatter falls with the distance the front is seen to travel.
``--preset sand`` does the same for the sand preset (300 frames, front 0.37 px/frame: ~110 px).

Not a test: it records the figure the tests' tolerances rest on.

    python benchmarks/bead_front.py [--seeds 32] [--first 0] [--noise clean] [--frames 400] [--preset beads]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import synthetic
from granimg import lateral, spacetime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=32)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--noise", default="clean", choices=["clean", "realistic", "heavy"])
    ap.add_argument("--preset", default="beads", choices=["beads", "sand"])
    ap.add_argument("--frames", type=int, default=None, help="frames rendered (default: the preset's)")
    args = ap.parse_args()
    errs = []
    t0 = time.perf_counter()
    for seed in range(args.first, args.first + args.seeds):
        case = synthetic.make_case(args.preset, seed=seed, noise=args.noise, laser=False,
                                   n_frames=args.frames)
        frames = case.calibration.apply(case.frames).compute()
        res = spacetime.measure(frames, tracks=lateral.measure(frames))
        e = 100.0 * (float(res.u_f[0]) / case.truth["u_f"] - 1.0)
        errs.append(e)
        print(f"seed {seed:3d}: u_f error {e:+6.2f} %", flush=True)
    rms = statistics.fmean(e * e for e in errs) ** 0.5
    print(f"{len(errs)} seeds in {time.perf_counter() - t0:.0f} s: mean {statistics.fmean(errs):+.2f} %, "
          f"sd {statistics.stdev(errs):.2f} %, rms {rms:.2f} %, "
          f"median |error| {statistics.median(abs(e) for e in errs):.2f} %")


if __name__ == "__main__":
    main()
