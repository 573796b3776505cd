"""Video reader (PyAV): lossless round trips, seeking by time stamp, rate warning, bad files."""

from __future__ import annotations

import warnings
from fractions import Fraction

import av
import numpy as np
import pytest

import granimg.io as gio
from granimg.errors import FootageError, FootageWarning
from synthetic import writers


@pytest.mark.parametrize(("ext", "dtype"), [("avi", np.uint8), ("avi", np.uint16), ("mkv", np.uint8),
                                            ("mp4", np.uint8), ("mov", np.uint8)])
def test_round_trip_lossless(tmp_path, rng, ext, dtype):
    a = rng.integers(0, np.iinfo(dtype).max, (9, 6, 10), dtype=dtype, endpoint=True)  # non-square
    p = writers.write_video(tmp_path / f"v.{ext}", a, fps=29.97)
    f = gio.open_frames(p, fps=1000.0, chunks=4)
    assert f.dtype == dtype
    np.testing.assert_array_equal(f.values, a)
    assert f.attrs["fps"] == 1000.0 and f.attrs["file_fps"] == pytest.approx(29.97, rel=1e-4)
    np.testing.assert_array_equal(f["frame"].values, np.arange(9))
    assert f.attrs["bit_depth"] == np.dtype(dtype).itemsize * 8


def test_container_rate_warns(tmp_path, rng):
    p = writers.write_video(tmp_path / "v.avi", rng.integers(0, 255, (3, 4, 6), dtype=np.uint8), fps=25.0)
    with pytest.warns(UserWarning, match=r"v\.avi: using the container's rate 25\.0 fps, which is a playback rate") as rec:
        f = gio.open_frames(p)
    assert rec[0].filename == __file__  # points at the caller's line
    assert f.attrs["fps"] == 25.0 and f.attrs["fps_is_playback_rate"] == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gio.open_frames(p, fps=5000.0)


def _encode(path, frames, *, rate, pts=None, gop=None, codec="libx264"):
    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=Fraction(rate))
        s.width, s.height, s.pix_fmt = frames.shape[2], frames.shape[1], "gray"
        s.options = {"qp": "0"}
        if gop:
            s.codec_context.gop_size = gop
        if pts is not None:
            s.codec_context.time_base = Fraction(1, rate)
        for i, img in enumerate(frames):
            fr = av.VideoFrame.from_ndarray(img, format="gray")
            if pts is not None:
                fr.pts = int(pts[i])
                fr.time_base = Fraction(1, rate)
            for pkt in s.encode(fr):
                c.mux(pkt)
        for pkt in s.encode():
            c.mux(pkt)


def test_chunks_seek_to_keyframes(tmp_path, rng):
    """Keyframes every 4 frames: each chunk starts mid-GOP and must still get its own frames."""
    a = rng.integers(0, 255, (23, 8, 12), dtype=np.uint8)
    _encode(tmp_path / "g.mp4", a, rate=100, gop=4)
    f = gio.open_frames(tmp_path / "g.mp4", fps=100.0, chunks=5)
    np.testing.assert_array_equal(f.values, a)
    np.testing.assert_array_equal(f[7:19].values, a[7:19])
    np.testing.assert_array_equal(f.isel(t=22).values, a[22])


def test_missing_frame_times_follow_time_stamps(tmp_path, rng):
    """A dropped frame (a jump in time stamps) shows in the frame numbers and t."""
    a = rng.integers(0, 255, (6, 4, 6), dtype=np.uint8)
    _encode(tmp_path / "d.mkv", a, rate=50, pts=[0, 1, 2, 4, 5, 6], codec="ffv1")
    f = gio.open_frames(tmp_path / "d.mkv", fps=50.0)
    np.testing.assert_array_equal(f["frame"].values, [0, 1, 2, 4, 5, 6])
    np.testing.assert_allclose(f["t"].values, np.array([0, 1, 2, 4, 5, 6]) / 50.0, rtol=1e-15)
    np.testing.assert_array_equal(f.values, a)


def test_garbage_avi(tmp_path, rng):
    (tmp_path / "g.avi").write_bytes(rng.integers(0, 255, 4000, dtype=np.uint8).tobytes())
    with pytest.raises(FootageError, match=r"g\.avi: not a readable video"):
        gio.open_frames(tmp_path / "g.avi", fps=10.0)


