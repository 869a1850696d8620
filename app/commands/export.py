"""`lesionmap export PROCEDURE_ID`: write a procedure's lesion record JSON (schema lesionmap.record/1)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

NAME = "export"
HELP = "Export a procedure's lesion record JSON from the database"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("procedure_id", type=int)
    parser.add_argument("--out", type=Path, help="file to write (default: standard output)")
    parser.add_argument("--images", choices=["none", "url", "datauri"], default="datauri",
                        help="representative frames as embedded data URIs (default), API URLs, or none")


def run(args: argparse.Namespace) -> int:
    from app.core.config import get_settings
    from app.core.db import session_scope
    from app.core.migrate import upgrade
    from app.models import Procedure
    from app.pipeline.record import validate_record
    from app.services.audit import audit_now, cli_actor
    from app.services.record import record_for

    upgrade()
    with session_scope(write=False) as session:
        procedure = session.get(Procedure, args.procedure_id)
        if procedure is None:
            raise ValueError(f"no procedure {args.procedure_id}")
        if procedure.deleted_at is not None:
            raise ValueError(f"procedure {args.procedure_id} was deleted; its decision log is in the archive")
        record = record_for(session, procedure, get_settings(), args.images)
    audit_now(None, "export_record", "procedure", procedure.id, **cli_actor(), out=str(args.out or "stdout"))
    problems = validate_record(record)
    if problems:
        raise ValueError("the record does not match its schema:\n  " + "\n  ".join(problems))
    text = json.dumps(record, indent=2)
    if args.out:
        args.out.write_text(text)
        print(f"wrote {args.out} ({len(record['lesions'])} lesions)", file=sys.stderr)
    else:
        print(text)
    return 0
