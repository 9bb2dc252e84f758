"""A simulated BigBIRD rig: the device interfaces of ``brass_scanner_control.devices``
backed by the shared CPU renderer (``brass_datasets.render``), on a virtual clock.

Nothing outside this subpackage imports it except the capture entry points that build a rig
and the benchmarks; calibration and model generation only read the files a scan writes.
"""

from .geometry import BoardSpec, RigTruth, SimSettings, draw_truth
from .rig import SimulatedRig, build_simulated_rig

__all__ = ["BoardSpec", "RigTruth", "SimSettings", "SimulatedRig", "build_simulated_rig",
           "draw_truth"]
