"""``falconlfd fit``, ``show``, ``export`` and ``recover``: results, and errors as exit code 2."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from falconlfd.cli import main
from falconlfd.demonstration import Demonstration
from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration
from falconlfd.storage import (
    DemonstrationRecorder,
    journal_path_for,
    load_demonstration,
    load_trajectory,
    save_demonstration,
)


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory):
    reach = MinimumJerkReach((0.005, -0.052, 0.108), (0.0, 0.05, 0.14), 0.8, t_start=0.3, seed=11)
    demo, _ = scripted_demonstration(reach, idle_before=0.3, idle_after=0.3, seed=12)
    p = tmp_path_factory.mktemp("cli") / "demo.h5"
    save_demonstration(demo, p)
    return p, demo


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_fit_writes_a_trajectory_with_its_source(tmp_path, demo_file, capsys):
    demo_path, demo = demo_file
    out = tmp_path / "traj.h5"
    code, stdout, err = _run(capsys, "fit", demo_path, "-o", out, "--csv", tmp_path / "t.csv")
    assert code == 0, err
    assert "fitted" in stdout and "smooth" in stdout  # smooth by default
    traj = load_trajectory(out)
    np.testing.assert_array_equal(traj.xd[[0, -1]], 0.0)  # rest to rest by default on the CLI
    assert traj.meta["rest_to_rest"]["enabled"]
    np.testing.assert_array_equal(load_demonstration(out).ticks, demo.ticks)
    assert (tmp_path / "t.csv").read_text().startswith("t [s],")


def test_fit_options(tmp_path, demo_file, capsys):
    demo_path, _ = demo_file
    out = tmp_path / "t500.h5"
    code, _, err = _run(capsys, "fit", demo_path, "-o", out, "--smoothing", "p=0.99999", "--rate", 500,
                        "--no-rest-to-rest", "--no-trim")
    assert code == 0, err
    traj = load_trajectory(out)
    assert traj.rate == pytest.approx(500.0)
    assert traj.meta["smoothing"]["requested"] == "p=0.99999"
    assert not traj.meta["trim"]["enabled"] and not traj.meta["rest_to_rest"]["enabled"]
    # default output name beside the demonstration
    code, stdout, _ = _run(capsys, "fit", demo_path)
    assert code == 0 and (demo_path.parent / "demo.traj.h5").exists()


def test_show_summarises_and_plots(tmp_path, demo_file, capsys):
    pytest.importorskip("matplotlib")
    demo_path, _ = demo_file
    out = tmp_path / "traj.h5"
    assert _run(capsys, "fit", demo_path, "-o", out)[0] == 0
    png = tmp_path / "plot.png"
    code, stdout, err = _run(capsys, "show", out, "--plot", png)
    assert code == 0, err
    for word in ("duration", "start", "end", "peak speed", "Smoothing", "smooth", "cut-off"):
        assert word in stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, stdout, _ = _run(capsys, "show", demo_path)
    assert code == 0 and "demonstration" in stdout and "gaps" in stdout


def test_show_plot_puts_every_axis_in_millimetres_and_seconds(tmp_path, demo_file, capsys, monkeypatch):
    """Position, velocity and acceleration in mm, mm/s and mm/s^2 (the acceleration was drawn
    in m/s^2 beside mm), every axis labelled with its unit as the paper's figures are."""
    pytest.importorskip("matplotlib")
    import re

    from matplotlib.figure import Figure

    saved = []
    savefig = Figure.savefig

    def keep(self, *a, **k):
        saved.append(self)
        return savefig(self, *a, **k)

    monkeypatch.setattr(Figure, "savefig", keep)
    demo_path, _ = demo_file
    out = tmp_path / "traj.h5"
    assert _run(capsys, "fit", demo_path, "-o", out)[0] == 0
    code, _, err = _run(capsys, "show", out, "--plot", tmp_path / "p.svg")
    assert code == 0, err
    (fig,) = saved
    traj = load_trajectory(out)
    units = set()
    for ax in fig.axes:
        labels = [ax.get_xlabel(), ax.get_ylabel()] + ([ax.get_zlabel()] if hasattr(ax, "get_zlabel") else [])
        for label in filter(None, labels):
            m = re.fullmatch(r".+ \((mm|mm/s|mm/s\^2|s)\)", label)
            assert m, f"axis label {label!r} has no unit of mm, mm/s, mm/s^2 or s"
            units.add(m.group(1))
    assert units == {"mm", "mm/s", "mm/s^2", "s"}
    grid = fig.axes[:9]  # row by row: position, velocity, acceleration; columns x, y, z
    assert [ax.get_ylabel() for ax in grid[::3]] == ["position (mm)", "velocity (mm/s)",
                                                      "acceleration (mm/s^2)"]
    for r, attr in enumerate(("x", "xd", "xdd")):  # the fit's line, in millimetres
        for c in range(3):
            np.testing.assert_allclose(grid[3 * r + c].lines[-1].get_ydata(), getattr(traj, attr)[:, c] * 1e3)


