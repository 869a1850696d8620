"""Build the configured engine of a role, falling back to nothing silently never."""

from __future__ import annotations

import importlib
from typing import Any

from app.engines.catalog import ENGINE_OPTIONS, ENGINES, checkpoint_field


class EngineUnavailable(RuntimeError):
    pass


def engine_class(role: str, name: str) -> type:
    path = ENGINES[role][name][0]
    module, _, cls = path.partition(":")
    return getattr(importlib.import_module(module), cls)


def load_engine(role: str, settings: Any, **kwargs: Any) -> Any:
    """The engine chosen in settings for `role`, built with its checkpoint when it has one."""
    name = getattr(settings, f"{role}_engine")
    cls = engine_class(role, name)
    ok, why = cls.is_available()
    if not ok:
        raise EngineUnavailable(f"{role} engine {name!r} is unavailable: {why}")
    field = checkpoint_field(role, name)
    if field:
        kwargs.setdefault("checkpoint", getattr(settings, field))
        kwargs.setdefault("device", settings.device)
    for keyword, setting in ENGINE_OPTIONS.get((role, name), {}).items():
        kwargs.setdefault(keyword, getattr(settings, setting))
    return cls(**kwargs)
