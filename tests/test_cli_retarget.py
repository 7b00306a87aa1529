"""falconlfd retarget, rescale, promp: end to end through files; errors exit 2 with one line."""

import numpy as np
import pytest

pytest.importorskip("movement_primitives")

from falconlfd.cli import main
from falconlfd.storage import load_trajectory, save_trajectory
from falconlfd.trajectory import minimum_jerk_trajectory

A = (0.005, -0.052, 0.108)
B = (0.0, 0.05, 0.14)


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture()
def traj_file(tmp_path):
    p = tmp_path / "task.h5"
    save_trajectory(minimum_jerk_trajectory(A, B, 1.5), p)
    return p


def test_retarget_writes_the_minimum_jerk_reach_between_the_new_points(tmp_path, traj_file, capsys):
    out = tmp_path / "new.h5"
    code, stdout, err = _run(capsys, "retarget", traj_file, "--start", "0.035,-0.052,0.108",
                             "--goal", "0,0.02,0.14", "-o", out)
    assert code == 0, err
    assert "similarity" in stdout
    new = load_trajectory(out)
    truth = minimum_jerk_trajectory((0.035, -0.052, 0.108), (0.0, 0.02, 0.14), 1.5)
    assert np.max(np.abs(new.x - truth.x)) < 2e-5
    # never over an existing file without --force, never over the input
    assert _run(capsys, "retarget", traj_file, "--start", "0.035,-0.052,0.108", "--goal", "0,0.02,0.14",
                "-o", out)[0] == 2
    code, _, err = _run(capsys, "retarget", traj_file, "--start", "0,0,0.11", "--goal", "0,0.02,0.14",
                        "-o", traj_file, "--force")
    assert code == 2 and "input" in err


def test_retarget_outside_the_workspace_says_how_far(tmp_path, traj_file, capsys):
    code, _, err = _run(capsys, "retarget", traj_file, "--start", "0,-0.05,0.108", "--goal", "0,0.05,0.21",
                        "-o", tmp_path / "x.h5")
    assert code == 2
    assert "leaves the workspace by" in err and "mm" in err and "Traceback" not in err
    assert not (tmp_path / "x.h5").exists()


def test_retarget_bad_point_is_a_usage_error(tmp_path, traj_file, capsys):
    code, _, err = _run(capsys, "retarget", traj_file, "--start", "0,0", "--goal", "0,0.05,0.14",
                        "-o", tmp_path / "x.h5")
    assert code == 2 and "X,Y,Z" in err


def test_rescale_half_speed(tmp_path, traj_file, capsys):
    out = tmp_path / "slow.h5"
    code, stdout, err = _run(capsys, "rescale", traj_file, "--speed", "0.5", "-o", out)
    assert code == 0, err
    assert load_trajectory(out).duration == pytest.approx(3.0)
    code, _, err = _run(capsys, "rescale", traj_file, "--speed", "4", "--mode-speed", "0.05", "-o",
                        tmp_path / "fast.h5")
    assert code == 2 and "largest factor allowed" in err


def test_promp_of_several_demonstrations_through_a_new_goal(tmp_path, capsys):
    rng = np.random.default_rng(1)
    files = []
    for k in range(3):
        p = tmp_path / f"d{k}.h5"
        save_trajectory(minimum_jerk_trajectory(np.add(A, rng.normal(0, 0.002, 3)),
                                                np.add(B, rng.normal(0, 0.002, 3)), 1.5), p)
        files.append(p)
    out = tmp_path / "mean.h5"
    code, stdout, err = _run(capsys, "promp", *files, "-o", out, "--via", "1:0.01,0.05,0.14")
    assert code == 0, err
    assert "spread" in stdout
    np.testing.assert_allclose(load_trajectory(out).x[-1], (0.01, 0.05, 0.14), atol=3e-4)
    code, _, err = _run(capsys, "promp", *files, "-o", tmp_path / "m2.h5", "--via", "2:0,0,0.1")
    assert code == 2 and "PHASE" in err
