"""Photron ``.mraw`` with its ``.cih`` (text) or ``.cihx`` (XML) header.

Written from the format's facts (../shared/footage/FORMATS.md): the ``.mraw`` is the frames
one after another with no header or padding; 8-bit, 16-bit little-endian words, or 12-bit
packed (2 pixels in 3 bytes, most significant bits first). The header beside it (same
stem) gives size, frame count, bit depth, effective bits, rate and shutter. 8/16-bit data
are memory-mapped; 12-bit packed data are unpacked chunk by chunk.

Colour MRAW (``.cih`` ``Color Type`` or ``.cihx`` ``imageDataInfo/colorInfo/type`` other
than Mono) is refused with a FootageError: how Photron stores colour frames (a raw Bayer
mosaic at 8/12/16 bits and its pattern, or interleaved RGB and its channel and byte order)
is not stated by any public reader or document we could find (pyMRAW and the other public
readers handle mono only), and a guessed layout would give wrong pixels silently.
"""

from __future__ import annotations

import functools
import warnings
import xml.etree.ElementTree as ET
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from granimg.errors import FootageError, FootageWarning
from granimg.io._common import MappedFrames, check_span, decode_plain, to_dataarray, unpack_12bit
from granimg.io._registry import register

__all__ = ["MrawReader", "find_header", "read_cih", "read_cihx"]


def find_header(path: Path) -> tuple[Path, Path]:
    """(mraw, header) for a path to either file; the header is ``.cihx`` or ``.cih``."""
    stem = path.with_suffix("")
    mraw = path if path.suffix.lower() == ".mraw" else _sibling(stem, (".mraw", ".MRAW"))
    if mraw is None:
        raise FootageError(f"{path}: no .mraw file beside the header")
    header = path if path.suffix.lower() in (".cih", ".cihx") else _sibling(stem, (".cihx", ".CIHX", ".cih", ".CIH"))
    if header is None:
        raise FootageError(f"{path}: no .cih or .cihx header beside the .mraw (expected {stem}.cihx or {stem}.cih)")
    return mraw, header


def _sibling(stem: Path, suffixes: tuple[str, ...]) -> Path | None:
    for s in suffixes:
        p = stem.with_suffix(s)
        if p.is_file():
            return p
    return None


def _number(text: str | None, *, where: str, key: str) -> float | None:
    """A number from header text; ``1/200000`` fractions allowed; None if empty."""
    if text is None or not text.strip():
        return None
    t = text.strip()
    try:
        return float(Fraction(t)) if "/" in t else float(t)
    except (ValueError, ZeroDivisionError):
        raise FootageError(f"{where}: {key} = {t!r} is not a number") from None


def read_cih(path: Path) -> dict[str, Any]:
    """Fields of a text ``.cih`` header (``Key : Value`` lines) in the common vocabulary."""
    text = path.read_bytes().decode("latin-1")
    kv: dict[str, str] = {}
    for line in text.splitlines():
        if ":" in line and not line.lstrip().startswith("#"):
            k, v = line.split(":", 1)
            kv[k.strip()] = v.strip()
    where = str(path)

    def num(key: str) -> float | None:
        return _number(kv.get(key), where=where, key=key)

    shutter = num("Shutter Speed(s)")
    return {
        "width": num("Image Width"),
        "height": num("Image Height"),
        "frames": num("Total Frame"),
        "bit": num("Color Bit"),
        "effective_bit": num("EffectiveBit Depth"),
        "effective_side": kv.get("EffectiveBit Side"),
        "fps": num("Record Rate(fps)"),
        # "Shutter Speed(s)" is 1/200000 (a time) or 200000 (a rate, as the cihx gives it)
        "exposure_s": (shutter if shutter is not None and shutter < 1 else (1 / shutter if shutter else None)),
        "start_frame": num("Start Frame"),
        "colour": kv.get("Color Type", "Mono"),
        "file_format": kv.get("File Format"),
        "camera": kv.get("Camera Type") or kv.get("Camera Name"),
    }


def read_cihx(path: Path) -> dict[str, Any]:
    """Fields of an XML ``.cihx`` header (binary preamble, then ``<cih>...</cih>``)."""
    raw = path.read_bytes()
    start, end = raw.find(b"<cih>"), raw.rfind(b"</cih>")
    if start < 0 or end < 0:
        raise FootageError(f"{path}: no <cih> XML document in the .cihx header")
    try:
        root = ET.fromstring(raw[start:end + len(b"</cih>")])
    except ET.ParseError as exc:
        raise FootageError(f"{path}: malformed .cihx XML ({exc})") from None
    where = str(path)

    def num(xpath: str) -> float | None:
        el = root.find(xpath)
        return _number(el.text if el is not None else None, where=where, key=xpath)

    def text(xpath: str) -> str | None:
        el = root.find(xpath)
        return el.text.strip() if el is not None and el.text else None

    ns = num("recordInfo/shutterSpeedNsec")
    rate = num("recordInfo/shutterSpeed")
    return {
        "width": num("imageDataInfo/resolution/width"),
        "height": num("imageDataInfo/resolution/height"),
        "frames": num("frameInfo/totalFrame"),
        "bit": num("imageDataInfo/colorInfo/bit"),
        "effective_bit": num("imageDataInfo/effectiveBit/depth"),
        "effective_side": text("imageDataInfo/effectiveBit/side"),
        "fps": num("recordInfo/recordRate"),
        "exposure_s": ns * 1e-9 if ns else (1.0 / rate if rate else None),
        "start_frame": num("frameInfo/startFrame"),
        "colour": text("imageDataInfo/colorInfo/type") or "Mono",
        "file_format": text("imageFileInfo/fileFormat"),
        "camera": text("deviceInfo/deviceName") or text("basicInfo/cameraName"),
    }


