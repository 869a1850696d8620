"""Field types shared by every entry point (JSON bodies, forms, imports, path parameters), so that a
label, a note or an id is checked the same way wherever it comes in."""

from __future__ import annotations

from typing import Annotated

from fastapi import Path
from pydantic import StringConstraints

# The database's integer columns are signed 64-bit; a larger id cannot name a row.
INT64_MAX = 2**63 - 1

LABEL_MAX = 120
NOTE_MAX = 2000
NAME_MAX = 255
PASSWORD_MAX = 128  # checked before hashing, so that a huge body costs nothing

DbId = Annotated[int, Path(ge=1, le=INT64_MAX, description="a row id")]
FrameIndex = Annotated[int, Path(ge=0, le=INT64_MAX, description="a video frame index")]
Label = Annotated[str, StringConstraints(strip_whitespace=True, max_length=LABEL_MAX)]
Note = Annotated[str, StringConstraints(max_length=NOTE_MAX)]
Name = Annotated[str, StringConstraints(strip_whitespace=True, max_length=NAME_MAX)]
