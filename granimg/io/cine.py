"""Phantom ``.cine`` files (Vision Research), read from the published file-format layout.

Layout (little-endian; see the "Cine File Format" manual and ../shared/footage/FORMATS.md):
a 44-byte file header (``CI``, counts, FirstImageNo, offsets of the bitmap header, SETUP
and the image-offset table, TriggerTime), a 40-byte BITMAPINFOHEADER, SETUP (its u16
``Length`` at +0x8E says how much of it the file has), tagged blocks from
``OffSetup + Length`` to the offset table (1002: TIME64 per frame, 1003: u32 exposure per
frame x 2**-32 s), the offset table (``ImageCount`` i64, i32 for Version 0), and at each
offset a u32 ``AnnotationSize``, the annotation (its last u32 is the image's byte size)
and the pixels.

Pixels are read through a numpy.memmap per chunk. Uncompressed images are stored
bottom-up and are flipped to top-down; packed images (biCompression 256: 10-bit, 4 pixels
in 5 bytes, linearised to 12-bit through the manual's table; 1024: 12-bit, 2 pixels in
3 bytes, most significant bits first) are taken top-down, as the manual's packed formats
carry no row-order flag (an assumption: no real packed file was available to check it).
Colour images (biBitCount 24 or 48: B, G, R per pixel, 8 or 16 bits each, as in a Windows
DIB) are read as grey: the ITU-R BT.601 luma 0.299 R + 0.587 G + 0.114 B, rounded to the
file's 8/16-bit words (the measurements need intensity only; no real colour file was
available to check the channel order). Every size and offset is checked against the file's
length before anything is mapped.

Raw Bayer cines (file header ``Compression`` = 2, "uninterpolated colour image": the
sensor's colour-filter mosaic, one 8/16-bit or packed 10/12-bit word per pixel, stored
like grey images) are read as grey. The facts relied on, and where they come from:

* ``Compression`` 0 is grey or RGB, 1 LEAD JPEG, 2 uninterpolated (the ``CFA`` field tells
  the colour order): the manual's CINEFILEHEADER, as FFmpeg's ``libavformat/cinedec.c``
  quotes it (``CC_RGB``, ``CC_LEAD``, ``CC_UNINT``).
* ``CFA`` is the u32 at SETUP + 0x328, after ``RecordingTimeZone`` (Vision Research's
  ``PhInt.h`` SETUP structure, shipped with the Phantom SDK; FFmpeg and pims read it at the
  same place; checked on the real ``cine_781.cine``: ``FrameRate`` 90000 at 0x300,
  ``RealBPP`` 12 at 0x380, ``CFA`` 0 on its grey camera). Only its low byte is the code
  (the SDK's ``CFA_MASK`` = 0xFF): 0 grey, 1 VRI (gbrg/rggb), 2 VRIV6 (bggr/grbg),
  3 Bayer GB/RG, 4 BayerFlip RG/GB (SDK ``PhConConst``, ``PhInt.h``, FFmpeg, pims), 5 GR/BG
  and 6 BG/GR (later manuals, as the Rust ``cine`` readers quote version 3.11.11.806).
  The high nibble flags multi-head images whose top-left / top-right / bottom-left /
  bottom-right head is grey (0x80000000, 0x40000000, 0x20000000, 0x10000000).
* The pattern's phase against the stored rows is not stated in the manual text available
  to us: FFmpeg and pycine apply it to the image after turning it top-down, but their
  rules for when a file is bottom-up disagree (FFmpeg follows ``bFlipV`` at SETUP + 0x2F8;
  pims, whose frames the real file's reference hashes are, follows the sign of
  ``biHeight``: checked, FFmpeg 8 (libavformat 62) through PyAV returns ``cine_781.cine``, ``bFlipV`` = 1,
  in the stored row order, upside down against the reference), and a one-row shift turns
  GB/RG into RG/GB. (FFmpeg does read this module's synthetic raw Bayer files as the
  writer meant them: ``test_raw_bayer_writer_read_by_ffmpeg``.) So the grey read here does not depend on the
  phase: every pixel becomes the 3x3 binomial mean ``[1 2 1]^T [1 2 1] / 16`` of the
  mosaic, which at any site of any 2x2 Bayer phase weighs the colours exactly
  R/4 + G/2 + B/4 (the filter's zeros at the half-sampling frequencies remove the mosaic's
  colour carriers), centred on the pixel (a 2x2 mean would shift the image by half a
  pixel), with mirrored borders (``reflect-101`` keeps the phase). Measured on a
  synthetic colour scene of discs (PSF sigma 0.6 / 1.0 px): rms error against the true
  grey 38.8 / 18.9 counts of 3000, against 33.7 / 16.2 for OpenCV's demosaicing with the
  right phase and 95 / 89 with the phase off by one row
  (``tests/test_io_cine.py::test_bayer_grey_against_demosaicing``). The pattern and its
  code are kept in the attrs (``cine_colour``, ``cine_cfa``).
  Mixed grey/colour multi-head images, unknown codes, and colour (24/48-bit) or JPEG data
  are refused with a FootageError.
"""

