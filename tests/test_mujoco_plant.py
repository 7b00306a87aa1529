"""The closed-chain MuJoCo Falcon: conformance, kinematics of the closed chain, physics."""

from __future__ import annotations

import numpy as np
import pytest

from falconlfd import dynamics as dyn
from falconlfd.errors import InputError
from falconlfd.kinematics import forward_kinematics, ticks_to_angles
from falconlfd.plant import PlantError, check_plant

pytest.importorskip("mujoco")

from falconlfd.mujoco_plant import MujocoConfig, MujocoFalcon, model_xml

P0 = np.array([0.005, -0.03, 0.12])


def _violation(plant) -> float:
    import mujoco

    mujoco.mj_forward(plant.model, plant.data)
    return float(np.abs(plant.data.efc_pos[: plant.data.ne]).max())


def test_conformance():
    check_plant(MujocoFalcon())
    check_plant(MujocoFalcon(MujocoConfig(noise_ticks=0.5), seed=1))


def test_is_a_closed_chain_with_its_own_masses():
    xml = model_xml()
    assert xml.count("<connect") == 3 and xml.count("<weld") == 3  # parallelograms and effector closed
    assert "armature" in xml and "frictionloss" in xml and "damping" in xml
    p = MujocoFalcon()
    assert p.model.neq == 6 and p.model.nu == 3
    # not Table 1's lumped mass (486 units)
    assert abs(p.lumped_mass - dyn.PAPER_PARAMETERS.m) > 50


def test_reset_pose_satisfies_the_constraints_and_the_kinematics():
    p = MujocoFalcon()
    r = p.reset(P0)
    assert _violation(p) < 1e-12
    np.testing.assert_allclose(r.truth["x"], P0, atol=1e-12)
    x_fk = forward_kinematics(ticks_to_angles(np.array(r.ticks)))
    assert np.linalg.norm(x_fk - P0) < 1e-4  # within the encoders' resolution


def test_moving_chain_stays_closed_and_matches_the_kinematics():
    """Under a torque that moves the grip, the effector stays where the legs' kinematics put it."""
    p = MujocoFalcon(MujocoConfig(integer_torque=False))
    p.reset(P0)
    hold = dyn.joint_torque(P0, np.zeros(3), np.zeros(3))
    for k in range(150):
        r = p.step(hold + 300.0 * np.sin(np.array([1.0, 2.0, 3.0]) * k * 0.02))
    assert _violation(p) < 1e-5
    x_fk = forward_kinematics(np.asarray(r.truth["q"]))
    assert np.linalg.norm(x_fk - r.truth["x"]) < 1e-5
    assert np.linalg.norm(r.truth["x"] - P0) > 1e-3  # it moved


def test_falls_under_gravity_without_torque():
    p = MujocoFalcon()
    p.reset(P0)
    with pytest.raises(PlantError, match="left the reach"):
        for _ in range(2000):
            r = p.step(np.zeros(3))
    assert r.truth["x"][1] < P0[1]  # it fell down (-y), not sideways


def test_payload_adds_weight():
    from falconlfd.sim import PayloadSchedule

    ys = []
    for grams in (0.0, 80.0):
        p = MujocoFalcon(payload=PayloadSchedule.toy(grams, added=0.0, removed=None))
        p.reset(P0)
        hold = dyn.joint_torque(P0, np.zeros(3), np.zeros(3))
        for _ in range(100):
            r = p.step(hold)
        ys.append(r.truth["x"][1])
    assert ys[1] < ys[0] - 1e-4


def test_bad_input():
    with pytest.raises(InputError, match="substeps"):
        MujocoConfig(substeps=0)
    with pytest.raises(InputError, match="reachable"):
        MujocoFalcon().reset(np.array([0.0, 0.0, 0.3]))
    p = MujocoFalcon()
    p.reset()
    with pytest.raises(InputError, match="3 finite counts"):
        p.step(np.array([np.nan, 0.0, 0.0]))
