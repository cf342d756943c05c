"""Learned models: the latent map g and the correlation models h_s."""

from aslap.models.correlation import CorrelationModel
from aslap.models.latent_map import LatentMap
from aslap.models.propagation import LatentMoments, gauss_hermite, monte_carlo

__all__ = ["CorrelationModel", "LatentMap", "LatentMoments", "gauss_hermite", "monte_carlo"]
