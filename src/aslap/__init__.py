"""aslap: adaptive sampling of latent phenomena with heterogeneous robot teams.

The package follows the IROS 2022 paper *Adaptive Sampling of Latent Phenomena using
Heterogeneous Robot Teams (ASLaP-HR)*: per-field Gaussian-process beliefs Ẑ of the
observable fields, a learned map g from observables to the latent field φ, correlation
models h_s between sensor types, and a myopic team planner (the paper's Algorithm 1).
"""

from aslap.errors import InputError

__version__ = "0.1.0"

__all__ = ["InputError", "__version__"]
