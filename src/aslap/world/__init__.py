"""The simulated world: grid and water mask, scalers, ground truth, learned models."""

from aslap.world.grid import Grid, make_grid, survey_region
from aslap.world.scaler import MinMaxScaler
from aslap.world.scenario import World, build_world

__all__ = ["Grid", "MinMaxScaler", "World", "build_world", "make_grid", "survey_region"]
