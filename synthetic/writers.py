"""Writers of footage files in every format granimg reads.

Used by the tests (round trips), by ``fixtures/make_fixtures.py`` and by the synthetic
generator (``synthetic.write_case``). Frames are ``(t, y, x)`` arrays (numpy, dask or
DataArray) of uint8 or uint16 raw counts, top-down rows. Every writer writes to a
temporary file beside the target and renames it into place (``os.replace``), so a reader
never sees a half-written file.
"""

from __future__ import annotations

import contextlib
import os
import struct
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np

__all__ = [
    "bayer_mosaic",
    "pack_10bit",
    "pack_12bit",
    "write_cine",
    "write_mraw",
    "write_sequence",
    "write_tiff_stack",
    "write_video",
]


def _as_frames(frames: Any, *, dtypes: tuple[type, ...] = (np.uint8, np.uint16)) -> np.ndarray:
    """Frames as a C-contiguous numpy array (t, y, x) of one of ``dtypes``."""
    a = np.asarray(getattr(frames, "values", frames))
    if a.ndim == 2:
        a = a[np.newaxis]
    if a.ndim != 3 or a.shape[0] < 1:
        raise ValueError(f"frames must have shape (t, y, x) with t >= 1, got {a.shape}")
    if a.dtype.type not in dtypes:
        raise ValueError(f"frames dtype {a.dtype} not supported; expected one of "
                         f"{', '.join(np.dtype(d).name for d in dtypes)}")
    return np.ascontiguousarray(a)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def _atomic(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_tiff_stack(path: str | Path, frames: Any, *, fps: float | None = None,
                     exposure_s: float | None = None, compression: str | None = None) -> Path:
    """Write a multipage grey TIFF, one page per frame (tifffile, shaped metadata).

    Parameters
    ----------
    path : str or Path
        Target ``.tif``.
    frames : array (t, y, x), uint8 or uint16
        Raw counts, top-down rows.
    fps : float, optional
        Frame rate [s-1], stored in the shaped-metadata JSON (``{"fps": ...}``).
    exposure_s : float, optional
        Exposure [s], stored likewise.
    compression : str, optional
        tifffile compression (e.g. ``"zlib"``); default uncompressed and contiguous, which
        granimg memory-maps.

    Returns
    -------
    Path
        ``path``.
    """
    import tifffile

    a = _as_frames(frames)
    meta: dict[str, Any] = {"axes": "TYX"}
    if fps is not None:
        meta["fps"] = float(fps)
    if exposure_s is not None:
        meta["exposure_s"] = float(exposure_s)
    with _atomic(path) as tmp:
        tifffile.imwrite(tmp, a, photometric="minisblack", metadata=meta, compression=compression)
    return Path(path)


def write_sequence(folder: str | Path, frames: Any, *, ext: str = "png", start: int = 0,
                   digits: int = 5, prefix: str = "frame_") -> list[Path]:
    """Write one numbered image per frame: ``folder/{prefix}{start + i:0{digits}d}.{ext}``.

    Parameters
    ----------
    folder : str or Path
        Created if missing.
    frames : array (t, y, x), uint8 or uint16
        Raw counts. BMP and JPEG hold uint8 only.
    ext : {"png", "tif", "tiff", "bmp", "jpg", "jpeg"}
        PNG, TIFF, BMP are lossless; JPEG is lossy (quality 95), use it only to test the
        reader, never for known-answer pixels.
    start, digits, prefix
        Numbering of the files.

    Returns
    -------
    list of Path
        The files written, in frame order.
    """
    import cv2
    import tifffile

    a = _as_frames(frames)
    ext = ext.lower().lstrip(".")
    if ext not in ("png", "tif", "tiff", "bmp", "jpg", "jpeg"):
        raise ValueError(f"ext={ext!r}: expected png, tif, tiff, bmp, jpg or jpeg")
    if ext in ("bmp", "jpg", "jpeg") and a.dtype != np.uint8:
        raise ValueError(f"ext={ext!r} holds 8-bit images only; frames are {a.dtype}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i, img in enumerate(a):
        target = folder / f"{prefix}{start + i:0{digits}d}.{ext}"
        with _atomic(target) as tmp:
            if ext in ("tif", "tiff"):
                tifffile.imwrite(tmp, img, photometric="minisblack")
            else:
                params = [cv2.IMWRITE_JPEG_QUALITY, 95] if ext in ("jpg", "jpeg") else []
                ok, buf = cv2.imencode("." + ext, img, params)
                if not ok:
                    raise OSError(f"{target}: OpenCV could not encode the frame")
                tmp.write_bytes(buf.tobytes())
        out.append(target)
    return out


def pack_12bit(values: np.ndarray) -> np.ndarray:
    """Pack 12-bit values, 2 in 3 bytes, most significant bits first (inverse of
    ``granimg.io._common.unpack_12bit``). ``values`` (k, n) with n even -> (k, 3n/2) uint8."""
    v = np.asarray(values, dtype=np.uint16)
    if v.size and int(v.max()) > 0xFFF:
        raise ValueError(f"values up to {int(v.max())} do not fit in 12 bits")
    k = v.shape[0]
    p = v.reshape(k, -1, 2)
    out = np.empty((k, p.shape[1], 3), dtype=np.uint8)
    out[..., 0] = p[..., 0] >> 4
    out[..., 1] = ((p[..., 0] & 0x0F) << 4) | (p[..., 1] >> 8)
    out[..., 2] = p[..., 1] & 0xFF
    return out.reshape(k, -1)


def pack_10bit(codes: np.ndarray) -> np.ndarray:
    """Pack 10-bit codes, 4 in 5 bytes, most significant bits first. (k, n) -> (k, 5n/4) uint8."""
    c = np.asarray(codes, dtype=np.uint16)
    if c.size and int(c.max()) > 0x3FF:
        raise ValueError(f"codes up to {int(c.max())} do not fit in 10 bits")
    k = c.shape[0]
    p = c.reshape(k, -1, 4)
    out = np.empty((k, p.shape[1], 5), dtype=np.uint8)
    out[..., 0] = p[..., 0] >> 2
    out[..., 1] = ((p[..., 0] & 0x03) << 6) | (p[..., 1] >> 4)
    out[..., 2] = ((p[..., 1] & 0x0F) << 4) | (p[..., 2] >> 6)
    out[..., 3] = ((p[..., 2] & 0x3F) << 2) | (p[..., 3] >> 8)
    out[..., 4] = p[..., 3] & 0xFF
    return out.reshape(k, -1)


def _encode_linear_10bit(frames: np.ndarray) -> np.ndarray:
    """12-bit linear counts -> the 10-bit codes whose table value they are (exact only)."""
    from granimg.io.cine import LINEARISE_10BIT

    inverse = np.full(4096, -1, dtype=np.int32)
    # first code of each value (the table repeats some values; any code decodes the same)
    values, first = np.unique(LINEARISE_10BIT, return_index=True)
    inverse[values] = first
    if int(frames.max()) > 4095:
        raise ValueError("packing='10bit' needs 12-bit linear counts (<= 4095)")
    codes = inverse[frames]
    if np.any(codes < 0):
        bad = int(frames[codes < 0][0])
        raise ValueError(f"packing='10bit': value {bad} is not in the 10-bit linearisation table; "
                         "pass LINEARISE_10BIT[codes] to round-trip exactly")
    return codes.astype(np.uint16)


#: 2x2 colour patterns by name (top row, second row; R, G, B = 0, 1, 2)
BAYER_PATTERNS = {
    "RGGB": ((0, 1), (1, 2)),
    "GBRG": ((1, 2), (0, 1)),
    "GRBG": ((1, 0), (2, 1)),
    "BGGR": ((2, 1), (1, 0)),
}


def bayer_mosaic(rgb: Any, pattern: str) -> np.ndarray:
    """Sample colour frames through a Bayer colour filter array.

    Parameters
    ----------
    rgb : array (t, y, x, 3) or (y, x, 3)
        Top-down R, G, B counts (any integer or float dtype; the result keeps it).
    pattern : {"RGGB", "GBRG", "GRBG", "BGGR"}
        The colours of the top-left 2x2 block, row by row (the top-down image's).

    Returns
    -------
    ndarray (t, y, x)
        Each pixel's one colour: ``mosaic[..., i, j] = rgb[..., i, j, c(i % 2, j % 2)]``.
    """
    a = np.asarray(getattr(rgb, "values", rgb))
    if a.ndim == 3:
        a = a[np.newaxis]
    if a.ndim != 4 or a.shape[-1] != 3:
        raise ValueError(f"rgb must have shape (t, y, x, 3), got {a.shape}")
    try:
        cells = BAYER_PATTERNS[pattern.upper()]
    except KeyError:
        raise ValueError(f"pattern={pattern!r}: expected one of {', '.join(BAYER_PATTERNS)}") from None
    out = np.empty(a.shape[:3], dtype=a.dtype)
    for dy in (0, 1):
        for dx in (0, 1):
            out[:, dy::2, dx::2] = a[:, dy::2, dx::2, cells[dy][dx]]
    return out


def _time64(t: float) -> tuple[int, int]:
    """Seconds since 1970 UTC -> TIME64 (fraction u32 x 2**-32 s, seconds u32)."""
    sec = int(np.floor(t))
    frac = int(round((t - sec) * 2.0**32))
    if frac >= 2**32:
        sec, frac = sec + 1, frac - 2**32
    return frac, sec


def write_cine(
    path: str | Path,
    frames: Any,
    *,
    fps: float,
    bit_depth: int | None = None,
    packing: Literal["10bit", "12bit"] | None = None,
    first_image_no: int = 0,
    exposure_s: float | None = None,
    trigger_time: datetime | float | None = None,
    black_level: int | None = None,
    white_level: int | None = None,
    cfa: int | None = None,
) -> Path:
    """Write a Phantom .cine (grey, colour, or raw Bayer) following the Vision Research file layout.

    File header (Version 1, 64-bit image offsets), BITMAPINFOHEADER (positive height:
    bottom-up rows for uncompressed data), SETUP with ``Length``, ``FrameRate``,
    ``RealBPP``, ``ShutterNs``, ``BlackLevel``/``WhiteLevel`` and the exact ``dFrameRate``,
    tagged blocks 1002 (TIME64 per frame) and 1003 (exposure per frame, x 2**-32 s), the
    offset table, then per image an 8-byte annotation (size, image bytes) and the pixels.

    Parameters
    ----------
    path : str or Path
        Target ``.cine``.
    frames : array (t, y, x) or (t, y, x, 3), uint8 or uint16
        Top-down raw counts; a last axis of 3 is R, G, B (a colour cine: biBitCount 24 or
        48, stored B, G, R bottom-up, uncompressed only). For ``packing="12bit"``: values
        < 4096. For
        ``packing="10bit"``: 12-bit linear counts that are values of
        ``granimg.io.cine.LINEARISE_10BIT`` (so the file round-trips exactly).
    fps : float
        Frame rate [s-1]; stored exactly in ``dFrameRate`` (``FrameRate`` gets it rounded).
    bit_depth : int, optional
        ``RealBPP`` (bits used); default 8 for uint8, 12 when packed, else 16.
    packing : {None, "10bit", "12bit"}
        biCompression 0 (uncompressed), 256 (packed 10-bit) or 1024 (packed 12-bit);
        packed images are written top-down (see granimg.io.cine).
    first_image_no : int
        ``FirstImageNo``: number of the first frame (negative for pre-trigger frames).
    exposure_s : float, optional
        Exposure [s]; default 1 / fps.
    trigger_time : datetime or float, optional
        UTC trigger time (aware datetime, or seconds since 1970); default 2020-01-01T00:00Z.
    black_level, white_level : int, optional
        SETUP levels; default 0 and 2**bit_depth - 1.
    cfa : int, optional
        A raw Bayer cine: ``frames`` (t, y, x) are the sensor's mosaic (e.g. from
        :func:`bayer_mosaic`, top-down rows), written like grey frames (any ``packing``)
        under file-header ``Compression`` 2, with this SETUP ``CFA`` code (3 GB/RG,
        4 RG/GB, 5 GR/BG, 6 BG/GR, 1/2 VRI; high bits: grey-head flags). Default: 0 in
        SETUP ``CFA`` and ``Compression`` 0.

    Returns
    -------
    Path
    """
    rgb = np.asarray(getattr(frames, "values", frames))
    colour = rgb.ndim == 4 and rgb.shape[-1] == 3
    if colour and cfa is not None:
        raise ValueError("cfa= writes a raw Bayer mosaic (t, y, x), not R, G, B frames")
    a = _as_frames(rgb[..., 0] if colour else frames)
    if not (fps > 0 and np.isfinite(fps)):
        raise ValueError(f"fps={fps!r} must be positive")
    n, ny, nx = a.shape
    if colour:
        if packing is not None:
            raise ValueError("colour frames are written uncompressed only (packing=None)")
        word = a.dtype.itemsize
        bit_count, comp, default_bits = 24 * word, 0, 8 * word
        bgr = np.ascontiguousarray(rgb[:, ::-1, :, ::-1]).astype(f"<u{word}")
        pix = bgr.reshape(n, -1).view(np.uint8)
    elif packing is None:
        bit_count = 8 if a.dtype == np.uint8 else 16
        comp = 0
        pix = a[:, ::-1, :].astype(f"<u{bit_count // 8}").reshape(n, -1).view(np.uint8)
        default_bits = bit_count
    elif packing in ("10bit", "12bit"):
        if a.dtype != np.uint16:
            raise ValueError(f"packing={packing!r} needs uint16 frames, got {a.dtype}")
        bit_count, default_bits = 16, 12
        flat = a.reshape(n, -1)
        if packing == "12bit":
            if (ny * nx) % 2:
                raise ValueError("packing='12bit' needs an even number of pixels per frame")
            comp, pix = 1024, pack_12bit(flat)
        else:
            if (ny * nx) % 4:
                raise ValueError("packing='10bit' needs a multiple of 4 pixels per frame")
            comp, pix = 256, pack_10bit(_encode_linear_10bit(flat))
    else:
        raise ValueError(f"packing={packing!r}: expected None, '10bit' or '12bit'")
    bits = int(bit_depth or default_bits)
    exposure_s = float(exposure_s) if exposure_s is not None else 1.0 / fps
    if isinstance(trigger_time, datetime):
        if trigger_time.tzinfo is None:
            raise ValueError("trigger_time must be timezone-aware (UTC)")
        trig = trigger_time.timestamp()
    else:
        trig = float(trigger_time) if trigger_time is not None else datetime(2020, 1, 1, tzinfo=UTC).timestamp()
    black = 0 if black_level is None else int(black_level)
    white = 2**bits - 1 if white_level is None else int(white_level)

    from granimg.io.cine import SETUP, SETUP_LENGTH

    img_bytes = pix.shape[1]
    off_bih, off_setup = 44, 84
    setup = bytearray(SETUP_LENGTH)
    struct.pack_into("<HH", setup, 0, min(int(round(fps)), 0xFFFF), 0)  # obsolete 16-bit fields
    setup[SETUP["Mark"]:SETUP["Mark"] + 2] = b"ST"
    struct.pack_into("<H", setup, SETUP["Length"], SETUP_LENGTH)
    struct.pack_into("<I", setup, SETUP["FrameRate"], int(round(fps)))
    struct.pack_into("<I", setup, SETUP["RealBPP"], bits)
    struct.pack_into("<I", setup, SETUP["ShutterNs"], int(round(exposure_s * 1e9)))
    desc = b"granimg synthetic.writers.write_cine"
    setup[SETUP["Description"]:SETUP["Description"] + len(desc)] = desc
    struct.pack_into("<ii", setup, SETUP["BlackLevel"], black, white)
    struct.pack_into("<I", setup, SETUP["CFA"], int(cfa or 0) & 0xFFFFFFFF)
    struct.pack_into("<d", setup, SETUP["dFrameRate"], float(fps))
    times = np.array([_time64(trig + (first_image_no + i) / fps) for i in range(n)], dtype="<u4")
    block_time = struct.pack("<IHH", 8 + 8 * n, 1002, 0) + times.tobytes()
    exp_u32 = np.full(n, min(int(round(exposure_s * 2.0**32)), 2**32 - 1), dtype="<u4")
    block_exp = struct.pack("<IHH", 8 + 4 * n, 1003, 0) + exp_u32.tobytes()
    off_offsets = off_setup + SETUP_LENGTH + len(block_time) + len(block_exp)
    first_image = off_offsets + 8 * n
    stride = 8 + img_bytes
    offsets = (first_image + stride * np.arange(n, dtype=np.int64)).astype("<i8")
    tfrac, tsec = _time64(trig)
    header = struct.pack("<2sHHHiIiIIIIII", b"CI", 44, 0 if cfa is None else 2, 1, int(first_image_no), n,
                         int(first_image_no), n, off_bih, off_setup, off_offsets, tfrac, tsec)
    bih = struct.pack("<IiiHHIIiiII", 40, nx, ny, 1, bit_count, comp, img_bytes, 0, 0, 0, 2**bits)
    with _atomic(path) as tmp, open(tmp, "wb") as fh:
        fh.write(header + bih + bytes(setup) + block_time + block_exp + offsets.tobytes())
        annotation = struct.pack("<II", 8, img_bytes)
        for row in pix:
            fh.write(annotation)
            fh.write(row.tobytes())
    return Path(path)


def _cihx_xml(fields: dict[str, Any]) -> bytes:
    """A minimal .cihx XML document with the fields granimg.io.mraw reads."""
    root = ET.Element("cih")
    tree = {
        "fileInfo": {"version": "1.0"},
        "imageFileInfo": {"fileFormat": "MRaw"},
        "imageDataInfo": {
            "resolution": {"width": fields["width"], "height": fields["height"]},
            "colorInfo": {"type": "Mono", "bit": fields["bit"]},
            "effectiveBit": {"depth": fields["effective_bit"], "side": "Lower"},
        },
        "frameInfo": {"totalFrame": fields["frames"], "startFrame": fields["start"]},
        "recordInfo": {"recordRate": fields["fps"], "shutterSpeed": fields["shutter_rate"],
                       "shutterSpeedNsec": fields["shutter_ns"]},
        "deviceInfo": {"deviceName": "granimg synthetic.writers.write_mraw"},
    }

    def build(parent: ET.Element, node: dict[str, Any]) -> None:
        for k, v in node.items():
            el = ET.SubElement(parent, k)
            if isinstance(v, dict):
                build(el, v)
            else:
                el.text = str(v)

    build(root, tree)
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8")


def write_mraw(
    path: str | Path,
    frames: Any,
    *,
    fps: float,
    bit: Literal[8, 12, 16] = 16,
    effective_bit: int | None = None,
    header: Literal["cihx", "cih"] = "cihx",
    start_frame: int = 0,
    exposure_s: float | None = None,
) -> Path:
    """Write a Photron .mraw and its header (``.cihx`` XML or ``.cih`` text) beside it.

    Parameters
    ----------
    path : str or Path
        Target ``.mraw``; the header goes to the same stem with ``.cihx`` or ``.cih``.
    frames : array (t, y, x)
        uint8 for ``bit=8``; uint16 for 16 (little-endian words) and 12 (values < 4096,
        packed 2 pixels in 3 bytes, most significant bits first).
    fps : float
        Record rate [s-1] (Photron stores an integer for most cameras; any float is written).
    effective_bit : int, optional
        Effective bits (default: ``bit``), side "Lower".
    header : {"cihx", "cih"}
        Header flavour.
    start_frame : int
        Number of the first frame.
    exposure_s : float, optional
        Shutter [s]; default 1 / fps.

    Returns
    -------
    Path
        The ``.mraw``.
    """
    a = _as_frames(frames)
    n, ny, nx = a.shape
    if bit == 8:
        if a.dtype != np.uint8:
            raise ValueError(f"bit=8 needs uint8 frames, got {a.dtype}")
        data = a.reshape(n, -1)
    elif bit == 16:
        data = a.astype("<u2").reshape(n, -1).view(np.uint8)
    elif bit == 12:
        if a.dtype != np.uint16 or (ny * nx) % 2:
            raise ValueError("bit=12 needs uint16 frames with an even number of pixels")
        data = pack_12bit(a.reshape(n, -1))
    else:
        raise ValueError(f"bit={bit!r}: expected 8, 12 or 16")
    if header not in ("cihx", "cih"):
        raise ValueError(f"header={header!r}: expected 'cihx' or 'cih'")
    exposure_s = float(exposure_s) if exposure_s is not None else 1.0 / fps
    fps_text = f"{fps:g}" if float(fps) != int(fps) else str(int(fps))
    fields = dict(width=nx, height=ny, frames=n, bit=bit, effective_bit=effective_bit or bit,
                  fps=fps_text, start=int(start_frame), shutter_rate=f"{1.0 / exposure_s:g}",
                  shutter_ns=int(round(exposure_s * 1e9)))
    path = Path(path)
    if header == "cihx":
        preamble = b"!!! This file can not be edited. !!!"
        head = preamble.ljust(356, b"\0") + _cihx_xml(fields) + b"\r\n"
    else:
        lines = [
            "#Camera Information Header",
            f"Record Rate(fps) : {fields['fps']}",
            f"Shutter Speed(s) : 1/{fields['shutter_rate']}",
            f"Total Frame : {n}",
            f"Start Frame : {int(start_frame)}",
            f"Image Width : {nx}",
            f"Image Height : {ny}",
            "Color Type : Mono",
            f"Color Bit : {bit}",
            "File Format : MRaw",
            f"EffectiveBit Depth : {fields['effective_bit']}",
            "EffectiveBit Side : Lower",
            "Camera Type : granimg synthetic.writers.write_mraw",
        ]
        head = ("\r\n".join(lines) + "\r\n").encode("ascii")
    with _atomic(path.with_suffix("." + header)) as tmp:
        tmp.write_bytes(head)
    with _atomic(path) as tmp, open(tmp, "wb") as fh:
        fh.writelines(row.tobytes() for row in data)
    return path


def write_video(path: str | Path, frames: Any, *, fps: float) -> Path:
    """Write a grey video with PyAV, losslessly where the container allows.

    ``.avi`` and ``.mkv``: FFV1 (lossless), ``gray`` or ``gray16le`` for uint16 frames.
    ``.mp4`` and ``.mov``: H.264 ``gray`` at ``qp=0`` (lossless luma; uint8 only; granimg
    reads the luma plane as stored, so the frames round-trip exactly, but players that
    convert to RGB show limited-range levels). No other losses: the rate is stored as the
    nearest fraction with denominator <= 1001 (e.g. 29.97 -> 30000/1001).

    Parameters
    ----------
    path : str or Path
        Target; the extension picks the container.
    frames : array (t, y, x), uint8 (or uint16 for .avi/.mkv)
    fps : float
        Rate written into the container [s-1] (a playback rate to any reader).

    Returns
    -------
    Path
    """
    from fractions import Fraction

    import av

    a = _as_frames(frames)
    path = Path(path)
    ext = path.suffix.lower()
    if ext in (".avi", ".mkv"):
        codec, pix, options = "ffv1", ("gray" if a.dtype == np.uint8 else "gray16le"), {}
    elif ext in (".mp4", ".mov"):
        if a.dtype != np.uint8:
            raise ValueError(f"{path}: {ext} is written with 8-bit H.264; use .avi/.mkv for uint16 frames")
        codec, pix, options = "libx264", "gray", {"qp": "0", "preset": "ultrafast"}
    else:
        raise ValueError(f"{path}: extension {ext!r} not supported (use .avi, .mkv, .mp4, .mov)")
    if not (fps > 0 and np.isfinite(fps)):
        raise ValueError(f"fps={fps!r} must be positive")
    rate = Fraction(float(fps)).limit_denominator(1001)
    n, ny, nx = a.shape
    with _atomic(path) as tmp:
        container = av.open(str(tmp), mode="w", format={".avi": "avi", ".mkv": "matroska",
                                                        ".mp4": "mp4", ".mov": "mov"}[ext])
        try:
            stream = container.add_stream(codec, rate=rate)
            stream.width, stream.height, stream.pix_fmt = nx, ny, pix
            stream.options = options
            for img in a:
                frame = av.VideoFrame.from_ndarray(img, format=pix)
                for packet in stream.encode(frame):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
        finally:
            container.close()
    return path
