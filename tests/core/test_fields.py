"""The one datetime type of the answers (app/core/fields.UTCDatetime), and what the database hands back
for it to read: aware UTC on SQLite (whose text carries no offset) and on PostgreSQL (timestamptz in a
UTC session) alike."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone

from pydantic import BaseModel
from sqlmodel import Session, select

from app.core.db import get_engine, write_bind
from app.core.fields import UTCDatetime, as_utc, utc_iso
from app.models import AuditEvent


class Answer(BaseModel):
    at: UTCDatetime
    maybe: UTCDatetime | None = None


def test_a_time_is_written_in_utc_with_its_zone():
    naive = datetime(2026, 12, 17, 1, 2, 3, 456789)  # the app keeps UTC: a value without offset is UTC
    paris = datetime(2026, 12, 17, 2, 2, 3, 456789, tzinfo=timezone(timedelta(hours=1)))
    for value in (naive, paris, naive.replace(tzinfo=UTC), "2026-12-17T01:02:03.456789", "2026-12-17T02:02:03.456789+01:00"):
        assert Answer(at=value, maybe=value).model_dump_json() == (
            '{"at":"2026-12-17T01:02:03.456789Z","maybe":"2026-12-17T01:02:03.456789Z"}'), value
    assert Answer(at=naive).model_dump()["at"] == naive.replace(tzinfo=UTC)
    # Built without validation, it is still written with its zone.
    assert Answer.model_construct(at=naive, maybe=None).model_dump_json() == '{"at":"2026-12-17T01:02:03.456789Z","maybe":null}'
    assert utc_iso(paris) == "2026-12-17T01:02:03.456789Z" and as_utc(paris) == paris


def test_the_schema_says_date_time():
    schema = Answer.model_json_schema(mode="serialization")
    assert schema["properties"]["at"] == {"format": "date-time", "title": "At", "type": "string"}


def test_the_database_hands_back_aware_utc():
    engine = get_engine()
    with Session(write_bind(engine)) as session:
        event = AuditEvent(action="test_datetime_roundtrip")
        session.add(event)
        session.commit()
        event_id, written = event.id, event.at
    with Session(engine) as session:
        read = session.exec(select(AuditEvent.at).where(AuditEvent.id == event_id)).one()
    assert read.utcoffset() == timedelta(0) and read == written
    assert abs(read - datetime.now(UTC)) < timedelta(minutes=5)
