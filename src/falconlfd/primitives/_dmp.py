r"""Retargeting: one demonstration carried to a new start and goal by a dynamic movement primitive.

The DMP is DFKI's ``movement_primitives.dmp.DMP`` (the transformation system of Ijspeert et
al. 2013, eq. 2.1, with the "smooth scaling" term of Pastor et al. 2009), learned from the
stored trajectory. What that package lacks, written here:

1. **Spatial scaling that keeps the shape** (Koutras & Doulgeri 2020). Its forcing term is
   not scaled with the goal, so a new goal bends the learned shape, and moving the goal
   closer to the start overshoots it (``movement_primitives`` issue #70). Here the DMP is
   rolled out between the demonstration's own end points and the result mapped by the
   similarity transform that takes the demonstrated start-to-goal vector :math:`d` onto the
   new one :math:`d'`:

   .. math::
       y'(t) = y_0' + \frac{\lVert d' \rVert}{\lVert d \rVert} R\,(y(t) - y_0),

   with :math:`R` the smallest rotation taking :math:`d` to :math:`d'` (about
   :math:`d \times d'`). A DMP is equivariant under such a map (its spring, damper and
   forcing term all transform alike), so this *is* the DMP of the moved frame. The shape is
   kept exactly (up to scale), nothing overshoots a goal the demonstration did not, and a
   minimum-jerk reach becomes the minimum-jerk reach between the new points.
2. **No acceleration bump at the start** (#25): the rollout starts from the
   demonstration's own start state (at rest), so its first acceleration is the
   demonstration's, whatever the new end points.
3. **Start equal to goal, a pick-and-return loop** (pydmps #5, where goal scaling by
   :math:`g - y_0 = 0` erases the movement): a demonstration whose goal is within
   :data:`LOOP_FRACTION` of its extent from its start is a loop; it is carried by
   translation (no scaling), and to a new goal that differs from the new start by the
   package's smooth-scaling DMP configured with the new end points. A *reach* asked to
   return to its start cannot be scaled to zero length and is refused with a clear error.
4. **Rest to rest with the exact end point**: the rollout's end state is corrected to the
   goal at rest by the quintic of :func:`~falconlfd.primitives._build.quintic_correction`
   over the last :data:`END_WINDOW` seconds (at most a quarter of the movement); its size
   is reported (``meta["retarget"]["end_correction_m"]``, micrometres in the tests).
   The package's RK4 rollout (version 0.9) runs one step ahead of the demonstration (it
   evaluates the phase at the step's end); it is read one sample late.
5. **Inside the workspace and the speed limit** (:func:`~falconlfd.primitives.check_replayable`),
   else an error saying how far out.

References
----------
A. J. Ijspeert, J. Nakanishi, H. Hoffmann, P. Pastor, S. Schaal, "Dynamical movement
primitives: learning attractor models for motor behaviors", Neural Computation 25 (2013)
328-373, doi:10.1162/NECO_a_00393.
P. Pastor, H. Hoffmann, T. Asfour, S. Schaal, "Learning and generalization of motor skills
by learning from demonstration", ICRA 2009, doi:10.1109/ROBOT.2009.5152385.
L. Koutras, Z. Doulgeri, "A novel DMP formulation for global and frame independent spatial
scaling in the task space", RO-MAN 2020, doi:10.1109/RO-MAN47096.2020.9223500.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import InputError
from ..trajectory import Trajectory
from ._build import build_trajectory, derivatives, quintic_correction
from ._limits import OutsideLimitsError, ReplayLimits

__all__ = ["retarget", "rotation_between", "LOOP_FRACTION", "WEIGHTS_PER_SECOND"]

#: A demonstration whose start-to-goal distance is below this fraction of its largest
#: excursion from the start is a loop (pick and return).
LOOP_FRACTION = 0.1
#: Radial basis functions of the forcing term per second of movement (at least 20).
WEIGHTS_PER_SECOND = 25
_MIN_WEIGHTS = 20


def _point(name: str, p) -> np.ndarray:
    try:
        arr = np.asarray(p, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be three numbers x, y, z in metres, got {p!r}") from None
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {p!r}")
    return arr


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation matrix R with R a/|a| = b/|b| (Rodrigues' formula about a x b)."""
    u, w = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(u, w)
    s, c = float(np.linalg.norm(axis)), float(np.dot(u, w))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # opposite: half a turn about any axis perpendicular to u
        p = np.cross(u, [1.0, 0.0, 0.0])
        if np.linalg.norm(p) < 1e-6:
            p = np.cross(u, [0.0, 1.0, 0.0])
        p /= np.linalg.norm(p)
        return 2.0 * np.outer(p, p) - np.eye(3)
    k = axis / s
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * Kx + (1.0 - c) * (Kx @ Kx)


