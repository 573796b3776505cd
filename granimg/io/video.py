"""Videos (AVI, MP4, MOV, MKV) through PyAV (FFmpeg).

At open the frames are counted and indexed by presentation time (the count a container
claims is not trusted, and OpenCV-style frame seeking can land on a keyframe): from the
packets when every packet is a key frame (intra-only streams: one packet, one frame),
else by decoding every frame once (pixels are not converted or kept). A chunk is read by
seeking to the keyframe at or before its first frame's time stamp and decoding forward,
keeping the frames whose time stamps the index holds. Uncompressed grey streams (raw AVI)
whose stored bytes are the decoded frame (top-down or bottom-up, checked on the first
frame) are memory-mapped instead, like a TIFF stack. Frames are grey: the luma plane as stored for YUV and
grey pixel formats (exact, no range conversion), FFmpeg's RGB-to-grey otherwise.

A container's rate is a playback rate, not necessarily the capture rate of a high-speed
camera; without ``fps=`` the reader warns.
"""

from __future__ import annotations

import functools
import warnings
from pathlib import Path

import av
import numpy as np
import xarray as xr

from granimg.errors import FootageError, FootageWarning
from granimg.io._common import FrameSource, MappedFrames, decode_plain, to_dataarray
from granimg.io._registry import register

__all__ = ["VideoFrames", "VideoReader", "grey"]

_AV_ERRORS = (av.FFmpegError, OSError, ValueError, EOFError)


def _is_planar_luma(fmt: av.VideoFormat) -> bool:
    name = fmt.name
    return name.startswith(("gray", "yuv", "yuvj", "nv12", "nv21", "nv16")) and not name.startswith("grayf")


def _bits(fmt: av.VideoFormat) -> int:
    return max(int(c.bits) for c in fmt.components[:1]) if fmt.components else 8


