"""The one settings object. Every knob is an env var with prefix LESIONMAP_ (or a field of a
config file passed to `lesionmap analyze --config`). Bad settings fail at start, saying what to change."""

from __future__ import annotations

import ipaddress
import json
import secrets
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.engines.catalog import ENGINES, checkpoint_field
from app.pipeline.identity.types import IdentityParams

DEV_SECRET = "dev-insecure-change-me"
# The session cookie's HMAC key: a short one can be brute-forced offline from any cookie it signed.
SECRET_MIN_LENGTH = 32
_IDENTITY = IdentityParams()  # the identity defaults, written once there


class Settings(BaseSettings):
    # hide_input_in_errors: a refused setting's message would otherwise quote every input, the secret
    # key and the database and Redis passwords among them.
    model_config = SettingsConfigDict(env_prefix="LESIONMAP_", extra="forbid", validate_default=True,
                                      hide_input_in_errors=True)

    env: Literal["development", "production"] = "development"
    data_dir: Path = Path("data")
    database_url: str | None = None
    secret_key: str = DEV_SECRET
    # The key patient keys are hashed with (HMAC-SHA256; app/services/patients.py). Unset: a random
    # secret made for this installation on first use, kept in <data_dir>/patient-key.secret (mode 0600).
    # Every web and worker process must see the same one (a shared data dir, or this setting); losing it
    # makes every stored patient unreachable by its key.
    patient_key_secret: str | None = None
    upload_max_bytes: int = Field(default=20 * 1024**3, gt=0)
    # Every request body but a video upload's. JSON bodies are small (a prompt is ~60 bytes); a VOC
    # import (one XML of ~500 bytes per boxed frame) gets its own, larger cap.
    body_max_bytes: int = Field(default=1024**2, gt=0)
    import_max_bytes: int = Field(default=64 * 1024**2, gt=0)
    # A resumable upload nobody touched for this long is deleted; each user holds at most this many.
    upload_expiry_hours: float = Field(default=24.0, gt=0)
    uploads_per_user_max: int = Field(default=4, ge=1)
    # Peers whose X-Forwarded-For / X-Forwarded-Proto are believed (addresses or networks, comma
    # separated; "*" for any). Empty: the headers are ignored and the client is the TCP peer, so that
    # nobody can rename themselves past the per-client login limit by sending the header.
    trusted_proxies: str = ""
    # The frame sizes an upload may have (each side, pixels). Below the minimum there is too little image
    # for Layer 1's local features (a 16-pixel-wide video has none); above the maximum one decoded frame
    # alone takes hundreds of MB at every stage. 4096 admits 4K UHD (3840x2160).
    video_min_side: int = Field(default=32, ge=2)
    video_max_side: int = Field(default=4096, ge=2)
    # A request body that stops arriving (a client that sent half and went quiet) gets a 408 after this
    # many seconds without a byte, instead of holding its connection and upload slot forever.
    body_timeout_s: float = Field(default=60.0, gt=0)

    queue_backend: Literal["sqlite", "redis", "immediate"] = "sqlite"
    redis_url: str = "redis://127.0.0.1:6379/0"
    job_max_attempts: int = Field(default=2, ge=1)
    # A worker that dies mid-job (killed, out of memory) is not the job's error: deaths have their own
    # allowance, and each re-queue after one waits longer (this many seconds, doubling per death), so
    # that a job that keeps killing its worker fails with a message instead of failing the next job.
    job_max_deaths: int = Field(default=5, ge=1)
    job_death_backoff_s: float = Field(default=10.0, ge=0)
    # A worker lowers its CPU priority by this much (Unix nice), so that on a host it shares with the
    # server the review pages are served first and the pipeline takes the cores they leave; 0 keeps it.
    worker_nice: int = Field(default=10, ge=0, le=19)
    # Jobs one worker process runs at once; 0: one per CPU it may use. Most stages keep about one core
    # busy, and a procedure's track parts need not wait for its Layer 1, so one job at a time leaves a
    # core of a small host idle for most of a procedure.
    worker_threads: int = Field(default=0, ge=0, le=64)

    # Engines per role; deep ones need a local checkpoint (never downloaded).
    descriptor_engine: str = "classical"
    tracker_engine: str = "nanotrack"  # shipped with the package: no checkpoint to configure
    depth_engine: str = "classical"
    embedder_engine: str = "classical"
    device: Literal["auto", "cpu", "cuda"] = "auto"
    netvlad_checkpoint: Path | None = None
    sam2_checkpoint: Path | None = None
    sam2_config: str = "configs/sam2.1/sam2.1_hiera_t.yaml"
    # The NanoTrack v2 files' folder; None: the copy shipped in the package (checked by SHA-256).
    nanotrack_dir: Path | None = None
    vggt_checkpoint: Path | None = None
    endo3r_checkpoint: Path | None = None
    endofm_checkpoint: Path | None = None

    # Layer 1 (registry and topology). stride None = 2 above `long_procedure_frames`, else 1.
    stride: int | None = Field(default=None, ge=1)
    long_procedure_frames: int = Field(default=5000, ge=1)
    work_width: int = Field(default=320, ge=64)
    revisit_gap: int | None = Field(default=None, ge=1)   # registry frames; None: revisit_gap_steps
    revisit_gap_steps: float = Field(default=30.0, gt=0)
    entry_cut: int | None = Field(default=None, ge=0)
    # The viewer's frame pack: Layer 1 keeps every registry frame as a JPEG at source size (about
    # 60 kB each at 1240x1080, 1.4 GB for a 45,000-frame procedure), so any frame is served with one
    # read instead of a decode from its keyframe. Off: frames are decoded on request and cached.
    frame_pack: bool = True

    # Layer 3.
    local3d_max_frames: int = Field(default=48, ge=2)

    # Layer 4: each `identity_<name>` is IdentityParams' field <name> (app/pipeline/identity/types.py,
    # which documents it and holds its default; IdentityParams.from_settings reads them by that name).
    # Pair score = weighted mean of the components; auto-merge at >= merge threshold (the paper's
    # adopted value), reject below the reject threshold.
    identity_merge_threshold: float = Field(default=_IDENTITY.merge_threshold, ge=0, le=1)
    identity_reject_threshold: float = Field(default=_IDENTITY.reject_threshold, ge=0, le=1)
    identity_weight_appearance: float = Field(default=_IDENTITY.weight_appearance, ge=0)
    identity_weight_node: float = Field(default=_IDENTITY.weight_node, ge=0)
    identity_weight_temporal: float = Field(default=_IDENTITY.weight_temporal, ge=0)
    # Auto-merge gates (place agreement, app/pipeline/identity/score.py place_disagreement).
    identity_node_merge_min: float = Field(default=_IDENTITY.node_merge_min, ge=0, le=1)
    identity_size_ratio_max: float = Field(default=_IDENTITY.size_ratio_max, ge=1)
    identity_fragment_gap: int = Field(default=_IDENTITY.fragment_gap, ge=0)
    identity_ambiguity_margin: float = Field(default=_IDENTITY.ambiguity_margin, ge=0)

    @model_validator(mode="after")
    def _check(self) -> Settings:
        problems: list[str] = []
        for role, engines in ENGINES.items():
            name = getattr(self, f"{role}_engine")
            if name not in engines:
                problems.append(
                    f"LESIONMAP_{role.upper()}_ENGINE={name!r} is unknown; choose one of {sorted(engines)}"
                )
                continue
            field = checkpoint_field(role, name)
            if field and getattr(self, field) is None:
                problems.append(
                    f"LESIONMAP_{role.upper()}_ENGINE={name!r} needs a local checkpoint: set "
                    f"LESIONMAP_{field.upper()} to its path, or use the classical engine"
                )
            elif field and not Path(getattr(self, field)).is_file():
                problems.append(f"LESIONMAP_{field.upper()}={getattr(self, field)} is not a file")
        if self.tracker_engine == "nanotrack":
            from app.engines.tracker.nanotrack_files import SHIPPED_DIR, ModelFileError, verified_files

            try:  # a missing or damaged model stops the program at start, not at the first track
                verified_files(self.nanotrack_dir or SHIPPED_DIR)
            except ModelFileError as exc:
                problems.append(str(exc))
        if self.patient_key_secret is not None and len(self.patient_key_secret) < SECRET_MIN_LENGTH:
            problems.append(f"LESIONMAP_PATIENT_KEY_SECRET is {len(self.patient_key_secret)} characters; it needs at "
                            f"least {SECRET_MIN_LENGTH}")
        if self.env != "development" and self.secret_key == DEV_SECRET:
            problems.append("LESIONMAP_SECRET_KEY must be set to a long random value outside development")
        elif self.env != "development" and len(self.secret_key) < SECRET_MIN_LENGTH:
            problems.append(f"LESIONMAP_SECRET_KEY is {len(self.secret_key)} characters; outside development it "
                            f"needs at least {SECRET_MIN_LENGTH} (python -c 'import secrets; "
                            "print(secrets.token_urlsafe(48))' makes one)")
        try:  # IdentityParams holds the rules the identity settings must keep together
            IdentityParams.from_settings(self)
        except ValueError as exc:
            problems.append(f"LESIONMAP_IDENTITY_ settings: {exc}")
        problems += _proxy_problems(self.trusted_proxies)
        if self.video_min_side > self.video_max_side:
            problems.append(f"LESIONMAP_VIDEO_MIN_SIDE={self.video_min_side} is above "
                            f"LESIONMAP_VIDEO_MAX_SIDE={self.video_max_side}")
        if self.queue_backend == "redis" and not self.redis_url.startswith(("redis://", "rediss://", "unix://")):
            problems.append("LESIONMAP_REDIS_URL must be a redis:// URL when the queue backend is redis")
        if problems:
            raise ValueError("bad lesionmap settings:\n  - " + "\n  - ".join(problems))
        return self

    @property
    def db_url(self) -> str:
        return self.database_url or f"sqlite:///{(self.data_dir / 'lesionmap.db').resolve()}"

    @property
    def videos_dir(self) -> Path:
        return self.data_dir / "videos"

    @property
    def artifacts_dir(self) -> Path:
        return self.data_dir / "artifacts"

    @property
    def queue_path(self) -> Path:
        return self.data_dir / "queue.db"

    def stride_for(self, frame_count: int) -> int:
        if self.stride is not None:
            return self.stride
        return 2 if frame_count > self.long_procedure_frames else 1

    def snapshot(self) -> dict[str, Any]:
        """What reproduces a run: every field except secrets and deployment (paths, the database and
        queue, request limits, the worker's priority, the viewer's frame pack): one SQLite process and
        many workers on PostgreSQL give the same record, config hash included."""
        skip = {"secret_key", "patient_key_secret", "database_url", "data_dir", "redis_url", "queue_backend", "job_max_attempts",
                "job_max_deaths", "job_death_backoff_s",
                "body_max_bytes", "import_max_bytes", "upload_expiry_hours", "uploads_per_user_max",
                "video_min_side", "video_max_side", "body_timeout_s",
                "worker_nice", "worker_threads", "frame_pack", "trusted_proxies",
                # the model's folder: the files in it are checked to be the shipped ones, byte for byte
                "nanotrack_dir"}
        return json.loads(self.model_dump_json(exclude=skip))


def _proxy_problems(value: str) -> list[str]:
    bad = []
    for item in filter(None, (part.strip() for part in value.split(","))):
        if item == "*":
            continue
        try:
            ipaddress.ip_network(item, strict=False)
        except ValueError:
            bad.append(item)
    return [f"LESIONMAP_TRUSTED_PROXIES: {', '.join(map(repr, bad))} is not an address or network "
            "(e.g. 10.0.0.5 or 10.0.0.0/24)"] if bad else []


def load_config_file(path: Path) -> dict[str, Any]:
    """A run config: JSON object of Settings fields (lower-case names, no prefix)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read config file {path}: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"config file {path} must hold a JSON object of settings")
    return data


@lru_cache
def get_settings() -> Settings:
    return Settings()


def random_secret() -> str:
    return secrets.token_urlsafe(48)
