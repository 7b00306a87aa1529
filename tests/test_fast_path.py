"""The public functions' fast path: compiled kernels and the numpy path agree, and raise alike.

With numba (the ``fast`` extra) the public kinematics and the Cartesian model dispatch one
point and batches to :mod:`falconlfd._kernels`; the numpy path (``_..._numpy``) is the
reference and the one that runs without numba. Results are compared norm-wise; errors
must be the same exception type with the same message.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from falconlfd import _kernels
from falconlfd import dynamics as dyn
from falconlfd import kinematics as kin
from falconlfd.errors import FalconError

needs_numba = pytest.mark.skipif(not _kernels.JIT, reason="numba absent or FALCONLFD_JIT=0")


def _rel(a, b) -> float:
    """Norm-wise relative difference ||a - b|| / max(||b||, tiny)."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def _outcome(fn, *args, **kwargs):
    try:
        return "ok", fn(*args, **kwargs)
    except Exception as exc:  # the point is to compare any error
        return "error", (type(exc), str(exc))


def test_single_points_agree_with_numpy(points):
    rng = np.random.default_rng(21)
    for p in points[:300]:
        v = rng.normal(scale=0.2, size=3)
        assert _rel(kin.inverse_kinematics(p), kin._inverse_kinematics_numpy(p)) <= 1e-13
        assert _rel(kin.jacobian(p), kin._jacobian_numpy(p)) <= 1e-12
        assert _rel(kin.jacobian_derivative(p, v), kin._jacobian_derivative_numpy(p, v)) <= 1e-11
        q, J = kin.inverse_kinematics_and_jacobian(p)
        q0, J0 = kin._inverse_kinematics_and_jacobian_numpy(p)
        assert _rel(q, q0) <= 1e-13 and _rel(J, J0) <= 1e-12
        for got, want in zip(dyn.cartesian_model(p, v), dyn._cartesian_model_numpy(p, v), strict=True):
            assert _rel(got, want) <= 1e-11
        # warm forward kinematics: the one-call path and the checked path find the same point
        guess = p + rng.normal(scale=1e-4, size=3)
        qp = kin._inverse_kinematics_numpy(p)
        fast = kin.forward_kinematics(qp, guess)
        assert np.linalg.norm(fast - kin.forward_kinematics_result(qp, guess).p) <= 1e-12
        assert np.linalg.norm(fast - p) <= 2e-9


@pytest.mark.parametrize("shape", [(1000, 3), (4, 25, 3), (0, 3), (1, 3)])
def test_batches_agree_with_numpy(points, shape):
    n = int(np.prod(shape[:-1]))
    P = points[:n].reshape(shape)
    V = np.random.default_rng(4).normal(scale=0.2, size=shape)
    pairs = [
        (kin.inverse_kinematics(P), kin._inverse_kinematics_numpy(P), 1e-13),
        (kin.jacobian(P), kin._jacobian_numpy(P), 1e-12),
        (kin.jacobian_derivative(P, V), kin._jacobian_derivative_numpy(P, V), 1e-11),
        (kin.jacobian_derivative(P, V.reshape(-1, 3)[0] if n else np.ones(3)),
         kin._jacobian_derivative_numpy(P, V.reshape(-1, 3)[0] if n else np.ones(3)), 1e-11),
        (kin.inverse_kinematics_and_jacobian(P)[1], kin._inverse_kinematics_and_jacobian_numpy(P)[1], 1e-12),
    ]
    for got, want, tol in pairs:
        assert got.shape == want.shape
        if want.size:
            assert _rel(got, want) <= tol


def test_other_layouts_and_dtypes_take_the_same_path(points):
    P = np.asfortranarray(points[:50])  # not C-contiguous
    assert _rel(kin.jacobian(P), kin._jacobian_numpy(P)) <= 1e-12
    P32 = points[:50].astype(np.float32)
    assert _rel(kin.inverse_kinematics(P32), kin._inverse_kinematics_numpy(P32)) <= 1e-13
    ro = np.broadcast_to(points[0], (7, 3))  # read-only, zero strides
    assert _rel(kin.inverse_kinematics(ro), kin._inverse_kinematics_numpy(ro)) <= 1e-13
    col = np.ascontiguousarray(points[:3].T)[:, 0]  # a strided view of shape (3,)
    assert _rel(kin.inverse_kinematics(col), kin._inverse_kinematics_numpy(col)) <= 1e-13
    assert _rel(kin.inverse_kinematics(list(points[0])), kin.inverse_kinematics(points[0])) <= 1e-15
    # results are new arrays, never views of the input
    q = kin.inverse_kinematics(points[0])
    q[:] = 0.0
    assert kin.inverse_kinematics(points[0])[0] != 0.0


