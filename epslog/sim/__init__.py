"""Closed-loop simulation of the paper's scenarios, with known ground truth."""

from .scenarios import SCENARIOS, Scenario
from .simulate import SensorModel, SimulationSettings, simulate

__all__ = ["SCENARIOS", "Scenario", "SensorModel", "SimulationSettings", "simulate"]
