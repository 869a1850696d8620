"""A request body that stops arriving is answered 408 and its connection closed, against a real uvicorn
on loopback: raw sockets send the headers and half a body, then go quiet. A streamed upload cut off so
leaves no temporary file."""

from __future__ import annotations

import http.client
import json
import socket
import threading
import time

import pytest
import uvicorn

from app import main
from app.core.config import get_settings
from tests.utils.users import PASSWORD, new_user

TIMEOUT_S = 1.0


@pytest.fixture
def server(monkeypatch):
    settings = get_settings().model_copy(update={"body_timeout_s": TIMEOUT_S})
    monkeypatch.setattr(main, "get_settings", lambda: settings)
    config = uvicorn.Config(main.create_app(), host="127.0.0.1", port=0, log_level="warning", lifespan="off")
    running = uvicorn.Server(config)
    thread = threading.Thread(target=running.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not running.started:
        assert time.monotonic() < deadline and thread.is_alive(), "uvicorn did not start"
        time.sleep(0.02)
    yield running.servers[0].sockets[0].getsockname()[1]
    running.should_exit = True
    thread.join(10)


def _stall(port: int, head: str, half: bytes) -> tuple[bytes, float]:
    """Send `head` and `half` of a body, then nothing; the server's whole answer and when it closed."""
    with socket.create_connection(("127.0.0.1", port), timeout=15) as sock:
        sock.sendall(head.encode() + b"\r\n" + half)
        start, answer = time.monotonic(), b""
        while chunk := sock.recv(65536):  # b"" once the server closes the connection
            answer += chunk
        return answer, time.monotonic() - start


def test_a_stalled_json_body_is_a_408_and_the_connection_closes(server):
    body = json.dumps({"email": "someone@example.org", "password": "whatever-it-is"}).encode()
    head = (f"POST /api/login HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
            f"Content-Length: {len(body)}\r\n")
    answer, waited = _stall(server, head, body[: len(body) // 2])
    assert answer.startswith(b"HTTP/1.1 408 "), answer[:200]
    assert b"the request body stopped arriving" in answer
    assert TIMEOUT_S <= waited < TIMEOUT_S + 5


def test_a_stalled_upload_is_a_408_and_leaves_no_file(server, video, data_dir):
    conn = http.client.HTTPConnection("127.0.0.1", server, timeout=10)
    conn.request("POST", "/api/login", json.dumps({"email": new_user(), "password": PASSWORD}),
                 {"Content-Type": "application/json"})
    login = conn.getresponse()
    cookie = "; ".join(c.split(";")[0] for c in login.headers.get_all("set-cookie"))
    csrf = json.loads(login.read())["csrf_token"]
    conn.close()
    uploads = data_dir / "uploads"
    before = set(uploads.iterdir()) if uploads.exists() else set()
    head = (f"POST /api/procedures?filename=clip.mp4 HTTP/1.1\r\nHost: 127.0.0.1\r\nCookie: {cookie}\r\n"
            f"X-CSRF-Token: {csrf}\r\nContent-Type: video/mp4\r\nContent-Length: {len(video)}\r\n")
    answer, _ = _stall(server, head, video[: len(video) // 2])
    assert answer.startswith(b"HTTP/1.1 408 "), answer[:200]
    assert (set(uploads.iterdir()) if uploads.exists() else set()) == before


def test_a_slow_body_that_keeps_arriving_is_read(server):
    body = json.dumps({"email": "someone@example.org", "password": "whatever-it-is"}).encode()
    with socket.create_connection(("127.0.0.1", server), timeout=15) as sock:
        sock.sendall(f"POST /api/login HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                     f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode())
        for i in range(0, len(body), len(body) // 3 + 1):  # each pause is under the timeout, together over
            time.sleep(TIMEOUT_S * 0.6)
            sock.sendall(body[i:i + len(body) // 3 + 1])
        answer = b""
        while chunk := sock.recv(65536):
            answer += chunk
    assert answer.startswith(b"HTTP/1.1 401 "), answer[:200]
