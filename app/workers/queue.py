"""The huey instance, built from settings: a SQLite file in data_dir by default, Redis when
configured, immediate (in-process, synchronous) in tests."""

from __future__ import annotations

from huey import Huey, MemoryHuey, RedisHuey, SqliteHuey

from app.core.config import Settings, get_settings


def build_huey(settings: Settings) -> Huey:
    if settings.queue_backend == "immediate":
        return MemoryHuey("lesionmap", immediate=True)
    if settings.queue_backend == "redis":
        return RedisHuey("lesionmap", url=settings.redis_url)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    return SqliteHuey("lesionmap", filename=str(settings.queue_path))


huey = build_huey(get_settings())