from __future__ import annotations

import functools
import os
import struct
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from granimg.errors import FootageError
from granimg.io._common import (
    MappedFrames,
    check_span,
    decode_colour,
    decode_plain,
    to_dataarray,
    unpack_10bit,
    unpack_12bit,
)
from granimg.io._registry import register

__all__ = ["LINEARISE_10BIT", "SETUP", "CineHeader", "CineReader", "read_cine_header"]

FILE_HEADER = struct.Struct("<2sHHHiIiIIIIII")  # ... TriggerTime as (fraction u32, seconds u32)
BITMAP_HEADER = struct.Struct("<IiiHHIIiiII")

#: byte offsets of the SETUP fields read here, from the start of SETUP (manual; FORMATS.md)
SETUP = {
    "Mark": 0x8C,          # 2 bytes "ST"
    "Length": 0x8E,        # u16
    "FrameRate": 0x300,    # u32, integer frames per second
    "RealBPP": 0x380,      # u32, bits used in each pixel word
    "ShutterNs": 0x620,    # u32 [ns]
    "Description": 0x63C,  # char[4096]
    "CFA": 0x328,          # u32, colour filter array code (low byte) and grey-head flags
    "BlackLevel": 0x1664,  # i32
    "WhiteLevel": 0x1668,  # i32
    "dFrameRate": 0x28A0,  # f64, the exact rate
}
SETUP_LENGTH = SETUP["dFrameRate"] + 12  # what write_cine writes (room for dFrameRate)



COMPRESSION_NONE, COMPRESSION_PACKED10, COMPRESSION_PACKED12 = 0, 256, 1024
TAG_TIME_ONLY, TAG_EXPOSURE_ONLY = 1002, 1003

#: file header ``Compression``: grey/RGB, LEAD JPEG, uninterpolated colour (raw Bayer)
CC_RGB, CC_LEAD, CC_UNINT = 0, 1, 2

#: SETUP ``CFA`` low byte -> the 2x2 colour pattern, top row / second row (manual; see above)
CFA_PATTERNS = {
    1: "VRI gbrg/rggb",
    2: "VRIV6 bggr/grbg",
    3: "Bayer GB/RG",
    4: "BayerFlip RG/GB",
    5: "Bayer GR/BG",
    6: "Bayer BG/GR",
}
CFA_CODE_MASK = 0x000000FF
CFA_GREY_HEADS = 0xF0000000  # TL, TR, BL, BR head is grey (multi-head Phantom v6)