#: Samples of continuation on each side of a rollout, so its ends get central differences.
_PAD = 20
#: Longest window (s) over which the end state is corrected to the goal at rest.
END_WINDOW = 0.25


def _rollout(T: np.ndarray, Y: np.ndarray, start: np.ndarray, goal: np.ndarray, n_weights: int) -> np.ndarray:
    """movement_primitives' DMP learned on (T, Y), rolled out from ``start`` to ``goal`` on T.

    Returns ``len(T) + 2 * _PAD`` samples: ``_PAD`` of rest at the start before, the
    rollout on T, and its continuation for ``_PAD`` samples after.
    """
    try:
        from movement_primitives.dmp import DMP
    except ImportError as exc:  # pragma: no cover - the extra is installed by make
        raise InputError("retargeting needs the 'primitives' extra: pip install 'falconlfd[primitives]' "
                         f"({exc})") from None
    dt = float(T[1] - T[0])
    dmp = DMP(n_dims=3, execution_time=float(T[-1]), dt=dt, int_dt=dt, n_weights_per_dim=n_weights,
              smooth_scaling=True)
    dmp.imitate(T, Y)
    dmp.configure(start_y=start, goal_y=goal)
    n = T.shape[0]
    Tr, Yr = dmp.open_loop(run_t=float(T[-1]) + (_PAD + 2) * dt)
    if Yr.shape[0] < n + _PAD:
        raise InputError(f"the DMP rollout returned {Yr.shape[0]} samples, expected {n + _PAD}")
    # version 0.9's RK4 step evaluates the phase at the end of the step: one step ahead
    out = np.empty((n + 2 * _PAD, 3))
    out[: _PAD + 1] = start
    out[_PAD + 1:] = Yr[: n + _PAD - 1]
    return out


