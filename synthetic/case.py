"""A synthetic case: footage (top view, laser, bare-plane reference), experiment.toml, truth.

:func:`make_case` renders a preset into a :class:`Case`; :func:`write_case` writes it to a
folder in any footage format granimg reads, with ``experiment.toml`` (only what an
experimenter would know), ``truth.json`` and ``truth.nc``.

Truth definitions (also written into ``truth.json["definitions"]``)
------------------------------------------------------------------
All lengths are in the calibrated frame: ``x`` [m] down-slope from the centre of the most
up-slope pixel, ``y`` [m] across from the centre of the first cross-slope pixel; frame k is
the scene at ``t_k = k / fps`` (the middle of its exposure).

- ``u_f``: the front speed [m s-1]; the whole avalanche shape translates at u_f.
- front position ``x_f(t)``: the most down-slope point of the footprint (on the centreline).
- footprint: where ``h - h_s >= 0.1 (h_m - h_s)`` (10 % of the avalanche's height above
  the static layer).
- ``u_p``: the down-slope surface speed of the grains with ``-window <= xi <= 0``
  (``window`` 20 mm sand, 15 mm beads; ``xi = x - x_f(t) + nose_kappa (y - y_c)**2``, the
  distance behind the parabolic front) and within ``half_width - edge`` of the centreline,
  where the prescribed u_s is constant and equal to u_p exactly (with ``fluctuation > 0``:
  the grains' mean speed there).
- moving region: where u_s > 0; it covers the footprint, reaches the support's lateral
  edge (about 0.2 edge beyond the footprint) and, for beads, ``accel`` (8 mm) ahead of
  the front; ``area_moving`` etc. give it on the pixel centres.
- ``h_s``: static-layer thickness; ``h_m``: the maximum height of the surface above the
  plane (h_s included), reached on the centreline ``rise`` behind the front's leading
  edge.
- ``Fr_f = u_f / sqrt(g h_s cos theta)``, ``Fr_p = u_p / sqrt(g h_s cos theta)``.
- ``area(t)``, ``length(t)`` (down-slope extent), ``width(t)`` (cross-slope extent): of the
  footprint's part inside the field of view (pixel edges); ``*_max``: their maxima over the
  video.
- ``t_start`` / ``t_end``: first / last frame time at which the footprint is in view.
- laser: ``x_line(t, y)`` where the sheet meets the surface; ``line_shift_px = (x_line -
  x_plane) / m_per_px`` [px] measured down-slope from the bare-plane line (positive
  down-slope; in raw columns/rows of a ``-x``/``-y`` camera it is a decrease of the index);
  ``h_line(t, y)`` the surface height there, ``= line_shift_px * m_per_px * tan(phi)``.
- ``kinematics="solver"``: u_f, u_p, h_m, footprint are the solver run's (see
  ``_SOLVER_DEFINITIONS``); the truth says which kinematics drew the case.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import dask.array as da
import numpy as np
import xarray as xr

from granimg.calibration import Calibration, G
from synthetic.camera import (
    Downslope,
    Noise,
    Sensor,
    camera_model,
    canonical_shape,
    flicker_series,
    jitter_series,
    orient,
    shift,
)
from synthetic.laser import LaserView
from synthetic.presets import Preset, SyntheticError, get_preset
from synthetic.render import MARGIN, TopView
from synthetic.scene import (
    FOOTPRINT,
    Avalanche,
    SolverAvalanche,
    footprint,
    height,
    surface_velocity,
)

__all__ = ["FORMATS", "Case", "make_case", "write_case"]

Format = Literal["tiff", "tiff-seq", "png-seq", "avi", "cine"]
FORMATS = ("tiff", "tiff-seq", "png-seq", "avi", "cine")
_N_REFERENCE = 12
_VERSION = "synthetic-1"


@dataclass(frozen=True)
class Case:
    """A rendered synthetic case.

    Attributes
    ----------
    frames : DataArray (t, y, x)
        Raw top-view counts, as :func:`granimg.io.open_frames` returns footage (dask-backed,
        pixel coords, coord ``frame``, attrs fps, exposure_s, bit_depth, source, format).
    laser : DataArray (t, y, x) or None
        Raw laser-sheet frames (same camera geometry and times).
    reference : DataArray (t, y, x) or None
        Raw bare-plane laser frames.
    experiment : dict
        The experiment.toml tables an experimenter would write.
    truth : dict
        truth.json (see the module docstring for definitions).
    truth_ds : Dataset
        truth.nc: time series per avalanche, the laser line, h(x, y) snapshots.
    avalanches : tuple
        The scene's avalanche objects (:class:`synthetic.scene.Avalanche` or
        :class:`synthetic.scene.SolverAvalanche`): h(x, y, t) and u_s(x, y, t) at any point,
        for tests that need the field itself.
    """

    frames: xr.DataArray
    laser: xr.DataArray | None
    reference: xr.DataArray | None
    experiment: dict[str, Any]
    truth: dict[str, Any]
    truth_ds: xr.Dataset
    avalanches: tuple[Avalanche, ...] = field(default=(), repr=False)

    @property
    def calibration(self) -> Calibration:
        """The top view's :class:`granimg.calibration.Calibration`."""
        cam = self.experiment["camera"]
        return Calibration(
            fps=cam["fps"],
            m_per_px=cam["m_per_px"],
            theta_deg=self.experiment["incline"]["theta_deg"],
            downslope=cam["downslope"],
            source=self.frames.attrs["source"],
        )


