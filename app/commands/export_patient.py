"""`lesionmap export-patient PATIENT_ID`: write a patient's record JSON (schema lesionmap.patient/1)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

NAME = "export-patient"
HELP = "Export a patient's record JSON (every procedure's lesions across examinations) from the database"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("patient_id", type=int)
    parser.add_argument("--out", type=Path, help="file to write (default: standard output)")


def run(args: argparse.Namespace) -> int:
    from app.core.config import get_settings
    from app.core.db import session_scope
    from app.core.migrate import upgrade
    from app.models import Patient
    from app.services.audit import audit_now, cli_actor
    from app.services.cross_exam import patient_record, validate_patient_record

    upgrade()
    with session_scope(write=False) as session:
        if session.get(Patient, args.patient_id) is None:
            raise ValueError(f"no patient {args.patient_id}")
        record = patient_record(session, get_settings(), args.patient_id)
    audit_now(None, "export_patient_record", "patient", args.patient_id, **cli_actor(),
              out=str(args.out or "stdout"))
    problems = validate_patient_record(record)
    if problems:
        raise ValueError("the patient record does not match its schema:\n  " + "\n  ".join(problems))
    text = json.dumps(record, indent=2)
    if args.out:
        args.out.write_text(text)
        print(f"wrote {args.out} ({len(record['procedures'])} procedures, {len(record['lesions'])} lesions)",
              file=sys.stderr)
    else:
        print(text)
    return 0
