"""Synthetic PREVENTION drives: the same layout and formats as the dataset, with known truth.

    from lcprep.synth import generate
    drives = generate("demo/drives", records=1, drives=2, frames=400, seed=0)

Modules: ``scenario`` plans traffic and lane changes from a seed (pure), ``detect`` turns the
plan into tracks and events (pure), ``render`` draws the frames, ``writers`` writes the formats,
``generate`` ties them together. No torch, no network.
"""

from lcprep.synth.generate import SynthDrive, generate
from lcprep.synth.scenario import Scenario, SynthConfig, plan_drive

__all__ = ["Scenario", "SynthConfig", "SynthDrive", "generate", "plan_drive"]
