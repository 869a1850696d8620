"""A real server (`lesionmap serve` with its worker, SQLite queue) on a free loopback port, and real
Chromium (Debian's package) driven by Playwright. Screenshots go to test-artifacts/screenshots/."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

REPO = Path(__file__).resolve().parents[2]
SCREENSHOTS = REPO / "test-artifacts" / "screenshots"
CHROMIUM = os.environ.get("LESIONMAP_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--enable-unsafe-swiftshader"]
EMAIL, PASSWORD = "doctor@example.org", "browser-test-pass"


@dataclass
class Server:
    url: str
    env: dict[str, str]
    data_dir: Path
    log: Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def running_server(root: Path, **settings: str) -> Iterator[Server]:
    """`lesionmap serve` with its worker on a free port, over a fresh data dir in `root`, with the
    physician EMAIL; `settings` are more environment variables (LESIONMAP_...)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("LESIONMAP_")}
    env.update(LESIONMAP_DATA_DIR=str(root / "data"), LESIONMAP_QUEUE_BACKEND="sqlite", PYTHONPATH=str(REPO),
               **settings)
    created = subprocess.run([sys.executable, "-m", "app.cli", "createuser", EMAIL, "--password-stdin",
                              "--name", "Dr Browser"], input=PASSWORD + "\n", text=True, env=env,
                             capture_output=True, timeout=120, cwd=REPO)
    assert created.returncode == 0, created.stderr
    port = _free_port()
    log = root / "server.log"
    with log.open("w") as out:
        # Own process group: the serve process and the worker it starts are stopped together.
        proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port)], env=env, cwd=REPO,
                                stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx.get(f"{url}/health", timeout=2).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline or proc.poll() is not None:
            _kill_group(proc.pid, signal.SIGKILL)
            raise AssertionError(f"the server did not start:\n{log.read_text()[-3000:]}")
        time.sleep(0.3)
    try:
        yield Server(url=url, env=env, data_dir=root / "data", log=log)
    finally:
        _kill_group(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            pass
        time.sleep(0.5)
        _kill_group(proc.pid, signal.SIGKILL)  # the worker, if it outlived serve


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("server")) as running:
        yield running


def _kill_group(pid: int, sig: int) -> None:
    try:
        os.killpg(pid, sig)
    except ProcessLookupError:
        pass


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, server):
    context = browser.new_context(viewport={"width": 1400, "height": 1000}, accept_downloads=True)
    pg = context.new_page()
    pg.errors, pg.console = [], []
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    pg.on("console", lambda m: pg.console.append(m.text))
    pg.set_default_timeout(30_000)
    yield pg
    context.close()


def screenshot(page, name: str) -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=True)
    return path


def log_in(page, server: Server) -> None:
    page.goto(f"{server.url}/login")
    page.get_by_label("E-mail").fill(EMAIL)
    page.get_by_label("Password").fill(PASSWORD)
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url(f"{server.url}/")


def upload_and_track(page, server: Server, video: Path, prompt_frame: int = 6) -> tuple[int, list[dict]]:
    """`video` (write_blob_video's) uploaded through the page's session, its disc prompted at
    `prompt_frame`, tracked, and every job left to finish: (procedure id, its jobs)."""
    from tests.utils.videos import blob_box

    headers = {"X-CSRF-Token": page.get_attribute('meta[name="csrf-token"]', "content")}
    created = page.request.post(f"{server.url}/api/procedures?filename={video.name}", data=video.read_bytes(),
                                headers={**headers, "Content-Type": "application/octet-stream"})
    assert created.status == 201, created.text()
    pid = created.json()["procedure"]["id"]
    wait_idle(page, server, pid)
    prompt = page.request.post(f"{server.url}/api/procedures/{pid}/prompts",
                               data={"frame": prompt_frame, "box": blob_box(prompt_frame)}, headers=headers)
    assert prompt.status == 201, prompt.text()
    assert page.request.post(f"{server.url}/api/procedures/{pid}/tracking", data={}, headers=headers).ok
    return pid, wait_idle(page, server, pid)


def wait_idle(page, server: Server, procedure_id: int, timeout: float = 240.0) -> list[dict]:
    """Until no job of the procedure is queued or running (through the page's own session)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        jobs = page.request.get(f"{server.url}/api/procedures/{procedure_id}/jobs").json()["data"]
        if jobs and not any(j["status"] in ("queued", "running") for j in jobs):
            return jobs
        time.sleep(0.5)
    raise AssertionError(f"jobs still running after {timeout} s: {jobs}\n{server.log.read_text()[-2000:]}")
