"""Simulation: the team's mission (Algorithm 1) and experiments over many trials."""

from aslap.sim.experiment import ExperimentResult, run_experiment, trial_starts
from aslap.sim.mission import MissionResult, run_mission, team_sensors

__all__ = [
    "ExperimentResult",
    "MissionResult",
    "run_experiment",
    "run_mission",
    "team_sensors",
    "trial_starts",
]