# ---------------------------------------------------------------------- layout
def _avalanches(
    p: Preset,
    *,
    n: int,
    widening: bool,
    across: float,
    down: float,
    duration: float,
    enter: bool = False,
) -> list[Avalanche]:
    """The avalanches of a case: lanes across the slope, fronts staggered down-slope.

    With `enter`, every front starts up-slope of the view: avalanche i reaches it at
    ``(0.05 + 0.3 i)`` of the video (kept apart in time as well as across the slope).
    """
    lane = across / n
    factors = (1.0, 0.85, 1.15, 0.92, 1.08)
    avs = []
    for i in range(n):
        x_f0 = 0.45 * down - 0.12 * down * (i % 3)
        if enter:
            x_f0 = -p.u_f * factors[i % len(factors)] * (0.05 + 0.3 * i) * duration
        avs.append(preset_avalanche(p, id=i, x_f0=x_f0, y_c=(i + 0.5) * lane, lane=lane,
                                    down=down, scale=factors[i % len(factors)],
                                    widening=widening, duration=duration))
    return avs


def preset_avalanche(p: Preset, *, id: int, x_f0: float, y_c: float, lane: float, down: float,
                     scale: float = 1.0, widening: bool = False,
                     duration: float = 0.0) -> Avalanche:
    """The preset's avalanche in a lane `lane` [m] wide centred at `y_c` [m], front at
    `x_f0` [m] at t = 0, speeds and excess height times `scale`, in a `down` [m] long view;
    with `widening`, its half-width grows by 1/0.7 over `duration` [s]."""
    hw = min(p.width / 2, 0.45 * lane)
    edge = min(p.edge, 0.3 * hw)
    w0, rate = hw, 0.0
    if widening:
        w0 = 0.7 * hw
        rate = (1.0 / 0.7 - 1.0) / max(duration, 1e-9)
    return Avalanche(
        id=id,
        material=p.material,
        u_f=p.u_f * scale,
        u_p=p.u_p * scale,
        h_s=p.h_s,
        dh=(p.h_m - p.h_s) * scale,
        x_f0=x_f0,
        t0=0.0,
        y_c=y_c,
        half_width=w0,
        edge=edge,
        nose_lag=p.nose_lag * w0 / (p.width / 2),
        length=min(p.length, 0.4 * down),
        rise=p.rise,
        window=p.window,
        accel=p.accel,
        widen_rate=rate,
        throw_fraction=p.throw_fraction,
    )


def _solver_avalanches(
    p: Preset,
    *,
    n: int,
    across: float,
    down: float,
    duration: float,
    fps: float,
    n_frames: int,
    mpp: float,
) -> list[SolverAvalanche]:
    """Avalanches driven by 1-D solver runs (a hump released on the static layer).

    Each run covers a plane that starts ``X_UP`` up-slope of the field of view; the video
    starts when the run's front has reached 45 % of the field of view.
    """
    from granimg.solver import avalanche_on_layer
    from granimg.theory import Rheology

    rheology = Rheology.preset("glass_beads" if p.material == "beads" else "sand")
    lane = across / n
    factors = (1.0, 0.85, 1.15, 0.92, 1.08)
    x_up = 0.12
    dx = 2e-3  # the run's cell [m]: a few pixels; fields are sampled bilinearly
    out = []
    for i in range(n):
        s = factors[i % len(factors)]
        hw = min(p.width / 2, 0.45 * lane)
        x_view = x_up + (0.45 - 0.12 * (i % 3)) * down
        t_end = 4.0 + duration
        n_out = int(min(max(t_end * fps / 4, 50), 2000))
        hump = max(1.5 * (p.h_m - p.h_s), 2.2 * p.h_s) * s  # beads need a big hump to run far
        run = avalanche_on_layer(
            rheology,
            theta_deg=p.theta_deg,
            h_s=p.h_s,
            hump_height=hump,
            hump_length=0.06,
            length=x_up + down + 0.05,
            dx=dx,
            t_end=t_end,
            n_out=n_out,
        )
        xf = np.asarray(run["x_front"].values, dtype=float)
        reached = np.flatnonzero(np.isfinite(xf) & (xf >= x_view))
        tt = np.asarray(run["t"].values, dtype=float)
        if not len(reached) or tt[reached[0]] + duration > tt[-1]:
            raise SyntheticError(
                f"kinematics='solver': the {p.name} run's front does not reach "
                f"{x_view - x_up:.3f} m into the view and stay for {duration:.3f} s; "
                "use kinematics='prescribed'"
            )
        out.append(
            SolverAvalanche(
                run,
                id=i,
                material=p.material,
                h_s=p.h_s,
                t_offset=float(tt[reached[0]]),
                x_offset=x_up,
                y_c=(i + 0.5) * lane,
                half_width=hw,
                edge=min(p.edge, 0.3 * hw),
                nose_lag=p.nose_lag * hw / (p.width / 2),
                window=p.window,
                throw_fraction=p.throw_fraction,
                fps=fps,
                n_frames=n_frames,
            )
        )
    return out


def _validate(
    preset: str | Preset,
    n_frames: int | None,
    shape: Any,
    fps: Any,
    m_per_px: Any,
    downslope: str,
    n_avalanches: int,
    bit_depth: int,
) -> tuple[Preset, int, tuple[int, int], float, float]:
    p = get_preset(preset)
    n = p.n_frames if n_frames is None else n_frames
    if not isinstance(n, (int, np.integer)) or n < 2:
        raise SyntheticError(f"n_frames={n_frames!r}: expected an integer >= 2")
    if downslope not in ("+x", "-x", "+y", "-y"):
        raise SyntheticError(f"downslope={downslope!r}: expected one of +x, -x, +y, -y")
    if shape is None:
        na, nd = p.shape
        raw = (na, nd) if downslope[1] == "x" else (nd, na)
    else:
        try:
            raw = (int(shape[0]), int(shape[1]))
        except (TypeError, ValueError, IndexError):
            raise SyntheticError(f"shape={shape!r}: expected (ny, nx) pixels") from None
        if len(shape) != 2 or min(raw) < 32:
            raise SyntheticError(f"shape={shape!r}: expected (ny, nx) with both >= 32 px")
    fps_v = p.fps if fps is None else fps
    if not isinstance(fps_v, (int, float)) or not math.isfinite(fps_v) or fps_v <= 0:
        raise SyntheticError(f"fps={fps!r}: expected a frame rate > 0 [s-1]")
    nd = canonical_shape(raw, downslope)[1]  # type: ignore[arg-type]
    mpp = p.fov[1] / nd if m_per_px is None else m_per_px
    if not isinstance(mpp, (int, float)) or not math.isfinite(mpp) or mpp <= 0:
        raise SyntheticError(f"m_per_px={m_per_px!r}: expected a scale > 0 [m px-1]")
    if not isinstance(n_avalanches, (int, np.integer)) or not 1 <= n_avalanches <= 5:
        raise SyntheticError(f"n_avalanches={n_avalanches!r}: expected 1..5")
    if bit_depth not in (8, 12):
        raise SyntheticError(f"bit_depth={bit_depth!r}: expected 8 or 12")
    return p, int(n), raw, float(fps_v), float(mpp)


