"""Pixels to metres, frames to seconds, image axes to the incline's axes.

A :class:`Calibration` is what the experimenter knows about the camera and the plane: the
frame rate (when it should override the file's), the scale (metres per pixel, or a
homography from image to plane points), the incline angle and which image axis points
down-slope. :meth:`Calibration.apply` turns raw footage ``(t, y, x)`` in pixels into
footage whose ``x`` [m] points down-slope, ``y`` [m] across the slope and ``t`` [s] is
time, once, so that no later stage takes a scale or a rate again.

:func:`read_experiment` reads a whole ``experiment.toml`` (camera, incline, material,
laser, centreline) into a frozen :class:`Experiment`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import xarray as xr

from granimg.errors import CalibrationError, ExperimentError

__all__ = ["Calibration", "Experiment", "G", "LaserSetup", "read_experiment"]

G = 9.81
"""Standard gravity used throughout granimg [m s-2] (DESIGN.md)."""

Downslope = Literal["+x", "-x", "+y", "-y"]
_DOWNSLOPES = ("+x", "-x", "+y", "-y")


def _positive(name: str, value: float | None, *, where: str = "calibration") -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: {name} = {value!r} is not a number") from None
    if not math.isfinite(v) or v <= 0:
        raise CalibrationError(f"{where}: {name} = {value!r} must be a finite number > 0")
    return v


@dataclass(frozen=True)
class Calibration:
    """Camera and incline geometry.

    Parameters
    ----------
    fps : float or None
        Capture rate [frames s-1]. ``None`` keeps the rate stored in the file.
    m_per_px : float or None
        Scale [m px-1] on the plane. Required unless `homography` is given.
    theta_deg : float
        Incline angle [degree], 0 < theta < 90.
    downslope : {"+x", "-x", "+y", "-y"}, default: "+x"
        Image axis and sign that point down-slope. With a homography the plane points
        already say it and this must stay "+x".
    homography : (3, 3) array or None
        Maps homogeneous image coordinates (column, row, 1) [px] to plane coordinates
        (x down-slope, y across, 1) [m]. Build it with :meth:`from_points`.
    g : float, default: 9.81
        Gravity [m s-2].

    Examples
    --------
    >>> cal = Calibration(fps=1000, m_per_px=2e-4, theta_deg=36.8, downslope="-y")
    >>> cal.g_normal  # doctest: +ELLIPSIS
    7.85...
    """

    fps: float | None = None
    m_per_px: float | None = None
    theta_deg: float = 0.0
    downslope: Downslope = "+x"
    homography: tuple[tuple[float, ...], ...] | None = None
    g: float = G
    source: str = field(default="calibration", compare=False)

    def __post_init__(self) -> None:
        where = self.source
        _positive("fps", self.fps, where=where)
        _positive("g", self.g, where=where)
        if self.homography is None:
            if self.m_per_px is None:
                raise CalibrationError(
                    f"{where}: m_per_px is missing; give [camera] m_per_px or a [camera.homography]"
                )
            _positive("m_per_px", self.m_per_px, where=where)
        else:
            h = np.asarray(self.homography, dtype=float)
            if h.shape != (3, 3) or not np.all(np.isfinite(h)) or abs(np.linalg.det(h)) < 1e-300:
                raise CalibrationError(f"{where}: homography must be a finite invertible 3x3 matrix")
            object.__setattr__(self, "homography", tuple(map(tuple, h.tolist())))
            if self.downslope != "+x":
                raise CalibrationError(
                    f"{where}: downslope = {self.downslope!r} with a homography; the plane points "
                    "already give the down-slope axis, leave downslope = '+x'"
                )
            if self.m_per_px is not None:
                _positive("m_per_px", self.m_per_px, where=where)
        if self.downslope not in _DOWNSLOPES:
            raise CalibrationError(
                f"{where}: downslope = {self.downslope!r} is not one of {', '.join(_DOWNSLOPES)}"
            )
        try:
            theta = float(self.theta_deg)
        except (TypeError, ValueError):
            raise CalibrationError(f"{where}: theta_deg = {self.theta_deg!r} is not a number") from None
        if not (0.0 < theta < 90.0):
            raise CalibrationError(
                f"{where}: theta_deg = {self.theta_deg!r} is outside 0-90 degrees (exclusive)"
            )

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_points(
        cls,
        image_points: Any,
        plane_points: Any,
        *,
        theta_deg: float,
        fps: float | None = None,
        m_per_px: float | None = None,
        g: float = G,
    ) -> Calibration:
        """Calibration from >= 4 image/plane point pairs (OpenCV homography).

        Parameters
        ----------
        image_points : (N, 2) array_like
            (column, row) [px] of marks in the image.
        plane_points : (N, 2) array_like
            (x down-slope, y across) [m] of the same marks on the plane.
        theta_deg, fps, g
            As in :class:`Calibration`.
        m_per_px : float, optional
            Output grid spacing [m] of :meth:`apply`; by default the scale of the
            homography at the image centre.
        """
        import cv2

        src = np.asarray(image_points, dtype=np.float64)
        dst = np.asarray(plane_points, dtype=np.float64)
        if src.ndim != 2 or src.shape[1] != 2 or src.shape != dst.shape or len(src) < 4:
            raise CalibrationError(
                f"homography needs >= 4 matching (x, y) point pairs, got image {src.shape} "
                f"and plane {dst.shape}"
            )
        # Hartley normalisation: image pixels (~1e3) and plane metres (~1e-2) differ by
        # orders of magnitude, which makes the plain DLT ill-conditioned.
        ts, td = _normaliser(src), _normaliser(dst)
        hn, _ = cv2.findHomography(_project(ts, src), _project(td, dst), method=0)
        h = None if hn is None else np.linalg.inv(td) @ hn @ ts
        if h is None:
            raise CalibrationError("homography: the point pairs are degenerate (collinear?)")
        return cls(fps=fps, m_per_px=m_per_px, theta_deg=theta_deg, homography=h, g=g)

    @classmethod
    def from_toml(cls, path: str | Path) -> Calibration:
        """The calibration of an ``experiment.toml`` (see :func:`read_experiment`)."""
        return read_experiment(path).calibration

    # ------------------------------------------------------------------ derived values
    @property
    def theta(self) -> float:
        """Incline angle [rad]."""
        return math.radians(self.theta_deg)

    @property
    def g_normal(self) -> float:
        """Gravity normal to the plane, g cos(theta) [m s-2]."""
        return self.g * math.cos(self.theta)

    def pixel_scale(self, shape: tuple[int, int] | None = None) -> float:
        """Metres per pixel of calibrated frames [m px-1]."""
        if self.m_per_px is not None:
            return float(self.m_per_px)
        if shape is None:
            raise CalibrationError("pixel scale of a homography needs the frame shape")
        return _homography_scale(np.asarray(self.homography), shape)

    def across_to_m(self, index: float) -> float:
        """Cross-slope position [m] of a pixel index along the raw cross-slope axis.

        The cross-slope axis is the image's rows when down-slope is ``±x`` and its
        columns when down-slope is ``±y`` (neither is flipped by :meth:`apply`).
        """
        if self.homography is not None:
            raise CalibrationError("across_to_m is not defined for a homography; give y in metres")
        return float(index) * float(self.m_per_px)

    def downslope_to_m(self, index: float, n: int) -> float:
        """Down-slope position [m] of a raw pixel index along the down-slope axis of length `n`."""
        if self.homography is not None:
            raise CalibrationError("downslope_to_m is not defined for a homography")
        i = float(index) if self.downslope[0] == "+" else (n - 1) - float(index)
        return i * float(self.m_per_px)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready description (for summary.json and result attrs)."""
        d = dataclasses.asdict(self)
        d.pop("source")
        return d

    # ------------------------------------------------------------------ apply
    def apply(self, frames: xr.DataArray) -> xr.DataArray:
        """Re-orient and scale raw frames.

        Parameters
        ----------
        frames : DataArray, dims ("t", "y", "x")
            Raw footage as returned by :func:`granimg.io.open_frames` (numpy or dask).

        Returns
        -------
        DataArray, dims ("t", "y", "x")
            The same counts (a lazy view when no homography is given), with ``x`` [m]
            down-slope from the first column, ``y`` [m] across, ``t`` [s] from the first
            frame. Attrs keep the file's metadata and add the calibration.

        Raises
        ------
        CalibrationError
            When neither the calibration nor the file gives a frame rate.
        """
        if tuple(frames.dims) != ("t", "y", "x"):
            raise CalibrationError(f"frames must have dims ('t', 'y', 'x'), got {frames.dims}")
        t = self._times(frames)
        if self.homography is not None:
            out, scale = _warp(frames, np.asarray(self.homography), self.m_per_px)
        else:
            out = _orient(frames, self.downslope)
            scale = float(self.m_per_px)
            out = out.assign_coords(
                x=np.arange(out.sizes["x"]) * scale, y=np.arange(out.sizes["y"]) * scale
            )
        out = out.assign_coords(t=t)
        if "frame" in frames.coords:
            out = out.assign_coords(frame=("t", np.asarray(frames["frame"].values)))
        out["t"].attrs.update(units="s", long_name="time")
        out["x"].attrs.update(units="m", long_name="down-slope distance")
        out["y"].attrs.update(units="m", long_name="cross-slope distance")
        attrs = dict(frames.attrs)
        attrs.update(
            fps=float(1.0 / np.median(np.diff(t))) if len(t) > 1 else attrs.get("fps"),
            m_per_px=scale,
            theta_deg=float(self.theta_deg),
            downslope=self.downslope if self.homography is None else "homography",
            g=float(self.g),
            calibrated=1,
        )
        out.attrs = {k: v for k, v in attrs.items() if v is not None}
        out.attrs.setdefault("units", "counts")
        return out

    def _times(self, frames: xr.DataArray) -> np.ndarray:
        n = frames.sizes["t"]
        if "frame" in frames.coords:
            number = np.asarray(frames["frame"].values, dtype=float)
        else:
            number = np.arange(n, dtype=float)
        number = number - number[0] if n else number
        if self.fps is not None:
            return number / float(self.fps)
        file_fps = frames.attrs.get("fps")
        if file_fps:
            return number / float(file_fps)
        src = frames.attrs.get("source", "frames")
        raise CalibrationError(
            f"{src}: the file gives no frame rate; set [camera] fps in experiment.toml"
        )


