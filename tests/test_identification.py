"""Identification: the safe excitation, the fit with varphi identified, refusal, profiles, CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from falconlfd.cli import main
from falconlfd.control import make_controller
from falconlfd.dynamics import PAPER_PARAMETERS, DynamicParameters
from falconlfd.errors import InputError
from falconlfd.identification import (
    ExcitationSpec,
    IdentificationError,
    excitation_trajectory,
    fit_parameters,
    identify,
)
from falconlfd.kinematics import in_workspace
from falconlfd.profile import (
    ProfileFileError,
    find_profile,
    load_profile,
    profile_from_result,
    profile_path_for,
    save_profile,
)
from falconlfd.sim import FalconSimulator, SimConfig

# `make test` (pytest-xdist, --dist loadgroup) runs the whole module in one worker:
# the mismatched plant is identified once for the module
pytestmark = pytest.mark.xdist_group("identification")


@pytest.fixture(scope="module")
def mismatched():
    """A simulator 20 % off Table 1 (seeded draw), identified once, from 8 s of excitation (570
    held-out rows; every parameter as close to the truth as from 12 s, each within its bound)."""
    sim = FalconSimulator(SimConfig(mismatch=0.2), seed=3)
    return sim, identify(sim, duration=8.0, seed=0)


def test_excitation_is_bounded_and_rest_to_rest():
    spec = ExcitationSpec(duration=12.0, max_speed=0.15)
    exc = excitation_trajectory(12.0, seed=4, max_speed=0.15)
    x, xd, xdd = exc.sample(np.arange(0.0, 12.0, 0.002))
    assert np.linalg.norm(xd, axis=1).max() <= spec.max_speed
    assert np.all(in_workspace(x, margin=0.005))
    assert np.all(np.abs(x - exc.center) <= np.asarray(spec.amplitude) + 1e-12)
    for t in (0.0, 12.0):
        xe, ve, ae = exc.reference(t)
        np.testing.assert_allclose(xe, exc.center, atol=1e-12)
        assert np.abs(ve).max() < 1e-12 and np.abs(ae).max() < 1e-9
    with pytest.raises(InputError, match="duration"):
        ExcitationSpec(duration=600.0)
    with pytest.raises(InputError, match="amplitude"):
        ExcitationSpec(amplitude=(0.2, 0.01, 0.01))


def test_identifies_a_mismatched_plant_with_varphi(mismatched):
    sim, res = mismatched
    true, p = sim.true_params, res.params
    assert isinstance(p, DynamicParameters)
    assert abs(p.c_m - true.c_m) < 0.05 * abs(true.c_m)
    assert abs(p.varphi - true.varphi) < math.radians(1.5)
    assert abs(p.m - true.m) < 0.04 * true.m
    assert abs(p.c_s - true.c_s) < 0.03 * true.c_s
    assert abs(p.c_d - true.c_d) < 0.1 * true.c_d
    assert abs(p.c_I - true.c_I) < 0.1 * true.c_I
    # intervals are reported and the fit beats Table 1 on the held-out data
    assert set(res.ci95) == {"c_m", "varphi", "c_I", "c_s", "c_d", "m"}
    assert all(v > 0 for v in res.ci95.values())
    assert res.heldout_rms < 0.5 * res.table1_heldout_rms
    assert res.rows["heldout"] > 500
    ex = res.excitation
    assert ex["max_torque_counts"] <= ExcitationSpec().torque_limit
    assert ex["max_reference_speed_m_s"] <= ExcitationSpec().max_speed


def test_make_controller_takes_the_identified_params(mismatched):
    _, res = mismatched
    for name in ("adaptive", "computed_torque", "pd"):
        ctrl = make_controller(name, params=res.params)
        assert ctrl.params is res.params


def test_refuses_data_that_do_not_excite():
    sim = FalconSimulator(seed=0)
    sim.reset()
    ctrl = make_controller("gravity")
    r = sim.reset()
    ctrl.reset(r)
    t, ticks, tau = [], [], []
    for _ in range(4000):  # the grip rests: nothing moves, nothing to identify
        u = ctrl.step(r, None, None, None)
        t.append(r.t)
        ticks.append(r.ticks)
        tau.append(np.rint(u))
        r = sim.step(u)
    with pytest.raises(IdentificationError, match="not exciting enough"):
        fit_parameters(np.array(t), np.array(ticks), np.array(tau))


def test_refuses_a_slow_small_excitation():
    sim = FalconSimulator(seed=0)
    with pytest.raises(IdentificationError, match="not exciting enough"):
        identify(sim, duration=6.0, spec=ExcitationSpec(duration=6.0, amplitude=(0.001, 0.001, 0.001),
                                                       max_speed=0.005))


def test_profile_round_trip_and_validation(mismatched, tmp_path):
    _, res = mismatched
    prof = profile_from_result(res, serial="FAL123", device="test")
    path = save_profile(prof, tmp_path / "f.profile.json")
    back = load_profile(path)
    assert back.params == res.params and back.serial == "FAL123"
    assert back.fit["heldout_rms_counts"] == pytest.approx(res.heldout_rms)
    doc = json.loads(path.read_text())
    bad = [({**doc, "format": "x"}, "field format"), ({**doc, "version": 9}, "field version"),
           ({**doc, "parameters": {**doc["parameters"], "c_I": -1.0}}, r"parameters\.c_I must be positive"),
           ({**doc, "parameters": {k: v for k, v in doc["parameters"].items() if k != "m"}},
            r"parameters\.m is missing"),
           ({**doc, "parameters": {**doc["parameters"], "varphi": "thirty"}}, "finite number")]
    for content, message in bad:
        p = tmp_path / "bad.json"
        p.write_text(json.dumps(content))
        with pytest.raises(ProfileFileError, match=message) as info:
            load_profile(p)
        assert "bad.json" in str(info.value)
    (tmp_path / "nojson.json").write_text("{")
    with pytest.raises(ProfileFileError, match="not JSON"):
        load_profile(tmp_path / "nojson.json")
    with pytest.raises(ProfileFileError, match="no such"):
        load_profile(tmp_path / "missing.json")
    # installed profiles are found by key (USB serial or device kind)
    assert find_profile("FAL123") is None
    target = profile_path_for("FAL123")
    target.parent.mkdir(parents=True, exist_ok=True)
    save_profile(prof, target)
    assert find_profile("FAL123").params == res.params


def test_cli_identify_then_replay_with_the_profile(tmp_path, capsys):
    out = tmp_path / "falcon.profile.json"
    # 6 s of excitation (the MuJoCo test's): what is tested is the CLI's path from identify to replay
    assert main(["identify", "--device", "sim", "--mismatch", "0.2", "--duration", "6", "-o", str(out),
                 "--install"]) == 0
    text = capsys.readouterr().out
    assert "varphi" in text and "held-out torque residual" in text and "Table 1" in text
    prof = load_profile(out)
    assert prof.params != PAPER_PARAMETERS
    assert find_profile("sim") is not None  # installed under the device kind
    # an existing profile is not overwritten without --force
    assert main(["identify", "--device", "sim", "--duration", "6", "-o", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    # replay loads the installed profile
    from falconlfd.storage import save_trajectory
    from falconlfd.trajectory import minimum_jerk_trajectory

    traj = minimum_jerk_trajectory((0.0, -0.02, 0.11), (0.01, 0.02, 0.12), 1.0)
    traj_path = save_trajectory(traj, tmp_path / "t.h5")
    assert main(["replay", str(traj_path), "--device", "sim", "-o", str(tmp_path / "r.h5"),
                 "--approach", "0.3"]) == 0
    assert "model: profile of" in capsys.readouterr().err


def test_identifies_the_mujoco_plant_better_than_table1():
    pytest.importorskip("mujoco")
    from falconlfd.mujoco_plant import MujocoFalcon

    res = identify(MujocoFalcon(), duration=6.0, seed=1)
    assert res.heldout_rms < 0.6 * res.table1_heldout_rms
    # the MuJoCo input link's centre of mass is not at Table 1's 30 degrees: varphi is found
    assert abs(math.degrees(res.params.varphi) - 30.0) > 5.0


def test_play_session_loads_the_installed_profile(mismatched, tmp_path):
    from falconlfd.play import Item, PlaySession
    from falconlfd.play.inputs import ScriptInput
    from falconlfd.trajectory import minimum_jerk_trajectory

    _, res = mismatched
    target = profile_path_for("sim")
    target.parent.mkdir(parents=True, exist_ok=True)
    save_profile(profile_from_result(res, device="sim test"), target)
    try:
        traj = minimum_jerk_trajectory((0.0, -0.01, 0.11), (0.0, 0.01, 0.11), 0.5, rate=1000.0)
        ev = tmp_path / "ev.csv"
        ev.write_text("time_s,switch,event\n")
        s = PlaySession(items=[Item.whole("reach", traj, 0.0)], device="sim", realtime=False, mode="timed",
                        inputs=[ScriptInput(ev)], until_time=0.2)
        s.start()
        s.wait(30)
        assert s.profile is not None and s.profile.params == res.params
        assert s._controller.params == res.params
        assert s.settings()["model"] == "profile of sim test"
    finally:
        target.unlink()


def test_cli_identify_install_refuses_before_the_device_opens(tmp_path, capsys, monkeypatch):
    """An existing installed profile is refused before the device opens (a USB Falcon would
    have loaded its firmware and asked to move first), and -o is not written."""
    import falconlfd.cli._device as dev

    monkeypatch.setenv("FALCONLFD_PROFILE_DIR", str(tmp_path / "profiles"))  # others read the session's
    opened = []
    real_open = dev._open_device
    monkeypatch.setattr(dev, "_open_device", lambda *a, **k: opened.append(a) or real_open(*a, **k))
    target = profile_path_for("emulated")
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text("{}")
    out = tmp_path / "new.profile.json"
    assert main(["identify", "--device", "emulated", "--duration", "5", "-o", str(out), "--install"]) == 2
    err = capsys.readouterr().err
    assert "--install: " in err and "already exists" in err and "--force" in err and "choose" not in err
    assert opened == [] and not out.exists() and target.read_text() == "{}"
    # -o naming the installed profile itself is refused as two outputs in one file
    assert main(["identify", "--device", "emulated", "--duration", "5", "-o", str(target), "--install",
                 "--force"]) == 2
    assert "name the same file" in capsys.readouterr().err and opened == []


def test_a_profile_directory_that_is_a_file_is_named(tmp_path, capsys, monkeypatch):
    (tmp_path / "f").write_text("x")
    monkeypatch.setenv("FALCONLFD_PROFILE_DIR", str(tmp_path / "f"))
    assert main(["identify", "--device", "sim", "--duration", "5", "-o", str(tmp_path / "p.json"),
                 "--install"]) == 2
    err = capsys.readouterr().err
    assert "FALCONLFD_PROFILE_DIR=" in err and "is a file" in err and "Errno" not in err, err
