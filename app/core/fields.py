"""Limits and text types shared by every entry point (JSON bodies, forms, imports, the pipeline's prompt
parser), so that a label, a note or a name is checked the same way wherever it comes in, and the one
datetime type of every answer. Every text a client sends is one of these types: none holds a control
character (PostgreSQL refuses U+0000 in text and JSON, so a NUL that got in would be a 500 there and a
stored oddity on SQLite), and no JSON number field takes `true`/`false`. Pydantic only: the pure
pipeline imports it too. Path-parameter types are in app/api/fields.py."""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import Annotated, Any

from pydantic import AfterValidator, PlainSerializer, Strict, StringConstraints

# The database's integer columns are signed 64-bit; a larger id cannot name a row.
INT64_MAX = 2**63 - 1

LABEL_MAX = 120
NOTE_MAX = 2000
NAME_MAX = 255
PASSWORD_MAX = 128  # checked before hashing, so that a huge body costs nothing
MAX_PROMPTS_PER_REQUEST = 1000  # one seed box per lesion appearance; a procedure has tens

# C0 and C1 controls and DEL. (A lone surrogate, which no encoding can write, pydantic's str refuses.)
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f]")
_CONTROL_BUT_LINES = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")


def _refuse(pattern: re.Pattern[str], value: str) -> str:
    found = pattern.search(value)
    if found:
        raise ValueError(f"holds the control character U+{ord(found.group()):04X} at position {found.start()}; "
                         "text may not hold control characters")
    return value


def no_control(value: str) -> str:
    """`value`, or ValueError naming its first control character (tab and line breaks included)."""
    return _refuse(_CONTROL, value)


def _no_control_but_lines(value: str) -> str:
    return _refuse(_CONTROL_BUT_LINES, value)


def Text(max_length: int, *, min_length: int = 0, strip: bool = False, lines: bool = False) -> Any:  # noqa: N802
    """A text field of at most `max_length` characters and no control character (`lines`: tab and line
    breaks allowed, as in a note). The length is checked first, so a huge value costs nothing more."""
    return Annotated[str, StringConstraints(strip_whitespace=strip, min_length=min_length, max_length=max_length),
                     AfterValidator(_no_control_but_lines if lines else no_control)]


Label = Text(LABEL_MAX, strip=True)
Note = Text(NOTE_MAX, lines=True)
Name = Text(NAME_MAX, strip=True)
Filename = Text(NAME_MAX, min_length=1)
Email = Text(NAME_MAX)
Password = Text(PASSWORD_MAX)

# JSON's true and false are not numbers, but pydantic's lax mode reads false as 0 and true as 1 (a cut
# "at frame false"). Strict refuses them (and a string of digits) while still taking 3 for a float.
JsonInt = Annotated[int, Strict()]
JsonFloat = Annotated[float, Strict()]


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
