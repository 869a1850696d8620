"""The run-directory store: prompt order, track ids, and the documents a run leaves."""

from __future__ import annotations

import json

from app.core.config import Settings
from app.pipeline.tracking import Track
from app.pipeline.tracking.prompts import Prompt
from app.stores.run_dir import RunDirStore


def _track(prompt: Prompt) -> Track:
    return Track(prompt=prompt, frames=[], first=None, representative=None, last=None, quality={}, engine={})


def test_prompts_come_in_frame_order_and_tracked_ones_are_left_out(tmp_path):
    store = RunDirStore(tmp_path / "run", tmp_path / "video.mp4", Settings())
    store.add_prompts([Prompt(frame=30, box=(0, 0, 4, 4)), Prompt(frame=10, box=(0, 0, 4, 4)),
                       Prompt(frame=20, box=(0, 0, 4, 4))])
    assert [p.id for p in store.prompts(None)] == [2, 3, 1]
    assert [p.id for p in store.prompts([1, 3])] == [3, 1]
    (tmp_path / "run" / "ingest.json").write_text(json.dumps({"stride": 1}))
    store.keep_track(7, 2, _track(store.prompts([2])[0].prompt))
    assert store.save_tracks([7], job_id=4) == 1
    assert [p.id for p in store.prompts(None)] == [3, 1]
    assert store.track_ids_of_job(4) == [1] and store.track_ids_of_job(5) == []


def test_a_run_opened_with_settings_writes_its_config_first(tmp_path):
    RunDirStore(tmp_path / "run", tmp_path / "video.mp4", Settings(local3d_max_frames=12))
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["settings"]["local3d_max_frames"] == 12 and len(config["hash"]) == 64
    reader = RunDirStore(tmp_path / "run")
    assert reader.documents()["config"] == config and reader.documents()["tracks"] is None


def test_tracking_a_prompt_again_replaces_its_track_under_a_new_id(tmp_path):
    store = RunDirStore(tmp_path / "run", tmp_path / "video.mp4", Settings())
    (tmp_path / "run" / "ingest.json").write_text(json.dumps({"stride": 1}))
    store.add_prompts([Prompt(frame=10, box=(0, 0, 4, 4)), Prompt(frame=20, box=(0, 0, 4, 4))])
    for key, prompt in enumerate(store.prompts(None), start=1):
        store.keep_track(key, prompt.id, _track(prompt.prompt))
    store.save_tracks([1, 2], job_id=1)
    store.keep_track(3, 1, _track(store.prompts([1])[0].prompt))
    store.save_tracks([3], job_id=2)
    saved = json.loads((tmp_path / "run" / "tracks.json").read_text())["tracks"]
    assert [t["id"] for t in saved] == [2, 3] and store.track_ids_of_job(2) == [3]
    assert [p.id for p in store.prompts(None)] == []
    store.keep_track(4, 1, _track(store.prompts([1])[0].prompt))  # again: track 3 is the newest
    store.save_tracks([4], job_id=3)
    assert store.track_ids_of_job(3) == [4]  # not 3, the id of the track it replaced
