"""The public API other layers build on: generate writes a readable directory, load_truth reads it."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from app.pipeline.video import probe, read_frames
from app.synth import SynthConfig, generate, load_truth, render

# speed="fast": 48 frames at the realistic speed cover a 60 mm stub of colon, too short for the
# re-passes and the lesions seen on insertion and again on withdrawal asserted below.
CFG = SynthConfig(frames=48, width=96, height=80, lesions=2, seed=3, speed="fast")


@pytest.fixture(scope="module")
def truth(tmp_path_factory):
    return generate(CFG, tmp_path_factory.mktemp("synth") / "out")


def test_truth_fields_have_the_documented_shapes(truth):
    n = CFG.frames
    assert truth.frame_count == n and truth.size == (96, 80) and truth.fps == 25.0
    assert truth.intrinsics.shape == (3, 3) and truth.intrinsics.dtype == np.float64
    assert truth.poses.shape == (n, 4, 4)
    assert np.allclose(truth.poses[:, 3], [0, 0, 0, 1])
    rot = truth.poses[:, :3, :3]
    assert np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-9)
    assert truth.arc_length.shape == (n,) and len(truth.segment) == n
    assert set(truth.segment) <= {"rectum", "sigmoid", "descending", "transverse", "ascending", "cecum"}
    assert truth.fov_mask.shape == (80, 96) and truth.fov_mask.dtype == bool
    assert not truth.fov_mask[0, 0] and truth.fov_mask[40, 48]
    d = truth.depth(5)
    assert d.shape == (80, 96) and d.dtype == np.float32
    assert (d[~truth.fov_mask] == 0).all() and (d[truth.fov_mask] > 0).mean() > 0.5
    assert truth.lesion_ids == [f"{CFG.name}_1", f"{CFG.name}_2"]
    assert set(np.unique(truth.phase)) <= {"insertion", "withdrawal", "repass"}


def test_video_decodes_to_the_truth_frames(truth):
    info = probe(truth.video_path)
    assert info.frame_count == truth.frame_count and (info.width, info.height) == truth.size
    assert info.codec == "h264"
    frames = read_frames(truth.video_path, [0, 10])
    for fr in render(CFG, [0, 10]):
        # Lossy H.264, but it is the same picture.
        assert np.abs(frames[fr.index].astype(int) - fr.rgb.astype(int)).mean() < 6


def test_voc_files_match_the_box_table(truth):
    for i in range(truth.frame_count):
        root = ET.parse(truth.voc_dir / f"{i:06d}.xml").getroot()
        objs = root.findall("object")
        assert len(objs) == len(truth.boxes(i))
        for o, (uid, (x0, y0, x1, y1)) in zip(objs, truth.boxes(i), strict=True):
            assert o.findtext("name") == "lesion" and o.findtext("unique_id") == uid
            bb = o.find("bndbox")
            assert [int(bb.findtext(k)) for k in ("xmin", "ymin", "xmax", "ymax")] == [x0, y0, x1, y1]


def test_in_memory_frames_carry_the_same_truth(truth):
    for fr in render(CFG, [0, 20, 40]):
        i = fr.index
        assert fr.rgb.shape == (80, 96, 3) and fr.rgb.dtype == np.uint8
        assert np.allclose(fr.pose, truth.poses[i])
        assert fr.boxes == truth.boxes(i)
        assert fr.arc_length == pytest.approx(truth.arc_length[i]) and fr.segment == truth.segment[i]
        assert np.abs(fr.depth - truth.depth(i)).max() <= 0.5 / CFG.depth_scale + 1e-4


def test_reloading_gives_the_same_truth(truth):
    again = load_truth(truth.root)
    assert np.array_equal(again.poses, truth.poses) and again.manifest == truth.manifest


def test_insertion_and_withdrawal_pass_the_same_places(truth):
    s, phase = truth.arc_length, truth.phase
    end = truth.insertion_end
    assert end == int(np.argmax(s)) and (phase[: end + 1] == "insertion").all()
    assert (phase[end + 1:] != "insertion").all() and (phase == "repass").any()
    bin_mm = truth.manifest["places"]["bin_mm"]
    ins = set(np.floor(s[: end + 1] / bin_mm).astype(int))
    wd = set(np.floor(s[end + 1:] / bin_mm).astype(int))
    assert len(ins & wd) >= 0.8 * len(ins)
    # The manifest's revisit frames are frames where the camera is back at a place seen before.
    places = truth.manifest["places"]["list"]
    assert truth.manifest["places"]["revisited"] >= 0.8 * len(places)
    for p in places:
        for f in p["revisit_frames"]:
            assert int(np.floor(s[f] / bin_mm)) == p["place"]
            earlier = np.floor(s[:f] / bin_mm).astype(int)
            assert (earlier == p["place"]).any() and earlier[-1] != p["place"]


def test_lesions_are_seen_on_insertion_and_again_on_withdrawal(truth):
    lesions = {les["unique_id"]: les for les in truth.manifest["lesions"]}
    assert set(lesions) == set(truth.lesion_ids)
    for uid, les in lesions.items():
        frames = [i for i in range(truth.frame_count) if any(u == uid for u, _ in truth.boxes(i))]
        assert les["frames_visible"] == len(frames)
        assert les["re_observations"] == len(les["observations"]) - 1
    both = [les for les in lesions.values() if les["seen_on_insertion"] and les["seen_on_withdrawal"]]
    assert both and all(les["re_observations"] >= 1 for les in both)
    assert truth.manifest["co_visible_lesions"], "the neighbouring pair is never in one frame"
