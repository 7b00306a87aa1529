"""Shared fixtures: seeded random reachable points; the worker count of ``-n auto``."""

from __future__ import annotations

import os

import numpy as np
import pytest

from falconlfd import kinematics as kin


def random_reachable(n: int, seed: int = 0, margin: float = 0.004) -> np.ndarray:
    """``n`` seeded random points inside the workspace (with a margin), shape (n, 3)."""
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(o) for o in out) < n:
        p = rng.uniform([-0.05, -0.055, 0.06], [0.05, 0.055, 0.18], (4 * n, 3))
        out.append(p[kin.in_workspace(p, margin=margin)])
    return np.concatenate(out)[:n]


@pytest.fixture(scope="session")
def points() -> np.ndarray:
    return random_reachable(1000, seed=12345)


@pytest.fixture(autouse=True, scope="session")
def _no_installed_profiles(tmp_path_factory):
    """Tests never see the user's installed device profiles, module- and session-scoped
    fixtures included (a function-scoped setting came after them: a profile installed with
    `falconlfd identify --install` changed the paper experiment's module fixture)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FALCONLFD_PROFILE_DIR", str(tmp_path_factory.getbasetemp() / "profiles"))
        yield


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (``make test``): one pytest-xdist worker more than the cores this process
    may run on, i.e. its CPU affinity (``taskset``), where xdist itself counts psutil's
    physical cores of the machine. The suite waits for a third of its time (real-time
    sessions at 1 kHz, the browser, a study's cluster starting, the CLI's children): on 2
    cores 2 workers used 139 % of the CPU (160 s), 3 workers 128 s, 4 no better (131 s).
    On a single core none, the suite running in-process as without xdist (a worker would
    only add its start-up). ``PYTEST_XDIST_AUTO_NUM_WORKERS`` still decides when set."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None
    n = len(os.sched_getaffinity(0))
    return n + 1 if n > 1 else 0
