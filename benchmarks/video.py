"""Video-loader benchmark: open time and streaming rate against bare PyAV decoding.

    python benchmarks/video.py [--frames 2000] [--repeats 3]

Writes 512x512 8-bit videos of ``--frames`` frames into a temporary folder (raw grey AVI,
MJPEG AVI: the intra-only formats high-speed camera software exports; H.264 MP4: an
inter-frame codec), then for each, in the same run:

* bare: PyAV decoding every frame of the file in order to grey numpy arrays (what indexing
  a video by decoding it costs, and the fastest possible sequential read);
* granimg: ``open_frames`` time (the index), then every dask chunk computed in order
  (synchronous scheduler) and summed.

Prints medians over repeats [s], frames/s and the ratios open/bare-decode (< 0.05 for the
intra-only streams, indexed from their packets) and streaming/bare (target >= 0.5x).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import av
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granimg.io import open_frames

NY = NX = 512
CASES = {"raw-avi": ("rawvideo", "avi", "gray"), "mjpeg-avi": ("mjpeg", "avi", "yuvj420p"),
         "h264-mp4": ("libx264", "mp4", "yuv420p")}


def write(path: Path, n: int, codec: str, pix: str) -> Path:
    rng = np.random.default_rng(0)
    base = (rng.random((NY, NX + n)) * 255).astype(np.uint8)  # texture drifting 1 px/frame
    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=1000)
        s.width, s.height, s.pix_fmt = NX, NY, pix
        for k in range(n):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(base[:, k:k + NX]), format="gray")
            for pk in s.encode(frame.reformat(format=pix)):
                c.mux(pk)
        for pk in s.encode():
            c.mux(pk)
    return path


def bare(path: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    total = n = 0
    with av.open(str(path)) as c:
        for frame in c.decode(video=0):
            total += int(frame.to_ndarray(format="gray").sum(dtype=np.uint64))
            n += 1
    return time.perf_counter() - t0, n


def granimg(path: Path) -> tuple[float, float, int]:
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        frames = open_frames(path, fps=1000.0)
    t_open = time.perf_counter() - t0
    t0 = time.perf_counter()
    total = 0
    for block in frames.data.to_delayed().ravel():
        total += int(block.compute(scheduler="synchronous").sum(dtype=np.uint64))
    return t_open, time.perf_counter() - t0, frames.sizes["t"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, Python {platform.python_version()}, PyAV {av.__version__}; "
          f"{args.frames} frames {NY}x{NX} uint8, medians of {args.repeats}")
    print(f"{'case':10s} | {'bare decode s':>13s} {'fps':>6s} | {'open s':>7s} {'stream s':>8s} {'fps':>6s} "
          f"| open/decode stream/bare")
    with tempfile.TemporaryDirectory() as tmp:
        for name, (codec, ext, pix) in CASES.items():
            path = write(Path(tmp) / f"{name}.{ext}", args.frames, codec, pix)
            b, g = [], []
            for _ in range(args.repeats):
                b.append(bare(path))
                g.append(granimg(path))
            tb = statistics.median(r[0] for r in b)
            to = statistics.median(r[0] for r in g)
            ts = statistics.median(r[1] for r in g)
            n = g[0][2]
            print(f"{name:10s} | {tb:13.3f} {n / tb:6.0f} | {to:7.3f} {ts:8.3f} {n / ts:6.0f} "
                  f"| {to / tb:11.3f} {tb / ts:11.2f}")


if __name__ == "__main__":
    main()
