r"""Several demonstrations of one task: a probabilistic movement primitive (ProMP).

:class:`TaskDistribution` wraps DFKI's ``movement_primitives.promp.ProMP`` (Paraschos et al.
2013): the demonstrations are put on a common phase :math:`z = t / D_i \in [0, 1]` (each
resampled to ``n_phase`` points), the weights' Gaussian is learned by the package's EM,
and the distribution gives the mean path and its spread (standard deviation per axis, for
the helper's app to draw), samples, and conditioning on a new point (eq. 5-6 of the
paper, the package's ``condition_position``): "pass through here at phase z". The mean
(conditioned or not) becomes a replayable :class:`~falconlfd.trajectory.Trajectory` of the
demonstrations' mean duration, checked against the workspace and speed limits.

Reference: A. Paraschos, C. Daniel, J. Peters, G. Neumann, "Probabilistic movement
primitives", NeurIPS 26 (2013).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import InputError
from ..trajectory import Trajectory
from ._build import build_trajectory, quintic_correction
from ._limits import ReplayLimits

__all__ = ["TaskDistribution"]

#: Phase samples each demonstration is resampled to for learning.
N_PHASE = 200


def _promp_class():
    try:
        from movement_primitives.promp import ProMP
    except ImportError as exc:  # pragma: no cover - the extra is installed by make
        raise InputError("ProMPs need the 'primitives' extra: pip install 'falconlfd[primitives]' "
                         f"({exc})") from None
    return ProMP


class TaskDistribution:
    """Mean and spread of several demonstrations of one task (a ProMP).

    Use :meth:`from_trajectories`. Attributes: ``duration`` (mean duration, s),
    ``n_demos``, ``promp`` (the ``movement_primitives`` object), ``conditions`` (the
    points conditioned on so far).
    """

    def __init__(self, promp, duration: float, n_demos: int, conditions: tuple = ()) -> None:
        self.promp = promp
        self.duration = float(duration)
        self.n_demos = int(n_demos)
        self.conditions = tuple(conditions)

    @classmethod
    def from_trajectories(cls, trajectories: Sequence[Trajectory], *, n_weights: int = 20,
                          n_phase: int = N_PHASE, n_iter: int = 100) -> TaskDistribution:
        """Learn the distribution from two or more trajectories of the same task.

        ``n_iter`` bounds the package's EM iterations (it stops earlier when the means change
        by less than 1e-5; on the tests' demonstrations 30 and 1000 give the same result).
        """
        trajs = list(trajectories)
        if len(trajs) < 2:
            raise InputError(f"a ProMP needs at least 2 demonstrations of the task, got {len(trajs)}")
        for i, tr in enumerate(trajs):
            if not isinstance(tr, Trajectory):
                raise InputError(f"trajectories[{i}] must be a Trajectory, got {type(tr).__name__}")
        if not (isinstance(n_weights, int) and n_weights >= 3 and isinstance(n_phase, int) and n_phase >= 10):
            raise InputError(f"n_weights must be an integer >= 3 and n_phase >= 10, "
                             f"got {n_weights!r}, {n_phase!r}")
        z = np.linspace(0.0, 1.0, n_phase)
        Ys = np.empty((len(trajs), n_phase, 3))
        for i, tr in enumerate(trajs):
            tz = tr.t[0] + z * tr.duration
            Ys[i] = np.column_stack([np.interp(tz, tr.t, tr.x[:, c]) for c in range(3)])
        Ts = np.tile(z, (len(trajs), 1))
        promp = _promp_class()(n_dims=3, n_weights_per_dim=n_weights)
        promp.imitate(Ts, Ys, n_iter=int(n_iter))
        return cls(promp, float(np.mean([tr.duration for tr in trajs])), len(trajs))

    # ---------------------------------------------------------------- queries
    def mean(self, z) -> np.ndarray:
        """Mean position (m) at phases ``z`` in [0, 1], shape (M, 3)."""
        return self.promp.mean_trajectory(self._phase(z))[:-1]

    def std(self, z) -> np.ndarray:
        """Standard deviation (m) per axis at phases ``z``, shape (M, 3) (the spread to draw)."""
        return np.sqrt(np.maximum(self.promp.var_trajectory(self._phase(z))[:-1], 0.0))

    def sample(self, z, n: int, seed=None) -> np.ndarray:
        """``n`` sample paths at phases ``z``, shape (n, M, 3)."""
        return self.promp.sample_trajectories(self._phase(z), int(n), np.random.RandomState(seed))[:, :-1]

    def condition(self, z: float, point, std: float = 1e-5) -> TaskDistribution:
        """The distribution of paths that pass through ``point`` (m) at phase ``z``.

        ``std`` (m) is how tightly (the standard deviation of the via point).
        """
        z = float(z)
        if not (0.0 <= z <= 1.0):
            raise InputError(f"phase z must be in [0, 1], got {z!r}")
        p = np.asarray(point, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError(f"point must be three finite numbers (m), got {point!r}")
        if not (math.isfinite(std) and std > 0):
            raise InputError(f"std must be a positive distance in m, got {std!r}")
        cond = self.promp.condition_position(p, y_cov=np.eye(3) * std * std, t=z, t_max=1.0)
        return TaskDistribution(cond, self.duration, self.n_demos, (*self.conditions, (z, p.tolist(), std)))

    def to_trajectory(self, *, duration: float | None = None, rate: float = 1000.0,
                      limits: ReplayLimits | None = None) -> Trajectory:
        """The mean path as a replayable trajectory, rest to rest (its end state corrected)."""
        D = self.duration if duration is None else float(duration)
        if not (math.isfinite(D) and D > 0) or not (math.isfinite(rate) and rate > 0):
            raise InputError(f"duration and rate must be positive, got {duration!r}, {rate!r}")
        n = int(math.floor(D * rate + 1e-9)) + 1
        t = np.arange(n) / rate
        X = self.promp.mean_trajectory(t / t[-1])
        V = self.promp.mean_velocities(t / t[-1]) / D
        A = np.gradient(V, t, axis=0, edge_order=2)
        # rest at both ends: quintic corrections of the start state (time reversed) and the end state
        w = min(0.25, 0.25 * D)
        c, c1, c2 = quintic_correction(t, np.zeros(3), -V[-1], -A[-1], w)
        X, V, A = X + c, V + c1, A + c2
        r, r1, r2 = quintic_correction(t, np.zeros(3), V[0], -A[0], w)
        X, V, A = X + r[::-1], V - r1[::-1], A + r2[::-1]
        meta = {"kind": "ProMP mean trajectory", "n_demos": self.n_demos, "duration": D,
                "conditions": [list(c) for c in self.conditions], "promp": "movement_primitives.ProMP"}
        return build_trajectory(t, X, V, A, meta, limits, "ProMP mean trajectory")

    @staticmethod
    def _phase(z) -> np.ndarray:
        """``z`` with 1 appended: the package rescales every time array by its maximum
        (version 0.9), so a query is evaluated together with the end phase, then dropped."""
        z = np.atleast_1d(np.asarray(z, dtype=float))
        if z.ndim != 1 or not np.all((z >= 0.0) & (z <= 1.0)):
            raise InputError("phases must be a 1-D array of values in [0, 1]")
        return np.append(z, 1.0)

    def __repr__(self) -> str:
        return (f"TaskDistribution(n_demos={self.n_demos}, duration={self.duration:.3f} s, "
                f"conditions={len(self.conditions)})")
