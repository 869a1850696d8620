"""Video uploads written to disk in chunks, never held in memory.

Two ways in: one streaming request (the whole file as the body), or a resumable upload (create,
PUT chunks at the current offset, complete) that survives a dropped connection. Either way the
file is hashed while written, validated by decoding, and atomically renamed into place; a file that
fails validation leaves nothing behind."""

from __future__ import annotations

import hashlib
import json
import os
import re
import secrets
from collections.abc import AsyncIterator
from dataclasses import asdict, dataclass
from pathlib import Path

from app.config import Settings
from app.pipeline.video import VideoError, VideoInfo, check_decodable

ALLOWED_SUFFIXES = {".mp4", ".m4v", ".mov", ".avi", ".mkv", ".webm", ".mpg", ".mpeg", ".ts"}
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


class UploadError(Exception):
    def __init__(self, status: int, detail: str) -> None:
        super().__init__(detail)
        self.status, self.detail = status, detail


@dataclass
class StoredVideo:
    relative_path: str
    sha256: str
    size_bytes: int
    info: VideoInfo


@dataclass
class PendingUpload:
    id: str
    owner_id: int
    filename: str
    name: str
    size: int
    offset: int = 0


def _suffix(filename: str) -> str:
    suffix = Path(filename).suffix.lower()
    if suffix not in ALLOWED_SUFFIXES:
        raise UploadError(422, f"unsupported file type {suffix or '(none)'!r}; expected one of "
                               f"{', '.join(sorted(ALLOWED_SUFFIXES))}")
    return suffix


def safe_name(filename: str) -> str:
    return _SAFE.sub("_", Path(filename).name)[:200] or "video"


def _finalise(settings: Settings, part: Path, suffix: str, digest: str, size: int) -> StoredVideo:
    """Validate by decoding, then atomically move the file under videos/<sha256><suffix>."""
    if size == 0:
        part.unlink(missing_ok=True)
        raise UploadError(422, "the file is empty")
    try:
        info = check_decodable(part)
    except VideoError as exc:
        part.unlink(missing_ok=True)
        raise UploadError(422, f"the file is not a usable video: {exc}") from exc
    settings.videos_dir.mkdir(parents=True, exist_ok=True)
    final = settings.videos_dir / f"{digest}{suffix}"
    os.replace(part, final)
    return StoredVideo(str(final.relative_to(settings.data_dir)), digest, size, info)


async def store_stream(settings: Settings, chunks: AsyncIterator[bytes], filename: str,
                       declared_size: int | None) -> StoredVideo:
    suffix = _suffix(filename)
    cap = settings.upload_max_bytes
    if declared_size is not None and declared_size > cap:
        raise UploadError(413, f"the file is {declared_size} bytes; the limit is {cap}")
    tmp_dir = settings.data_dir / "uploads"
    tmp_dir.mkdir(parents=True, exist_ok=True)
    part = tmp_dir / f"{secrets.token_hex(12)}.part"
    digest, size = hashlib.sha256(), 0
    try:
        with part.open("wb") as out:
            async for chunk in chunks:
                size += len(chunk)
                if size > cap:
                    raise UploadError(413, f"the upload exceeds the limit of {cap} bytes")
                digest.update(chunk)
                out.write(chunk)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    return _finalise(settings, part, suffix, digest.hexdigest(), size)


class ResumableUploads:
    """Pending uploads as <id>.part + <id>.json under data_dir/uploads."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.root = settings.data_dir / "uploads"
        self.root.mkdir(parents=True, exist_ok=True)

    def _meta(self, upload_id: str) -> Path:
        if not re.fullmatch(r"[0-9a-f]{24}", upload_id):
            raise UploadError(404, "no such upload")
        return self.root / f"{upload_id}.json"

    def create(self, owner_id: int, filename: str, name: str, size: int) -> PendingUpload:
        _suffix(filename)
        if size <= 0:
            raise UploadError(422, "the file is empty")
        if size > self.settings.upload_max_bytes:
            raise UploadError(413, f"the file is {size} bytes; the limit is {self.settings.upload_max_bytes}")
        upload = PendingUpload(secrets.token_hex(12), owner_id, filename, name, size)
        (self.root / f"{upload.id}.part").touch()
        self._meta(upload.id).write_text(json.dumps(asdict(upload)))
        return upload

    def get(self, upload_id: str, owner_id: int) -> PendingUpload:
        meta = self._meta(upload_id)
        if not meta.exists():
            raise UploadError(404, "no such upload")
        upload = PendingUpload(**json.loads(meta.read_text()))
        if upload.owner_id != owner_id:
            raise UploadError(404, "no such upload")
        upload.offset = (self.root / f"{upload.id}.part").stat().st_size
        return upload

    async def append(self, upload: PendingUpload, start: int, chunks: AsyncIterator[bytes]) -> int:
        """Write a chunk that starts at `start`; it must continue the bytes already received."""
        if start != upload.offset:
            raise UploadError(409, f"chunk starts at byte {start} but the server has {upload.offset}; "
                                   "resume from the server's offset")
        part = self.root / f"{upload.id}.part"
        offset = upload.offset
        with part.open("r+b") as out:
            out.seek(offset)
            async for chunk in chunks:
                if offset + len(chunk) > upload.size:
                    out.truncate(upload.offset)
                    raise UploadError(413, f"more bytes than the declared size {upload.size}")
                out.write(chunk)
                offset += len(chunk)
        return offset

    def complete(self, upload: PendingUpload) -> StoredVideo:
        if upload.offset != upload.size:
            raise UploadError(409, f"upload incomplete: {upload.offset} of {upload.size} bytes received")
        part = self.root / f"{upload.id}.part"
        digest = hashlib.sha256()
        with part.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
        self._meta(upload.id).unlink(missing_ok=True)
        return _finalise(self.settings, part, _suffix(upload.filename), digest.hexdigest(), upload.size)

    def discard(self, upload: PendingUpload) -> None:
        (self.root / f"{upload.id}.part").unlink(missing_ok=True)
        self._meta(upload.id).unlink(missing_ok=True)


def store_file(settings: Settings, source: Path) -> StoredVideo:
    """Copy a local video into the data directory the way an upload is stored (hash, validate, rename)."""
    suffix = _suffix(source.name)
    tmp_dir = settings.data_dir / "uploads"
    tmp_dir.mkdir(parents=True, exist_ok=True)
    part = tmp_dir / f"{secrets.token_hex(12)}.part"
    digest, size = hashlib.sha256(), 0
    with source.open("rb") as src, part.open("wb") as out:
        for block in iter(lambda: src.read(1 << 20), b""):
            digest.update(block)
            size += len(block)
            out.write(block)
    return _finalise(settings, part, suffix, digest.hexdigest(), size)
