"""Shared fixtures: seeded random reachable points."""

from __future__ import annotations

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
