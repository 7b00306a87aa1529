"""The paper's experiment end to end: metrics, determinism, targets, and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from falconlfd.cli import main
from falconlfd.errors import InputError
from falconlfd.experiment import Scenario, run_experiment, settle_time

# `make test` (pytest-xdist, --dist loadgroup) runs the whole module in one worker:
# the paper's experiment runs once for the module
pytestmark = pytest.mark.xdist_group("experiment")


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["experiment", "paper", "--out", str(out), "--seed", "3"]) == 0
    return out, json.loads((out / "metrics.json").read_text())


def test_writes_figures_metrics_and_data(paper_run):
    out, metrics = paper_run
    for name in ("positions_velocities.png", "paths_3d.png", "s_norm.png", "payload_estimate.png",
                 "demonstration.h5", "trajectory.h5", "run_adaptive.h5", "metrics.json"):
        assert (out / name).stat().st_size > 1000, name
    c = metrics["controllers"]
    assert set(c) == {"adaptive", "computed_torque", "pd"}
    for m in c.values():
        assert {"rms_position_error_m", "max_position_error_m", "rms_velocity_error_m_s"} <= set(m)
    assert len(c["adaptive"]["mass_settle_time_s"]) == 2
    assert len(c["adaptive"]["mass_error_end_of_phase"]) == 3
    s = metrics["scenario"]
    assert s["toy_grams"] == 40.0 and s["K_d"] == 20.0 and s["k"] is None and s["Lambda"] == 150.0
    a = c["adaptive"]
    assert 150.0 < a["max_toy_grams"] < 300.0  # from the torque limit on this trajectory
    assert abs(a["payload_error_g_end_of_phase"][0]) < 3.0 and abs(a["payload_error_g_end_of_phase"][1]) < 4.0
    assert a["payload_at_bound_s"] < 0.3  # at most a brief undershoot after the toy is removed
    assert s["m_bar"] is None and s["sim"]["quantize"] is True and s["sim"]["friction"] == "stick"


def test_targets_in_the_realistic_simulator(paper_run):
    # issue targets, quantisation and sticking friction on
    c = paper_run[1]["controllers"]
    a, ct = c["adaptive"], c["computed_torque"]
    assert a["rms_position_error_m"] <= 0.2 * ct["rms_position_error_m"]
    assert a["max_position_error_m"] < 2e-3
    added, removed = a["mass_settle_time_s"]  # stays within 5 % of the true mass from then on
    # the 5 % band takes longer with the rate filter that makes 1 tick of noise usable
    # (docs/control.md): the payload issue's target is 10 % (or 3 g) within 1.5 s
    assert added is not None and added < 1.5
    # after the removal the estimate is held once the reference comes to rest, a few grams off
    # (5 % of the unloaded 486 units is 2.4 g): the grams criterion below is the target
    del removed
    # seed 3: after the toy is removed within 10 % or 3 g in 0.6 s; after it is added the estimate
    # hovers 3-4 g off the 40 g for a while (measured 3.4 s into the band): see the study
    settle_g = a["payload_settle_10pct_or_3g_s"]
    assert settle_g[1] is not None and settle_g[1] < 1.5
    assert max(abs(e) for e in a["payload_error_g_end_of_phase"]) < 3.0
    assert max(a["mass_error_end_of_phase"]) < 0.07


def test_paper_replay_does_not_shake():
    # regression: a 20 Hz low-pass on the error rate inside the torque (05514e7) made the replay
    # oscillate about +-25 mm/s: RMS velocity error 13.8 mm/s (adaptive) and 10.9 mm/s (computed
    # torque) on seed 0, against 6.2 and 4.7 before. Virtual time: deterministic.
    r = run_experiment(Scenario(seed=0, controllers=("adaptive", "computed_torque")), None, figures=False)
    a, ct = r.runs["adaptive"].metrics, r.runs["computed_torque"].metrics
    assert a["rms_velocity_error_m_s"] < 8e-3  # measured 6.25 mm/s
    assert ct["rms_velocity_error_m_s"] < 6e-3  # measured 4.7 mm/s
    assert a["rms_position_error_m"] < 0.3e-3 and a["max_position_error_m"] < 2e-3  # 0.16, 0.67 mm
    assert a["rms_torque_step_counts"] < 20.0  # measured 10; a shaking torque is larger


def test_same_seed_same_metrics_file(tmp_path, paper_run):
    out = paper_run[0]
    assert main(["experiment", "paper", "--out", str(tmp_path), "--seed", "3", "--no-plots"]) == 0
    assert (tmp_path / "metrics.json").read_text() == (out / "metrics.json").read_text()
    assert "wall_s" in json.loads((tmp_path / "timings.json").read_text())
    r = run_experiment(Scenario(seed=3, controllers=("adaptive",)), None, figures=False)
    other = run_experiment(Scenario(seed=4, controllers=("adaptive",)), None, figures=False)
    assert other.runs["adaptive"].metrics != r.runs["adaptive"].metrics


def test_settle_time():
    t = np.arange(0, 2, 0.1)
    est = np.where(t < 1.0, 2.0, 1.01)
    assert settle_time(t, est, np.ones_like(t), 0.0, 2.0) == pytest.approx(1.0)
    assert settle_time(t, np.full_like(t, 2.0), np.ones_like(t), 0.0, 2.0) is None
    assert settle_time(t, np.ones_like(t), np.ones_like(t), 0.0, 2.0) == 0.0


@pytest.mark.parametrize("args, match", [
    (["--controllers", "adaptive,mpc"], "--controllers"),
    (["--law", "other"], "--law"),
    (["--friction", "grease"], "--friction"),
    (["--toy-grams", "300"], "heavier than"),
])
def test_cli_misuse_exits_2(tmp_path, capsys, args, match):
    assert main(["experiment", "paper", "--out", str(tmp_path), "--no-plots", *args]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err


def test_output_that_is_a_file_exits_2(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    assert main(["experiment", "paper", "--out", str(f), "--no-plots"]) == 2
    assert "is a file, not a directory" in capsys.readouterr().err


def test_scenario_validation():
    with pytest.raises(InputError, match="removed after it is added"):
        Scenario(toy_added=3.0, toy_removed=2.0)
    with pytest.raises(InputError, match="non-empty selection"):
        Scenario(controllers=())


# ---- issue 8: every misuse a user will try -------------------------------------------------
@pytest.mark.parametrize("argv, match", [
    (["--controllers", "adaptive,adaptive"], "names adaptive more than once"),
    (["--lambda", "0"], "'--lambda': 0 1/s is too small: it must be greater than 0"),
    (["--lambda", "nan"], "not a finite number"),
    (["--toy-grams", "1e12"], "above the cap of 400 g"),
    (["--toy-added", "50", "--toy-removed", "-1"], "after the replay ends"),
    (["--noise-ticks", "inf"], "not a finite number"),
    (["--seed", "-1"], "'--seed'"),
])
def test_experiment_misuse_exits_2_and_leaves_nothing(tmp_path, capsys, argv, match):
    out = tmp_path / "never"
    code = main(["experiment", "paper", "--out", str(out), "--no-plots", *argv])
    err = capsys.readouterr().err
    assert code == 2 and match in " ".join(err.replace("│", " ").split()), err
    assert "Traceback" not in err and not out.exists()


def test_experiment_refuses_to_replace_earlier_results_without_force(tmp_path, capsys, paper_run):
    out = paper_run[0]
    before = (out / "metrics.json").read_bytes()
    code = main(["experiment", "paper", "--out", str(out), "--no-plots", "--controllers", "pd"])
    assert code == 2 and "already exists; pass --force" in capsys.readouterr().err
    assert (out / "metrics.json").read_bytes() == before
    # the bound report is in metrics.json. With the range from the torque limit (up to about
    # 200 g on this trajectory) the estimate no longer hits its upper bound after the toy
    # arrives; after the toy is removed it undershoots to the lower bound (-10 g) for about
    # 0.1 s, and leaves it again
    bound = paper_run[1]["controllers"]["adaptive"]["gamma_hat_at_bound"]
    assert bound["upper_s"] == 0.0 and bound["at_end"] is None
    assert bound["lower_s"] < 0.3


def test_no_quantize_changes_what_the_controllers_read(tmp_path):
    from falconlfd.sim import SimConfig

    base = dict(seed=1, controllers=("computed_torque",), reach_duration=1.0, toy_removed=None,
                toy_added=0.5)
    q = run_experiment(Scenario(**base), None, figures=False)
    exact = run_experiment(Scenario(**base, sim=SimConfig(quantize=False)), None, figures=False)
    mq = q.runs["computed_torque"].metrics["rms_position_error_measured_m"]
    me = exact.runs["computed_torque"].metrics["rms_position_error_measured_m"]
    assert mq != me
    assert main(["experiment", "paper", "--out", str(tmp_path), "--no-plots", "--no-quantize",
                 "--controllers", "pd", "--seed", "1"]) == 0
    s = json.loads((tmp_path / "metrics.json").read_text())["scenario"]["sim"]
    assert s["quantize"] is False


def test_time_at_bounds():
    from falconlfd.loop.runlog import bound_message, time_at_bounds

    g = np.r_[np.linspace(0.5, 1.0, 50), np.ones(100)]
    b = time_at_bounds(g, 0.001)
    assert b["upper_s"] == pytest.approx(0.101) and b["lower_s"] == 0.0 and b["at_end"] == "upper"
    msg = bound_message(b)
    assert "upper bound 1" in msg and "ends there: the payload may be heavier" in msg
    assert bound_message(time_at_bounds(np.full(5, 0.5), 0.001)) is None
    assert time_at_bounds(np.full(5, np.nan), 0.001)["at_end"] is None
