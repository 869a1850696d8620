"""The response models change no answer: the topology routes send the stored topology.json's own
content, and the identity routes the summary the route assembles, key for key and of the same JSON
types (an int stays an int, a null stays a null, a key absent stays absent)."""

from __future__ import annotations

import json

import pytest
from sqlmodel import Session, select

from app.core.config import get_settings
from app.core.db import get_engine
from app.models import TopologyRun


@pytest.fixture
def procedure(panning_procedure):
    return panning_procedure


def _document_path(procedure_id: int):
    with Session(get_engine()) as session:
        run = session.exec(select(TopologyRun).where(TopologyRun.procedure_id == procedure_id)).one()
        return get_settings().data_dir / run.artifact_dir / "topology.json"


def _document(procedure_id: int) -> dict:
    return json.loads(_document_path(procedure_id).read_text())


def _typed(value):
    """The value with each leaf replaced by (JSON type, value): 1 and 1.0 differ here."""
    if isinstance(value, dict):
        return {k: _typed(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_typed(v) for v in value]
    return (type(value).__name__, value)


def test_topology_answers_are_the_documents_content(client, procedure):
    pid = procedure["id"]
    doc = _document(pid)
    growth = client.get(f"/api/procedures/{pid}/topology/growth").json()
    assert _typed(growth) == _typed(doc["node_growth"])
    for name, variant in doc["variants"].items():
        answer = client.get(f"/api/procedures/{pid}/topology/assignments", params={"variant": name}).json()
        want = {"variant": name, "map": variant["map"], "gate": variant["gate"], "entry_cut": doc["entry_cut"],
                "summary": variant["summary"], **variant["assignments"]}
        assert _typed(answer) == _typed(want)
    run = client.get(f"/api/procedures/{pid}/topology").json()
    assert _typed(run["variant_table"]) == _typed(doc["variant_table"])


def test_a_document_with_a_key_no_model_names_still_answers(client, procedure):
    """A topology.json written by other code (a key added, or since removed) is not a 500."""
    pid = procedure["id"]
    path = _document_path(pid)
    doc = json.loads(path.read_text())
    doc["node_growth"]["written_by_other_code"] = [1]
    path.write_text(json.dumps(doc))
    growth = client.get(f"/api/procedures/{pid}/topology/growth")
    assert growth.status_code == 200 and "written_by_other_code" not in growth.json()


def test_identity_answers_are_the_summary_unchanged(client, seen_twice):
    """Before its model, /identity answered the route's summary dict as it was; it still does, with a
    physician's edge (user, time, no score) and an undecided state alike."""
    from app.api.routes.identity import _summary

    def untyped() -> dict:
        with Session(get_engine()) as session:
            return json.loads(json.dumps(_summary(session, seen_twice, get_settings())))

    assert _typed(client.get(f"/api/procedures/{seen_twice}/identity").json()) == _typed(untyped())
    [pair] = client.get(f"/api/procedures/{seen_twice}/identity/pairs").json()
    decided = client.post(f"/api/procedures/{seen_twice}/identity/decisions",
                          json={"a": pair["a"], "b": pair["b"], "action": "confirm", "a_key": pair["a_key"],
                                "b_key": pair["b_key"]}).json()
    summary = untyped()
    assert [e["source"] for les in summary["lesions"] for e in les["edges"]] == ["physician"]
    assert _typed(client.get(f"/api/procedures/{seen_twice}/identity").json()) == _typed(summary)
    assert _typed({k: v for k, v in decided.items() if k != "decision"}) == _typed(summary)
    assert _typed(client.get(f"/api/procedures/{seen_twice}/lesions").json()) == _typed(summary["lesions"])
