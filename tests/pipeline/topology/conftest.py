from __future__ import annotations

from pathlib import Path

import pytest

from tests.pipeline.topology.strip_video import StripTruth, make_strip_video


@pytest.fixture(scope="module")
def strip(tmp_path_factory: pytest.TempPathFactory) -> StripTruth:
    return make_strip_video(Path(tmp_path_factory.mktemp("strip")), frames=360)


@pytest.fixture(scope="module")
def strip_result(strip: StripTruth):
    from app.engines.descriptor.classical import ClassicalDescriptor, ClassicalParams
    from app.pipeline.topology import TopologyParams, run_topology

    # The strip is a flat textured wall seen face-on: it has no lumen, so the lumen-centred ring
    # spectrum (made for endoscopic views; measured on app.synth) has no centre to hold on to and is
    # turned off here. The strip tests the state machine and the filter, not that descriptor.
    return run_topology(strip.video_path, TopologyParams(stride=1, work_width=256),
                        ClassicalDescriptor(ClassicalParams(polar_weight=0.0)))
