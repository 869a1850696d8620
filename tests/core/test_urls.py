"""URLs as commands print them: every password masked, everything else as written."""

from __future__ import annotations

import pytest

from app.core.urls import redact_url


@pytest.mark.parametrize(("url", "shown"), [
    ("redis://:hunter2@127.0.0.1:6379/0", "redis://:***@127.0.0.1:6379/0"),
    ("redis://worker:hunter2@queue.internal:6380/1", "redis://worker:***@queue.internal:6380/1"),
    # An @ inside the password: the host is what follows the last one.
    ("rediss://:pa@ss@10.0.0.5:6379", "rediss://:***@10.0.0.5:6379"),
    ("unix:///run/redis.sock?db=2&password=hunter2", "unix:///run/redis.sock?db=2&password=***"),
    ("postgresql+psycopg://lesionmap:hun%40ter2@db:5432/lesionmap?sslmode=require",
     "postgresql+psycopg://lesionmap:***@db:5432/lesionmap?sslmode=require"),
    ("postgresql+psycopg://lesionmap@db/lesionmap?PassWord=hunter2", "postgresql+psycopg://lesionmap@db/lesionmap?PassWord=***"),
])
def test_passwords_are_masked_and_the_rest_kept(url, shown):
    assert redact_url(url) == shown
    assert "hunter2" not in redact_url(url) and "ter2" not in redact_url(url)


@pytest.mark.parametrize("url", ["redis://127.0.0.1:6379/0", "redis://worker@host/0", "sqlite:////srv/data/lesionmap.db",
                                 "sqlite:///relative.db", "postgresql+psycopg://db/lesionmap?sslmode=require"])
def test_urls_without_a_password_are_unchanged(url):
    assert redact_url(url) == url


def test_an_unparseable_url_shows_nothing_of_itself():
    assert redact_url("redis://:hunter2@[::1") == "***"
    assert redact_url("") == "" and redact_url(None) == ""