def bayer_grey(mosaic: np.ndarray) -> np.ndarray:
    """Grey frames from Bayer mosaics, whatever the pattern's phase.

    Parameters
    ----------
    mosaic : ndarray (k, ny, nx), uint8 or uint16
        Raw colour-filter-array counts, top-down rows; ``ny, nx >= 2``.

    Returns
    -------
    ndarray (k, ny, nx), same dtype
        The 3x3 binomial mean ``[1 2 1]^T [1 2 1] / 16`` of each pixel's neighbourhood
        (borders mirrored without repeating the edge, which keeps the 2x2 phase), rounded
        to the nearest count (halves up): R/4 + G/2 + B/4 of the local colours at every
        site of any 2x2 Bayer phase [counts]. A uniform mosaic stays exactly itself.
    """
    k, ny, nx = mosaic.shape
    out = np.empty((k, ny, nx), dtype=mosaic.dtype)
    # frame by frame: one frame's uint32 temporaries, not a chunk's (a chunk is ~48 MB)
    for i in range(k):
        p = np.pad(mosaic[i].astype(np.uint32), 1, mode="reflect")
        v = p[:-2] + 2 * p[1:-1] + p[2:]
        h = v[:, :-2] + 2 * v[:, 1:-1] + v[:, 2:]
        h += 8
        h >>= 4
        out[i] = h
    return out


def decode_bayer(raw: np.ndarray, frame_shape: tuple[int, int], *, inner: Any) -> np.ndarray:
    """Raw Bayer pixels ``raw`` (k, nbytes): the mosaic by ``inner`` (the grey decoder of
    the storage), then :func:`bayer_grey`; (k, ny, nx) of the storage's dtype."""
    return bayer_grey(inner(raw, frame_shape))


def _linearise_10bit() -> np.ndarray:
    """The manual's table from packed 10-bit codes to 12-bit linear counts, (1024,) uint16.

    Stored as its first value and the 1014 successive differences (each 0..9) up to code
    1014 (value 4064, the white level); codes 1015..1023 give 4095 (saturation).
    """
    steps = (
        "311111111111101111111111111111011111111111111101111111111111110111111111111111101111111111"
        "111110111111111111111101111111111111110111111111111011111111111111111211111111121111112111"
        "121112111211121121121121121211212121121212121212122121221212212212212212221222122212222212"
        "222222122222222222222222222222322222223222223222322232223223223223223232322323232323232323"
        "323232332332332332333233323332333332333333332333333333333333333343333333343333433334333433"
        "433343343433434334343434343434343443434434434434434443444344443444444344444444444444444444"
        "444444544444544445444544454454454454454545445454545454554545455455455455455545554555545555"
        "554555555555555555555555555565555556555565556555655655655656556565656565656565656656656566"
        "566656665666566665666666665666666666666667666666667666676666766676676676676766767676767676"
        "767676776767767767776777677767777767777777777767777787777777777787777787777877787787787787"
        "787878778787878788787878878878878878887888878888878888888888888888888888888988888988889888"
        "988988988988989898898988"
    )
    lut = np.full(1024, 4095, dtype=np.uint16)
    lut[:1015] = 2 + np.concatenate([[0], np.cumsum(np.frombuffer(steps.encode(), np.uint8) - 48)])
    return lut


#: packed 10-bit code -> 12-bit linear count (Vision Research's linearisation table)
LINEARISE_10BIT = _linearise_10bit()


def decode_packed(raw: np.ndarray, frame_shape: tuple[int, int], *, bits: int) -> np.ndarray:
    """Packed cine pixels ``raw`` (k, nbytes) -> (k, ny, nx) uint16 (10-bit linearised)."""
    ny, nx = frame_shape
    if bits == 10:
        out = LINEARISE_10BIT[unpack_10bit(raw, ny * nx)]
    else:
        out = unpack_12bit(raw, ny * nx)
    return out.reshape(raw.shape[0], ny, nx)


def _time64(fraction: np.ndarray | int, seconds: np.ndarray | int) -> np.ndarray:
    """TIME64 (u32 fraction x 2**-32 s, u32 seconds since 1970 UTC) -> seconds [s] float."""
    return np.asarray(seconds, dtype=np.float64) + np.asarray(fraction, dtype=np.float64) / 2.0**32


