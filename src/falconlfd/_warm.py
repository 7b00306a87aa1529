"""Compile every numba kernel the package runs into numba's cache, once (``make install``).

The app's :func:`~falconlfd.app._devices.warm_up` compiles what a first recording or replay
needs; this adds what the other controllers, the impedance mode, the Cartesian model and the
batch kinematics use. Without it the first process to call one of those compiles it, and
several at once (the test suite's workers, a study's workers) each compile it again: in a
clean clone 16 kernels were compiled by each of the suite's workers rather than once.
"""

from __future__ import annotations


def warm_kernels() -> None:
    """Run each kernel once, on the simulator in virtual time and on a few points."""
    import numpy as np

    from . import _kernels, dynamics
    from . import kinematics as kin
    from .app._devices import warm_up
    from .control import make_controller
    from .control.impedance import ImpedanceController
    from .loop import run_replay
    from .obstacles import Wall
    from .sim import FalconSimulator
    from .timescale import TimeScale
    from .trajectory import minimum_jerk_trajectory

    warm_up()
    P = np.array([[0.0, 0.0, 0.11], [0.01, -0.01, 0.12], [-0.01, 0.02, 0.1]])
    V = np.full((3, 3), 0.01)
    kin.inverse_kinematics(P)
    kin.jacobian(P)
    kin.jacobian_derivative(P, V)
    kin.inverse_kinematics_and_jacobian(P)
    kin.in_workspace(P)
    ro = P.copy()
    ro.flags.writeable = False  # a read-only batch is another type to numba, compiled apart
    kin.inverse_kinematics(ro)
    kin.jacobian(ro)
    kin.inverse_kinematics_and_jacobian(ro)
    kin.jacobian_derivative(ro, V)
    dynamics.cartesian_model(P[0], V[0])
    dynamics.joint_torque(P[0], V[0], V[0])
    if _kernels.JIT:  # the Cartesian model's kernel on its own (the bench's and the tests' call)
        M, S, D, G = np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3)
        _kernels.cartesian_model(P[0], V[0], dynamics.params_vector(dynamics.PAPER_PARAMETERS), 486.0,
                                 M, S, D, G)
    if _kernels.JIT:  # the inlined helpers, called as the kernels' plain-Python versions call them
        q, J, Jd, p = np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
        _kernels.ik_jac.py_func(0.0, 0.0, 0.11, q, J)
        _kernels.jdot.py_func(0.0, 0.0, 0.11, 0.01, 0.01, 0.01, J, Jd)
        _kernels.fk.py_func(float(q[0]), float(q[1]), float(q[2]), 0.0, 0.0, 0.11, 1e-9, 30, 12, p, J)
    traj = minimum_jerk_trajectory((0.0, 0.0, 0.11), (0.0, 0.01, 0.115), 0.05)
    for name in ("computed_torque", "pd"):
        run_replay(FalconSimulator(seed=0, start=traj.start), make_controller(name), traj, approach=0.01)
    ts = TimeScale()
    ctl = ImpedanceController.for_task(traj, time_scale=ts)
    wall = Wall(point=(0.0, 0.0, 0.1125), normal=(0.0, 0.0, -1.0), stiffness=5000.0, damping=5.0)
    run_replay(FalconSimulator(seed=0, start=traj.start, f_ext=wall), ctl, traj, approach=0, settle=0.2,
               time_scale=ts)


if __name__ == "__main__":
    warm_kernels()