def test_unreadable_video_message_is_ffmpegs_words_once(tmp_path):
    # on main: "not a readable video ([Errno 1094995529] Invalid data found when processing
    # input: '.../t.avi')": FFmpeg's error number and the path a second time
    p = tmp_path / "t.avi"
    p.write_text("x")
    with pytest.raises(FootageError) as info:
        gio.open_frames(p, fps=10.0)
    assert str(info.value) == f"{p}: not a readable video (Invalid data found when processing input)"


def test_avi_with_no_frames(tmp_path):
    """A valid AVI header whose 'movi' list (the frames) was cut off."""
    data = writers.write_video(tmp_path / "full.avi", np.zeros((3, 6, 8), np.uint8), fps=25.0).read_bytes()
    (tmp_path / "n.avi").write_bytes(data[: data.find(b"movi") + 4])
    with pytest.raises(FootageError, match=r"n\.avi: the video holds no readable frames"):
        gio.open_frames(tmp_path / "n.avi", fps=10.0)


def test_zero_byte_video(tmp_path):
    (tmp_path / "z.mp4").write_bytes(b"")
    with pytest.raises(FootageError, match=r"z\.mp4: empty file"):
        gio.open_frames(tmp_path / "z.mp4", fps=10.0)


def test_writer_rejects_16bit_mp4(tmp_path):
    with pytest.raises(ValueError, match="8-bit H.264"):
        writers.write_video(tmp_path / "v.mp4", np.zeros((1, 2, 2), np.uint16), fps=10.0)


def _write_intra(path, frames, codec, pix):
    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=1000)
        s.height, s.width = frames.shape[1:]
        s.pix_fmt = pix
        for a in frames:
            for pk in s.encode(av.VideoFrame.from_ndarray(a, format="gray").reformat(format=pix)):
                c.mux(pk)
        for pk in s.encode():
            c.mux(pk)
    return path


@pytest.mark.parametrize(("codec", "pix"), [("rawvideo", "gray"), ("mjpeg", "yuvj420p")])
def test_intra_only_streams_are_indexed_without_decoding(tmp_path, rng, monkeypatch, codec, pix):
    # every packet a key frame: the index comes from the packets (one packet, one frame),
    # and gives the frames and time stamps the full decode gives
    from granimg.io import video

    a = rng.integers(0, 256, (12, 16, 24), dtype=np.uint8)
    p = _write_intra(tmp_path / "v.avi", a, codec, pix)
    with av.open(str(p)) as c:
        by_decoding = video._decoded_index(c, c.streams.video[0], p)
        c.seek(0)
        decoded = np.stack([video.grey(fr) for fr in c.decode(video=0)])
    monkeypatch.setattr(video, "_decoded_index", lambda *a, **k: pytest.fail("decoded the whole video"))
    assert video._index(p)["pts"] == by_decoding["pts"]
    f = gio.open_frames(p, fps=1000.0, chunks=5)
    assert f.shape == (12, 16, 24)
    np.testing.assert_array_equal(f["frame"].values, np.arange(12))
    np.testing.assert_array_equal(f.values, decoded)
    if codec == "rawvideo":  # the stored bytes are the frames: memory-mapped, exact
        np.testing.assert_array_equal(f.values, a)
        assert f.attrs["memory_mapped"] == 1
        # a band of rows is read alone from the stored rows (AVI's run bottom-up)
        np.testing.assert_array_equal(f.data[:, 3:9].compute(), a[:, 3:9])
        np.testing.assert_array_equal(f.data[2:7, 15].compute(), a[2:7, 15])
    else:
        assert f.attrs["memory_mapped"] == 0


def test_inter_frame_streams_are_decoded_to_index(tmp_path, rng, monkeypatch):
    from granimg.io import video

    p = writers.write_video(tmp_path / "v.mp4", rng.integers(0, 256, (9, 6, 10), dtype=np.uint8), fps=25.0)
    calls = []
    real = video._decoded_index
    monkeypatch.setattr(video, "_decoded_index", lambda *a: calls.append(1) or real(*a))
    assert gio.open_frames(p, fps=1000.0).sizes["t"] == 9
    assert calls  # H.264 has inter frames: the packets do not tell the frames



def test_video_warnings_are_footage_warnings(tmp_path, rng):
    # on main: plain UserWarnings, which `granimg analyze` could not tell from a library's
    p = writers.write_video(tmp_path / "v.avi", rng.integers(0, 255, (3, 4, 6), dtype=np.uint8), fps=25.0)
    with pytest.warns(FootageWarning, match=r"v\.avi: using the container's rate 25\.0 fps"):
        gio.open_frames(p)
