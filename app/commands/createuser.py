"""`lesionmap createuser EMAIL`: add a user (the password is asked for, or read from --password-stdin)."""

from __future__ import annotations

import argparse
import getpass
import sys

from pydantic import ValidationError

NAME = "createuser"
HELP = "Create a user account (roles: physician, reviewer (read-only), admin)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("email")
    parser.add_argument("--role", choices=["physician", "reviewer", "admin"], default="physician")
    parser.add_argument("--name", default="", help="full name shown in the UI and the decision log")
    parser.add_argument("--password-stdin", action="store_true", help="read the password from standard input")
    parser.add_argument("--update", action="store_true", help="reset the password/role if the user exists")


def run(args: argparse.Namespace) -> int:
    from app.core.migrate import upgrade
    from app.services.audit import cli_actor
    from app.services.users import create_user

    upgrade()
    if args.password_stdin:
        password = sys.stdin.readline().rstrip("\n")
    else:
        password = getpass.getpass("password: ")
        if getpass.getpass("again: ") != password:
            raise ValueError("the passwords differ")
    try:
        user_id = create_user(args.email, password, args.role, args.name, args.update, by=cli_actor())
    except ValidationError as exc:
        raise ValueError("; ".join(e["msg"] for e in exc.errors())) from exc
    print(f"user {args.email} ({args.role}) has id {user_id}")
    return 0
