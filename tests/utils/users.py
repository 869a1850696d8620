"""Users and logged-in clients for API tests."""

from __future__ import annotations

import secrets

from fastapi.testclient import TestClient

from app.services.users import create_user

PASSWORD = "correct-horse-battery"


def new_user(role: str = "physician") -> str:
    email = f"{role}-{secrets.token_hex(4)}@example.org"
    create_user(email, PASSWORD, role=role, name=f"Test {role}")
    return email


def login(client: TestClient, email: str, password: str = PASSWORD) -> str:
    response = client.post("/api/login", json={"email": email, "password": password})
    assert response.status_code == 200, response.text
    token = response.json()["csrf_token"]
    client.headers["X-CSRF-Token"] = token
    return token
