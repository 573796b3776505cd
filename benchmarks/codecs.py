"""The stages on compressed video: sizes and speeds after a round trip through a codec.

Renders the independent renderer's speckle look (``tests/altgen.py``, seed 20261213, both
materials), writes it through each encoder below into a temporary folder, reads it back
with ``open_frames`` and measures it (``lateral.measure``, then ``spacetime.measure`` on
its tracks). Prints, per encode and material: the file size, the number of avalanches,
``attrs["noise_free"]`` and ``attrs["codec_floor"]``, whether a ``FootageWarning`` was
raised, and the errors of area, length, width, u_f and u_p against the renderer's truth.

Encoders: libx264 (PyAV) at crf 17 with tune=grain, 20, 23, 23 with preset ultrafast, 28;
MPEG-4 part 2 at q 4 and MJPEG at q 5 (PyAV); OpenCV's ``VideoWriter`` with mp4v and MJPG.
Not a test: it records the figures of docs/methods.md, section 2.

    python benchmarks/codecs.py [--only NAME ...]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import altgen

import granimg
from granimg import lateral, spacetime

SEED = 20261213
N_FRAMES = 260

#: name -> (writer, codec or fourcc, container suffix, pixel format, options)
ENCODES = {
    "x264 crf17 grain": ("av", "libx264", "mp4", "yuv420p", {"crf": "17", "tune": "grain"}),
    "x264 crf20": ("av", "libx264", "mp4", "yuv420p", {"crf": "20"}),
    "x264 crf23": ("av", "libx264", "mp4", "yuv420p", {"crf": "23"}),
    "x264 crf23 ultrafast": ("av", "libx264", "mp4", "yuv420p",
                             {"crf": "23", "preset": "ultrafast"}),
    "x264 crf28": ("av", "libx264", "mp4", "yuv420p", {"crf": "28"}),
    "mpeg4 q4": ("av", "mpeg4", "avi", "yuv420p", {"qscale": "4", "qmin": "4", "qmax": "4"}),
    "mjpeg q5": ("av", "mjpeg", "avi", "yuvj420p", {"q:v": "5", "qmin": "5", "qmax": "5"}),
    "opencv mp4v": ("cv2", "mp4v", "mp4", None, None),
    "opencv MJPG": ("cv2", "MJPG", "avi", None, None),
}


def write(a: np.ndarray, path: Path, how: tuple) -> None:
    """Write uint8 frames `a` (t, y, x) with one encoder of :data:`ENCODES`."""
    writer, codec, _, pix, opts = how
    if writer == "cv2":
        import cv2

        w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), 1000.0,
                            (a.shape[2], a.shape[1]), isColor=False)
        for f in a:
            w.write(f)
        w.release()
        return
    import av

    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=1000)
        s.width, s.height, s.pix_fmt = a.shape[2], a.shape[1], pix
        s.options = {**opts, "threads": "1"} if codec == "libx264" else opts
        for f in a:
            rgb = np.repeat(f[..., None], 3, axis=-1)
            for p in s.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None, help="encodes to run (names above)")
    args = ap.parse_args()
    names = args.only or list(ENCODES)
    print(f"{'encode':22s} {'kind':5s} {'MB':>5s} {'n':>2s} {'noise0':>6s} {'floor':>6s} "
          f"{'warn':>4s} {'area':>7s} {'length':>7s} {'width':>7s} {'u_f':>7s} {'u_p':>7s}"
          "   (errors in %)")
    t0 = time.perf_counter()
    for name in names:
        for kind in ("sand", "beads"):
            raw, cal, truth = altgen.render_alt(kind, seed=SEED, shape=(128, 512),
                                                n_frames=N_FRAMES, look="speckle")
            how = ENCODES[name]
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / f"clip.{how[2]}"
                write(np.asarray(raw.values, dtype=np.uint8), path, how)
                mb = path.stat().st_size / 1e6
                frames = cal.apply(granimg.open_frames(path, fps=1000.0)).compute()
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", granimg.FootageWarning)
                tracks = lateral.measure(frames)
            warned = any(issubclass(w.category, granimg.FootageWarning) for w in caught)
            speeds = spacetime.measure(frames, tracks=tracks)
            row = (f"{name:22s} {kind:5s} {mb:5.1f} {tracks.sizes['avalanche']:2d} "
                   f"{tracks.attrs['noise_free']:6.2f} {tracks.attrs['codec_floor']:6.2f} "
                   f"{'yes' if warned else 'no':>4s}")
            if tracks.sizes["avalanche"]:
                big = int(np.argmax(tracks["area_max"].values))
                for k in ("area_max", "length_max", "width_max"):
                    row += f" {100 * (float(tracks[k][big]) / truth[k] - 1):+7.2f}"
            if speeds.sizes["avalanche"]:
                for k in ("u_f", "u_p"):
                    row += f" {100 * (float(speeds[k][0]) / truth[k] - 1):+7.2f}"
            print(row, flush=True)
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
