"""Bad settings fail at start with a message that says what to change."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from app.core.config import Settings


def test_defaults_work_without_configuration(tmp_path, monkeypatch):
    monkeypatch.delenv("LESIONMAP_QUEUE_BACKEND")
    settings = Settings(data_dir=tmp_path)
    assert settings.db_url.endswith("lesionmap.db") and settings.queue_backend == "sqlite"
    assert settings.identity_merge_threshold == 0.5 and settings.identity_reject_threshold == 0.35
    assert settings.revisit_gap is None and settings.revisit_gap_steps == 30.0   # from the video
    assert settings.stride_for(45000) == 2 and settings.stride_for(400) == 1


@pytest.mark.parametrize("kwargs, words", [
    ({"tracker_engine": "magic"}, "LESIONMAP_TRACKER_ENGINE='magic' is unknown"),
    ({"tracker_engine": "sam2"}, "set LESIONMAP_SAM2_CHECKPOINT"),
    ({"depth_engine": "vggt", "vggt_checkpoint": "/no/such/file.pt"}, "is not a file"),
    ({"env": "production"}, "LESIONMAP_SECRET_KEY must be set"),
    ({"identity_merge_threshold": 0.3}, "must not exceed the merge threshold"),
    ({"queue_backend": "redis", "redis_url": "http://x"}, "redis:// URL"),
])
def test_bad_settings_say_what_to_change(kwargs, words):
    with pytest.raises(ValidationError, match=words):
        Settings(**kwargs)


def test_env_prefix(monkeypatch, tmp_path):
    monkeypatch.setenv("LESIONMAP_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("LESIONMAP_REVISIT_GAP", "200")
    settings = Settings()
    assert settings.data_dir == tmp_path and settings.revisit_gap == 200


def test_snapshot_leaves_out_secrets():
    snapshot = Settings(secret_key="s3cret-value").snapshot()
    assert "secret_key" not in snapshot and "s3cret-value" not in str(snapshot)
    assert snapshot["identity_merge_threshold"] == 0.5


def test_each_identity_setting_is_the_identity_param_of_its_name(monkeypatch):
    """LESIONMAP_IDENTITY_<NAME> sets IdentityParams.<name>, and the settings default to its defaults."""
    from dataclasses import fields

    from app.pipeline.identity import IdentityParams

    settable = [name.removeprefix("identity_") for name in Settings.model_fields if name.startswith("identity_")]
    assert "merge_threshold" in settable and set(settable) <= {f.name for f in fields(IdentityParams)}
    assert IdentityParams.from_settings(Settings()) == IdentityParams()
    monkeypatch.setenv("LESIONMAP_IDENTITY_MERGE_THRESHOLD", "0.6")
    monkeypatch.setenv("LESIONMAP_IDENTITY_FRAGMENT_GAP", "30")
    params = IdentityParams.from_settings(Settings())
    assert (params.merge_threshold, params.fragment_gap, params.reject_threshold) == (0.6, 30, 0.35)


@pytest.mark.parametrize("secret", ["x", "a" * 31])
def test_production_refuses_a_short_secret_key(secret):
    with pytest.raises(ValidationError, match="LESIONMAP_SECRET_KEY is .* needs at least 32"):
        Settings(env="production", secret_key=secret)


def test_production_takes_a_long_secret_and_development_any():
    assert Settings(env="production", secret_key="k" * 32).env == "production"
    assert Settings(env="development", secret_key="x").secret_key == "x"


@pytest.mark.slow  # two CLI processes, ~15 s
def test_what_the_program_writes_is_private_to_its_user(tmp_path):
    """Every file the CLI writes is 0600 and every directory 0700 (they were world-readable once)."""
    import os
    import stat
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[2]
    data = tmp_path / "data"
    env = {k: v for k, v in os.environ.items() if not k.startswith("LESIONMAP_")}
    env.update(LESIONMAP_DATA_DIR=str(data), PYTHONPATH=str(repo))
    for argv in (["migrate"], ["createuser", "who@example.org", "--password-stdin"]):
        done = subprocess.run([sys.executable, "-m", "app.cli", *argv], input="a-long-enough-password\n", text=True,
                              env=env, cwd=tmp_path, capture_output=True, timeout=120)
        assert done.returncode == 0, done.stderr
    modes = {p.relative_to(tmp_path).as_posix(): stat.S_IMODE(p.stat().st_mode) for p in [data, *data.rglob("*")]}
    assert "data/lesionmap.db" in modes
    wrong = {p: oct(m) for p, m in modes.items() if m != (0o700 if (tmp_path / p).is_dir() else 0o600)}
    assert wrong == {}


REPO = Path(__file__).resolve().parents[2]


def test_the_image_runs_as_an_unprivileged_user_through_the_cli():
    """Dockerfile: the last USER is not root and comes after every RUN (the image once ran as
    root); the command is the `lesionmap` CLI, whose entry point sets the 077 umask."""
    lines = [ln.strip() for ln in (REPO / "Dockerfile").read_text().splitlines() if ln.strip()
             and not ln.lstrip().startswith("#")]
    instructions = [ln.split(None, 1) for ln in lines if ln.split(None, 1)[0].isupper()]
    users = [i for i, (op, *_) in enumerate(instructions) if op == "USER"]
    assert users, "the Dockerfile has no USER instruction: the container runs as root"
    user = instructions[users[-1]][1].split(":")[0]
    assert user not in ("root", "0")
    assert all(op != "RUN" for op, *_ in instructions[users[-1]:])
    cmd = next(rest for op, rest in reversed(instructions) if op == "CMD")
    assert cmd.startswith('["lesionmap"')


def test_compose_runs_lesionmap_services_without_capabilities():
    yaml = pytest.importorskip("yaml")
    services = yaml.safe_load((REPO / "docker-compose.yml").read_text())["services"]
    ours = {name: s for name, s in services.items() if s.get("build")}
    assert {"migrate", "api", "worker"} <= set(ours)  # and worker-gpu, with the same hardening
    for name, service in ours.items():
        assert service["command"][0] == "lesionmap", name
        assert service.get("cap_drop") == ["ALL"] and "no-new-privileges:true" in service.get("security_opt", []), name
        assert service.get("user") in (None, "lesionmap", "10001:10001"), name


def test_where_the_proxy_and_the_model_files_live_does_not_change_the_config_hash(tmp_path):
    """A deployment detail is not a result's input: the proxy's address, and the model folder (its files
    are checked to be the shipped ones, so any folder that passes holds the same model)."""
    import shutil

    from app.engines.tracker.nanotrack_files import FILES, SHIPPED_DIR

    for name, _ in FILES.values():
        shutil.copy(SHIPPED_DIR / name, tmp_path / name)
    moved = Settings(trusted_proxies="10.0.0.1", nanotrack_dir=tmp_path).snapshot()
    assert moved == Settings().snapshot()


def test_a_patient_key_secret_given_must_be_long():
    with pytest.raises(ValueError, match="LESIONMAP_PATIENT_KEY_SECRET"):
        Settings(patient_key_secret="short")
    assert Settings(patient_key_secret="p" * 32).patient_key_secret == "p" * 32