def retarget(traj: Trajectory, start, goal, *, duration: float | None = None,
             limits: ReplayLimits | None = None, n_weights: int | None = None) -> Trajectory:
    """The demonstrated movement carried to a new start and goal (see the module docstring).

    Parameters
    ----------
    traj : Trajectory
        The stored task (a fitted demonstration, on a uniform grid).
    start, goal : array-like, shape (3,)
        New end points (m), in the Falcon's frame (x right, y up, z towards the user).
    duration : float, optional
        Duration of the result (s); default the demonstration's (speeds then scale with
        the distance).
    limits : ReplayLimits, optional
        Workspace margin and speed limit the result must respect.
    n_weights : int, optional
        Basis functions per axis of the DMP's forcing term; default
        :data:`WEIGHTS_PER_SECOND` per second, at least 20.

    Returns
    -------
    Trajectory
        Rest to rest from ``start`` to ``goal`` exactly; ``meta["retarget"]`` records the
        mode (``"similarity"``, ``"translation"`` or ``"loop-dmp"``), the scale, the rotation
        angle, the DMP's size and the end correction applied.

    Raises
    ------
    InputError
        Bad points or options, a non-uniform trajectory, or a reach asked to end where it
        starts.
    OutsideLimitsError
        The result leaves the workspace or exceeds the speed limit (the message says by how
        much and what to change).
    """
    if not isinstance(traj, Trajectory):
        raise InputError(f"traj must be a Trajectory, got {type(traj).__name__}")
    if not traj.uniform:
        raise InputError("retargeting needs a trajectory on a uniform time grid (as fitted)")
    y0n, gn = _point("start", start), _point("goal", goal)
    T = traj.t - traj.t[0]
    Y = np.asarray(traj.x)
    y0, g = Y[0], Y[-1]
    d, dn = g - y0, gn - y0n
    extent = float(np.max(np.linalg.norm(Y - y0, axis=1)))
    if extent <= 0.0:
        raise InputError("the trajectory does not move: there is no movement to retarget")
    nw = int(n_weights) if n_weights is not None else max(_MIN_WEIGHTS, round(WEIGHTS_PER_SECOND * T[-1]))
    if nw < 2:
        raise InputError(f"n_weights must be at least 2, got {n_weights!r}")
    loop = float(np.linalg.norm(d)) < LOOP_FRACTION * extent
    info: dict[str, Any] = {"start": y0n.tolist(), "goal": gn.tolist(), "demo_start": y0.tolist(),
                            "demo_goal": g.tolist(), "n_weights_per_dim": nw,
                            "dmp": "movement_primitives.DMP"}
    if not loop:
        if float(np.linalg.norm(dn)) < LOOP_FRACTION * extent:
            least = LOOP_FRACTION * extent * 1e3  # a nearer goal was refused without saying so
            raise InputError(
                f"start and goal are {np.linalg.norm(dn) * 1e3:.1f} mm apart, under {least:.1f} mm (a tenth "
                f"of the demonstration's extent, {extent * 1e3:.1f} mm): the demonstration is a reach of "
                f"{np.linalg.norm(d) * 1e3:.1f} mm, which cannot be scaled to end at or near where it "
                "starts; demonstrate a pick-and-return loop for that, or choose a goal at least "
                f"{least:.1f} mm from the start")
        Yr = _rollout(T, Y, y0, g, nw)
        scale = float(np.linalg.norm(dn) / np.linalg.norm(d))
        R = rotation_between(d, dn)
        Xn = y0n + scale * (Yr - y0) @ R.T
        info.update(mode="similarity", scale=scale,
                    rotation_deg=math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))))
    else:
        # a loop: carried by translation; a new goal off the new start through the DMP's own goal
        Yr = _rollout(T, Y, y0n, gn, nw)
        Xn = Yr
        info.update(mode="translation" if np.allclose(dn, d, atol=1e-6) else "loop-dmp", scale=1.0,
                    rotation_deg=0.0)
    V, A = derivatives(T, Xn, _PAD)
    Xn = Xn[_PAD:-_PAD]
    # rest to rest, ending exactly at the goal: the quintic correction of the end state
    dp, dv, da = gn - Xn[-1], -V[-1], -A[-1]
    c, c1, c2 = quintic_correction(T, dp, dv, da, min(END_WINDOW, 0.25 * float(T[-1])))
    Xn, V, A = Xn + c, V + c1, A + c2
    X0 = Xn[0].copy()
    V[0] = 0.0
    A[0] = 0.0
    info["end_correction_m"] = float(np.linalg.norm(dp))
    info["end_correction_velocity"] = float(np.linalg.norm(dv))
    info["end_correction_acceleration"] = float(np.linalg.norm(da))
    info["start_error_m"] = float(np.linalg.norm(X0 - y0n))
    meta: dict[str, Any] = {"kind": "retargeted trajectory", "retarget": info, "source": dict(traj.meta)}
    out = build_trajectory(T, Xn, V, A, meta, limits, "retargeted trajectory") if duration is None else None
    if duration is not None:
        from ._retime import scale_speed

        D = float(duration)
        if not (math.isfinite(D) and D > 0):
            raise InputError(f"duration must be a positive number of seconds, got {duration!r}")
        tmp = Trajectory(t=T, x=Xn, xd=V, xdd=A, q=np.zeros_like(Xn), qd=np.zeros_like(Xn),
                         qdd=np.zeros_like(Xn), meta=meta)
        try:
            out = scale_speed(tmp, float(T[-1]) / D, limits=limits)
        except OutsideLimitsError as exc:  # said of the duration asked (scale_speed names a speed factor)
            if exc.speed_ratio <= 1.0:
                raise
            lim = (limits or ReplayLimits()).speed
            shortest = math.ceil(D * exc.speed_ratio * 1e3) / 1e3
            raise OutsideLimitsError(
                f"duration {D:g} s would reach {exc.speed_ratio * lim:.3f} m/s, over the speed limit "
                f"{lim:.3f} m/s: the shortest duration allowed for this movement is {shortest:.3f} s",
                speed_ratio=exc.speed_ratio) from None
        out = Trajectory(t=out.t, x=out.x, xd=out.xd, xdd=out.xdd, q=out.q, qd=out.qd, qdd=out.qdd,
                         meta={**meta, "duration": D})
    return out
