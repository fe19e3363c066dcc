"""Exact two-IMU arm recordings with ground truth: motions, the arm, the sensors' errors.
"""

from armtrack.simulation.simulator import Simulation, SimulationSettings, simulate
from armtrack.simulation.motion import Motion, named_motion

__all__ = ["Simulation", "SimulationSettings", "simulate", "Motion", "named_motion"]
