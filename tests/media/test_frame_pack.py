"""The frame pack: the registry frames Layer 1's decode hands over, served with one read, the same
JPEG the server would have decoded; readable while written, never serving a wrong frame."""

from __future__ import annotations

import contextlib
import fcntl
import os
import time

import pytest

from app.media import frame_pack as fp
from app.media import frames as media
from app.pipeline import video as pv
from tests.media.test_frames import _video


@pytest.fixture
def video(tmp_path):
    path = _video(tmp_path / "v.mp4", frames=60)
    yield path
    with media._readers_lock:
        for reader in media._readers.values():
            reader.close()
        media._readers.clear()


def _write(video, folder, stride):
    with fp.frame_pack_writer(folder, stride) as writer:
        for _ in pv.iter_decoded(video, stride=stride, width=32, full=writer):
            pass
    return writer


def test_the_pack_serves_each_registry_frame_as_the_server_would_decode_it(video, tmp_path):
    cache = tmp_path / "cache"
    writer = _write(video, fp.pack_folder(cache), stride=2)
    assert writer.count == 30 and writer.error is None and fp.is_complete(fp.pack_folder(cache))
    uncached = tmp_path / "uncached"
    for frame in (0, 2, 34, 58):
        packed = fp.packed_frame(fp.pack_folder(cache), frame, 2)
        assert packed == media.frame_jpeg(video, uncached, frame).data  # the same pixels, the same encoder
        assert media.frame_jpeg(video, cache, frame, stride=2) == (packed, "pack")
    assert not (cache / "w0").exists()  # served from the pack, nothing decoded
    for frame in (1, 59, 60, -2):  # not registry frames, or outside the video
        assert fp.packed_frame(fp.pack_folder(cache), frame, 2) is None
    assert media.frame_jpeg(video, cache, 1, stride=2).source == "decoded"


def test_frames_are_readable_while_the_pack_is_written(video, tmp_path):
    folder = fp.pack_folder(tmp_path / "cache")
    writer = fp.FramePackWriter.open(folder, 1)
    with contextlib.closing(pv.iter_decoded(video, full=writer)) as frames:
        for _ in range(10):
            next(frames)
        for _ in range(500):  # the encoder thread catching up
            if writer.count == 10:
                break
            time.sleep(0.01)
        assert [fp.packed_frame(folder, f, 1) is not None for f in (0, 9, 10)] == [True, True, False]
    writer.close(complete=False)
    assert not fp.is_complete(folder)  # Layer 1 did not finish: the next run writes it again
    assert fp.FramePackWriter.open(folder, 1) is not None


def test_a_failed_layer_1_leaves_an_incomplete_pack_and_a_complete_one_is_not_rewritten(video, tmp_path):
    folder = fp.pack_folder(tmp_path / "cache")
    with pytest.raises(RuntimeError), fp.frame_pack_writer(folder, 3) as writer:
        for i, _ in enumerate(pv.iter_decoded(video, stride=3, full=writer)):
            if i == 4:
                raise RuntimeError("cancelled")
    assert not fp.is_complete(folder) and fp.packed_frame(folder, 9, 3) is not None
    _write(video, folder, 3)
    assert fp.is_complete(folder)
    assert fp.FramePackWriter.open(folder, 3) is None
    with fp.frame_pack_writer(folder, 3) as nothing:
        assert nothing is None


def test_another_writer_holding_the_lock_is_left_alone(video, tmp_path):
    folder = fp.pack_folder(tmp_path / "cache")
    folder.mkdir(parents=True)
    fd = os.open(folder / fp.LOCK, os.O_CREAT | os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        assert fp.FramePackWriter.open(folder, 1) is None
    finally:
        os.close(fd)
    assert fp.FramePackWriter.open(folder, 1) is not None


def test_a_pack_rewritten_under_a_reader_is_never_served_wrongly(video, tmp_path):
    folder = fp.pack_folder(tmp_path / "cache")
    _write(video, folder, 1)
    (folder / fp.DATA).write_bytes(b"\x00" * 64)  # the data replaced, an old index left
    assert fp.packed_frame(folder, 5, 1) is None
    (folder / fp.INDEX).unlink()
    assert fp.packed_frame(folder, 5, 1) is None


def test_a_write_error_stops_the_pack_and_not_the_decode(video, tmp_path, monkeypatch):
    folder = fp.pack_folder(tmp_path / "cache")
    writer = fp.FramePackWriter.open(folder, 1)
    real = fp.FramePackWriter._write

    def full_disk(file, payload):
        if writer.count >= 5:
            raise OSError(28, "No space left on device")
        real(file, payload)

    monkeypatch.setattr(fp.FramePackWriter, "_write", staticmethod(full_disk))
    with contextlib.closing(pv.iter_decoded(video, full=writer)) as frames:
        assert sum(1 for _ in frames) == 60
    writer.close(complete=True)
    assert writer.count == 5 and "No space left" in writer.error
    assert not fp.is_complete(folder)
    assert fp.packed_frame(folder, 4, 1) is not None and fp.packed_frame(folder, 5, 1) is None
