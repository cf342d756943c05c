"""Surveys: loading sonde logs, projecting to metres, the synthetic scenario, downloads."""

from aslap.data.survey import Survey, load_survey

__all__ = ["Survey", "load_survey"]
