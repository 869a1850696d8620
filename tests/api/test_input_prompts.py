"""Bad prompt input answers a 4xx that says what is wrong and stores nothing: labels over
LABEL_MAX at every entry point, VOC files Python cannot read or whose part names are not file names,
numbers no column holds, and batches past the per-request cap."""

from __future__ import annotations

import pytest

from app.core.fields import INT64_MAX, LABEL_MAX, MAX_PROMPTS_PER_REQUEST
from tests.utils.videos import blob_box

VOC = """<annotation><filename>{name}</filename><size><width>160</width><height>120</height></size>
<object><name>{label}</name><unique_id>case_1</unique_id>
<bndbox><xmin>{x0}</xmin><ymin>{y0}</ymin><xmax>{x1}</xmax><ymax>{y1}</ymax></bndbox></object></annotation>"""
LONG = "x" * (LABEL_MAX + 1)


def _voc(name: str, frame: int, label: str = "lesion", head: str = "") -> tuple[str, bytes, str]:
    x0, y0, x1, y1 = blob_box(frame)
    text = head + VOC.format(name=f"frame_{frame:05d}.jpg", label=label, x0=x0, y0=y0, x1=x1, y1=y1)
    return (name, text.encode(), "application/xml")


def _raw_multipart(parts: list[tuple[str, bytes]]) -> tuple[bytes, dict[str, str]]:
    """A multipart body written by hand: httpx percent-encodes odd file names, a hostile client does not."""
    boundary = "lesionmap-test-boundary"
    body = b"".join(b"--%s\r\nContent-Disposition: form-data; name=\"files\"; filename=\"%s\"\r\n"
                    b"Content-Type: application/xml\r\n\r\n%s\r\n" % (boundary.encode(), name.encode(), data)
                    for name, data in parts) + b"--%s--\r\n" % boundary.encode()
    return body, {"content-type": f"multipart/form-data; boundary={boundary}"}


def _nothing_stored(client, pid):
    listed = client.get(f"/api/procedures/{pid}/prompts")
    assert listed.status_code == 200, listed.text
    assert listed.json() == []


def test_long_label_in_a_json_import_is_refused_and_prompts_still_list(client, procedure):
    pid = procedure["id"]
    response = client.post(f"/api/procedures/{pid}/prompts/json",
                           json=[{"frame": 1, "box": blob_box(1)}, {"frame": 2, "box": blob_box(2), "label": LONG}])
    assert response.status_code == 422, response.text
    assert response.json()["detail"]["problems"] == [
        ["body[1]", f"label is {LABEL_MAX + 1} characters long; at most {LABEL_MAX} are allowed"]]
    _nothing_stored(client, pid)


def test_long_label_in_a_voc_import_is_refused(client, procedure):
    pid = procedure["id"]
    files = [("files", _voc("frame_00003.xml", 3)), ("files", _voc("frame_00004.xml", 4, label=LONG))]
    response = client.post(f"/api/procedures/{pid}/prompts/voc", files=files)
    assert response.status_code == 422, response.text
    [[where, why]] = response.json()["detail"]["problems"]
    assert where == "frame_00004.xml" and f"at most {LABEL_MAX}" in why
    _nothing_stored(client, pid)


@pytest.mark.parametrize("method, path", [("post", "/api/procedures/{pid}/prompts"), ("patch", "/api/prompts/{id}")])
def test_long_label_in_a_drawn_prompt_is_refused(client, procedure, method, path):
    pid = procedure["id"]
    first = client.post(f"/api/procedures/{pid}/prompts", json={"frame": 1, "box": blob_box(1), "label": "ok"})
    assert first.status_code == 201
    url = path.format(pid=pid, id=first.json()["id"])
    response = getattr(client, method)(url, json={"frame": 1, "box": blob_box(1), "label": LONG})
    assert response.status_code == 422
    assert [p["label"] for p in client.get(f"/api/procedures/{pid}/prompts").json()] == ["ok"]


def test_a_voc_folder_of_more_than_a_thousand_files_is_imported(client, procedure):
    # One file per frame, as REAL-Colon ships them: most frames hold no lesion.
    empty = "<annotation><filename>frame_{:05d}.jpg</filename></annotation>"
    files = [("files", _voc("frame_00001.xml", 1))] + [
        ("files", (f"x{i:05d}.xml", empty.format(2).encode(), "application/xml")) for i in range(1200)]
    response = client.post(f"/api/procedures/{procedure['id']}/prompts/voc", files=files)
    assert response.status_code == 201, response.text
    assert response.json()["prompts_created"] == 1


def test_voc_with_an_unknown_encoding_is_a_named_problem(client, procedure):
    pid = procedure["id"]
    files = [("files", _voc("frame_00003.xml", 3, head='<?xml version="1.0" encoding="no-such-codec"?>')),
             ("files", _voc("frame_00005.xml", 5, head='<?xml version="1.0" encoding="utf-32"?>'))]
    response = client.post(f"/api/procedures/{pid}/prompts/voc", files=files)
    assert response.status_code == 422, response.text
    problems = dict(map(tuple, response.json()["detail"]["problems"]))
    assert set(problems) == {"frame_00003.xml", "frame_00005.xml"}
    assert "no-such-codec" in problems["frame_00003.xml"]
    _nothing_stored(client, pid)