def test_export_and_recover(tmp_path, demo_file, capsys):
    demo_path, demo = demo_file
    code, _, _ = _run(capsys, "export", demo_path, "-o", tmp_path / "d.csv")
    assert code == 0 and len((tmp_path / "d.csv").read_text().splitlines()) == demo.n_samples + 1
    target = tmp_path / "live.h5"
    rec = DemonstrationRecorder(target, {"device": "cli test"})
    for i in range(200):
        rec.append(float(demo.t[i]), demo.ticks[i], 0)
    rec.flush()
    # a running recorder holds the journal: refused, and nothing is touched
    code, _, err = _run(capsys, "recover", journal_path_for(target))
    assert code == 2 and "still writing to this journal" in err
    assert journal_path_for(target).exists() and not target.exists()
    rec._fh.close()  # the recording process dies: its lock goes with it, the journal stays
    code, stdout, err = _run(capsys, "recover", journal_path_for(target))
    assert code == 0, err
    assert "recovered 200 samples" in stdout
    assert load_demonstration(target).n_samples == 200
    assert not journal_path_for(target).exists()


@pytest.mark.parametrize(("argv", "match"), [
    (["fit", "{tmp}/missing.h5"], "missing.h5: no such file"),
    (["fit", "{demo}", "--smoothing", "fast"], "smoothing 'fast' not understood"),
    (["fit", "{text}"], "not a readable HDF5 file"),
    (["show", "{tmp}/missing.h5"], "no such file"),
    (["show", "{foreign}"], "not a falconlfd file"),
    (["recover", "{text}"], "bad magic"),
    (["fit", "{gappy}", "-o", "{tmp}/x.h5"], "without samples after t = "),
    (["fit", "{demo}", "-o", "{tmp}/nodir/x.h5"], "does not exist"),
])
def test_errors_exit_2_with_one_line(tmp_path, demo_file, capsys, argv, match):
    demo_path, demo = demo_file
    (tmp_path / "text.txt").write_text("not hdf5")
    with h5py.File(tmp_path / "foreign.h5", "w") as f:
        f["data"] = np.arange(3)
    keep = (demo.t < 0.5) | (demo.t > 0.65)
    gappy = tmp_path / "gappy.h5"
    save_demonstration(Demonstration.from_ticks(demo.t[keep], demo.ticks[keep]), gappy)
    subs = {"tmp": tmp_path, "demo": demo_path, "text": tmp_path / "text.txt",
            "foreign": tmp_path / "foreign.h5", "gappy": gappy}
    code, out, err = _run(capsys, *[a.format(**subs) for a in argv])
    assert code == 2
    assert err.startswith("error: ") and match in err
    assert "Traceback" not in err + out
    assert err.count("\n") == 1


@pytest.mark.parametrize(("argv", "match"), [
    (["fit", "{demo}", "-o", "{tmp}/x.h5", "--rate", "-5"], "'--rate': -5 Hz is too small"),
    (["fit", "{demo}", "-o", "{tmp}/x.h5", "--rate", "nan"], "'--rate': nan is not a finite"),
    (["fit", "{demo}", "-o", "{tmp}/x.h5", "--rate", "1e9"], "above the cap of 10000 Hz"),
    (["fit", "{demo}", "-o", "{tmp}/x.h5", "--idle-threshold", "1.0"], "'--idle-threshold': 1 m is above"),
    (["fit", "{demo}", "-o", "{tmp}/x.h5", "--max-gap", "0"], "'--max-gap': 0 s is too small"),
    (["fit", "{demo}", "-o", "{tmp}/x.h5", "--margin", "1e300"], "'--margin'"),
])
def test_out_of_range_options_are_usage_errors(tmp_path, demo_file, capsys, argv, match):
    demo_path, _ = demo_file
    code, out, err = _run(capsys, *[a.format(tmp=tmp_path, demo=demo_path) for a in argv])
    assert code == 2
    assert match in " ".join(err.replace("│", " ").split()), err
    assert "Traceback" not in err + out and not (tmp_path / "x.h5").exists()