def _orient(frames: xr.DataArray, downslope: str) -> xr.DataArray:
    """Lazy flips/transposes so that down-slope is +x (pixel coords are dropped)."""
    da = frames.drop_vars([c for c in ("x", "y") if c in frames.coords])
    axis = downslope[1]
    if axis == "y":
        da = da.rename({"x": "_x", "y": "_y"}).rename({"_y": "x", "_x": "y"}).transpose("t", "y", "x")
    if downslope[0] == "-":
        da = da.isel(x=slice(None, None, -1))
    return da


def _homography_scale(h: np.ndarray, shape: tuple[int, int]) -> float:
    """sqrt(|det J|) of the image-to-plane map at the image centre [m px-1]."""
    ny, nx = shape
    c = np.array([(nx - 1) / 2, (ny - 1) / 2])
    pts = np.array([c, c + [1, 0], c + [0, 1]])
    p = _project(h, pts)
    j = np.column_stack([p[1] - p[0], p[2] - p[0]])
    return float(math.sqrt(abs(np.linalg.det(j))))


def _normaliser(pts: np.ndarray) -> np.ndarray:
    """Similarity that moves `pts` to zero mean and RMS distance sqrt(2) (Hartley 1997)."""
    c = pts.mean(axis=0)
    rms = float(np.sqrt(((pts - c) ** 2).sum(axis=1).mean())) or 1.0
    k = math.sqrt(2.0) / rms
    return np.array([[k, 0, -k * c[0]], [0, k, -k * c[1]], [0, 0, 1.0]])