@pytest.mark.parametrize("name, words", [
    (".", "not a file name"), ("..", "not a file name"), ("voc/..", "not a file name"),
    ("frame\x00_00003.xml", "NUL or control character"), ("f" * 300 + ".xml", "at most 255"),
])
def test_voc_part_names_that_are_not_file_names_are_refused(client, procedure, name, words):
    pid = procedure["id"]
    body, headers = _raw_multipart([_voc("frame_00003.xml", 3)[:2], _voc(name, 4)[:2]])
    response = client.post(f"/api/procedures/{pid}/prompts/voc", content=body, headers=headers)
    assert response.status_code == 422, response.text
    [[where, why]] = response.json()["detail"]["problems"]
    assert where.startswith("part 1") and words in why
    _nothing_stored(client, pid)


def test_a_voc_file_for_another_frame_size_is_refused_not_rescaled(client, procedure):
    """1920x1080 boxes on a 160x120 video: the import says both sizes and stores nothing."""
    pid = procedure["id"]
    other = VOC.replace("<width>160</width><height>120</height>", "<width>1920</width><height>1080</height>")
    text = other.format(name="frame_00004.jpg", label="lesion", x0=10, y0=10, x1=40, y1=40).encode()
    files = [("files", _voc("frame_00003.xml", 3)), ("files", ("frame_00004.xml", text, "application/xml"))]
    response = client.post(f"/api/procedures/{pid}/prompts/voc", files=files)
    assert response.status_code == 422, response.text
    [[where, why]] = response.json()["detail"]["problems"]
    assert where == "frame_00004.xml" and "1920x1080 but the video is 160x120" in why and "not rescaled" in why
    _nothing_stored(client, pid)


def test_voc_folder_upload_keeps_working(client, procedure):
    """A browser's folder upload names parts `folder/file.xml` and may carry non-XML files."""
    pid = procedure["id"]
    files = [("files", _voc("voc/frame_00003.xml", 3)), ("files", ("voc/notes.txt", b"hello", "text/plain"))]
    response = client.post(f"/api/procedures/{pid}/prompts/voc", files=files)
    assert response.status_code == 201, response.text
    assert response.json()["prompts_created"] == 1


@pytest.mark.parametrize("box", [[0, 0, 10**400, 5], [0, 0, 5, -(10**400)]])
def test_a_400_digit_integer_in_a_box_is_refused(client, procedure, box):
    pid = procedure["id"]
    # Raw JSON: a 401-digit literal, which json.dumps writes as is.
    numbers = ", ".join(str(v) for v in box)
    body = '[{"frame": 1, "box": [' + numbers + ']}]'
    response = client.post(f"/api/procedures/{pid}/prompts/json", content=body,
                           headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text
    assert "finite" in str(response.json()["detail"])
    drawn = client.post(f"/api/procedures/{pid}/prompts", content='{"frame": 1, "box": [' + numbers + ']}',
                        headers={"content-type": "application/json"})
    assert drawn.status_code == 422, drawn.text
    _nothing_stored(client, pid)


@pytest.mark.parametrize("url", ["/api/prompts/{big}", "/api/procedures/{pid}/prompts?frame={big}"])
def test_numbers_past_int64_are_422_not_500(client, procedure, url):
    response = client.get(url.format(big=INT64_MAX + 1, pid=procedure["id"]))
    assert response.status_code == 422, response.text
    assert client.get(url.format(big=INT64_MAX, pid=procedure["id"])).status_code in (200, 404)


def test_prompts_per_request_are_capped(client, procedure):
    pid = procedure["id"]
    body = [{"frame": 1, "box": blob_box(1)}] * (MAX_PROMPTS_PER_REQUEST + 1)
    response = client.post(f"/api/procedures/{pid}/prompts/json", json=body)
    assert response.status_code == 422, response.text
    assert str(MAX_PROMPTS_PER_REQUEST) in response.text
    _nothing_stored(client, pid)
    ok = client.post(f"/api/procedures/{pid}/prompts/json", json=body[:MAX_PROMPTS_PER_REQUEST])
    assert ok.status_code == 201 and ok.json()["prompts_created"] == MAX_PROMPTS_PER_REQUEST


def test_every_box_voc_import_is_capped(client, procedure, monkeypatch):
    from app.api.routes import prompts as route

    monkeypatch.setattr(route, "MAX_PROMPTS_PER_REQUEST", 2)
    pid = procedure["id"]
    files = [("files", _voc(f"frame_{i:05d}.xml", i)) for i in range(3, 6)]
    response = client.post(f"/api/procedures/{pid}/prompts/voc", params={"every_box": "true"}, files=files)
    assert response.status_code == 422 and "3 prompts in one request; at most 2" in response.text
    _nothing_stored(client, pid)
