"""aslap: adaptive sampling of latent phenomena with heterogeneous robot teams.

The package follows the IROS 2022 paper *Adaptive Sampling of Latent Phenomena using
Heterogeneous Robot Teams (ASLaP-HR)*: per-field Gaussian-process beliefs Ẑ of the
observable fields, a learned map g from observables to the latent field φ, correlation
models h_s between sensor types, and a myopic team planner (the paper's Algorithm 1).
For field missions, :class:`Model` (learned once, saved as data) and :class:`Session`
(tell readings, ask for waypoints) are importable from here.
"""

from aslap.errors import InputError
from aslap.version import __version__

__all__ = ["InputError", "Model", "Session", "__version__"]


def __getattr__(name: str):
    # Imported on first use: `import aslap` stays light for the command line's workers.
    if name == "Model":
        from aslap.field.model import Model

        return Model
    if name == "Session":
        from aslap.field.session import Session

        return Session
    raise AttributeError(f"module 'aslap' has no attribute {name!r}")
