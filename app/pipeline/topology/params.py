"""Every number Layer 1 uses, in one dataclass written with each result."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from app.pipeline.fov import FovParams
from app.pipeline.topology.calibrate import CalibrationParams
from app.pipeline.topology.geometry import GeometryParams
from app.pipeline.topology.localize import LocalizationParams
from app.pipeline.topology.mapping import MappingParams


@dataclass(frozen=True)
class TopologyParams:
    stride: int | None = None            # None: 2 above long_procedure_frames video frames, else 1
    long_procedure_frames: int = 5000
    work_width: int = 320                # frames are decoded at this width (aspect kept)
    # Registry frames between a frame and its node for a revisit event. None: revisit_gap_steps times
    # the procedure's temporal scale (calibration's seq_step), filled in per run. A gap in frames means
    # another stretch of colon at every camera speed, frame rate and look: the independent renderer's
    # frames decorrelate at 8 frames where app.synth's do at 5 at the same 0.2 mm per frame.
    revisit_gap: int | None = None
    revisit_gap_steps: float = 30.0      # 30 x 5: the paper's 150 frames at app.synth's realistic speed
    entry_cut_frame: int | None = None   # video frame ending insertion; None: median registry index
    min_inliers: int = 30                # verification threshold when calibration is off
    fov: FovParams = field(default_factory=FovParams)
    geometry: GeometryParams = field(default_factory=GeometryParams)
    mapping: MappingParams = field(default_factory=MappingParams)
    localization: LocalizationParams = field(default_factory=LocalizationParams)
    calibration: CalibrationParams = field(default_factory=CalibrationParams)

    def to_json(self) -> dict[str, Any]:
        def plain(v: Any) -> Any:
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            if isinstance(v, tuple):
                return [plain(x) for x in v]
            return v
        return plain(asdict(self))

    @staticmethod
    def from_settings(settings: Any) -> TopologyParams:
        """The Settings fields that concern Layer 1 (stride, work_width, revisit_gap, entry_cut)."""
        return TopologyParams(stride=settings.stride, long_procedure_frames=settings.long_procedure_frames,
                              work_width=settings.work_width, revisit_gap=settings.revisit_gap,
                              revisit_gap_steps=settings.revisit_gap_steps, entry_cut_frame=settings.entry_cut)

    @staticmethod
    def from_json(doc: dict[str, Any]) -> TopologyParams:
        sub = {"fov": FovParams, "geometry": GeometryParams, "mapping": MappingParams,
               "localization": LocalizationParams, "calibration": CalibrationParams}
        kwargs: dict[str, Any] = {}
        for k, v in doc.items():
            if k in sub:
                cls = sub[k]
                vals = {a: (tuple(b) if isinstance(b, list) else b) for a, b in v.items()}
                kwargs[k] = cls(**vals)
            else:
                kwargs[k] = v
        return TopologyParams(**kwargs)

    def gap_for(self, seq_step: int | None) -> int:
        """The revisit gap in registry frames: the one given, else revisit_gap_steps of the temporal
        scale (the paper's 150 frames when calibration measured none)."""
        if self.revisit_gap is not None:
            return int(self.revisit_gap)
        return 150 if seq_step is None else max(1, int(round(self.revisit_gap_steps * seq_step)))

    def with_calibration(self, tau_s: float, sim_lo: float, sim_hi: float,
                         max_skipped: int | None = None, seq_step: int | None = None) -> TopologyParams:
        mapping = replace(self.mapping, tau_s=tau_s)
        if max_skipped is not None:
            mapping = replace(mapping, max_skipped=max_skipped)
        localization = replace(self.localization, sim_lo=sim_lo, sim_hi=sim_hi)
        if seq_step is not None:
            localization = replace(localization, seq_step=seq_step)
        return replace(self, mapping=mapping, localization=localization)