class MrawReader:
    """Photron MRAW (``.mraw`` + ``.cih``/``.cihx``)."""

    name = "mraw"
    extensions = (".mraw", ".cih", ".cihx")
    description = "Photron MRAW with .cih/.cihx header: mono 8/16-bit (memory-mapped), packed 12-bit"

    def can_read(self, path: Path) -> bool:
        return path.suffix.lower() in self.extensions and path.is_file()

    def open(self, path: Path, *, chunks: int | None = None, fps: float | None = None,
             allow_gaps: bool = False, scale: bool = False) -> xr.DataArray:
        mraw, header = find_header(Path(path))
        h = read_cihx(header) if header.suffix.lower() == ".cihx" else read_cih(header)
        for key in ("width", "height", "frames", "bit"):
            if h[key] is None or h[key] <= 0 or h[key] != int(h[key]):
                raise FootageError(f"{header}: header gives {key} = {h[key]!r}; expected a positive integer")
        nx, ny, n, bit = int(h["width"]), int(h["height"]), int(h["frames"]), int(h["bit"])
        if str(h["colour"]).strip().lower() not in ("mono", "monochrome", "b/w"):
            raise FootageError(f"{header}: colour type {h['colour']!r}; only mono MRAW is supported (the layout of "
                               "colour frames, raw Bayer or RGB, is not established; export mono or TIFF from PFV)")
        if h["file_format"] and h["file_format"].strip().lower() != "mraw":
            raise FootageError(f"{header}: file format {h['file_format']!r}, expected MRaw")
        if bit == 8:
            dtype, frame_bytes = np.uint8, ny * nx
            decode = functools.partial(decode_plain, file_dtype="|u1")
        elif bit == 16:
            dtype, frame_bytes = np.uint16, ny * nx * 2
            decode = functools.partial(decode_plain, file_dtype="<u2")
        elif bit == 12:
            if (ny * nx) % 2:
                raise FootageError(f"{header}: packed 12-bit frames need an even pixel count, got {nx}x{ny}")
            dtype, frame_bytes = np.uint16, ny * nx * 3 // 2
            decode = _decode_packed12
        else:
            raise FootageError(f"{header}: Color Bit = {bit}; supported: 8, 12 (packed), 16")
        size = mraw.stat().st_size
        what = f"{n} frames of {nx}x{ny} at {bit} bits"
        check_span(mraw, 0, n * frame_bytes, size, what)
        extra = size - n * frame_bytes
        if extra % frame_bytes:  # the .mraw is whole frames, no padding: the size is wrong
            raise FootageError(
                f"{mraw}: {size} bytes is not a whole number of the frames of {header.name} "
                f"({nx}x{ny} at {bit} bits, {frame_bytes} bytes each): the header does not "
                "match this .mraw")
        if extra:
            warnings.warn(
                f"{mraw}: holds {size // frame_bytes} frames but {header.name} gives Total Frame "
                f"{n}; only the first {n} are read", FootageWarning, stacklevel=3)
        effective = int(h["effective_bit"]) if h["effective_bit"] else bit
        side = (h["effective_side"] or "Lower").strip()
        bit_depth = effective if side.lower() == "lower" or effective == bit else bit
        rate = h["fps"] if h["fps"] and h["fps"] > 0 else None
        start = int(h["start_frame"] or 0)
        row_bits = nx * bit  # a band of rows is read alone when rows start on whole bytes
        source = MappedFrames(mraw, frame_bytes * np.arange(n, dtype=np.int64), frame_bytes, (ny, nx), dtype,
                              decode, row_bytes=row_bits // 8 if row_bits % 8 == 0 else None)
        return to_dataarray(
            source,
            path=mraw,
            format=self.name,
            fps=fps or rate,
            file_fps=rate,
            frame_numbers=start + np.arange(n, dtype=np.int64),
            bit_depth=bit_depth,
            exposure_s=h["exposure_s"],
            chunks=chunks,
            scale=(0.0, float(2**bit_depth - 1)) if scale else None,
            metadata={
                "header": str(header),
                "color_bit": bit,
                "effective_bit_depth": effective,
                "effective_bit_side": side,
                "camera": h["camera"],
                "extra_bytes": size - n * frame_bytes or None,
            },
        )


def _decode_packed12(raw: np.ndarray, frame_shape: tuple[int, int]) -> np.ndarray:
    ny, nx = frame_shape
    return unpack_12bit(raw, ny * nx).reshape(raw.shape[0], ny, nx)


register(MrawReader())
