"""Long synthetic videos: avalanches passing one after another down the same lane.

A campaign video often holds several avalanches triggered in turn, each running over the
layer the previous one left. :func:`write_passages` renders such a video frame by frame
straight into a multipage TIFF (never the whole video in memory), so that videos of
several GB can be made for benchmarks and end-to-end tests; every passage is a
:class:`synthetic.scene.Avalanche` of the preset (prescribed kinematics, the preset's
u_f, u_p and h_m exactly), entering the view from up-slope ``period_s`` after the previous.

>>> info = write_passages("sand", "out/long.tif", n_frames=3200, period_s=1.6)  # doctest: +SKIP
>>> [round(p["t_start"], 3) for p in info["passages"]]                          # doctest: +SKIP
[0.08, 1.68]
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from synthetic.camera import Sensor, camera_model, flicker_series
from synthetic.case import _toml, preset_avalanche
from synthetic.presets import Preset, SyntheticError, get_preset
from synthetic.render import MARGIN, TopView
from synthetic.scene import Avalanche

__all__ = ["write_passages"]


def _passages(p: Preset, *, n: int, period: float, across: float, down: float,
              lead: float) -> list[Avalanche]:
    """`n` avalanches on the lane's centre; avalanche i's front enters at ``lead + i period``."""
    return [preset_avalanche(p, id=i, x_f0=-p.u_f * (lead + i * period), y_c=0.5 * across,
                             lane=across, down=down) for i in range(n)]


def write_passages(
    preset: str | Preset,
    path: str | os.PathLike,
    *,
    n_frames: int,
    period_s: float,
    shape: tuple[int, int] = (512, 512),
    m_per_px: float | None = None,
    fps: float | None = None,
    noise: str = "clean",
    flicker: bool = False,
    seed: int = 0,
) -> dict[str, Any]:
    """Render avalanches passing one after another into a multipage TIFF, streaming.

    Parameters
    ----------
    preset : {"sand", "beads"} or Preset
        Material scenario.
    path : path-like
        Output ``.tif`` (BigTIFF, uncompressed, one page per frame, 8-bit); written to a
        temporary name and renamed when complete.
    n_frames : int
        Frames of the video [frames].
    period_s : float
        Time between two fronts entering the view [s]; must exceed the time one
        avalanche needs to cross the view, so that they never overlap.
    shape : (ny, nx), default: (512, 512)
        Frame size [px]; ``x`` (columns) points down-slope.
    m_per_px : float, optional
        Pixel size [m]; default: the preset's field of view over ``nx``.
    fps : float, optional
        Frame rate [s-1]; default: the preset's.
    noise : {"clean", "realistic", "heavy"}
        Camera noise (:func:`synthetic.camera.camera_model`).
    flicker : bool
        Global illumination flicker.
    seed : int
        Seed of the scene and the sensor noise.

    Returns
    -------
    dict
        ``experiment`` (the experiment.toml tables) and ``experiment_toml`` (its text),
        ``n_frames``, and ``passages``: per
        avalanche in view, ``t_start`` [s] (front enters the view), ``t_end`` [s] (tail
        leaves it), ``u_f``, ``u_p`` [m s-1].

    Raises
    ------
    SyntheticError
        Bad options, or passages that would overlap in the view.
    """
    p = get_preset(preset)
    if not isinstance(n_frames, (int, np.integer)) or n_frames < 2:
        raise SyntheticError(f"n_frames={n_frames!r}: expected an integer >= 2")
    ny, nx = (int(shape[0]), int(shape[1]))
    if min(ny, nx) < 32:
        raise SyntheticError(f"shape={shape!r}: expected (ny, nx) with both >= 32 px")
    fps_v = float(p.fps if fps is None else fps)
    mpp = float(p.fov[1] / nx if m_per_px is None else m_per_px)
    if not (math.isfinite(fps_v) and fps_v > 0 and math.isfinite(mpp) and mpp > 0):
        raise SyntheticError(f"fps={fps!r}, m_per_px={m_per_px!r}: expected positive numbers")
    down, across = nx * mpp, ny * mpp
    length = min(p.length, 0.4 * down)
    crossing = (down + length) / p.u_f
    if not (math.isfinite(period_s) and period_s > crossing):
        raise SyntheticError(
            f"period_s={period_s!r}: one avalanche needs {crossing:.3f} s to cross the "
            f"{down * 100:.1f} cm view; the passages would overlap"
        )
    duration = (n_frames - 1) / fps_v
    lead = 0.05 * min(duration, period_s)
    n_pass = max(1, math.ceil((duration - lead) / period_s))
    avs = _passages(p, n=n_pass, period=period_s, across=across, down=down, lead=lead)
    top = TopView(
        avs, shape=(ny, nx), m_per_px=mpp, fps=fps_v, exposure_s=1.0 / fps_v, h_s=p.h_s,
        rng=np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0]),
        grain_px=p.grain_px, spin_up=min(1.2 * length / p.u_f, 3.0),
        brightness=0.45 if p.material == "sand" else 0.3,
    )
    model = camera_model(noise, bit_depth=8, flicker=flicker)
    rng_cam = np.random.default_rng(seed + 1)
    sensor = Sensor(model, (ny, nx), rng_cam)
    gains = flicker_series(int(n_frames), fps_v, model.flicker, rng_cam)

    import tifffile

    path = Path(path)
    tmp = path.with_name(f".{path.name}.part")
    try:
        with tifffile.TiffWriter(tmp, bigtiff=True) as tw:
            for k, canvas in top.step_frames(int(n_frames), margin=True):
                frame = sensor.expose(canvas[MARGIN:-MARGIN, MARGIN:-MARGIN], float(gains[k]))
                tw.write(frame, contiguous=True, photometric="minisblack")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)

    passages = []
    for i in range(n_pass):
        t_in = lead + i * period_s
        if t_in > duration:
            break
        passages.append({"t_start": t_in, "t_end": min(t_in + crossing, duration),
                         "u_f": p.u_f, "u_p": p.u_p})
    experiment = {
        "camera": {"fps": fps_v, "m_per_px": mpp, "downslope": "+x"},
        "incline": {"theta_deg": p.theta_deg},
        "material": {"name": p.material},
    }
    return {"experiment": experiment, "experiment_toml": _toml(experiment),
            "n_frames": int(n_frames), "passages": passages}
