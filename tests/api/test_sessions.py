"""Sessions the server can end (logout, password change), failed logins throttled (a growing delay per
account that a known browser skips, a hard limit per client) and audited, and the password length
checked before any hashing."""

from __future__ import annotations

from datetime import timedelta

import pytest
from fastapi.testclient import TestClient
from sqlmodel import delete, select

from app.core.db import session_scope
from app.models import AuditEvent, LoginFailure
from app.services.logins import FIRST_DELAY, FREE_FAILURES_PER_ACCOUNT, MAX_FAILURES_PER_CLIENT
from tests.utils.users import PASSWORD, login, new_user


@pytest.fixture
def forget_failures():
    yield
    with session_scope() as session:
        session.exec(delete(LoginFailure))


def _cookie(client: TestClient) -> str:
    return client.cookies["lesionmap_session"]


def test_a_cookie_saved_before_logout_reads_and_writes_nothing(app):
    with TestClient(app) as client:
        token = login(client, new_user("physician"))
        saved = _cookie(client)
        assert client.post("/api/logout").status_code == 200
    with TestClient(app, cookies={"lesionmap_session": saved}, headers={"X-CSRF-Token": token}) as replay:
        assert replay.get("/api/me").status_code == 401
        assert replay.get("/api/procedures").status_code == 401
        assert replay.post("/api/uploads", json={"filename": "a.mp4", "size": 10}).status_code == 401


def test_logout_from_the_page_ends_the_session_too(app):
    with TestClient(app, follow_redirects=False) as client:
        token = login(client, new_user("physician"))
        saved = _cookie(client)
        assert client.post("/logout", data={"csrf_token": token}).status_code == 303
    with TestClient(app, cookies={"lesionmap_session": saved}) as replay:
        assert replay.get("/api/me").status_code == 401


def test_a_password_change_ends_every_other_session(app):
    email = new_user("physician")
    with TestClient(app) as laptop, TestClient(app) as ward:
        login(laptop, email)
        login(ward, email)
        wrong = laptop.post("/api/me/password", json={"current_password": "nope-nope", "new_password": "n3w-passw0rd"})
        assert wrong.status_code == 403
        changed = laptop.post("/api/me/password", json={"current_password": PASSWORD, "new_password": "n3w-passw0rd"})
        assert changed.status_code == 200, changed.text
        laptop.headers["X-CSRF-Token"] = changed.json()["csrf_token"]
        assert laptop.get("/api/me").status_code == 200  # this session continues, on a new cookie
        assert ward.get("/api/me").status_code == 401
        assert ward.post("/api/login", json={"email": email, "password": PASSWORD}).status_code == 401
        login(ward, email, "n3w-passw0rd")


def _guess(client: TestClient, email: str) -> int:
    return client.post("/api/login", json={"email": email, "password": "guess-guess"}).status_code


def _age_failures(email: str, seconds: float) -> None:
    """As if the account's failures had happened `seconds` earlier."""
    with session_scope() as session:
        for row in session.exec(select(LoginFailure).where(LoginFailure.email == email)).all():
            row.at -= timedelta(seconds=seconds)
            session.add(row)


def test_failed_logins_delay_the_account_and_are_audited(app, forget_failures):
    email = new_user("physician")
    with TestClient(app, client=("10.0.0.7", 4000)) as client:
        for _ in range(FREE_FAILURES_PER_ACCOUNT):
            assert _guess(client, email) == 401
        blocked = client.post("/api/login", json={"email": email, "password": PASSWORD})
        assert blocked.status_code == 429 and 0 < int(blocked.headers["Retry-After"]) <= FIRST_DELAY.total_seconds()
    with TestClient(app, client=("10.0.0.8", 4000)) as elsewhere:  # the account waits, not the client
        assert elsewhere.post("/api/login", json={"email": email, "password": PASSWORD}).status_code == 429
    with session_scope(write=False) as session:
        failed = session.exec(select(AuditEvent).where(AuditEvent.action == "login_failed")).all()
    assert sum(e.detail.get("email") == email for e in failed) == FREE_FAILURES_PER_ACCOUNT


