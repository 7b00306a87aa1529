"""The simulator: conformance, physics against the model, sticking friction, sensors, accuracy."""

from __future__ import annotations

import numpy as np
import pytest

from falconlfd import dynamics as dyn
from falconlfd import kinematics as kin
from falconlfd.errors import InputError
from falconlfd.plant import PlantError, check_plant
from falconlfd.sim import FalconSimulator, PayloadSchedule, SimConfig

P0 = np.array([0.005, -0.052, 0.108])
Z = np.zeros(3)


def test_conformance():
    check_plant(FalconSimulator())
    check_plant(FalconSimulator(SimConfig(latency=3, noise_ticks=0.5), seed=1))


def test_holds_at_rest_under_exact_gravity_torque():
    sim = FalconSimulator(SimConfig.ideal())
    sim.reset(P0)
    tau = dyn.joint_torque(P0, Z, Z)
    for _ in range(1000):
        r = sim.step(tau)
    assert np.abs(r.truth["x"] - P0).max() < 1e-9


def test_initial_acceleration_matches_forward_dynamics():
    cfg = SimConfig.ideal(substeps=1)
    sim = FalconSimulator(cfg)
    sim.reset(P0)
    tau = np.array([50.0, -30.0, 20.0])
    r = sim.step(tau)
    a_model = dyn.cartesian_acceleration(P0, Z, tau, cfg.params)
    np.testing.assert_allclose(r.truth["v"] / cfg.dt, a_model, rtol=1e-9)


def test_payload_adds_weight():
    sim = FalconSimulator(SimConfig.ideal(), payload=PayloadSchedule(initial=400.0))
    sim.reset(P0)
    tau = dyn.joint_torque(P0, Z, Z)  # holds the unloaded effector only
    r = sim.step(tau)
    assert r.truth["v"][1] < 0  # the toy pulls it down
    tau_loaded = dyn.joint_torque(P0, Z, Z, dyn.PAPER_PARAMETERS.with_mass(886.0))
    sim.reset(P0)
    for _ in range(100):
        r = sim.step(tau_loaded)
    assert np.abs(r.truth["x"] - P0).max() < 1e-9


def test_coulomb_friction_sticks_below_and_slips_above():
    tau0 = dyn.joint_torque(P0, Z, Z)
    sim = FalconSimulator(SimConfig(integer_torque=False))
    sim.reset(P0)
    for _ in range(300):
        r = sim.step(tau0 + np.array([100.0, -100.0, 90.0]))  # below c_s = 112 on every joint
    np.testing.assert_allclose(r.truth["v"], 0.0, atol=1e-15)  # sticks (no creep, no chatter)
    assert np.abs(r.truth["x"] - P0).max() < 1e-12
    for _ in range(100):
        r = sim.step(tau0 + np.array([200.0, -200.0, 0.0]))
    assert np.linalg.norm(r.truth["v"]) > 1e-3
    # the smooth model creeps where the sticking one holds
    smooth = FalconSimulator(SimConfig(integer_torque=False, friction="smooth"))
    smooth.reset(P0)
    for _ in range(300):
        r = smooth.step(tau0 + np.array([100.0, -100.0, 90.0]))
    assert np.linalg.norm(r.truth["x"] - P0) > 1e-6


def _open_loop(substeps: int, friction: str, amplitude: float) -> np.ndarray:
    sim = FalconSimulator(SimConfig(substeps=substeps, friction=friction, integer_torque=False))
    sim.reset(P0)
    tau0 = dyn.joint_torque(P0, Z, Z)
    xs = []
    for k in range(1000):
        t = k * 1e-3
        tau = tau0 + amplitude * np.array([np.sin(6 * t), -np.sin(4 * t), np.sin(5 * t)])
        xs.append(sim.step(tau).truth["x"])
    return np.array(xs)


@pytest.mark.parametrize("friction, amplitude", [("stick", 150.0), ("none", 40.0)])
def test_integration_converges_when_the_step_is_halved(friction, amplitude):
    a, b, c = (_open_loop(n, friction, amplitude) for n in (4, 8, 16))
    assert np.abs(a - P0).max() > 1e-2  # it really moved (centimetres)
    d1, d2 = np.abs(a - b).max(), np.abs(b - c).max()
    assert d1 < 2e-5  # 4 -> 8 substeps (the default is 4): under 20 micrometres over 1 s
    assert d2 < 0.7 * d1  # and the difference shrinks with the step (first order)


def test_encoder_quantisation_and_noise():
    sim = FalconSimulator()
    r = sim.reset(P0)
    assert all(isinstance(k, int) for k in r.ticks)
    np.testing.assert_array_equal(r.ticks, kin.angles_to_ticks(kin.inverse_kinematics(P0)))
    assert r.q is None and r.qd is None
    noisy = FalconSimulator(SimConfig(noise_ticks=2.0), seed=3)
    ticks = np.array([noisy.reset(P0).ticks for _ in range(50)])
    assert ticks.std(axis=0).min() > 0.5
    ideal = FalconSimulator(SimConfig.ideal()).reset(P0)
    np.testing.assert_allclose(ideal.q, kin.inverse_kinematics(P0))
    assert ideal.qd == (0.0, 0.0, 0.0)


def test_latency_delays_readings():
    tau = np.array([300.0, -300.0, 300.0])
    fresh = FalconSimulator(SimConfig(friction="none"))
    late = FalconSimulator(SimConfig(friction="none", latency=2))
    fresh.reset(P0)
    late.reset(P0)
    a = [fresh.step(tau).ticks for _ in range(20)]
    b = [late.step(tau) for _ in range(20)]
    assert [r.ticks for r in b[2:]] == a[:-2]
    assert b[5].t == pytest.approx(0.006)