def _project(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    q = np.column_stack([pts, np.ones(len(pts))]) @ h.T
    return q[:, :2] / q[:, 2:3]


def _warp(frames: xr.DataArray, h: np.ndarray, spacing: float | None) -> tuple[xr.DataArray, float]:
    """Resample frames onto a regular plane grid through homography `h` (lazy per chunk)."""
    import cv2
    import dask.array as da

    ny, nx = frames.sizes["y"], frames.sizes["x"]
    scale = float(spacing) if spacing else _homography_scale(h, (ny, nx))
    corners = _project(h, np.array([[0, 0], [nx - 1, 0], [0, ny - 1], [nx - 1, ny - 1]], float))
    x0, y0 = corners.min(axis=0)
    x1, y1 = corners.max(axis=0)
    n_out_x = int(math.floor((x1 - x0) / scale + 1e-6)) + 1  # 1e-6: round-off of exact fits
    n_out_y = int(math.floor((y1 - y0) / scale + 1e-6)) + 1
    # plane grid index (i, j) -> plane metres -> image pixels; warpPerspective wants dst->src
    to_plane = np.array([[scale, 0, x0], [0, scale, y0], [0, 0, 1]])
    dst_to_src = np.linalg.inv(h) @ to_plane

    def kernel(block: np.ndarray) -> np.ndarray:
        out = np.empty((block.shape[0], n_out_y, n_out_x), dtype=block.dtype)
        for k in range(block.shape[0]):  # per frame: OpenCV warps whole images
            out[k] = cv2.warpPerspective(
                block[k], dst_to_src, (n_out_x, n_out_y),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
            )
        return out

    data = frames.data
    if not isinstance(data, da.Array):
        data = da.from_array(np.asarray(data), chunks=(max(1, min(64, frames.sizes["t"])), -1, -1))
    data = data.rechunk({1: -1, 2: -1})
    warped = data.map_blocks(kernel, chunks=(data.chunks[0], (n_out_y,), (n_out_x,)), dtype=data.dtype)
    out = xr.DataArray(
        warped,
        dims=("t", "y", "x"),
        coords={"x": x0 + np.arange(n_out_x) * scale, "y": y0 + np.arange(n_out_y) * scale},
    )
    return out, scale


# ---------------------------------------------------------------------- experiment.toml
@dataclass(frozen=True)
class LaserSetup:
    """The laser-sheet view of an experiment.

    Parameters
    ----------
    phi_deg : float
        Angle between the laser sheet and the plane [degree]; a surface raised by dh moves
        the line down-slope by dh / tan(phi).
    line_row : int or None
        Nominal pixel index of the line on the static layer along the raw image's
        down-slope axis (a column when down-slope is ±x, a row when it is ±y).
    h_s : float or None
        Static-layer thickness [m] when known; otherwise measured against a bare-plane
        reference.
    calibration : Calibration or None
        The laser camera's own calibration when it differs from the top view's.
    """

    phi_deg: float
    line_row: int | None = None
    h_s: float | None = None
    calibration: Calibration | None = None


@dataclass(frozen=True)
class Experiment:
    """Everything an ``experiment.toml`` says (see DESIGN.md)."""

    calibration: Calibration
    material: str | Mapping[str, float] = "sand"
    laser: LaserSetup | None = None
    centreline_row: int | None = None
    source: str = "experiment"

    def rheology(self):
        """The material as a :class:`granimg.theory.Rheology`."""
        from granimg.theory import Rheology

        if isinstance(self.material, str):
            try:
                return Rheology.preset(self.material)
            except (KeyError, ValueError) as exc:
                raise ExperimentError(f"{self.source}: [material] name: {_msg(exc)}") from None
        try:
            return Rheology(**dict(self.material))
        except (TypeError, ValueError) as exc:
            raise ExperimentError(f"{self.source}: [material]: {_msg(exc)}") from None


def _msg(exc: BaseException) -> str:
    return str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)