def _utc_iso(seconds: int, fraction: int) -> str:
    """ISO 8601 UTC string with nanoseconds from TIME64 parts."""
    base = datetime.fromtimestamp(seconds, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{base}.{min(round(fraction / 2.0**32 * 1e9), 999_999_999):09d}Z"


def _u32(buf: memoryview, off: int) -> int:
    return struct.unpack_from("<I", buf, off)[0]


def _pread_u32(fd: int, offset: int) -> int:
    return struct.unpack("<I", os.pread(fd, 4, offset))[0]


class CineHeader(dict):
    """Parsed, checked header fields (a dict with attribute-free access)."""


def read_cine_header(path: Path) -> CineHeader:
    """Parse and check every header of a .cine file; never touches pixel data.

    Raises
    ------
    FootageError
        Empty, truncated or not a cine file; unsupported compression or colour; any
        offset or size that points past the end of the file.
    """
    size = path.stat().st_size
    if size == 0:
        raise FootageError(f"{path}: empty file (0 bytes)")
    with open(path, "rb") as fh:
        head = fh.read(FILE_HEADER.size)
        if len(head) < FILE_HEADER.size:
            raise FootageError(f"{path}: {size} bytes, too short for the 44-byte cine file header (truncated)")
        (kind, _header_size, compression, version, first_movie, total_count, first_no, count,
         off_bih, off_setup, off_offsets, trig_frac, trig_sec) = FILE_HEADER.unpack(head)
        if kind != b"CI":
            raise FootageError(f"{path}: not a Phantom cine file (starts with {kind!r}, expected b'CI')")
        if compression not in (CC_RGB, CC_UNINT):
            raise FootageError(f"{path}: cine Compression={compression} (JPEG) is not supported; "
                               "only uncompressed/packed grey, colour and raw Bayer cines are")
        if count == 0:
            raise FootageError(f"{path}: cine header says ImageCount=0 (no images)")
        check_span(path, off_bih, BITMAP_HEADER.size, size, "bitmap header")
        check_span(path, off_setup, SETUP["Length"] + 2, size, "SETUP")
        width_off = 8 if version >= 1 else 4
        check_span(path, off_offsets, count * width_off, size, f"offset table of {count} images")
        fh.seek(off_bih)
        (_bi_size, width, height, _planes, bit_count, bi_comp, _bi_size_image, xppm, yppm,
         _clr_used, _clr_imp) = BITMAP_HEADER.unpack(fh.read(BITMAP_HEADER.size))
        fh.seek(off_setup)
        setup_head = fh.read(SETUP["Length"] + 2)
        if setup_head[SETUP["Mark"]:SETUP["Mark"] + 2] != b"ST":
            raise FootageError(f"{path}: SETUP at byte {off_setup} lacks its 'ST' mark (corrupted header)")
        length = struct.unpack_from("<H", setup_head, SETUP["Length"])[0]
        check_span(path, off_setup, length, size, f"SETUP of {length} bytes")
        if off_setup + length > off_offsets:
            raise FootageError(f"{path}: SETUP ({off_setup}+{length}) overlaps the offset table at {off_offsets}")
        fh.seek(off_setup)
        setup = fh.read(length)
        tagged = fh.read(off_offsets - off_setup - length)
        fh.seek(off_offsets)
        table = np.frombuffer(fh.read(count * width_off), dtype="<i8" if version >= 1 else "<u4").astype(np.int64)

    if width <= 0 or height == 0:
        raise FootageError(f"{path}: bitmap header gives an image of {width} x {height} px")
    if bit_count not in (8, 16, 24, 48):
        raise FootageError(f"{path}: biBitCount={bit_count}; expected 8/16 (grey) or 24/48 (colour)")
    if bit_count in (24, 48) and bi_comp != COMPRESSION_NONE:
        raise FootageError(f"{path}: colour (biBitCount={bit_count}) with biCompression={bi_comp}; "
                           "only uncompressed colour cines are supported")
    if bi_comp not in (COMPRESSION_NONE, COMPRESSION_PACKED10, COMPRESSION_PACKED12):
        raise FootageError(f"{path}: biCompression={bi_comp} is not one of 0, 256 (packed 10-bit), 1024 (packed 12-bit)")
    ny, nx = abs(height), width

    def field(name: str, fmt: str) -> Any:
        off = SETUP[name]
        if off + struct.calcsize(fmt) > length:
            return None
        return struct.unpack_from("<" + fmt, setup, off)[0]

    cfa = field("CFA", "I")
    if compression == CC_UNINT:
        if bit_count not in (8, 16):
            raise FootageError(f"{path}: raw Bayer cine (Compression=2) with biBitCount={bit_count}; "
                               "expected 8 or 16 (one word per sensor pixel)")
        if cfa is None:
            raise FootageError(f"{path}: raw Bayer cine (Compression=2) whose SETUP ({length} bytes) "
                               f"ends before its CFA field at {SETUP['CFA']:#x}")
        if cfa & CFA_GREY_HEADS:
            raise FootageError(f"{path}: CFA={cfa:#010x} flags grey heads in a multi-head colour image; "
                               "mixed grey/colour images are not supported")
        if cfa & ~CFA_CODE_MASK & 0xFFFFFFFF or (cfa & CFA_CODE_MASK) not in CFA_PATTERNS:
            what = "a grey sensor" if cfa == 0 else "not a known colour filter array (1..6)"
            raise FootageError(f"{path}: raw Bayer cine (Compression=2) with CFA={cfa} ({what}; corrupted header?)")
        if ny < 2 or nx < 2:
            raise FootageError(f"{path}: raw Bayer image of {nx} x {ny} px; a Bayer mosaic needs 2 x 2 px at least")

    frame_rate_int = field("FrameRate", "I")
    d_rate = field("dFrameRate", "d")
    fps = d_rate if d_rate and np.isfinite(d_rate) and d_rate > 0 else (frame_rate_int or None)
    real_bpp = field("RealBPP", "I") or None
    shutter_ns = field("ShutterNs", "I") or None
    black, white = field("BlackLevel", "i"), field("WhiteLevel", "i")
    desc = None
    if SETUP["Description"] + 4096 <= length:
        raw_desc = setup[SETUP["Description"]:SETUP["Description"] + 4096].lstrip(b"\0").split(b"\0")[0]
        desc = raw_desc.decode("latin-1").strip() or None

    # tagged blocks: {u32 size, u16 type, u16 reserved, data}
    stamps = exposures = None
    pos = 0
    while pos + 8 <= len(tagged):
        bsize, btype = struct.unpack_from("<IH", tagged, pos)
        if bsize < 8 or pos + bsize > len(tagged):
            raise FootageError(f"{path}: tagged block at byte {off_setup + length + pos} claims {bsize} bytes, "
                               f"past the offset table at {off_offsets} (corrupted header)")
        data = tagged[pos + 8:pos + bsize]
        if btype == TAG_TIME_ONLY and len(data) >= 8 * count:
            t64 = np.frombuffer(data, dtype="<u4", count=2 * count).reshape(count, 2)
            stamps = _time64(t64[:, 0], t64[:, 1])
        elif btype == TAG_EXPOSURE_ONLY and len(data) >= 4 * count:
            exposures = np.frombuffer(data, dtype="<u4", count=count).astype(np.float64) / 2.0**32
        pos += bsize

    # images: annotation size at each offset, image byte size in the annotation's last u32
    if np.any(table < 0) or np.any(table + 4 > size):
        bad = int(np.flatnonzero((table < 0) | (table + 4 > size))[0])
        raise FootageError(f"{path}: image {bad} offset {table[bad]} points past the end of the file "
                           f"({size} bytes; truncated?)")
    # small positioned reads, not a memory map: touching one word per image through a map
    # would fault in (and count in RSS) tens of kB around each of thousands of offsets
    with open(path, "rb") as fh:
        fd = fh.fileno()
        ann = np.array([_pread_u32(fd, int(o)) for o in table], dtype=np.int64)
        if np.any(ann < 8):
            bad = int(np.flatnonzero(ann < 8)[0])
            raise FootageError(f"{path}: image {bad} has AnnotationSize {ann[bad]} (< 8; corrupted)")
        if np.any(table + ann > size):
            bad = int(np.flatnonzero(table + ann > size)[0])
            raise FootageError(f"{path}: image {bad} annotation ends past the end of the file (truncated)")
        img_bytes = np.array([_pread_u32(fd, int(o)) for o in table + ann - 4], dtype=np.int64)
    word = bit_count // 8  # bytes per pixel (3 or 6 for colour)
    if bi_comp == COMPRESSION_NONE and bit_count == 16 and len(img_bytes) and ny * nx % 4 == 0:
        # some writers leave biCompression 0 on packed data; the annotation's image size
        # tells (as established readers infer it): 10 or 12 bits per pixel exactly
        for bits, comp in ((10, COMPRESSION_PACKED10), (12, COMPRESSION_PACKED12)):
            if np.all(img_bytes == ny * nx * bits // 8):
                bi_comp = comp
    need = {COMPRESSION_NONE: ny * nx * word, COMPRESSION_PACKED10: ny * nx * 10 // 8,
            COMPRESSION_PACKED12: ny * nx * 12 // 8}[bi_comp]
    if bi_comp == COMPRESSION_PACKED10 and (ny * nx) % 4:
        raise FootageError(f"{path}: packed 10-bit image of {ny * nx} px is not a multiple of 4 pixels")
    if bi_comp == COMPRESSION_PACKED12 and (ny * nx) % 2:
        raise FootageError(f"{path}: packed 12-bit image of {ny * nx} px is not a multiple of 2 pixels")
    if np.any(img_bytes < need):
        bad = int(np.flatnonzero(img_bytes < need)[0])
        raise FootageError(f"{path}: image {bad} holds {img_bytes[bad]} bytes, a {nx}x{ny} image needs {need}")
    pixel_offsets = table + ann
    ends = pixel_offsets + need
    if np.any(ends > size):
        bad = int(np.flatnonzero(ends > size)[0])
        raise FootageError(f"{path}: image {bad} pixels end at byte {ends[bad]}, past the end of the file "
                           f"({size} bytes; truncated)")
    return CineHeader(
        size=size, version=version, count=int(count), total_count=int(total_count),
        first_no=int(first_no), first_movie=int(first_movie), ny=ny, nx=nx, bottom_up=height > 0,
        bit_count=bit_count, compression=bi_comp, fps=fps, frame_rate_int=frame_rate_int,
        real_bpp=real_bpp, shutter_ns=shutter_ns, black=black, white=white, description=desc,
        trigger=(trig_sec, trig_frac), stamps=stamps, exposures=exposures,
        pixel_offsets=pixel_offsets, nbytes=need, setup_length=length,
        pels_per_m=(xppm, yppm), raw_bayer=compression == CC_UNINT, cfa=cfa,
    )


class CineReader:
    """Phantom cine (``.cine``)."""

    name = "cine"
    extensions = (".cine",)
    description = ("Phantom cine: 8/16-bit, packed 10/12-bit grey; 24/48-bit colour and raw Bayer "
                   "(Compression 2) read as grey (memory-mapped)")

    def can_read(self, path: Path) -> bool:
        return path.suffix.lower() in self.extensions and path.is_file()

    def open(self, path: Path, *, chunks: int | None = None, fps: float | None = None,
             allow_gaps: bool = False, scale: bool = False) -> xr.DataArray:
        path = Path(path)
        h = read_cine_header(path)
        ny, nx = h["ny"], h["nx"]
        colour = h["bit_count"] in (24, 48)
        if colour:
            dtype = np.uint8 if h["bit_count"] == 24 else np.uint16
            decode = functools.partial(decode_colour, file_dtype=np.dtype(dtype).newbyteorder("<").str,
                                       order="bgr", bottom_up=h["bottom_up"])
            per_channel = h["bit_count"] // 3
            real = h["real_bpp"]  # bits used per channel, or per pixel (x 3) in some files
            bit_depth = int(real if real and real <= per_channel else
                            real // 3 if real and real % 3 == 0 and real // 3 <= per_channel else per_channel)
        elif h["compression"] == COMPRESSION_NONE:
            dtype = np.uint8 if h["bit_count"] == 8 else np.uint16
            decode = functools.partial(decode_plain, file_dtype=np.dtype(dtype).newbyteorder("<").str,
                                       bottom_up=h["bottom_up"])
            bit_depth = int(h["real_bpp"] or h["bit_count"])
        else:
            dtype = np.uint16
            bits = 10 if h["compression"] == COMPRESSION_PACKED10 else 12
            decode = functools.partial(decode_packed, bits=bits)
            bit_depth = 12  # 10-bit codes are linearised to 12-bit counts
        # a band of rows is read alone when rows start on whole bytes (packed: nx a
        # multiple of 4 at 10 bits, of 2 at 12); the packed decoder never flips
        packed = not colour and h["compression"] != COMPRESSION_NONE
        row_bits = nx * (bits if packed else h["bit_count"])
        row_bytes = row_bits // 8 if row_bits % 8 == 0 else None
        if h["raw_bayer"]:
            # the grey of a row needs the rows beside it: bands are cut from whole frames
            decode = functools.partial(decode_bayer, inner=decode)
            row_bytes = None
            pattern = CFA_PATTERNS[h["cfa"] & CFA_CODE_MASK]
        source = MappedFrames(path, h["pixel_offsets"], h["nbytes"], (ny, nx), dtype, decode,
                              row_bytes=row_bytes, bottom_up=h["bottom_up"] and not packed)
        sec, frac = h["trigger"]
        trigger = _time64(frac, sec)
        exposure = h["shutter_ns"] * 1e-9 if h["shutter_ns"] else None
        coords: dict[str, Any] = {}
        if h["stamps"] is not None:
            coords["time_from_trigger"] = (h["stamps"] - float(trigger),
                                           {"units": "s", "long_name": "camera time stamp minus trigger time"})
        if h["exposures"] is not None:
            coords["exposure"] = (h["exposures"], {"units": "s", "long_name": "exposure of each frame"})
            if exposure is None:
                exposure = float(np.median(h["exposures"]))
        black, white = h["black"], h["white"]
        if black is None or white is None or white <= black:
            black, white = 0, 2**bit_depth - 1
        meta = {
            "trigger_time": _utc_iso(sec, frac),
            "trigger_time_unix_s": float(trigger),
            "first_image_no": h["first_no"],
            "total_image_count": h["total_count"],
            "frame_rate_int": h["frame_rate_int"],
            "black_level": h["black"],
            "white_level": h["white"],
            "cine_version": h["version"],
            "cine_compression": {0: "none", 256: "packed 10-bit", 1024: "packed 12-bit"}[h["compression"]],
            "cine_colour": ("BGR, read as grey: 0.299 R + 0.587 G + 0.114 B (ITU-R BT.601)" if colour else
                            f"raw {pattern} (CFA {h['cfa']}), not demosaiced, read as grey: R/4 + G/2 + B/4, "
                            "the 3x3 binomial mean of the mosaic (independent of the pattern's phase)"
                            if h["raw_bayer"] else "grey"),
            "cine_cfa": h["cfa"] if h["raw_bayer"] else None,
            "description": h["description"],
            "sensor_pels_per_m_x": h["pels_per_m"][0] or None,
            "sensor_pels_per_m_y": h["pels_per_m"][1] or None,
        }
        return to_dataarray(
            source,
            path=path,
            format=self.name,
            fps=fps or h["fps"],
            file_fps=h["fps"],
            frame_numbers=h["first_no"] + np.arange(h["count"], dtype=np.int64),
            bit_depth=bit_depth,
            exposure_s=exposure,
            chunks=chunks,
            scale=(float(black), float(white)) if scale else None,
            metadata=meta,
            extra_coords=coords,
        )


register(CineReader())
