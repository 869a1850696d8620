"""Frame JPEGs from the decoder's YUV planes show what the RGB decode shows, for studio-range and
full-range video, at any size."""

from __future__ import annotations

import av
import cv2
import numpy as np
import pytest

from app.media.jpeg import planes_jpeg
from app.pipeline.video import VideoFrames


def _video(path, size, pix_fmt):
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=25)
        stream.width, stream.height, stream.pix_fmt = size[0], size[1], pix_fmt
        yy, xx = np.mgrid[0:size[1], 0:size[0]]
        for i in range(3):
            rgb = np.stack([(xx * 255 // size[0]), (yy * 255 // size[1]), np.full_like(xx, 40 + 60 * i)], -1)
            frame = av.VideoFrame.from_ndarray(rgb.astype(np.uint8), format="rgb24").reformat(format=pix_fmt)
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path


@pytest.mark.parametrize(("size", "pix_fmt"), [((160, 120), "yuv420p"), ((161, 121), "yuv444p"),  # odd: 4:2:0 by reformat
                                               ((160, 120), "yuvj420p"), ((96, 64), "yuv444p")])
def test_a_jpeg_of_the_planes_is_the_frame_the_rgb_decode_gives(tmp_path, size, pix_fmt):
    video = _video(tmp_path / "v.mp4", size, pix_fmt)
    with VideoFrames(video) as frames:
        for index in range(3):
            rgb = frames.read(index).astype(int)
            jpeg = cv2.imdecode(np.frombuffer(planes_jpeg(frames.read_planes(index)), np.uint8), cv2.IMREAD_COLOR)
            assert jpeg.shape[:2] == (size[1], size[0])
            diff = np.abs(jpeg[..., ::-1].astype(int) - rgb)
            assert diff.mean() < 3, (pix_fmt, diff.mean())  # JPEG loss only: a range or matrix slip is > 10