_KNOWN = {
    "camera": {"fps", "m_per_px", "downslope", "homography"},
    "incline": {"theta_deg", "g"},
    "material": None,  # free-form: a preset name or rheology parameters
    "laser": {"phi_deg", "line_row", "h_s", "m_per_px", "downslope", "fps"},
    "centreline": {"row"},
}


def read_experiment(path: str | Path) -> Experiment:
    """Read an ``experiment.toml``.

    Parameters
    ----------
    path : str or Path
        The file; see DESIGN.md for its tables ([camera], [incline], [material], [laser],
        [centreline]).

    Returns
    -------
    Experiment

    Raises
    ------
    ExperimentError
        Missing file, bad TOML, an unknown table or key, a missing or non-physical value.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ExperimentError(f"{path}: no such experiment file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ExperimentError(f"{path}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentError(f"{path}: not valid TOML: {exc}") from None
    return experiment_from_dict(doc, source=str(path))


def experiment_from_dict(doc: Mapping[str, Any], *, source: str = "experiment") -> Experiment:
    """Build an :class:`Experiment` from the parsed tables of an experiment.toml."""
    for table, value in doc.items():
        if table not in _KNOWN:
            raise ExperimentError(f"{source}: unknown table [{table}]; expected one of {sorted(_KNOWN)}")
        keys = _KNOWN[table]
        if keys is not None:
            if not isinstance(value, Mapping):
                raise ExperimentError(f"{source}: [{table}] must be a table")
            for k in value:
                if k not in keys:
                    raise ExperimentError(f"{source}: unknown key [{table}] {k}; expected {sorted(keys)}")
    camera = doc.get("camera", {})
    incline = doc.get("incline", {})
    if "theta_deg" not in incline:
        raise ExperimentError(f"{source}: [incline] theta_deg is missing")
    try:
        cal = _calibration(camera, incline, source=source)
    except ExperimentError:
        raise
    except CalibrationError as exc:
        raise ExperimentError(str(exc)) from None

    material = doc.get("material", {"name": "sand"})
    if isinstance(material, Mapping) and set(material) == {"name"}:
        material = str(material["name"])
    elif not isinstance(material, Mapping):
        raise ExperimentError(f"{source}: [material] must be a table")

    laser = None
    if "laser" in doc:
        lz = doc["laser"]
        if "phi_deg" not in lz:
            raise ExperimentError(f"{source}: [laser] phi_deg is missing")
        phi = lz["phi_deg"]
        if not isinstance(phi, (int, float)) or not (0 < phi < 90):
            raise ExperimentError(f"{source}: [laser] phi_deg = {phi!r} is outside 0-90 degrees")
        h_s = lz.get("h_s")
        if h_s is not None:
            try:
                _positive("[laser] h_s", h_s, where=source)
            except CalibrationError as exc:
                raise ExperimentError(str(exc)) from None
        line_row = lz.get("line_row")
        if line_row is not None and (not isinstance(line_row, int) or line_row < 0):
            raise ExperimentError(f"{source}: [laser] line_row = {line_row!r} must be a pixel index >= 0")
        lcal = None
        if any(k in lz for k in ("m_per_px", "downslope", "fps")):
            lcam = {k: lz[k] for k in ("m_per_px", "downslope", "fps") if k in lz}
            merged = {**{k: v for k, v in camera.items() if k != "homography"}, **lcam}
            try:
                lcal = _calibration(merged, incline, source=f"{source} [laser]")
            except CalibrationError as exc:
                raise ExperimentError(str(exc)) from None
        laser = LaserSetup(phi_deg=float(phi), line_row=line_row,
                           h_s=None if h_s is None else float(h_s), calibration=lcal)

    row = doc.get("centreline", {}).get("row")
    if row is not None and (not isinstance(row, int) or row < 0):
        raise ExperimentError(f"{source}: [centreline] row = {row!r} must be a pixel index >= 0")
    exp = Experiment(calibration=cal, material=material, laser=laser, centreline_row=row, source=source)
    exp.rheology()  # an unknown preset or a bad parameter is an error of the file, found now
    return exp


def _calibration(camera: Mapping[str, Any], incline: Mapping[str, Any], *, source: str) -> Calibration:
    theta = incline.get("theta_deg")
    if not isinstance(theta, (int, float)) or isinstance(theta, bool):
        raise ExperimentError(f"{source}: [incline] theta_deg = {theta!r} is not a number")
    g = incline.get("g", G)
    fps = camera.get("fps")
    downslope = camera.get("downslope", "+x")
    if downslope not in _DOWNSLOPES:
        raise ExperimentError(
            f"{source}: [camera] downslope = {downslope!r} is not one of {', '.join(_DOWNSLOPES)}"
        )
    try:
        if "homography" in camera:
            hom = camera["homography"]
            if not isinstance(hom, Mapping) or "image" not in hom or "plane" not in hom:
                raise ExperimentError(
                    f"{source}: [camera.homography] needs 'image' and 'plane' lists of [x, y] pairs"
                )
            return dataclasses.replace(
                Calibration.from_points(hom["image"], hom["plane"], theta_deg=theta, fps=fps,
                                        m_per_px=camera.get("m_per_px"), g=g),
                source=source,
            )
        if "m_per_px" not in camera:
            raise ExperimentError(f"{source}: [camera] m_per_px is missing (or give [camera.homography])")
        return Calibration(fps=fps, m_per_px=camera["m_per_px"], theta_deg=theta,
                           downslope=downslope, g=g, source=source)
    except ExperimentError:
        raise
    except CalibrationError as exc:
        msg = str(exc)
        if not msg.startswith(source):
            msg = f"{source}: {msg}"
        # Calibration names its fields; the file's reader wants the table they are in
        for key, table in (("fps", "camera"), ("m_per_px", "camera"), ("g", "incline")):
            msg = msg.replace(f"{source}: {key} = ", f"{source}: [{table}] {key} = ", 1)
        raise ExperimentError(msg) from None
