"""``aslap report``: one self-contained HTML file a person opens, offline.

Field laptops and CI have no internet, so nothing may leave the file: the styles are
inline, and plotly.js and every figure (plotly JSON, numpy arrays as base64 typed
arrays) travel gzip-packed inside it (:mod:`.page`). plotly is the library because its
figures zoom, hover and animate (the maps' step slider) without a server, and a figure
is plain JSON that a browser test can read back.

- :mod:`.runs` reads a finished run (summary.json, each map's belief.nc);
- :mod:`.figures` draws the experiment's figures, :mod:`.goals` its goal section
  (``--goal``: the goal's metrics over steps, p's reliability, what the maps' trial
  says at the end), :mod:`.experiment` assembles its page;
- a field session's page is drawn by :mod:`aslap.field.report` (sessions sit above the
  outputs), and :mod:`aslap.report` picks the page a folder makes.

Two kinds of folder make a report:

- an experiment or sweep (``summary.json``): the MSE median and its 25–75 % band per
  setting and condition with the oracle floor, 95 % coverage over steps, distinct cells
  visited, each setting's map of its representative trial (truth, belief mean and sd,
  the robots' tracks, a step slider), the resolved configuration and the world;
- a field session (``session.json``): the live belief with each robot's track, its
  readings and its next waypoint.

Every figure's traces carry ``meta`` (what the trace is: ``median``, ``band``, ``track``,
``waypoint``…, and its setting, condition or robot), so tests and scripts can find them.
"""

from __future__ import annotations

from aslap.eval.report.experiment import experiment_report
from aslap.eval.report.figures import (
    cells_figure,
    coverage_figure,
    frame_indices,
    map_figure,
    mse_figure,
)
from aslap.eval.report.page import pack, packed_figures, render, unpack
from aslap.eval.report.runs import MapData, Setting, read_map, read_settings

__all__ = [
    "MapData",
    "Setting",
    "cells_figure",
    "coverage_figure",
    "experiment_report",
    "frame_indices",
    "map_figure",
    "mse_figure",
    "pack",
    "packed_figures",
    "read_map",
    "read_settings",
    "render",
    "unpack",
]
