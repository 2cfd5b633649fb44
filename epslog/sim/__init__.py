"""Closed-loop simulation of the paper's scenarios, with known ground truth."""

from .simulate import SensorModel, SimulationSettings, simulate
from .scenarios import SCENARIOS, Scenario

__all__ = ["SCENARIOS", "Scenario", "SensorModel", "SimulationSettings", "simulate"]