def grey(frame: av.VideoFrame) -> np.ndarray:
    """Grey image (ny, nx) of a decoded frame: uint8, or uint16 for > 8-bit formats."""
    fmt = frame.format
    bits = _bits(fmt)
    if _is_planar_luma(fmt):
        plane = frame.planes[0]
        dtype = np.dtype("<u2") if bits > 8 else np.dtype(np.uint8)
        rows = np.frombuffer(plane, dtype=dtype).reshape(frame.height, plane.line_size // dtype.itemsize)
        return np.array(rows[:, : frame.width], dtype=dtype.newbyteorder("="))
    return frame.to_ndarray(format="gray16le" if bits > 8 else "gray")


class VideoFrames(FrameSource):
    """Frames of a video, decoded per chunk from the keyframe before the chunk's start."""

    def __init__(self, path: Path, pts: np.ndarray, frame_shape: tuple[int, int], dtype: np.dtype) -> None:
        self.path = Path(path)
        self.pts = np.asarray(pts, dtype=np.int64)
        self.shape = (len(self.pts), int(frame_shape[0]), int(frame_shape[1]))
        self.dtype = np.dtype(dtype)

    def read(self, start: int, stop: int) -> np.ndarray:
        k = stop - start
        out = np.empty((max(k, 0),) + self.shape[1:], dtype=self.dtype)
        if k <= 0:
            return out
        want = {int(p): i for i, p in enumerate(self.pts[start:stop])}
        last = int(self.pts[stop - 1])
        got = np.zeros(k, dtype=bool)
        try:
            with av.open(str(self.path)) as container:
                stream = container.streams.video[0]
                if start > 0:
                    container.seek(int(self.pts[start]), stream=stream, backward=True, any_frame=False)
                for frame in container.decode(stream):
                    if frame.pts is None:
                        continue
                    i = want.get(int(frame.pts))
                    if i is not None:
                        out[i] = grey(frame)
                        got[i] = True
                    if frame.pts >= last:
                        break
        except _AV_ERRORS as exc:
            raise FootageError(f"{self.path}: decoding frames {start}..{stop - 1} failed ({exc})") from None
        if not got.all():
            miss = start + int(np.flatnonzero(~got)[0])
            raise FootageError(f"{self.path}: frame {miss} (pts {self.pts[miss]}) not found when decoding "
                               "(file changed since opening?)")
        return out


def _index(path: Path) -> dict:
    """Time stamps, size, pixel format and rates of every frame of the video.

    Intra-only streams (every packet a key frame: raw video, MJPEG, FFV1 ...) are indexed
    from their packets without decoding them (one packet, one frame; ~100x faster than
    decoding MJPEG or FFV1); other codecs are decoded once, so that the index holds
    exactly the frames the decoder gives.
    """
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise FootageError(f"{path}: no video stream in the container")
            stream = container.streams.video[0]
            info = _packet_index(container, stream)
            if info is not None:
                info.update(_stream_info(container, stream))
        if info is None:
            with av.open(str(path)) as container:
                stream = container.streams.video[0]
                info = _decoded_index(container, stream, path)
                info.update(_stream_info(container, stream))
    except FootageError:
        raise
    except _AV_ERRORS as exc:
        # FFmpeg's own words, without its error number and a repeat of the path
        why = getattr(exc, "strerror", None) or str(exc)
        raise FootageError(f"{path}: not a readable video ({why})") from None
    if not info["pts"]:
        raise FootageError(f"{path}: the video holds no readable frames")
    if any(p is None for p in info["pts"]):
        raise FootageError(f"{path}: decoded frames carry no presentation time stamps; cannot index them")
    if np.any(np.diff(info["pts"]) <= 0):
        raise FootageError(f"{path}: presentation time stamps are not increasing; cannot index frames")
    return info


def _stream_info(container, stream) -> dict:
    """Rates, time base, claimed frame count, codec and container of a read stream."""
    rate = stream.average_rate or stream.guessed_rate or stream.base_rate
    return {
        "rate": float(rate) if rate else None,
        "time_base": float(stream.time_base) if stream.time_base else None,
        "claimed": int(stream.frames or 0),
        "codec": stream.codec_context.name,
        "container": container.format.name,
    }


def _packet_index(container, stream) -> dict | None:
    """Index from the packets when every one is a key frame with a time stamp, else None.

    The first packet is decoded for the frames' size and pixel format.
    """
    pts, pos, sizes, first = [], [], [], None
    for packet in container.demux(stream):
        if packet.size == 0:  # the demuxer's end-of-stream flush
            continue
        if packet.pts is None or not packet.is_keyframe:
            return None
        if first is None:
            frames = packet.decode()
            if not frames:
                return None
            first = frames[0]
        pts.append(int(packet.pts))
        pos.append(-1 if packet.pos is None else int(packet.pos))
        sizes.append(int(packet.size))
    if first is None:
        return {"pts": [], "format": None, "size": None}
    order = np.argsort(pts, kind="stable")
    return {"pts": sorted(pts), "format": first.format, "size": (first.height, first.width),
            "pos": np.asarray(pos, np.int64)[order], "sizes": np.asarray(sizes, np.int64)[order],
            "first": grey(first)}


def _mapped(path: Path, info: dict) -> MappedFrames | None:
    """Frames memory-mapped where the file stores each frame's pixels as decoded, else None.

    The packets of an uncompressed grey stream are the frames' bytes; whether rows run
    top-down or bottom-up (AVI's DIB convention) is read off the first frame, compared
    with what the decoder made of it. Anything else (padding, palettes, colour, a first
    frame that reads the same both ways) is decoded instead.
    """
    if info.get("codec") != "rawvideo" or "pos" not in info:
        return None
    first = info["first"]
    ny, nx = first.shape
    nbytes = ny * nx * first.dtype.itemsize
    pos, sizes = info["pos"], info["sizes"]
    if np.any(pos < 0) or np.any(sizes != nbytes) or pos[-1] + nbytes > path.stat().st_size:
        return None
    with open(path, "rb") as fh:
        fh.seek(int(pos[0]))
        raw = np.frombuffer(fh.read(nbytes), dtype=first.dtype.newbyteorder("<")).reshape(ny, nx)
    down, up = np.array_equal(raw, first), np.array_equal(raw[::-1], first)
    if down == up:
        return None
    decode = functools.partial(decode_plain, file_dtype=first.dtype.newbyteorder("<").str, bottom_up=up)
    return MappedFrames(path, pos, nbytes, (ny, nx), first.dtype, decode,
                        row_bytes=nx * first.dtype.itemsize, bottom_up=up)


def _decoded_index(container, stream, path: Path) -> dict:
    """Index from decoding every frame (codecs with inter frames)."""
    pts, fmt, size = [], None, None
    for frame in container.decode(stream):
        if fmt is None:
            fmt, size = frame.format, (frame.height, frame.width)
        elif (frame.height, frame.width) != size:
            raise FootageError(f"{path}: frame {len(pts)} is {frame.width}x{frame.height}, "
                               f"the first is {size[1]}x{size[0]}")
        pts.append(frame.pts)
    return {"pts": pts, "format": fmt, "size": size}


def _frame_numbers(pts: np.ndarray, time_base: float | None, rate: float | None) -> np.ndarray:
    """Frame numbers from time stamps (pts x time_base x rate), or 0..n-1 if they do not fit."""
    n = len(pts)
    if time_base and rate:
        num = np.rint((pts - pts[0]) * time_base * rate).astype(np.int64)
        if len(np.unique(num)) == n:
            return num
    return np.arange(n, dtype=np.int64)


class VideoReader:
    """Compressed video via PyAV."""

    name = "video"
    extensions = (".avi", ".mp4", ".mov", ".mkv", ".m4v", ".webm")
    description = "AVI/MP4/MOV/MKV via PyAV: indexed by time stamp (intra-only streams without decoding), grey"

    def can_read(self, path: Path) -> bool:
        return path.suffix.lower() in self.extensions and path.is_file()

    def open(self, path: Path, *, chunks: int | None = None, fps: float | None = None,
             allow_gaps: bool = False, scale: bool = False) -> xr.DataArray:
        path = Path(path)
        if path.stat().st_size == 0:
            raise FootageError(f"{path}: empty file (0 bytes)")
        info = _index(path)
        bits = _bits(info["format"])
        dtype = np.uint16 if bits > 8 else np.uint8
        pts = np.asarray(info["pts"], dtype=np.int64)
        rate = info["rate"]
        if info["claimed"] and info["claimed"] != len(pts):
            warnings.warn(
                f"{path}: the container claims {info['claimed']} frames but decoding found {len(pts)}; "
                f"using the {len(pts)} decoded frames",
                FootageWarning,
                stacklevel=3,
            )
        if fps is None:
            warnings.warn(
                f"{path}: using the container's rate {rate} fps, which is a playback rate, not "
                "necessarily the capture rate; pass fps= (or [camera] fps) to be sure",
                FootageWarning,
                stacklevel=3,  # the caller of granimg.io.open_frames
            )
        source = _mapped(path, info) or VideoFrames(path, pts, info["size"], dtype)
        return to_dataarray(
            source,
            path=path,
            format=self.name,
            fps=fps or rate,
            file_fps=rate,
            frame_numbers=_frame_numbers(pts, info["time_base"], rate),
            bit_depth=bits,
            chunks=chunks,
            scale=(0.0, float(2**bits - 1)) if scale else None,
            metadata={
                "codec": info["codec"],
                "container": info["container"],
                "pixel_format": info["format"].name,
                "container_frame_count": info["claimed"] or None,
                "fps_is_playback_rate": 0 if fps else 1,
                "memory_mapped": int(isinstance(source, MappedFrames)),
            },
        )


register(VideoReader())
