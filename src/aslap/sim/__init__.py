"""Simulation: the team's mission (Algorithm 1), and trials of it from random starts."""

from aslap.sim.experiment import representative_missions, run_trials
from aslap.sim.mission import MissionResult, run_mission, run_missions, team_sensors
from aslap.sim.streams import plan_rng, trial_rng, trial_starts

__all__ = [
    "MissionResult",
    "plan_rng",
    "representative_missions",
    "run_mission",
    "run_missions",
    "run_trials",
    "team_sensors",
    "trial_rng",
    "trial_starts",
]