# ---------------------------------------------------------------------- make_case
def make_case(
    preset: str | Preset,
    *,
    seed: int = 0,
    n_frames: int | None = None,
    shape: tuple[int, int] | None = None,
    fps: float | None = None,
    m_per_px: float | None = None,
    downslope: Downslope = "+x",
    noise: Noise = "clean",
    flicker: bool = False,
    jitter: bool = False,
    n_avalanches: int = 1,
    widening: bool = False,
    laser: bool = True,
    bit_depth: int = 8,
    no_avalanche: bool = False,
    kinematics: Literal["prescribed", "solver"] = "prescribed",
    fluctuation: float = 0.0,
    enter: bool = False,
) -> Case:
    """Render a synthetic avalanche case with exact ground truth.

    Parameters
    ----------
    preset : {"sand", "beads"} or Preset
        Material scenario (:data:`synthetic.presets.PRESETS`).
    seed : int, default: 0
        Everything random (grains, noise, speckle) follows from it; the scene does not
        change with the camera options.
    n_frames : int, optional
        Frames (preset default: 300 sand, 400 beads).
    shape : (ny, nx), optional
        Raw frame size [px] (preset default 128 x 1024 sand, 192 x 768 beads, transposed
        for a ``±y`` down-slope).
    fps : float, optional
        Frame rate [s-1] (default 1000); the exposure is 1 / fps.
    m_per_px : float, optional
        Scale [m px-1]; default: the paper's down-slope field of view over the down-slope
        pixels.
    downslope : {"+x", "-x", "+y", "-y"}
        Raw image axis and sign pointing down-slope.
    noise : {"clean", "realistic", "heavy"}
        Camera noise level (:func:`synthetic.camera.camera_model`).
    flicker, jitter : bool
        Global flicker; sub-pixel camera shake.
    n_avalanches : int
        Avalanches side by side across the slope (1..5), fronts staggered down-slope, each
        with its own size and speeds.
    widening : bool
        The avalanches widen (half-width x 1/0.7 over the video).
    laser : bool
        Also render laser frames and bare-plane reference frames.
    bit_depth : {8, 12}
        8-bit uint8 or 12-bit counts in uint16.
    no_avalanche : bool
        Only the static layer (a control case; truth speeds are None).
    kinematics : {"prescribed", "solver"}
        ``"prescribed"`` (default): the translating shape of :mod:`synthetic.scene`, with
        the preset's u_f, u_p, h_m exactly. ``"solver"``: the centreline h(x, t), u_s(x, t)
        of a :func:`granimg.solver.avalanche_on_layer` run with the material's rheology
        (a hump released on the static layer; the front may decelerate), extruded across
        the slope; its truth is the run's (see ``truth["definitions"]``). The solver does
        not reproduce the paper's u_p/u_f for either material (its docs), so the
        presets default to the prescribed kinematics.
    enter : bool, default: False
        The avalanches enter the view from up-slope during the video (avalanche i at
        ``0.05 + 0.3 i`` of it), so that ``t_start > 0``; by default they are in view
        from the first frame.
    fluctuation : float, default: 0
        Granular agitation: each moving grain's speed is u_s times its own factor
        1 + N(0, fluctuation) (truncated at +-0.5: the mean stays u_s, so u_p is then the
        grains' MEAN speed in the window), and grains jostle across the slope by
        fluctuation x their down-slope step per frame. 0: the surface moves rigidly.

    Returns
    -------
    Case

    Examples
    --------
    >>> case = make_case("sand", n_frames=20, shape=(64, 256))
    >>> case.frames.dims
    ('t', 'y', 'x')
    >>> round(case.truth["u_p_over_u_f"], 2)
    1.4
    """
    p, n, raw, fps_v, mpp = _validate(
        preset, n_frames, shape, fps, m_per_px, downslope, n_avalanches, bit_depth
    )
    na, nd = canonical_shape(raw, downslope)
    ss = np.random.SeedSequence(int(seed))
    rng_scene, rng_cam, rng_laser, rng_lcam = (np.random.default_rng(s) for s in ss.spawn(4))
    duration = (n - 1) / fps_v
    exposure = 1.0 / fps_v
    if not isinstance(fluctuation, (int, float)) or not 0 <= fluctuation <= 0.5:
        raise SyntheticError(f"fluctuation={fluctuation!r}: expected a number in 0..0.5")
    if kinematics not in ("prescribed", "solver"):
        raise SyntheticError(f"kinematics={kinematics!r}: expected 'prescribed' or 'solver'")
    if no_avalanche:
        avs: list[Any] = []
    elif kinematics == "solver":
        if widening or enter:
            raise SyntheticError(
                "widening=True and enter=True need kinematics='prescribed' (the solver runs "
                "are 1-D and start in view)"
            )
        avs = _solver_avalanches(
            p,
            n=int(n_avalanches),
            across=na * mpp,
            down=nd * mpp,
            duration=duration,
            fps=fps_v,
            n_frames=n,
            mpp=mpp,
        )
    else:
        avs = _avalanches(
            p,
            n=int(n_avalanches),
            widening=widening,
            across=na * mpp,
            down=nd * mpp,
            duration=duration,
            enter=enter,
        )
    spin = (
        0.0 if not avs else min(1.2 * max(av.length for av in avs) / min(av.u_f for av in avs), 3.0)
    )
    top = TopView(
        avs,
        shape=(na, nd),
        m_per_px=mpp,
        fps=fps_v,
        exposure_s=exposure,
        h_s=p.h_s,
        rng=rng_scene,
        grain_px=p.grain_px,
        spin_up=spin,
        brightness=0.45 if p.material == "sand" else 0.3,
        fluctuation=float(fluctuation),
    )
    model = camera_model(noise, bit_depth=bit_depth, flicker=flicker, jitter=jitter)
    sensor = Sensor(model, (na, nd), rng_cam)
    gains = flicker_series(n, fps_v, model.flicker, rng_cam)
    jit = jitter_series(n, model.jitter_px, rng_cam)

    lview = None
    x_plane = None
    if laser:
        tan_phi = math.tan(math.radians(p.phi_deg))
        if avs:
            # the front reaches the line after the first frames and the crest (h_m) by
            # 80 % of the video when it can (the raised surface meets the sheet
            # (h_m - h_s) / tan(phi) further down-slope than the resting layer)
            av0 = avs[0]
            crest = av0.rise - av0.a10
            x_plane = max(
                float(av0.front(0.05 * duration)) - p.h_s / tan_phi,
                float(av0.front(0.8 * duration)) - crest - av0.h_m / tan_phi,
                16 * mpp - p.h_s / tan_phi,  # the resting line at least 16 px into the view
            )
            # and the crest's line at least 16 px inside the far edge (a long video's front
            # has left the view by 80 % of it: the line would be drawn outside the frame)
            x_plane = min(x_plane, (nd - 16) * mpp - av0.h_m / tan_phi)
        else:
            x_plane = 0.5 * nd * mpp - p.h_s / tan_phi
        lview = LaserView(
            avs,
            shape=(na, nd),
            m_per_px=mpp,
            h_s=p.h_s,
            x_plane=x_plane,
            phi_deg=p.phi_deg,
            rng=rng_laser,
            speckle_2d={"clean": 0.0, "realistic": 0.15, "heavy": 0.3}[noise],
        )
        lsensor = Sensor(model, (na, nd), rng_lcam)

    top_counts = np.empty((n, na, nd), dtype=model.dtype)
    las_counts = np.empty((n, na, nd), dtype=model.dtype) if laser else None
    x_line = np.zeros((n, na))
    h_line = np.zeros((n, na))
    shake = model.jitter_px > 0
    for k, canvas in top.step_frames(n, margin=True):
        img = None
        if lview is not None:  # the laser view of the same (unshaken) scene
            img, x_line[k], h_line[k] = lview.frame(
                k / fps_v, canvas[MARGIN:-MARGIN, MARGIN:-MARGIN]
            )
        if shake:  # the camera shakes: the whole image moves, the laser line with it
            canvas = shift(canvas, float(jit[k, 0]), float(jit[k, 1]))
            if img is not None:
                img = shift(img, float(jit[k, 0]), float(jit[k, 1]))
        top_counts[k] = sensor.expose(canvas[MARGIN:-MARGIN, MARGIN:-MARGIN], float(gains[k]))
        if img is not None:
            las_counts[k] = lsensor.expose(img, float(gains[k]))
    ref_counts = None
    if lview is not None:
        ref = lview.reference(_N_REFERENCE)
        ref_counts = np.stack([lsensor.expose(f) for f in ref])

    source = f"synthetic:{p.name}"
    attrs = dict(
        fps=fps_v, exposure_s=exposure, bit_depth=int(bit_depth), source=source, format="synthetic"
    )
    frames_da = _raw_dataarray(orient(top_counts, downslope), fps_v, attrs, name="frames")
    laser_da = ref_da = None
    if laser:
        laser_da = _raw_dataarray(
            orient(las_counts, downslope),
            fps_v,
            {**attrs, "source": source + ":laser"},
            name="laser",
        )
        ref_da = _raw_dataarray(
            orient(ref_counts, downslope),
            fps_v,
            {**attrs, "source": source + ":reference"},
            name="reference",
        )

    experiment = _experiment(p, fps_v, mpp, downslope, x_plane, nd)
    truth, truth_ds = _truth(
        p,
        avs,
        n=n,
        fps=fps_v,
        mpp=mpp,
        na=na,
        nd=nd,
        seed=seed,
        kinematics=kinematics,
        noise=noise,
        downslope=downslope,
        x_plane=x_plane,
        x_line=x_line,
        h_line=h_line,
        gains=gains,
        jitter=jit,
        laser=laser,
        bit_depth=bit_depth,
        flicker=flicker,
    )
    truth["fluctuation"] = float(fluctuation)
    if fluctuation > 0:
        truth["definitions"] = {
            **truth["definitions"],
            "u_p": truth["definitions"]["u_p"] + "; with fluctuation > 0 each grain moves at "
            "its own factor (mean 1) times u_s, so u_p is the grains' mean speed there",
        }
    return Case(
        frames=frames_da,
        laser=laser_da,
        reference=ref_da,
        experiment=experiment,
        truth=truth,
        truth_ds=truth_ds,
        avalanches=tuple(avs),
    )