def test_mismatch_is_seeded():
    a = FalconSimulator(SimConfig(mismatch=0.2), seed=4).true_params
    b = FalconSimulator(SimConfig(mismatch=0.2), seed=4).true_params
    c = FalconSimulator(SimConfig(mismatch=0.2), seed=5).true_params
    assert a == b and a != c
    assert 0.8 * 486 <= a.m <= 1.2 * 486 and a.m != 486


def test_integer_torque_is_clamped_like_the_firmware():
    sim = FalconSimulator()
    sim.reset(P0)
    r = sim.step([1e6, -1e6, 12.4])
    np.testing.assert_array_equal(r.truth["tau"], [4096.0, -4096.0, 12.0])


def test_hand_moves_the_grip():
    sim = FalconSimulator()
    sim.reset(P0)
    path = lambda t: P0 + np.array([0.0, 0.01 * t, 0.0])  # noqa: E731
    sim.set_hand(path)
    for _ in range(500):
        r = sim.step(Z)
    np.testing.assert_allclose(r.truth["x"], path(0.5), atol=1e-12)
    np.testing.assert_allclose(r.truth["v"], [0.0, 0.01, 0.0], atol=1e-9)


def test_payload_schedule():
    s = PayloadSchedule.parse("+40g@1.5,-40g@5")
    assert s(1.0) == 0.0 and s(2.0) == pytest.approx(400.0) and s(6.0) == pytest.approx(0.0)
    assert s.describe() == "+40 g at 1.5 s, -40 g at 5 s"
    r = PayloadSchedule.toy(40, 1.0, None, ramp=0.5)
    assert r(1.25) == pytest.approx(200.0) and r(9.0) == pytest.approx(400.0)
    assert PayloadSchedule.parse("none")(3.0) == 0.0
    with pytest.raises(InputError, match="cannot read '40 grams'"):
        PayloadSchedule.parse("40 grams")
    with pytest.raises(InputError, match="times must increase"):
        PayloadSchedule(((2.0, 1.0), (1.0, -1.0)))
    with pytest.raises(InputError, match="would become negative"):
        PayloadSchedule.parse("-10g@1")
    # a first entry without a time: the toy there from the start (the new-user trial's '-40g@4.5
    # with a toy on from the start' had no way to be said)
    s0 = PayloadSchedule.parse("40g,-40g@4.5")
    assert s0(-1e9) == pytest.approx(400.0) and s0(4.4) == pytest.approx(400.0)
    assert s0(5.0) == pytest.approx(0.0)
    assert s0.describe() == "40 g from the start, -40 g at 4.5 s"
    assert PayloadSchedule.parse("40g").initial == pytest.approx(400.0)
    for bad in ("+20g@1,40g", "-40g", "40g,20g"):  # only first, only a toy put on
        with pytest.raises(InputError, match="cannot read"):
            PayloadSchedule.parse(bad)
    with pytest.raises(InputError, match="would become negative"):
        PayloadSchedule.parse("40g,-80g@1")


@pytest.mark.parametrize("kwargs, match", [
    ({"dt": 0.0}, "dt must be in"),
    ({"substeps": 0}, "substeps must be a positive whole number"),
    ({"friction": "sticky"}, "friction must be 'stick', 'smooth' or 'none'"),
    ({"mismatch": 1.5}, "mismatch in"),
])
def test_bad_config(kwargs, match):
    with pytest.raises(InputError, match=match):
        SimConfig(**kwargs)


def test_errors():
    sim = FalconSimulator()
    with pytest.raises(InputError, match="not a reachable point"):
        sim.reset([0.0, 0.0, 0.3])
    sim.reset(P0)
    with pytest.raises(InputError, match="torque must be 3 finite counts"):
        sim.step([0.0, np.nan, 0.0])
    with pytest.raises(InputError, match="torque must be 3 finite counts"):
        sim.step([0.0, 0.0])
    with pytest.raises(PlantError, match="left the Falcon's reach"):
        for _ in range(3000):
            sim.step([-4096.0, 4096.0, -4096.0])
    sim.close()
    with pytest.raises(PlantError, match="closed"):
        sim.step(Z)


def test_kernels_a_real_time_run_needs_later_are_loaded_before_it_starts():
    """numba loads a kernel from its cache at its first call, 15-20 ms: the simulator's physics
    first ran in a replay's first real-time cycle on the emulated Falcon (which homes by a
    scripted hand) and the watchdog stopped 13 of 17 such replays at cycle 2 or 3; the compliant
    law of the impedance mode first runs at a contact. Both are loaded at construction/reset
    now. A fresh interpreter, since this process has long called them."""
    import subprocess
    import sys

    from falconlfd import _kernels as K

    if not K.JIT:
        pytest.skip("numba off: nothing is compiled")
    code = (
        "import numpy as np\n"
        "from falconlfd.sim import FalconSimulator, _physics\n"
        "from falconlfd.control import ImpedanceController\n"
        "from falconlfd.control.impedance import impedance_step\n"
        "sim = FalconSimulator(seed=0)\n"
        "assert _physics.signatures, 'physics not loaded by the constructor'\n"
        "ctl = ImpedanceController()\n"
        "ctl.reset(sim.reset())\n"
        "assert impedance_step.signatures, 'compliant law not loaded by reset'\n"
        "n = len(_physics.signatures), len(impedance_step.signatures)\n"
        "sim.step(np.zeros(3)); ctl.step(sim.reset(), sim.x.copy(), np.zeros(3), np.zeros(3))\n"
        "ctl.alpha = 1.0; ctl.step(sim.step(np.zeros(3)), sim.x.copy(), np.zeros(3), np.zeros(3))\n"
        "assert (len(_physics.signatures), len(impedance_step.signatures)) == n, 'new at run time'\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