def _numpy_path_fails(monkeypatch):
    """Make the numpy path raise, so a test sees that good input never reaches it."""
    def boom(*args, **kwargs):
        raise AssertionError("the numpy path ran")

    for name in ("_inverse_kinematics_numpy", "_jacobian_numpy", "_jacobian_derivative_numpy",
                 "_inverse_kinematics_and_jacobian_numpy"):
        monkeypatch.setattr(kin, name, boom)
    monkeypatch.setattr(dyn, "_cartesian_model_numpy", boom)
    monkeypatch.setattr(kin, "forward_kinematics_result", boom)


@needs_numba
def test_one_point_views_and_read_only_arrays_give_the_same_bits(points, monkeypatch):
    """One point reaches the kernels' compiled functions without numba's type dispatch
    (kinematics' fast check): a strided view of shape (3,), a read-only array and a list
    must give exactly the numbers of a contiguous copy, in the kernels, in fresh arrays."""
    rng = np.random.default_rng(8)
    cases = []
    for p in points[:40]:
        v = rng.normal(scale=0.2, size=3)
        q = kin.inverse_kinematics(p)
        guess = p + rng.normal(scale=1e-4, size=3)
        want = (q, kin.jacobian(p), kin.jacobian_derivative(p, v), kin.inverse_kinematics_and_jacobian(p),
                kin.forward_kinematics(q, guess))
        cases.append(((p, v, q, guess), want))
    _numpy_path_fails(monkeypatch)
    for args, want in cases:
        strided = [np.ascontiguousarray(np.stack([a, a + 1.0]).T)[:, 0] for a in args]
        frozen = [a.copy() for a in args]
        for a in frozen:
            a.flags.writeable = False
        for pp, vv, qq, gg in (strided, frozen, [list(a) for a in args]):
            np.testing.assert_array_equal(kin.inverse_kinematics(pp), want[0])
            np.testing.assert_array_equal(kin.jacobian(pp), want[1])
            np.testing.assert_array_equal(kin.jacobian_derivative(pp, vv), want[2])
            for got, w in zip(kin.inverse_kinematics_and_jacobian(pp), want[3], strict=True):
                np.testing.assert_array_equal(got, w)
            if not isinstance(qq, list):  # a list takes the checked path of forward kinematics
                np.testing.assert_array_equal(kin.forward_kinematics(qq, gg), want[4])
        assert kin.jacobian(args[0]) is not kin.jacobian(args[0])


UNREACH = [0.0, 0.0, 0.3]
BAD_POINTS = [
    [0.0, 0.0, 0.2],                                     # out of reach
    [[0.0, 0.0, 0.11], UNREACH, [0.04, 0.0, 0.175]],     # two of three out of reach
    [0.0, np.nan, 0.1],                                  # not finite
    [[0.0, 0.0, 0.11], [np.inf, 0.0, 0.1]],              # not finite, in a batch
    [1e200, 0.0, 0.1],                                   # finite but absurd
    [0.0, 0.0],                                          # wrong shape
    1.0,                                                 # a scalar
    np.zeros((3, 2)),                                    # last axis not 3
    "abc",                                               # not numbers
]


@pytest.mark.parametrize("bad", BAD_POINTS, ids=range(len(BAD_POINTS)))
def test_errors_are_the_numpy_paths(bad):
    for public, ref in [(kin.inverse_kinematics, kin._inverse_kinematics_numpy),
                        (kin.jacobian, kin._jacobian_numpy),
                        (kin.inverse_kinematics_and_jacobian, kin._inverse_kinematics_and_jacobian_numpy)]:
        got, want = _outcome(public, bad), _outcome(ref, bad)
        assert got[0] == want[0] == "error", public.__name__
        assert got[1] == want[1], public.__name__
    v = np.full(np.shape(bad), 0.1) if np.ndim(bad) and not isinstance(bad, str) else np.full(3, 0.1)
    got, want = _outcome(kin.jacobian_derivative, bad, v), _outcome(kin._jacobian_derivative_numpy, bad, v)
    assert got[0] == "error" and got[1] == want[1]