def _raw_dataarray(
    counts: np.ndarray, fps: float, attrs: dict[str, Any], *, name: str
) -> xr.DataArray:
    """Counts (t, y, x) as the lazy DataArray open_frames returns."""
    n, ny, nx = counts.shape
    step = max(1, min(n, (48 * 2**20) // max(ny * nx * counts.itemsize, 1)))
    data = da.from_array(counts, chunks=(step, ny, nx), name=f"synthetic-{name}-{uuid.uuid4().hex}")
    coords = {
        "t": xr.Variable("t", np.arange(n) / fps, attrs={"units": "s", "long_name": "time"}),
        "frame": xr.Variable(
            "t",
            np.arange(n, dtype=np.int64),
            attrs={"units": "1", "long_name": "frame number in the file"},
        ),
        "y": xr.Variable("y", np.arange(ny), attrs={"units": "px", "long_name": "pixel row"}),
        "x": xr.Variable("x", np.arange(nx), attrs={"units": "px", "long_name": "pixel column"}),
    }
    a = {"units": "counts", "long_name": "raw intensity", **attrs}
    return xr.DataArray(data, dims=("t", "y", "x"), coords=coords, attrs=a, name=name)


def _experiment(
    p: Preset, fps: float, mpp: float, downslope: str, x_plane: float | None, nd: int
) -> dict[str, Any]:
    """What an experimenter knows: camera, incline, material, laser angle, where its line sits."""
    exp: dict[str, Any] = {
        "camera": {"fps": float(fps), "m_per_px": float(mpp), "downslope": downslope},
        "incline": {"theta_deg": float(p.theta_deg)},
        "material": {"name": "glass_beads" if p.material == "beads" else "sand"},
    }
    if x_plane is not None:
        tan_phi = math.tan(math.radians(p.phi_deg))
        col = (x_plane + p.h_s / tan_phi) / mpp  # the line as seen on the resting layer
        raw_index = int(round(col)) if downslope[0] == "+" else int(round(nd - 1 - col))
        exp["laser"] = {"phi_deg": float(p.phi_deg), "line_row": raw_index}
    return exp


def _footprint_grid(
    av: Any, t: np.ndarray, *, mpp: float, na: int, nd: int
) -> dict[str, np.ndarray]:
    """Footprint (h - h_s >= FOOTPRINT dh) measured on the pixel centres, per frame."""
    out = {
        k: np.full(len(t), np.nan if k.startswith("centroid") else 0.0)
        for k in ("area", "length", "width", "centroid_x", "centroid_y")
    }
    for k, tk in enumerate(t):
        x0, x1, y0, y1 = av.bbox(float(tk))
        j0, j1 = max(int(math.floor(x0 / mpp)), 0), min(int(math.ceil(x1 / mpp)) + 1, nd)
        i0, i1 = max(int(math.floor(y0 / mpp)), 0), min(int(math.ceil(y1 / mpp)) + 1, na)
        if j1 <= j0 or i1 <= i0:
            continue
        xs, ys = np.arange(j0, j1) * mpp, np.arange(i0, i1) * mpp
        m = av.excess_height(xs[None, :], ys[:, None], float(tk)) >= FOOTPRINT * av.dh
        if not m.any():
            continue
        cols, rows = np.flatnonzero(m.any(axis=0)), np.flatnonzero(m.any(axis=1))
        out["area"][k] = m.sum() * mpp**2
        out["length"][k] = (cols[-1] - cols[0] + 1) * mpp
        out["width"][k] = (rows[-1] - rows[0] + 1) * mpp
        yy, xx = np.nonzero(m)
        out["centroid_x"][k] = float(xs[xx].mean())
        out["centroid_y"][k] = float(ys[yy].mean())
    return out


def _truth(
    p: Preset,
    avs: list[Any],
    *,
    n: int,
    fps: float,
    mpp: float,
    na: int,
    nd: int,
    seed: int,
    kinematics: str,
    noise: str,
    downslope: str,
    x_plane: float | None,
    x_line: np.ndarray,
    h_line: np.ndarray,
    gains: np.ndarray,
    jitter: np.ndarray,
    laser: bool,
    bit_depth: int,
    flicker: bool,
) -> tuple[dict[str, Any], xr.Dataset]:
    t = np.arange(n) / fps
    x_range = (-0.5 * mpp, (nd - 0.5) * mpp)
    y_range = (-0.5 * mpp, (na - 0.5) * mpp)
    scale = math.sqrt(G * p.h_s * math.cos(math.radians(p.theta_deg)))
    per: list[dict[str, Any]] = []
    series = {
        k: np.full((len(avs), n), np.nan)
        for k in (
            "front_position",
            "area",
            "length",
            "width",
            "centroid_x",
            "centroid_y",
            "area_moving",
            "length_moving",
            "width_moving",
        )
    }
    for i, av in enumerate(avs):
        if isinstance(av, SolverAvalanche):
            fp = _footprint_grid(av, t, mpp=mpp, na=na, nd=nd)
        else:
            fp = footprint(av, t, x_range=x_range, y_range=y_range)
        series["front_position"][i] = av.front(t)
        for k in ("area", "length", "width", "centroid_x", "centroid_y"):
            series[k][i] = fp[k]
        mv = _moving_region(av, t, mpp=mpp, na=na, nd=nd)
        for k in ("area_moving", "length_moving", "width_moving"):
            series[k][i] = mv[k]
        seen = np.flatnonzero(fp["area"] > 0)
        per.append(
            {
                "id": av.id,
                "u_f": av.u_f,
                "u_p": av.u_p,
                "u_p_over_u_f": av.u_p / av.u_f,
                "h_s": av.h_s,
                "h_m": av.h_m,
                "h_m_over_h_s": av.h_m / av.h_s,
                "Fr_f": av.u_f / scale,
                "Fr_p": av.u_p / scale,
                "area_max": float(fp["area"].max()),
                "length_max": float(fp["length"].max()),
                "width_max": float(fp["width"].max()),
                "A_max": float(fp["area"].max()) / p.h_s**2,
                "area_moving_max": float(mv["area_moving"].max()),
                "length_moving_max": float(mv["length_moving"].max()),
                "width_moving_max": float(mv["width_moving"].max()),
                "t_start": float(t[seen[0]]) if len(seen) else None,
                "t_end": float(t[seen[-1]]) if len(seen) else None,
                "centreline_y": av.y_c,
                "front_x0": float(av.front(0.0)),
                "u_p_window": [-av.window, 0.0],
                "nose_kappa": av.kappa,
                "u_p_half_band": av.half_width - av.edge,
                "half_width": av.half_width,
                "edge": av.edge,
                "nose_lag": av.nose_lag,
                "length": av.length,
                "rise": av.rise,
                "accel": av.accel,
                "u_f_range": [
                    float(np.min(_series(av, "u_f", n))),
                    float(np.max(_series(av, "u_f", n))),
                ],
                "u_p_range": [
                    float(np.min(_series(av, "u_p", n))),
                    float(np.max(_series(av, "u_p", n))),
                ],
                "widen_rate": av.widen_rate,
                "throw_fraction": av.throw_fraction,
                "u_depth_averaged": av.u_p / getattr(av, "profile_factor", p.profile_factor),
            }
        )
    main = per[0] if per else {}
    keys = (
        "u_f",
        "u_p",
        "u_p_over_u_f",
        "h_s",
        "h_m",
        "h_m_over_h_s",
        "Fr_f",
        "Fr_p",
        "area_max",
        "length_max",
        "width_max",
        "area_moving_max",
        "length_moving_max",
        "width_moving_max",
        "A_max",
        "t_start",
        "t_end",
    )
    truth: dict[str, Any] = {k: main.get(k) for k in keys}
    truth["h_s"] = p.h_s
    truth.update(
        {
            "preset": p.name,
            "material": p.material,
            "seed": int(seed),
            "generator": _VERSION,
            "kinematics": kinematics,
            "kinematics_note": (
                "a translating shape with a prescribed surface velocity field (synthetic.scene); "
                "not a solver run"
                if kinematics == "prescribed"
                else "centreline h(x, t) and u_s(x, t) of granimg.solver.avalanche_on_layer with "
                "the "
                "material's rheology, extruded across the slope (synthetic.scene.SolverAvalanche); "
                "u_f, u_p are the run's averages over the video, see definitions_solver"
            ),
            "n_avalanches": len(avs),
            "avalanches": per,
            "theta_deg": p.theta_deg,
            "g": G,
            "profile": p.profile,
            "profile_factor": p.profile_factor,
            "footprint_threshold": FOOTPRINT,
            "camera": {
                "noise": noise,
                "bit_depth": int(bit_depth),
                "flicker": bool(flicker),
                "jitter": bool(np.any(jitter)),
                "fps": fps,
                "exposure_s": 1.0 / fps,
                "m_per_px": mpp,
                "downslope": downslope,
                "shape_canonical": [na, nd],
            },
            "definitions": _DEFINITIONS
            if kinematics == "prescribed"
            else {**_DEFINITIONS, **_SOLVER_DEFINITIONS},
        }
    )
    if laser:
        tan_phi = math.tan(math.radians(p.phi_deg))
        truth["laser"] = {
            "phi_deg": p.phi_deg,
            "x_plane": x_plane,
            "x_plane_px": x_plane / mpp,
            "static_shift_px": p.h_s / tan_phi / mpp,
            "convention": "line_shift_px = (x_line - x_plane) / m_per_px along the calibrated "
            "down-slope axis (positive down-slope); h = line_shift_px * m_per_px "
            "* tan(phi)",
            "h_line_max": float(h_line.max()) if h_line.size else None,
        }
    ds = _truth_dataset(
        avs,
        series,
        t=t,
        mpp=mpp,
        na=na,
        nd=nd,
        p=p,
        x_line=x_line,
        h_line=h_line,
        x_plane=x_plane,
        gains=gains,
        jitter=jitter,
        laser=laser,
    )
    ds.attrs.update(
        {"preset": p.name, "kinematics": kinematics, "generator": _VERSION, "seed": int(seed)}
    )
    return _jsonable(truth), ds


def _series(av: Any, name: str, n: int) -> np.ndarray:
    """Per-frame u_f or u_p of an avalanche (constant for the prescribed kinematics)."""
    v = getattr(av, f"{name}_series", None)
    return np.full(n, getattr(av, name)) if v is None else np.asarray(v, dtype=float)


def _moving_region(
    av: Avalanche, t: np.ndarray, *, mpp: float, na: int, nd: int
) -> dict[str, np.ndarray]:
    """Area, length, width of the pixel centres where u_s > 0 (grains move), per frame."""
    out = {k: np.zeros(len(t)) for k in ("area_moving", "length_moving", "width_moving")}
    for k, tk in enumerate(t):
        x0, x1, y0, y1 = av.bbox(float(tk))
        j0, j1 = max(int(math.floor(x0 / mpp)), 0), min(int(math.ceil(x1 / mpp)) + 1, nd)
        i0, i1 = max(int(math.floor(y0 / mpp)), 0), min(int(math.ceil(y1 / mpp)) + 1, na)
        if j1 <= j0 or i1 <= i0:
            continue
        m = (
            av.velocity(
                np.arange(j0, j1)[None, :] * mpp, np.arange(i0, i1)[:, None] * mpp, float(tk)
            )
            > 0
        )
        if not m.any():
            continue
        cols = np.flatnonzero(m.any(axis=0))
        rows = np.flatnonzero(m.any(axis=1))
        out["area_moving"][k] = m.sum() * mpp**2
        out["length_moving"][k] = (cols[-1] - cols[0] + 1) * mpp
        out["width_moving"][k] = (rows[-1] - rows[0] + 1) * mpp
    return out


_DEFINITIONS = {
    "x": "calibrated down-slope coordinate [m] from the centre of the most up-slope pixel",
    "y": "calibrated cross-slope coordinate [m] from the centre of the first pixel",
    "t": "frame k shows the scene at t = k / fps (middle of its exposure)",
    "u_f": "front speed [m s-1]: the whole avalanche shape translates at u_f",
    "front_position": "most down-slope point of the footprint (on the centreline) [m]",
    "footprint": "where h - h_s >= 0.1 (h_m - h_s)",
    "u_p": "down-slope surface speed of the grains with u_p_window[0] <= xi <= 0 and "
    "|y - centreline_y| <= u_p_half_band, where xi = x - front_position(t) + "
    "nose_kappa (y - centreline_y)**2 (the front bent into a parabolic nose); the "
    "prescribed u_s is exactly u_p there, so those grains move exactly u_p / fps per "
    "frame [m s-1]",
    "h_m": "maximum surface height above the plane, static layer included [m]",
    "h_s": "static-layer thickness [m]",
    "Fr_f": "u_f / sqrt(g h_s cos theta)",
    "Fr_p": "u_p / sqrt(g h_s cos theta)",
    "area": "area of the footprint inside the field of view (pixel edges) [m2]",
    "length": "down-slope extent of the footprint inside the field of view [m]",
    "width": "cross-slope extent of the footprint inside the field of view [m]",
    "A_max": "area_max / h_s**2",
    "area_moving": "pixel-centre count x m_per_px**2 of where u_s > 0 (grains move: from the "
    "tail to the acceleration zone ahead of the front, out to the lateral edge "
    "of the support); what frame differencing can see at best [m2]",
    "length_moving": "down-slope extent of the moving region (pixel centres) [m]",
    "width_moving": "cross-slope extent of the moving region (pixel centres) [m]",
    "t_start": "first frame time with the footprint in view [s]",
    "t_end": "last frame time with the footprint in view [s]",
    "scalars": "top-level u_f, u_p, ... are those of avalanche 0; see 'avalanches'",
    "jitter": "camera shake: both views' images are displaced by (jitter_x_px down-slope, "
    "jitter_y_px across) per frame (truth.nc); every truth position is in the unshaken plane "
    "frame",
    "flicker": "both views' counts are multiplied by flicker_gain per frame (truth.nc)",
    "u_depth_averaged": "u_p / profile_factor (plug 1, bagnold 5/3, linear 2)",
}


_SOLVER_DEFINITIONS = {
    "u_f": "least-squares slope of the run's front position over the video frames [m s-1] "
    "(the front need not be steady: truth_ds.u_f_t holds its speed per frame)",
    "u_p": "mean over the video frames of the run's surface velocity averaged over "
    "[front - u_p_window, front) on the centreline [m s-1] (per frame: truth_ds.u_p_t)",
    "h_m": "maximum of the run's h over the video frames [m]",
    "area": "pixel-centre count x m_per_px**2 of h - h_s >= 0.1 (h_m - h_s) [m2]",
    "length": "down-slope extent of those pixel centres [m]",
    "width": "cross-slope extent of those pixel centres [m]",
}


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _truth_dataset(
    avs: list[Avalanche],
    series: dict[str, np.ndarray],
    *,
    t: np.ndarray,
    mpp: float,
    na: int,
    nd: int,
    p: Preset,
    x_line: np.ndarray,
    h_line: np.ndarray,
    x_plane: float | None,
    gains: np.ndarray,
    jitter: np.ndarray,
    laser: bool,
) -> xr.Dataset:
    x = np.arange(nd) * mpp
    y = np.arange(na) * mpp
    n_snap = 3
    t_snap = t[np.linspace(0, len(t) - 1, n_snap).round().astype(int)]
    h_map = np.stack([height(avs, x[None, :], y[:, None], ts, h_s=p.h_s) for ts in t_snap])
    u_map = np.stack([surface_velocity(avs, x[None, :], y[:, None], ts) for ts in t_snap])
    units = {
        "front_position": "m",
        "area": "m2",
        "length": "m",
        "width": "m",
        "centroid_x": "m",
        "centroid_y": "m",
        "area_moving": "m2",
        "length_moving": "m",
        "width_moving": "m",
    }
    names = {
        "front_position": "front position (most down-slope point of the footprint)",
        "area": "footprint area in view",
        "length": "footprint down-slope extent in view",
        "width": "footprint cross-slope extent in view",
        "centroid_x": "footprint centroid, down-slope",
        "centroid_y": "footprint centroid, across",
        "area_moving": "area where grains move (u_s > 0), pixel centres",
        "length_moving": "down-slope extent where grains move",
        "width_moving": "cross-slope extent where grains move",
    }
    dv: dict[str, Any] = {}
    for k, v in series.items():
        dv[k] = xr.Variable(("avalanche", "t"), v, attrs={"units": units[k], "long_name": names[k]})
    dv["u_f_t"] = xr.Variable(
        ("avalanche", "t"),
        np.array([_series(a, "u_f", len(t)) for a in avs]).reshape(len(avs), len(t)),
        attrs={"units": "m s-1", "long_name": "front speed per frame"},
    )
    dv["u_p_t"] = xr.Variable(
        ("avalanche", "t"),
        np.array([_series(a, "u_p", len(t)) for a in avs]).reshape(len(avs), len(t)),
        attrs={"units": "m s-1", "long_name": "surface particle speed behind the front per frame"},
    )
    dv["u_f"] = xr.Variable(
        "avalanche",
        np.array([a.u_f for a in avs], float),
        attrs={"units": "m s-1", "long_name": "front speed"},
    )
    dv["u_p"] = xr.Variable(
        "avalanche",
        np.array([a.u_p for a in avs], float),
        attrs={"units": "m s-1", "long_name": "surface particle speed behind the front"},
    )
    dv["h_m"] = xr.Variable(
        "avalanche",
        np.array([a.h_m for a in avs], float),
        attrs={"units": "m", "long_name": "maximum height"},
    )
    dv["h_map"] = xr.Variable(
        ("snapshot", "y", "x"),
        h_map.astype(np.float32),
        attrs={"units": "m", "long_name": "surface height above the plane"},
    )
    dv["u_s_map"] = xr.Variable(
        ("snapshot", "y", "x"),
        u_map.astype(np.float32),
        attrs={"units": "m s-1", "long_name": "down-slope surface velocity"},
    )
    dv["flicker_gain"] = xr.Variable(
        "t", np.asarray(gains, float), attrs={"units": "1", "long_name": "global flicker gain"}
    )
    dv["jitter_x_px"] = xr.Variable(
        "t",
        jitter[:, 0],
        attrs={"units": "px", "long_name": "scene displacement down-slope (camera shake)"},
    )
    dv["jitter_y_px"] = xr.Variable(
        "t",
        jitter[:, 1],
        attrs={"units": "px", "long_name": "scene displacement across (camera shake)"},
    )
    if laser:
        tan_phi = math.tan(math.radians(p.phi_deg))
        dv["x_line"] = xr.Variable(
            ("t", "y"),
            x_line,
            attrs={"units": "m", "long_name": "laser line position (down-slope)"},
        )
        dv["h_line"] = xr.Variable(
            ("t", "y"),
            h_line,
            attrs={"units": "m", "long_name": "surface height at the laser line"},
        )
        dv["line_shift_px"] = xr.Variable(
            ("t", "y"),
            (x_line - x_plane) / mpp,
            attrs={
                "units": "px",
                "long_name": "laser line shift down-slope from the bare-plane line",
            },
        )
        dv["line_shift_static_px"] = xr.Variable(
            (),
            p.h_s / tan_phi / mpp,
            attrs={"units": "px", "long_name": "line shift on the resting static layer"},
        )
    coords = {
        "t": xr.Variable("t", t, attrs={"units": "s", "long_name": "time"}),
        "avalanche": xr.Variable(
            "avalanche",
            np.arange(len(avs), dtype=np.int32),
            attrs={"units": "1", "long_name": "avalanche index"},
        ),
        "avalanche_id": xr.Variable(
            "avalanche",
            np.array([a.id for a in avs], dtype=np.int32),
            attrs={"units": "1", "long_name": "avalanche id"},
        ),
        "x": xr.Variable("x", x, attrs={"units": "m", "long_name": "down-slope distance"}),
        "y": xr.Variable("y", y, attrs={"units": "m", "long_name": "cross-slope distance"}),
        "t_snapshot": xr.Variable(
            "snapshot", t_snap, attrs={"units": "s", "long_name": "snapshot time"}
        ),
    }
    return xr.Dataset(dv, coords=coords)


# ---------------------------------------------------------------------- write_case
def write_case(
    case: Case, out_dir: str | Path, *, format: Format = "tiff", compression: str | None = None
) -> Path:
    """Write a case to a folder, atomically.

    Writes ``frames.<ext>`` (or ``frames/`` for sequences), ``laser.*`` and
    ``reference.*`` (when the case has them), ``experiment.toml``, ``truth.json`` and
    ``truth.nc`` (netCDF3 via scipy) into a temporary folder beside `out_dir`, then renames
    it into place.

    Parameters
    ----------
    case : Case
    out_dir : str or Path
        Target folder; must not exist or be empty.
    format : {"tiff", "tiff-seq", "png-seq", "avi", "cine"}
        Footage format: multipage TIFF, TIFF or PNG sequence (lossless), lossless AVI
        (FFV1), Phantom .cine.
    compression : str, optional
        tifffile compression of ``format="tiff"`` (e.g. ``"zlib"``, lossless); default
        uncompressed, which granimg memory-maps.

    Returns
    -------
    Path
        `out_dir`.
    """
    if format not in FORMATS:
        raise SyntheticError(f"format={format!r}: expected one of {', '.join(FORMATS)}")
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SyntheticError(f"{out}: exists and is not an empty folder; choose a new one")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        fps = float(case.frames.attrs["fps"])
        exposure = float(case.frames.attrs["exposure_s"])
        for name in ("frames", "laser", "reference"):
            da_ = getattr(case, name)
            if da_ is not None:
                _write_footage(
                    tmp,
                    name,
                    np.asarray(da_.values),
                    format=format,
                    fps=fps,
                    exposure_s=exposure,
                    bit_depth=int(case.frames.attrs["bit_depth"]),
                    compression=compression,
                )
        (tmp / "experiment.toml").write_text(_toml(case.experiment), encoding="utf-8")
        (tmp / "truth.json").write_text(json.dumps(case.truth, indent=2), encoding="utf-8")
        case.truth_ds.to_netcdf(tmp / "truth.nc", engine="scipy")
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _write_footage(
    folder: Path,
    name: str,
    counts: np.ndarray,
    *,
    format: str,
    fps: float,
    exposure_s: float,
    bit_depth: int,
    compression: str | None = None,
) -> None:
    from synthetic import writers

    if format == "tiff":
        writers.write_tiff_stack(
            folder / f"{name}.tif", counts, fps=fps, exposure_s=exposure_s, compression=compression
        )
    elif format in ("tiff-seq", "png-seq"):
        writers.write_sequence(folder / name, counts, ext="tif" if format == "tiff-seq" else "png")
    elif format == "avi":
        if counts.dtype != np.uint8:
            raise SyntheticError("format='avi' holds 8-bit frames only; use bit_depth=8")
        writers.write_video(folder / f"{name}.avi", counts, fps=fps)
    elif format == "cine":
        writers.write_cine(
            folder / f"{name}.cine", counts, fps=fps, exposure_s=exposure_s, bit_depth=bit_depth
        )


def _toml(doc: dict[str, Any]) -> str:
    """A flat two-level TOML document (tables of scalars)."""
    lines = []
    for table, values in doc.items():
        lines.append(f"[{table}]")
        for k, v in values.items():
            if isinstance(v, bool):
                s = "true" if v else "false"
            elif isinstance(v, str):
                s = json.dumps(v)
            elif isinstance(v, float):
                s = repr(v)
            else:
                s = str(v)
            lines.append(f"{k} = {s}")
        lines.append("")
    return "\n".join(lines)
