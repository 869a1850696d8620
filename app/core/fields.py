"""Limits and text types shared by every entry point (JSON bodies, forms, imports, the pipeline's prompt
parser), so that a label, a note or a name is checked the same way wherever it comes in. Pydantic only:
the pure pipeline imports it too. Path-parameter types are in app/api/fields.py."""

from __future__ import annotations

from typing import Annotated

from pydantic import StringConstraints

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
