"""`lesionmap serve`'s uvicorn believes X-Forwarded-For only from the proxies LESIONMAP_TRUSTED_PROXIES
names: with none, a client on loopback that rotates the header is still one client to the login
throttle (uvicorn's own default believes loopback, which let it dodge the per-client limit)."""

from __future__ import annotations

import socket
import threading
import time
from contextlib import contextmanager

import httpx
import pytest
from sqlmodel import delete

from app.commands.serve import uvicorn_config
from app.core.config import Settings
from app.core.db import session_scope
from app.models import LoginFailure
from app.services.logins import MAX_FAILURES_PER_CLIENT


@pytest.fixture
def forget_failures():
    yield
    with session_scope() as session:
        session.exec(delete(LoginFailure))


@contextmanager
def _served(settings: Settings):
    """The app under serve's uvicorn settings, on a loopback port in this process."""
    import uvicorn

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn_config(settings, "127.0.0.1", port))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    assert server.started
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as client:
            yield client
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        sock.close()


def _guess(client: httpx.Client, i: int, forwarded: str) -> int:
    return client.post("/api/login", json={"email": f"nobody-{i}@example.org", "password": "guess-guess"},
                       headers={"X-Forwarded-For": forwarded}).status_code


def test_a_rotated_forwarded_for_does_not_reset_the_client_limit(forget_failures):
    with _served(Settings(trusted_proxies="")) as client:
        statuses = [_guess(client, i, f"203.0.113.{i}") for i in range(MAX_FAILURES_PER_CLIENT + 1)]
    assert statuses[:MAX_FAILURES_PER_CLIENT] == [401] * MAX_FAILURES_PER_CLIENT
    assert statuses[-1] == 429, "each forged address counted as a new client"


def test_a_named_proxy_forwards_the_clients_address(forget_failures):
    with _served(Settings(trusted_proxies="127.0.0.1")) as client:
        statuses = [_guess(client, i, "203.0.113.50") for i in range(MAX_FAILURES_PER_CLIENT)]
        assert statuses == [401] * MAX_FAILURES_PER_CLIENT
        assert _guess(client, 99, "203.0.113.50") == 429  # the client behind the proxy is limited
        assert _guess(client, 100, "203.0.113.51") == 401  # and another one behind it is not


def test_trusted_proxies_must_be_addresses():
    with pytest.raises(ValueError, match="LESIONMAP_TRUSTED_PROXIES"):
        Settings(trusted_proxies="10.0.0.1, proxy.local")
    assert Settings(trusted_proxies="10.0.0.1, 10.1.0.0/16, ::1, *").trusted_proxies