@pytest.mark.parametrize("v", [[0.1, np.nan, 0.0], [0.1, 0.2], "x", np.ones((2, 3))])
def test_velocity_errors_are_the_numpy_paths(points, v):
    for p in (points[0], points[:3], [0.0, 0.0, 0.3], [0.0, np.nan, 0.1]):
        got, want = _outcome(kin.jacobian_derivative, p, v), _outcome(kin._jacobian_derivative_numpy, p, v)
        assert got[0] == want[0]
        if want[0] == "error":
            assert got[1] == want[1]
        else:  # (2, 3) velocities broadcast against one point
            assert _rel(got[1], want[1]) <= 1e-11


@pytest.mark.parametrize("p, v", [([0.0, 0.0, 0.3], np.zeros(3)), ([0.0, np.nan, 0.1], np.zeros(3)),
                                  (np.array([0.0, 0.0, 0.11]), np.array([0.0, np.inf, 0.0])),
                                  (np.zeros((2, 3)) + 0.11, np.zeros(3)), ([0.0, 0.0, 0.11], [0.0, 1.0])])
def test_cartesian_model_errors_are_the_numpy_paths(p, v):
    got, want = _outcome(dyn.cartesian_model, p, v), _outcome(dyn._cartesian_model_numpy, p, v)
    assert got[0] == want[0] == "error"
    assert got[1] == want[1]
    assert issubclass(got[1][0], FalconError)


def test_forward_kinematics_errors_unchanged():
    q = kin._inverse_kinematics_numpy(np.array([0.03, 0.03, 0.15]))
    cases = [((np.array([3.0, 3.0, 3.0]),), {}),
             ((q, np.array([-0.03, -0.03, 0.08])), {"max_iter": 1, "continuation_steps": 0}),
             ((np.array([0.1, np.nan, 0.2]),), {}),
             ((q, np.array([0.0, np.inf, 0.1])), {}),
             ((q,), {"tol": 0.0}), ((q,), {"tol": -1.0}), ((q,), {"max_iter": 0}),
             ((q,), {"max_halvings": -1}), ((q,), {"continuation_steps": -1})]
    for args, kwargs in cases:
        got = _outcome(kin.forward_kinematics, *args, **kwargs)
        r = kin.forward_kinematics_result  # the checked path the fast one falls back to
        want = _outcome(r, *args, **kwargs)
        assert got[0] == "error", (args, kwargs)
        if want[0] == "error":  # bad arguments: the same InputError
            assert got[1] == want[1]
        else:  # no convergence: the ConvergenceError reports the checked path's figures
            assert got[1][0].__name__ == "ConvergenceError"
            assert f"after {want[1].iterations} iterations" in got[1][1]


@needs_numba
def test_public_functions_dispatch_to_the_kernels(points, monkeypatch):
    # with numba, good input never reaches the numpy path: make it fail and call the API
    _numpy_path_fails(monkeypatch)
    p, v = points[5], np.array([0.1, 0.0, -0.1])
    kin.inverse_kinematics(p), kin.jacobian(p), kin.jacobian_derivative(p, v)
    kin.inverse_kinematics(points), kin.jacobian(points), kin.jacobian_derivative(points, v)
    kin.inverse_kinematics_and_jacobian(points)
    dyn.cartesian_model(p, v)
    kin.forward_kinematics(kin.inverse_kinematics(p), p + 1e-4)
    with pytest.raises(AssertionError, match="numpy path ran"):  # an error goes to the numpy path
        kin.inverse_kinematics(np.array([0.0, 0.0, 0.3]))