def test_the_account_delay_doubles_and_then_lets_the_right_password_in(app, forget_failures):
    email = new_user("physician")
    with TestClient(app, client=("10.0.0.12", 4000)) as client:
        for _ in range(FREE_FAILURES_PER_ACCOUNT):
            assert _guess(client, email) == 401
        assert _guess(client, email) == 429  # refused unrecorded: guessing in the wait gains nothing
        _age_failures(email, FIRST_DELAY.total_seconds() + 1)
        assert _guess(client, email) == 401  # one more guess after the wait ...
        again = client.post("/api/login", json={"email": email, "password": PASSWORD})
        assert again.status_code == 429  # ... and the next wait is twice as long
        assert FIRST_DELAY.total_seconds() < int(again.headers["Retry-After"]) <= 2 * FIRST_DELAY.total_seconds()
        _age_failures(email, 2 * FIRST_DELAY.total_seconds() + 1)
        login(client, email)  # not locked out for the whole window: the wait is over


def test_a_stranger_cannot_delay_the_physicians_own_browser(app, forget_failures):
    email = new_user("physician")
    with TestClient(app, client=("10.0.1.1", 4000)) as own:
        login(own, email)
        assert own.post("/api/logout").status_code == 200
        for i in range(3 * FREE_FAILURES_PER_ACCOUNT):  # from many addresses, past any per-client limit
            with TestClient(app, client=(f"10.0.2.{i}", 4000)) as stranger:
                stranger.post("/api/login", json={"email": email, "password": "guess-guess"})
        with TestClient(app, client=("10.0.2.99", 4000)) as stranger:
            assert stranger.post("/api/login", json={"email": email, "password": PASSWORD}).status_code == 429
        login(own, email)  # the browser the physician logged in from before is not delayed
        with session_scope(write=False) as session:
            assert session.exec(select(LoginFailure).where(LoginFailure.email == email)).first() is None


def test_a_device_cookie_is_for_its_account_and_password_only(app, forget_failures):
    email, other = new_user("physician"), new_user("physician")
    with TestClient(app, client=("10.0.3.1", 4000)) as browser:
        login(browser, other)  # a device cookie, but for another account
        for _ in range(FREE_FAILURES_PER_ACCOUNT):
            with TestClient(app, client=("10.0.3.2", 4000)) as stranger:
                assert _guess(stranger, email) == 401
        assert browser.post("/api/login", json={"email": email, "password": PASSWORD}).status_code == 429
    with TestClient(app, client=("10.0.3.3", 4000)) as laptop:
        login(laptop, other)
        saved = dict(laptop.cookies)
        changed = laptop.post("/api/me/password", json={"current_password": PASSWORD, "new_password": "n3w-passw0rd"})
        assert changed.status_code == 200
        for _ in range(FREE_FAILURES_PER_ACCOUNT):
            assert _guess(laptop, other) == 401
        with TestClient(app, client=("10.0.3.4", 4000), cookies=saved) as copy:  # signed with the old password
            assert copy.post("/api/login", json={"email": other, "password": "n3w-passw0rd"}).status_code == 429
        assert laptop.post("/api/login", json={"email": other, "password": "n3w-passw0rd"}).status_code == 200


def test_failed_logins_are_throttled_per_client(app, forget_failures):
    email = new_user("physician")
    with TestClient(app, client=("10.0.0.9", 4000)) as client:
        login(client, email)  # a known device gets no more guesses than any client
        for i in range(MAX_FAILURES_PER_CLIENT):
            client.post("/api/login", json={"email": f"nobody-{i}@example.org", "password": "guess-guess"})
        assert client.post("/api/login", json={"email": email, "password": PASSWORD}).status_code == 429
    with TestClient(app, client=("10.0.0.10", 4000)) as other:
        login(other, new_user("physician"))


def test_the_login_page_shows_the_throttle(app, forget_failures):
    email = new_user("physician")
    with TestClient(app, client=("10.0.0.11", 4000), follow_redirects=False) as client:
        page = client.get("/login").text
        token = page.split('name="csrf_token" value="')[1].split('"')[0]
        for _ in range(FREE_FAILURES_PER_ACCOUNT):
            client.post("/login", data={"email": email, "password": "guess-guess", "csrf_token": token})
        blocked = client.post("/login", data={"email": email, "password": PASSWORD, "csrf_token": token})
        assert blocked.status_code == 429 and "Too many failed logins" in blocked.text


def test_a_huge_password_is_refused_before_hashing(anon):
    response = anon.post("/api/login", json={"email": "a@example.org", "password": "x" * 100_000})
    assert response.status_code == 422


def test_a_password_reset_from_the_cli_ends_the_users_sessions(app):
    from app.services.users import create_user

    email = new_user("physician")
    with TestClient(app) as client:
        login(client, email)
        create_user(email, "r3set-passw0rd", update=True)
        assert client.get("/api/me").status_code == 401
        login(client, email, "r3set-passw0rd")
