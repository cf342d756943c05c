"""Results as GIS tools open them: GeoTIFF rasters, GeoJSON vectors, CF NetCDF
(:mod:`aslap.gis.formats`), a goal's maps (:mod:`aslap.gis.goals`), and the maps of
simulated missions and experiments (:mod:`aslap.gis.missions`)."""

from aslap.gis.formats import (
    UNITS,
    Layer,
    physical_history,
    raster_transform,
    samples_geojson,
    to_raster,
    tracks_geojson,
    units_of,
    write_geojson,
    write_geotiff,
    write_netcdf,
    write_rasters,
)
from aslap.gis.goals import (
    cells_polygon,
    describe_estimate,
    extreme_geojson,
    goal_estimate,
    goal_raster_name,
    level_set_regions,
    lonlat_geometry,
    regions_geojson,
    value_token,
    write_goal_outputs,
)
from aslap.gis.missions import (
    replace_folder,
    write_experiment_maps,
    write_mission_maps,
)

__all__ = [
    "describe_estimate",
    "Layer",
    "UNITS",
    "cells_polygon",
    "extreme_geojson",
    "goal_estimate",
    "goal_raster_name",
    "level_set_regions",
    "lonlat_geometry",
    "physical_history",
    "raster_transform",
    "regions_geojson",
    "replace_folder",
    "samples_geojson",
    "to_raster",
    "tracks_geojson",
    "units_of",
    "value_token",
    "write_experiment_maps",
    "write_geojson",
    "write_geotiff",
    "write_goal_outputs",
    "write_mission_maps",
    "write_netcdf",
    "write_rasters",
]
