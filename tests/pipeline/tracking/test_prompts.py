from __future__ import annotations

import json

import pytest

from app.pipeline.tracking.prompts import (
    Prompt,
    PromptImportError,
    load_prompt_file,
    load_voc_dir,
    make_prompt,
    parse_prompt_json,
    seed_prompts,
)

VOC = """<annotation>
  <folder>002-001_frames</folder>
  <filename>002-001_{frame}.jpg</filename>
  <size><width>1240</width><height>1080</height><depth>3</depth></size>
  {objects}
</annotation>"""
OBJ = """<object><name>lesion</name><unique_id>{uid}</unique_id><box_id>1</box_id>
  <bndbox>{coords}</bndbox></object>"""


def _voc(d, frame, uid="002-001_1", coords="<xmin>540</xmin><xmax>1196</xmax><ymin>852</ymin><ymax>1070</ymax>",
         name=None):
    objects = OBJ.format(uid=uid, coords=coords) if coords is not None else ""
    (d / (name or f"002-001_{frame}.xml")).write_text(VOC.format(frame=frame, objects=objects))


def test_voc_directory_in_real_colon_format(tmp_path):
    _voc(tmp_path, 18185)
    _voc(tmp_path, 18186, coords="<ymax>1070</ymax><xmin>541</xmin><ymin>853</ymin><xmax>1190</xmax>")
    _voc(tmp_path, 18187, coords=None)  # a negative frame: no object
    prompts = load_voc_dir(tmp_path)
    assert prompts == [
        Prompt(18185, (540.0, 852.0, 1196.0, 1070.0), "lesion", "voc", "002-001_1"),
        Prompt(18186, (541.0, 853.0, 1190.0, 1070.0), "lesion", "voc", "002-001_1"),
    ]


def test_bad_files_are_all_named_and_nothing_is_imported(tmp_path):
    _voc(tmp_path, 1)
    (tmp_path / "broken_2.xml").write_text("<annotation><filename>x_2.jpg</filename>")
    _voc(tmp_path, 3, coords="<xmin>5</xmin><xmax>1</xmax><ymin>1</ymin><ymax>9</ymax>")
    _voc(tmp_path, 4, coords="<xmin>5</xmin><ymin>1</ymin><ymax>9</ymax>")
    _voc(tmp_path, 5, coords="<xmin>5</xmin><xmax>1300</xmax><ymin>1</ymin><ymax>9</ymax>")
    with pytest.raises(PromptImportError) as err:
        load_voc_dir(tmp_path)
    named = {where for where, _ in err.value.problems}
    assert named == {"broken_2.xml", "002-001_3.xml", "002-001_4.xml", "002-001_5.xml"}
    assert "xmax" in str(err.value) and "width 1240" in str(err.value)


def test_entity_expansion_is_refused(tmp_path):
    bomb = ('<?xml version="1.0"?><!DOCTYPE a [<!ENTITY x "xxxxxxxxxx"><!ENTITY y "&x;&x;&x;&x;">]>'
            '<annotation><filename>f_1.jpg</filename><object><name>&y;</name></object></annotation>')
    (tmp_path / "f_1.xml").write_text(bomb)
    with pytest.raises(PromptImportError, match="unsafe XML"):
        load_voc_dir(tmp_path)


def test_empty_or_missing_directory(tmp_path):
    with pytest.raises(PromptImportError, match="no .xml"):
        load_voc_dir(tmp_path)
    with pytest.raises(PromptImportError, match="not a directory"):
        load_voc_dir(tmp_path / "nope")


def test_json_prompt_file(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps([{"frame": 10, "box": [1, 2, 30, 40], "label": "polyp"},
                                {"frame": 3, "box": [0, 0, 5.5, 6]}]))
    assert load_prompt_file(path) == [Prompt(10, (1.0, 2.0, 30.0, 40.0), "polyp", "json"),
                                      Prompt(3, (0.0, 0.0, 5.5, 6.0), None, "json")]