def test_without_numba_the_numpy_path_gives_the_same_results(points, tmp_path):
    """FALCONLFD_JIT=0 (as without the ``fast`` extra): the public functions still work."""
    P = points[:20]
    np.save(tmp_path / "p.npy", P)
    code = (
        "import json, sys, numpy as np\n"
        "from falconlfd import kinematics as kin, dynamics as dyn\n"
        "P = np.load(sys.argv[1]); v = np.array([0.1, -0.2, 0.05])\n"
        "out = {'fast': bool(kin._load_fast()), 'q': kin.inverse_kinematics(P).tolist(),\n"
        "       'J': kin.jacobian(P[0]).tolist(), 'Jd': kin.jacobian_derivative(P, v).tolist(),\n"
        "       'fk': kin.forward_kinematics(kin.inverse_kinematics(P[1]), P[1] + 1e-4).tolist(),\n"
        "       'M': dyn.cartesian_model(P[2], v).M_x.tolist()}\n"
        "try:\n    kin.inverse_kinematics([0.0, 0.0, 0.3])\n"
        "except ValueError as e:\n    out['err'] = [type(e).__name__, str(e)]\n"
        "print(json.dumps(out))\n")
    env = dict(os.environ, FALCONLFD_JIT="0")
    res = subprocess.run([sys.executable, "-c", code, str(tmp_path / "p.npy")], env=env,
                         capture_output=True, text=True, timeout=120, check=True)
    out = json.loads(res.stdout)
    assert out["fast"] is False
    v = np.array([0.1, -0.2, 0.05])
    assert _rel(out["q"], kin.inverse_kinematics(P)) <= 1e-13
    assert _rel(out["J"], kin.jacobian(P[0])) <= 1e-12
    assert _rel(out["Jd"], kin.jacobian_derivative(P, v)) <= 1e-11
    assert np.linalg.norm(np.array(out["fk"]) - P[1]) <= 2e-9
    assert _rel(out["M"], dyn.cartesian_model(P[2], v).M_x) <= 1e-11
    err = _outcome(kin.inverse_kinematics, [0.0, 0.0, 0.3])[1]
    assert out["err"] == [err[0].__name__, err[1]]


def test_cartesian_model_takes_lists_and_other_dtypes(points):
    p, v = points[7], np.array([0.05, 0.0, -0.02])
    ref = dyn._cartesian_model_numpy(p, v)
    for pp, vv in ((list(p), list(v)), (p.astype(np.float32), v), (tuple(p), v.astype(np.float32))):
        for got, want in zip(dyn.cartesian_model(pp, vv), dyn._cartesian_model_numpy(pp, vv), strict=True):
            assert _rel(got, want) <= 1e-11
    assert _rel(dyn.cartesian_model(list(p), list(v)).M_x, ref.M_x) <= 1e-12
    got, want = _outcome(dyn.cartesian_model, [0.0, "a", 0.1], v), _outcome(dyn._cartesian_model_numpy,
                                                                          [0.0, "a", 0.1], v)
    assert got[0] == want[0] == "error" and got[1] == want[1]
    got, want = _outcome(dyn.cartesian_model, [0.0, 0.0], "v"), _outcome(dyn._cartesian_model_numpy,
                                                                         [0.0, 0.0], "v")
    assert got[0] == want[0] == "error" and got[1] == want[1]


@needs_numba
@pytest.mark.parametrize("margin", [0.0, 0.002, 0.005, 0.01])
def test_in_workspace_agrees_with_numpy_inside_outside_and_at_the_edge(margin):
    """The compiled workspace check (each plant reading goes through it) gives the numpy
    path's answer point by point, for one point and batches, inside, outside and at the edge."""
    rng = np.random.default_rng(7)
    P = rng.uniform([-0.08, -0.085, 0.03], [0.08, 0.085, 0.21], (20_000, 3))
    want = kin._in_workspace_numpy(P, margin)
    assert 0.05 < want.mean() < 0.95  # both answers are well represented
    got = kin.in_workspace(P, margin=margin)
    assert got.dtype == bool and got.shape == (20_000,)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(kin.in_workspace(P.reshape(100, 200, 3), margin=margin),
                                  want.reshape(100, 200))
    for p, w in zip(P[:300], want[:300], strict=True):
        one = kin.in_workspace(p, margin=margin)
        assert type(one) is bool and one == w
    # points on the box's faces shrunk by the margin: in (if reachable), and just beyond them: out
    lo = np.array([b[0] for b in kin.WORKSPACE_BOX]) + margin
    edge = np.array([lo[0], 0.0, 0.11])
    assert kin.in_workspace(edge, margin=margin) == kin._in_workspace_numpy(edge, margin)
    assert not kin.in_workspace(edge - [1e-12, 0.0, 0.0], margin=margin)
    with pytest.raises(FalconError, match="finite"):
        kin.in_workspace([np.nan, 0.0, 0.11])
    with pytest.raises(FalconError, match="non-negative"):
        kin.in_workspace([0.0, 0.0, 0.11], margin=-1e-3)
