"""Video uploads written to disk in chunks, never held in memory.

Two ways in: one streaming request (the whole file as the body), or a resumable upload (create,
PUT chunks at the current offset, complete) that survives a dropped connection. Either way the
file is hashed while written and validated by decoding; a file that fails validation leaves nothing
behind. A valid one waits under uploads/ until its procedure row is written, and is then atomically
renamed into place (`place`, from register_video): a file under videos/ always has a row. Disk writes,
hashing and decoding run in a worker thread, off the event loop that serves every other request.

A resumable upload nobody touched for `upload_expiry_hours` is deleted (swept whenever one is created
or read), and a user holds at most `uploads_per_user_max` at a time: each may claim up to the upload
cap of disk. Its owner may discard it at any moment (the page's Cancel), even while a chunk is being
written or the upload completed: whichever comes second finds no upload (404), and a discarded one
leaves neither its file nor a procedure behind."""

from __future__ import annotations

import hashlib
import json
import os
import re
import secrets
import shutil
import time
from collections.abc import AsyncIterator
from dataclasses import asdict, dataclass
from pathlib import Path

from anyio import to_thread

from app.core.config import Settings
from app.core.hashing import sha256_of
from app.pipeline.video import VideoError, VideoInfo, check_decodable

ALLOWED_SUFFIXES = {".mp4", ".m4v", ".mov", ".avi", ".mkv", ".webm", ".mpg", ".mpeg", ".ts"}
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")
_ID = re.compile(r"[0-9a-f]{24}")
# Chunks of a request body are ~64 KiB; a thread hop per megabyte keeps the overhead negligible.
_WRITE_BATCH = 1 << 20


class UploadError(Exception):
    def __init__(self, status: int, detail: str) -> None:
        super().__init__(detail)
        self.status, self.detail = status, detail


@dataclass
class StoredVideo:
    relative_path: str  # where it goes, under the data directory: videos/<sha256><suffix>
    sha256: str
    size_bytes: int
    info: VideoInfo
    staged: Path  # where it waits, validated, until a row owns it


def place(settings: Settings, stored: StoredVideo) -> Path:
    """Move a validated video to its content-addressed place (replacing the same bytes if another
    procedure holds them). Its time is set to now: the orphan sweep spares files this young, so a video
    placed a moment before its row commits is not taken for an orphan."""
    final = settings.data_dir / stored.relative_path
    final.parent.mkdir(parents=True, exist_ok=True)
    os.replace(stored.staged, final)
    os.utime(final)
    return final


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
    """Validate by decoding; the file stays where it is until `place`."""
    if size == 0:
        part.unlink(missing_ok=True)
        raise UploadError(422, "the file is empty")
    try:
        info = check_decodable(part)
    except VideoError as exc:
        part.unlink(missing_ok=True)
        raise UploadError(422, f"the file is not a usable video: {exc}") from exc
    low, high = settings.video_min_side, settings.video_max_side
    if not (low <= info.width <= high and low <= info.height <= high):
        part.unlink(missing_ok=True)
        raise UploadError(422, f"the video is {info.width}x{info.height} pixels; each side must be between "
                               f"{low} and {high} (LESIONMAP_VIDEO_MIN_SIDE / _MAX_SIDE)")
    final = settings.videos_dir / f"{digest}{suffix}"
    return StoredVideo(final.relative_to(settings.data_dir).as_posix(), digest, size, info, part)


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
            async for batch in _batched(chunks):
                size += len(batch)
                if size > cap:
                    raise UploadError(413, f"the upload exceeds the limit of {cap} bytes")
                await to_thread.run_sync(_hash_and_write, digest, out, batch)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    return await to_thread.run_sync(_finalise, settings, part, suffix, digest.hexdigest(), size)


async def _batched(chunks: AsyncIterator[bytes]) -> AsyncIterator[bytes]:
    pending, held = [], 0
    async for chunk in chunks:
        pending.append(chunk)
        held += len(chunk)
        if held >= _WRITE_BATCH:
            yield b"".join(pending)
            pending, held = [], 0
    if held:
        yield b"".join(pending)


def _hash_and_write(digest, out, data: bytes) -> None:
    digest.update(data)
    out.write(data)


