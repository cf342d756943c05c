"""Gaussian processes: kernels, the incremental exact GP of the hot path, offline fitting."""

from aslap.gp.incremental import IncrementalGP
from aslap.gp.kernels import RBF

__all__ = ["RBF", "IncrementalGP"]
