"""Limits and text types shared by every entry point (JSON bodies, forms, imports, the pipeline's prompt
parser), so that a label, a note or a name is checked the same way wherever it comes in, and the one
datetime type of every answer. Pydantic only: the pure pipeline imports it too. Path-parameter types are
in app/api/fields.py."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from pydantic import AfterValidator, PlainSerializer, StringConstraints

# The database's integer columns are signed 64-bit; a larger id cannot name a row.
INT64_MAX = 2**63 - 1

LABEL_MAX = 120
NOTE_MAX = 2000
NAME_MAX = 255
PASSWORD_MAX = 128  # checked before hashing, so that a huge body costs nothing
MAX_PROMPTS_PER_REQUEST = 1000  # one seed box per lesion appearance; a procedure has tens

Label = Annotated[str, StringConstraints(strip_whitespace=True, max_length=LABEL_MAX)]
Note = Annotated[str, StringConstraints(max_length=NOTE_MAX)]
Name = Annotated[str, StringConstraints(strip_whitespace=True, max_length=NAME_MAX)]


def as_utc(value: datetime) -> datetime:
    """The same instant in UTC. Every time the app keeps is UTC, so a value without an offset is UTC:
    what a driver or column hands back without one (SQLite's text has none), never a local time."""
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def utc_iso(value: datetime) -> str:
    """RFC 3339 in UTC with its zone, as every answer writes it: 2026-12-17T01:02:03.456789Z."""
    return as_utc(value).isoformat().replace("+00:00", "Z")


# Every datetime an answer carries (the response models' fields): read as UTC and written with its zone
# ("...Z"), so that a browser's Date() takes it as UTC and shows it in the reader's local time; without
# the zone it would read a UTC time as a local one. The serializer converts too: a model built without
# validation (model_construct, an attribute set later) is written the same way.
UTCDatetime = Annotated[datetime, AfterValidator(as_utc), PlainSerializer(as_utc, return_type=datetime)]