class ResumableUploads:
    """Pending uploads as <id>.part + <id>.json under data_dir/uploads."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.root = settings.data_dir / "uploads"
        self.root.mkdir(parents=True, exist_ok=True)

    def _meta(self, upload_id: str) -> Path:
        if not _ID.fullmatch(upload_id):
            raise UploadError(404, "no such upload")
        return self.root / f"{upload_id}.json"

    def _part(self, upload_id: str) -> Path:
        return self.root / f"{upload_id}.part"

    def expired(self) -> list[str]:
        """The pending uploads (and stray .part files, e.g. of a streamed upload cut off by a crash, or
        a validated video whose registration never finished) untouched for longer than the expiry."""
        cutoff = time.time() - self.settings.upload_expiry_hours * 3600
        newest: dict[str, float] = {}
        for path in self.root.iterdir():
            if path.suffix in (".part", ".json"):
                try:
                    mtime = path.stat().st_mtime
                except FileNotFoundError:
                    continue  # taken by a concurrent sweep or complete
                newest[path.stem] = max(newest.get(path.stem, 0.0), mtime)
        return [stem for stem, mtime in newest.items() if mtime < cutoff]

    def files_of(self, stem: str) -> list[Path]:
        return [p for p in (self._part(stem), self.root / f"{stem}.json") if p.exists()]

    def sweep(self) -> list[str]:
        """Delete the expired uploads; returns their ids."""
        gone = self.expired()
        for stem in gone:
            self._part(stem).unlink(missing_ok=True)
            (self.root / f"{stem}.json").unlink(missing_ok=True)
        return gone

    def pending(self, owner_id: int) -> list[PendingUpload]:
        mine = []
        for meta in self.root.glob("*.json"):
            try:
                upload = PendingUpload(**json.loads(meta.read_text()))
            except (OSError, ValueError, TypeError):
                continue
            if upload.owner_id == owner_id:
                mine.append(upload)
        return mine

    def create(self, owner_id: int, filename: str, name: str, size: int) -> PendingUpload:
        _suffix(filename)
        if size <= 0:
            raise UploadError(422, "the file is empty")
        if size > self.settings.upload_max_bytes:
            raise UploadError(413, f"the file is {size} bytes; the limit is {self.settings.upload_max_bytes}")
        self.sweep()
        open_now = len(self.pending(owner_id))
        if open_now >= self.settings.uploads_per_user_max:
            raise UploadError(409, f"you have {open_now} unfinished uploads, the most one user may hold; "
                                   "finish one or discard it (DELETE /api/uploads/ID)")
        free = shutil.disk_usage(self.root).free
        if size > free:
            raise UploadError(507, f"the file is {size} bytes but the server has {free} bytes free")
        upload = PendingUpload(secrets.token_hex(12), owner_id, filename, name, size)
        self._part(upload.id).touch()
        self._meta(upload.id).write_text(json.dumps(asdict(upload)))
        return upload

    def get(self, upload_id: str, owner_id: int) -> PendingUpload:
        meta = self._meta(upload_id)
        self.sweep()
        try:
            upload = PendingUpload(**json.loads(meta.read_text()))
        except FileNotFoundError:
            raise UploadError(404, "no such upload (unfinished uploads expire after "
                                   f"{self.settings.upload_expiry_hours:g} hours untouched, and a "
                                   "cancelled or completed one is gone)") from None
        if upload.owner_id != owner_id:
            raise UploadError(404, "no such upload")
        try:
            upload.offset = self._part(upload.id).stat().st_size
        except FileNotFoundError:  # discarded between the two reads
            raise UploadError(404, "no such upload (it was cancelled)") from None
        return upload

    async def append(self, upload: PendingUpload, start: int, end: int, chunks: AsyncIterator[bytes]) -> int:
        """Write the chunk of bytes start..end (inclusive), which must continue the bytes already
        received. A body longer or shorter than that range is refused and leaves the upload as it was."""
        if start != upload.offset:
            raise UploadError(409, f"chunk starts at byte {start} but the server has {upload.offset}; "
                                   "resume from the server's offset")
        if end >= upload.size:
            raise UploadError(416, f"the chunk ends at byte {end}, past the last byte {upload.size - 1} "
                                   f"of the declared size {upload.size}")
        expected = end - start + 1
        part = self._part(upload.id)
        offset = upload.offset
        try:
            out = part.open("r+b")
        except FileNotFoundError:  # discarded since get(); a chunk must not bring the file back
            raise UploadError(404, "no such upload (it was cancelled)") from None
        # A discard while the chunk is written unlinks the file under this handle: the rest of the
        # chunk goes nowhere, and nothing is left once the handle closes.
        with out:
            await to_thread.run_sync(out.seek, offset)
            async for batch in _batched(chunks):
                if offset + len(batch) > end + 1:
                    await to_thread.run_sync(out.truncate, upload.offset)
                    raise UploadError(400, f"the body is longer than Content-Range's {expected} bytes")
                await to_thread.run_sync(out.write, batch)
                offset += len(batch)
            if offset != end + 1:
                await to_thread.run_sync(out.truncate, upload.offset)
                raise UploadError(400, f"the body has {offset - upload.offset} bytes but Content-Range "
                                       f"declares {expected}")
        return offset

    def complete(self, upload: PendingUpload) -> StoredVideo:
        if upload.offset != upload.size:
            raise UploadError(409, f"upload incomplete: {upload.offset} of {upload.size} bytes received")
        part = self._part(upload.id)
        try:
            os.utime(part)  # the expiry sweep goes by time: the last chunk may be hours old
            digest = sha256_of(part)
            # The claim: once its description is gone, a discard finds no upload and cannot take the
            # file from under the procedure about to be registered.
            self._meta(upload.id).unlink()
        except FileNotFoundError:  # discarded (or completed by another request) since get()
            raise UploadError(404, "no such upload (it was cancelled)") from None
        return _finalise(self.settings, part, _suffix(upload.filename), digest, upload.size)

    def discard(self, upload: PendingUpload) -> None:
        """Delete a pending upload: its description first, so that a chunk or a completion arriving
        meanwhile finds no upload, then its bytes."""
        try:
            self._meta(upload.id).unlink()
        except FileNotFoundError:  # completed or discarded by another request since get()
            raise UploadError(404, "no such upload") from None
        self._part(upload.id).unlink(missing_ok=True)


def store_file(settings: Settings, source: Path) -> StoredVideo:
    """Copy a local video into the data directory the way an upload is stored (hash, validate; register_video
    moves it into place)."""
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
