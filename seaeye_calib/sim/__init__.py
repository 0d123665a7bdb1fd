"""Synthetic, physically faithful commissioning datasets (``seaeye simulate``).

The public surface::

    simulate_dataset(out_dir, preset="thesis-sd", *, frames=100, targets=12, seed=0, preview=False,
                     progress=False, overwrite=False, **options) -> Path
    SimOptions, Preset, PRESETS, get_preset           settings
    build_scenario(preset, options) -> Scenario      the run in memory (camera, ships, weather)
    FrameRenderer(scenario).render(i)                one frame and its truth, in memory
    build_log(scenario) -> (lines, ais_truth)        the NMEA log

See docs/simulate.md for the physics, the files and every option.
"""

from seaeye_calib.sim.dataset import camera_init as camera_init, simulate_dataset as simulate_dataset
from seaeye_calib.sim.frames import FrameRenderer as FrameRenderer, RenderedFrame as RenderedFrame
from seaeye_calib.sim.nmea_log import build_log as build_log
from seaeye_calib.sim.options import SimOptions as SimOptions, Weather as Weather
from seaeye_calib.sim.presets import PRESETS as PRESETS, Preset as Preset, get_preset as get_preset
from seaeye_calib.sim.scenario import Scenario as Scenario, build_scenario as build_scenario
