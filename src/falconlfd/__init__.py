"""falconlfd: learning from demonstration on the Novint Falcon.

A helper demonstrates a movement with the Falcon's grip; a smoothing spline turns the
encoder samples into a trajectory; a Lyapunov-based adaptive tracking controller replays
it while a toy of unknown weight is carried, estimating the payload as it goes.

The math core (:mod:`falconlfd.kinematics`, :mod:`falconlfd.dynamics`) imports only numpy;
plotting, USB and the compiled loop kernels load on first use.
"""

from __future__ import annotations

from .errors import ConvergenceError, FalconError, InputError, UnreachableError

__version__ = "0.1.0"

__all__ = ["ConvergenceError", "FalconError", "InputError", "UnreachableError", "__version__"]
