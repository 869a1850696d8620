"""`lesionmap createuser EMAIL`: add a user (the password is asked for, or read from --password-stdin)."""

from __future__ import annotations

import argparse
import getpass
import sys

from pydantic import ValidationError
from sqlmodel import select

NAME = "createuser"
HELP = "Create a user account (roles: physician, reviewer (read-only), admin)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("email")
    parser.add_argument("--role", choices=["physician", "reviewer", "admin"], default="physician")
    parser.add_argument("--name", default="", help="full name shown in the UI and the decision log")
    parser.add_argument("--password-stdin", action="store_true", help="read the password from standard input")
    parser.add_argument("--update", action="store_true", help="reset the password/role if the user exists")


def create_user(email: str, password: str, role: str = "physician", name: str = "", update: bool = False):
    from app.db import session_scope
    from app.logins import revoke_sessions
    from app.models import User, UserCreate
    from app.security import hash_password

    data = UserCreate(email=email.strip().lower(), password=password, role=role, full_name=name)
    with session_scope() as session:
        user = session.exec(select(User).where(User.email == data.email)).first()
        if user and not update:
            raise ValueError(f"user {data.email} exists (use --update to reset it)")
        user = user or User(email=data.email, hashed_password="")
        user.hashed_password = hash_password(data.password)
        user.role, user.full_name, user.is_active = data.role, data.full_name, True
        session.add(user)
        session.flush()
        if update:  # a reset password, like a changed one, ends every session logged in with the old
            revoke_sessions(session, user.id)
        return user.id


def run(args: argparse.Namespace) -> int:
    from app.migrate import upgrade

    upgrade()
    if args.password_stdin:
        password = sys.stdin.readline().rstrip("\n")
    else:
        password = getpass.getpass("password: ")
        if getpass.getpass("again: ") != password:
            raise ValueError("the passwords differ")
    try:
        user_id = create_user(args.email, password, args.role, args.name, args.update)
    except ValidationError as exc:
        raise ValueError("; ".join(e["msg"] for e in exc.errors())) from exc
    print(f"user {args.email} ({args.role}) has id {user_id}")
    return 0
