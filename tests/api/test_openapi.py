"""The OpenAPI document describes every answer: no JSON endpoint is left as an untyped object, files
name their media type, and the lesion record carries its JSON Schema (app/schemas/record.schema.json)."""

from __future__ import annotations

import json

import jsonschema

from app.pipeline.record import SCHEMA_PATH


def _success(spec: dict) -> list[tuple[str, str, dict]]:
    out = []
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            for code, response in operation["responses"].items():
                if code.startswith("2") and code != "204":
                    out.append((f"{method.upper()} {path}", code, response))
    return out


def _untyped(schema: dict) -> bool:
    if "$ref" in schema or "anyOf" in schema or "oneOf" in schema:
        return False
    if schema.get("type") == "array":
        return _untyped(schema.get("items", {}))
    return "properties" not in schema and "format" not in schema


def test_every_success_answer_has_a_described_schema(app):
    spec = app.openapi()
    problems = []
    for label, code, response in _success(spec):
        content = response.get("content")
        if not content:
            problems.append(f"{label} {code}: no content")
            continue
        for media_type, body in content.items():
            if _untyped(body.get("schema", {})):
                problems.append(f"{label} {code} {media_type}: untyped {body.get('schema')}")
    assert problems == []


def test_file_routes_name_their_media_type_not_json(app):
    spec = app.openapi()
    media = {label: set(response.get("content", {})) for label, _, response in _success(spec)}
    assert media["GET /api/tracks/{track_id}/masks/{frame}.png"] == {"image/png"}
    assert media["GET /api/tracks/{track_id}/outline/{frame}.jpg"] == {"image/jpeg"}
    assert media["GET /api/procedures/{procedure_id}/video"] == {"video/*"}  # typed by the file name


def test_the_record_answer_is_described_by_the_record_schema(app):
    spec = app.openapi()
    schema = spec["paths"]["/api/procedures/{procedure_id}/record"]["get"]["responses"]["200"]["content"][
        "application/json"]["schema"]
    assert "$ref" not in json.dumps(schema)  # inlined: "#/$defs/..." would resolve against /openapi.json
    source = json.loads(SCHEMA_PATH.read_text())
    assert schema["required"] == source["required"]
    assert set(schema["properties"]) == set(source["properties"])
    # The same documents pass and fail under both: a lesion's shape is the one in $defs.
    lesion = source["$defs"]["lesion"]
    assert schema["properties"]["lesions"]["items"] == _resolved(lesion, source["$defs"])
    jsonschema.Draft202012Validator.check_schema(schema)


def _resolved(node, defs):
    if isinstance(node, dict):
        if "$ref" in node:
            return _resolved(defs[node["$ref"].removeprefix("#/$defs/")], defs)
        return {k: _resolved(v, defs) for k, v in node.items()}
    if isinstance(node, list):
        return [_resolved(v, defs) for v in node]
    return node


def test_identity_answers_are_typed_models(app):
    spec = app.openapi()
    paths = spec["paths"]
    refs = {path: json.dumps(paths[path]["get"]["responses"]["200"]["content"]["application/json"]["schema"])
            for path in ("/api/procedures/{procedure_id}/identity", "/api/procedures/{procedure_id}/lesions",
                         "/api/procedures/{procedure_id}/identity/queue",
                         "/api/procedures/{procedure_id}/topology/assignments", "/health")}
    assert "IdentitySummary" in refs["/api/procedures/{procedure_id}/identity"]
    assert "LesionPublic" in refs["/api/procedures/{procedure_id}/lesions"]
    assert "QueuePublic" in refs["/api/procedures/{procedure_id}/identity/queue"]
    assert "Assignments" in refs["/api/procedures/{procedure_id}/topology/assignments"]
    assert "Health" in refs["/health"]
    summary = spec["components"]["schemas"]["IdentitySummary"]
    assert set(summary["required"]) >= {"scored", "params", "engine", "counts", "lesions", "blocked"}
    counts = spec["components"]["schemas"]["IdentityCounts"]
    assert "auto-merge" in counts["properties"]  # the key the server sends, not the Python name
