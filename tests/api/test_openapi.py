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


# --- errors and methods -------------------------------------------------------------------------------

def _operations(spec: dict):
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            yield path, method.upper(), operation


def test_every_error_answer_is_declared_with_the_one_error_model(app):
    spec = app.openapi()
    problems = []
    for path, method, operation in _operations(spec):
        codes = {int(c) for c in operation["responses"] if c[0] in "45"}
        must = {422} if operation.get("parameters") or "requestBody" in operation else set()
        if path.startswith("/api/") and path != "/api/login":
            must.add(401)
        if method in ("POST", "PUT", "PATCH", "DELETE"):
            must |= {408, 413} if path == "/api/login" else {403, 408, 413}
        if "{" in path:
            must.add(404)
        if "requestBody" in operation:
            must.add(400)
        if must - codes:
            problems.append(f"{method} {path}: {sorted(must - codes)} not declared")
        for code in codes:
            schema = operation["responses"][str(code)]["content"]["application/json"]["schema"]
            if schema != {"$ref": "#/components/schemas/ErrorResponse"}:
                problems.append(f"{method} {path} {code}: {schema}")
    assert problems == []
    assert "HTTPValidationError" not in spec["components"]["schemas"]


def _error_validator(spec: dict):
    root = {"$ref": "#/components/schemas/ErrorResponse", "components": spec["components"]}
    return jsonschema.Draft202012Validator(root)


def test_error_answers_match_their_declaration(app, client, anon, procedure):
    """Each kind of error the app makes, against the declared model: a sentence, FastAPI's list, and a
    batch's problems (422 once said only the list)."""
    spec = app.openapi()
    validator = _error_validator(spec)
    pid = procedure["id"]
    answers = {
        ("GET", "/api/procedures"): anon.get("/api/procedures"),  # 401
        ("POST", "/api/uploads"): client.post("/api/uploads", json={"filename": "a.mp4", "size": 10},
                                              headers={"X-CSRF-Token": "forged"}),  # 403
        ("GET", "/api/procedures/{procedure_id}"): client.get("/api/procedures/999999"),  # 404
        ("POST", "/api/procedures/{procedure_id}/prompts"): client.post(
            f"/api/procedures/{pid}/prompts", json={"frame": 5, "box": [10, 10, 5, 5]}),  # 422, a sentence
        ("POST", "/api/procedures/{procedure_id}/jobs"): client.post(
            f"/api/procedures/{pid}/jobs", json={"stage": "tracking", "params": {"nope": 1}}),  # 422, problems
        ("PATCH", "/api/prompts/{prompt_id}"): client.patch("/api/prompts/1", json={"frame": "x"}),  # 422, list
        ("POST", "/api/procedures/{procedure_id}/topology/cut"): client.post(
            f"/api/procedures/{pid}/topology/cut", content=b"x" * (2 * 1024**2),
            headers={"content-type": "application/json"}),  # 413
    }
    shapes = set()
    for (method, path), response in answers.items():
        declared = spec["paths"][path][method.lower()]["responses"]
        assert str(response.status_code) in declared, (method, path, response.status_code)
        body = response.json()
        errors = [e.message for e in validator.iter_errors(body)]
        assert errors == [], (method, path, response.status_code, body, errors)
        shapes.add(type(body["detail"]).__name__)
    assert shapes == {"str", "list", "dict"}


def test_an_unserved_method_is_405_with_every_method_of_its_path(app, client, anon):
    spec = app.openapi()
    bodies = []
    for path, operations in spec["paths"].items():
        url = path.replace("{", "").replace("}", "")  # any value: the method is refused before the route runs
        documented = {m.upper() for m in operations}
        for method in ("OPTIONS", "TRACE", *({"GET", "POST", "PUT", "PATCH", "DELETE"} - documented)):
            for caller in (client, anon):
                response = caller.request(method, url)
                assert response.status_code == 405, (method, path, response.status_code)
                allowed = {m.strip() for m in response.headers["allow"].split(",")} - {"HEAD"}
                assert allowed == documented, (method, path, response.headers["allow"])
                bodies.append(response.json())
    assert all(_error_validator(spec).is_valid(body) for body in bodies)