@pytest.mark.parametrize("data, needle", [
    ({"frame": 1}, "JSON list"),
    ([{"frame": 1}], "needs both"),
    ([{"frame": -1, "box": [0, 0, 1, 1]}], "non-negative"),
    ([{"frame": True, "box": [0, 0, 1, 1]}], "non-negative"),
    ([{"frame": 1, "box": [0, 0, 1]}], "4 numbers"),
    ([{"frame": 1, "box": [3, 0, 1, 1]}], "empty"),
    ([{"frame": 1, "box": [0, 0, 1, 1], "colour": "red"}], "unknown keys"),
    ([{"frame": 1, "box": [0, 0, 1, 1], "label": 5}], "label"),
    ([{"frame": 1, "box": [0, 0, "a", 1]}], "numbers"),
])
def test_json_validation(data, needle):
    with pytest.raises(PromptImportError, match=needle):
        parse_prompt_json(data)


def test_json_all_errors_listed_and_bounds_checked(tmp_path):
    with pytest.raises(PromptImportError) as err:
        parse_prompt_json([{"frame": 1, "box": [0, 0, 1, 1]}, {"frame": 99, "box": [0, 0, 1, 1]},
                           {"frame": 1, "box": [0, 0, 700, 1]}], width=640, height=480, frame_count=50)
    assert [w for w, _ in err.value.problems] == ["prompts[1]", "prompts[2]"]
    (tmp_path / "bad.json").write_text("{nope")
    with pytest.raises(PromptImportError, match="bad.json"):
        load_prompt_file(tmp_path / "bad.json")


def test_seed_prompts_skip_slivers_at_the_start_of_an_appearance():
    sizes = {10: 2, 11: 8, 12: 16, 40: 6, 41: 6}  # areas 4, 64, 256: the first box >= 25% is frame 11
    ps = [make_prompt(f, [0, 0, s, s], "lesion", "voc", "a") for f, s in sizes.items()]
    assert [p.frame for p in seed_prompts(ps)] == [11, 40]
    assert [p.frame for p in seed_prompts(ps, min_area_share=0)] == [10, 40]
    assert [p.frame for p in seed_prompts(ps, min_area_share=1)] == [12, 40]


def test_seed_prompts_keep_the_first_box_of_each_appearance_among_equals():
    ps = [make_prompt(f, [0, 0, 10, 10], "lesion", "voc", uid) for f, uid in
          [(10, "a"), (11, "a"), (12, "a"), (40, "a"), (41, "a"), (11, "b"), (12, "b")]]
    assert [(p.frame, p.unique_id) for p in seed_prompts(ps)] == [(10, "a"), (11, "b"), (40, "a")]
    assert len(seed_prompts(ps, max_gap=100)) == 2


def test_a_lesion_unboxed_for_a_frame_or_two_is_seeded_once():
    ps = [make_prompt(f, [0, 0, 10, 10], "lesion", "voc", "a") for f in (10, 11, 14, 15, 19)]
    assert [p.frame for p in seed_prompts(ps)] == [10, 19]        # 11 -> 14 is a gap of 3, 15 -> 19 of 4
    assert [p.frame for p in seed_prompts(ps, max_gap=1)] == [10, 14, 19]


def test_prompt_json_round_trip():
    p = make_prompt(5, [1, 2, 3, 4], "x", "api", "u")
    assert Prompt.from_json(json.loads(json.dumps(p.to_json()))) == p


def test_seed_prompts_pass_over_boxes_cut_by_the_image_edge_when_the_size_is_known():
    # a lesion sliding in from the right edge (x1 = 320): its first big boxes are cut by the frame; the
    # seed is the first box clear of the edge, sized against the clear boxes only
    boxes = {10: [300, 50, 320, 90], 11: [280, 50, 320, 90], 12: [262, 50, 317, 90], 13: [250, 50, 300, 90],
             14: [250, 50, 290, 80], 40: [0, 0, 30, 30], 41: [0, 0, 20, 20]}
    ps = [make_prompt(f, b, "lesion", "voc", "a") for f, b in boxes.items()]
    assert [p.frame for p in seed_prompts(ps)] == [10, 40]  # size unknown: the area rule alone
    assert [p.frame for p in seed_prompts(ps, width=320, height=280)] == [12, 40]  # 40: none clear
    assert [p.frame for p in seed_prompts(ps, width=320, height=280, border_px=3)] == [13, 40]
