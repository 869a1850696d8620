"""The columns two procedures' classical descriptors share, now that the ring spectrum's share is
learnt per procedure (params.polar_weight None, the share used under `learnt`)."""

from app.engines.descriptor.classical import ClassicalDescriptor, ClassicalParams
from app.engines.descriptor.shared import shared_columns


def test_a_learnt_ring_spectrum_share_still_names_the_shared_columns():
    info = ClassicalDescriptor(ClassicalParams()).info()
    ring = 3 * 16 * 10
    info["learnt"] = {"polar_weight": 0.36}
    assert shared_columns(info, 1012) == slice(1012 - ring, 1012)
    info["learnt"] = {"polar_weight": 0.0}
    assert shared_columns(info, 1012) is None
    fixed_off = ClassicalDescriptor(ClassicalParams(polar_weight=0.0)).info()
    assert shared_columns(fixed_off, 532) is None
