"""Rendering speed of the synthetic generator at 512 x 512.

Prints, as medians of repeats measured in the same run:
- baseline: plain numpy noise frames (``Generator.standard_normal`` -> uint8), the cheapest
  possible "video generator";
- the top-view render loop (grains moving, bed, brightness), clean and realistic camera;
- the top view with its laser view;
- a whole ``make_case`` (set-up, spin-up, truth), frames per second of wall time;
and the ratios of each to the baseline. The target is >= 200 frames/s for the render loop.

Run: ``python benchmarks/render.py [--repeats 5]``
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

# this script is called synthetic.py: keep its own folder off the path so that
# ``import synthetic`` finds the package (the checkout root), not this file
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

from synthetic import make_case
from synthetic.camera import Sensor, camera_model
from synthetic.case import _avalanches
from synthetic.laser import LaserView
from synthetic.presets import get_preset
from synthetic.render import MARGIN, TopView

SHAPE = (512, 512)


def _baseline(n: int) -> float:
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    for _ in range(n):
        f = rng.standard_normal(SHAPE, dtype=np.float32) * 10 + 128
        np.clip(f, 0, 255, out=f).astype(np.uint8)
    return n / (time.perf_counter() - t)


def _render(n: int, *, noise: str, laser: bool) -> float:
    p = get_preset("sand")
    mpp = p.fov[1] / SHAPE[1]
    avs = _avalanches(
        p, n=1, widening=False, across=SHAPE[0] * mpp, down=SHAPE[1] * mpp, duration=n / p.fps
    )
    rng = np.random.default_rng(1)
    top = TopView(
        avs,
        shape=SHAPE,
        m_per_px=mpp,
        fps=p.fps,
        exposure_s=1 / p.fps,
        h_s=p.h_s,
        rng=rng,
        spin_up=0.05,
    )
    sensor = Sensor(camera_model(noise), SHAPE, np.random.default_rng(2))
    lview = (
        LaserView(
            avs,
            shape=SHAPE,
            m_per_px=mpp,
            h_s=p.h_s,
            x_plane=float(avs[0].front(0.01)),
            phi_deg=p.phi_deg,
            rng=np.random.default_rng(3),
        )
        if laser
        else None
    )
    t = time.perf_counter()
    for k, canvas in top.step_frames(n, margin=True):
        scene = canvas[MARGIN:-MARGIN, MARGIN:-MARGIN]
        sensor.expose(scene)
        if lview is not None:
            img, _, _ = lview.frame(k / p.fps, scene)
            sensor.expose(img)
    return n / (time.perf_counter() - t)


def _make_case(n: int) -> float:
    t = time.perf_counter()
    make_case("sand", n_frames=n, shape=SHAPE, noise="realistic", laser=False)
    return n / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args()
    n, r = args.frames, args.repeats
    rows = {
        "baseline: numpy noise frames": [_baseline(n) for _ in range(r)],
        "top view, clean camera": [_render(n, noise="clean", laser=False) for _ in range(r)],
        "top view, realistic camera": [
            _render(n, noise="realistic", laser=False) for _ in range(r)
        ],
        "top view + laser view, realistic": [
            _render(n, noise="realistic", laser=True) for _ in range(r)
        ],
        "make_case end to end (sand, realistic, no laser)": [
            _make_case(n) for _ in range(max(1, r // 2))
        ],
    }
    base = statistics.median(rows["baseline: numpy noise frames"])
    print(f"synthetic render benchmark, {SHAPE[0]}x{SHAPE[1]} px, {n} frames, {r} repeats")
    print(
        f"machine: {platform.machine()} {platform.processor() or ''} "
        f"python {platform.python_version()}"
    )
    print(f"{'case':52s} {'median fps':>11s} {'min':>8s} {'max':>8s} {'/ baseline':>11s}")
    for name, v in rows.items():
        m = statistics.median(v)
        print(f"{name:52s} {m:11.1f} {min(v):8.1f} {max(v):8.1f} {m / base:11.3f}")


if __name__ == "__main__":
    main()
