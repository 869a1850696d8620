"""Synthetic colonoscopy procedures with full ground truth (`lesionmap synth`).

    from app.synth import SynthConfig, generate, load_truth, render
    truth = generate(SynthConfig(frames=200, width=256, height=256, lesions=3, seed=7), out_dir)
    for fr in render(cfg):          # in memory, no files
        fr.rgb, fr.depth, fr.pose, fr.boxes, fr.arc_length, fr.segment, fr.phase
"""

from .config import SEGMENTS, SynthConfig
from .renderer import RenderedFrame, World, build_world, render, render_frame
from .truth import FORMAT_VERSION, Truth, load_truth
from .writer import generate

__all__ = ["SEGMENTS", "SynthConfig", "RenderedFrame", "World", "build_world", "render", "render_frame",
           "FORMAT_VERSION", "Truth", "load_truth", "generate"]
