from __future__ import annotations

from pathlib import Path

import pytest

from tests.pipeline.topology.strip_video import StripTruth, make_strip_video


@pytest.fixture(scope="module")
def strip(tmp_path_factory: pytest.TempPathFactory) -> StripTruth:
    return make_strip_video(Path(tmp_path_factory.mktemp("strip")), frames=360)


@pytest.fixture(scope="module")
def strip_result(strip: StripTruth):
    from app.pipeline.topology import TopologyParams, run_topology

    return run_topology(strip.video_path, TopologyParams(stride=1, work_width=256))
