"""Issue 8's guarantees for the commands added beside fit, replay and record: identify,
study robustness, tasks, play, app, retarget, rescale, promp (and experiment's stale outputs).
Every test goes through the CLI (``falconlfd.cli.main(argv)`` returns the exit code)."""

from __future__ import annotations

import hashlib
import os
import pathlib
import signal
import subprocess
import sys

import pytest

from falconlfd.cli import main
from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration
from falconlfd.fitting import fit_trajectory
from falconlfd.storage import save_demonstration, save_trajectory


def flat(text: str) -> str:
    return " ".join(text.replace("│", " ").replace("╭", " ").replace("╰", " ").replace("─", "").split())


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, flat(err)


def digest(path) -> str:
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Two trajectories of one task (with their demonstrations) and a library holding one."""
    d = tmp_path_factory.mktemp("more")
    for i in range(2):
        reach = MinimumJerkReach((0.005, -0.03, 0.11), (0.0, 0.02, 0.13 + 0.004 * i), 0.5, t_start=0.2,
                                 seed=5 + i)
        demo, _ = scripted_demonstration(reach, idle_before=0.2, idle_after=0.2, seed=6 + i)
        save_demonstration(demo, d / f"demo{i}.h5")
        save_trajectory(fit_trajectory(demo, rest_to_rest=True), d / f"traj{i}.h5", source=demo)
    assert main(["tasks", str(d / "lib"), "add", "reach", str(d / "traj0.h5")]) == 0
    (d / "ev.csv").write_text("time_s,switch,event\n0.2,1,press\n0.3,1,release\n")
    return d


# ---- retarget, rescale, promp ---------------------------------------------------------------
def _prim(cmd, src, out, *extra):
    if cmd == "retarget":
        return ["retarget", src, "--start", "0,0,0.11", "--goal", "0,0.02,0.13", "-o", out, *extra]
    if cmd == "rescale":
        return ["rescale", src, "--speed", "0.5", "-o", out, *extra]
    return ["promp", src, pathlib.Path(src).parent / "traj1.h5", "-o", out, *extra]


@pytest.mark.parametrize("cmd", ["retarget", "rescale", "promp"])
def test_primitives_never_write_over_an_input_or_an_existing_file(files, tmp_path, capsys, cmd):
    src = tmp_path / "traj0.h5"
    src.write_bytes((files / "traj0.h5").read_bytes())
    (tmp_path / "traj1.h5").write_bytes((files / "traj1.h5").read_bytes())
    (tmp_path / "link.h5").symlink_to(src)
    before = digest(src)
    for spelling in (src, f"{tmp_path}/./traj0.h5", tmp_path / "link.h5"):
        code, _, err = run(capsys, *_prim(cmd, src, spelling, "--force"))
        assert code == 2 and "would destroy the input" in err, err
    assert digest(src) == before
    out = tmp_path / "out.h5"
    assert run(capsys, *_prim(cmd, src, out))[0] == 0
    old = digest(out)
    code, _, err = run(capsys, *_prim(cmd, src, out))
    assert code == 2 and "pass --force" in err and digest(out) == old
    assert run(capsys, *_prim(cmd, src, out, "--force"))[0] == 0
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize("point", ["1e300,0,0", "0,nan,0.1", "0,0,-2", "inf,0,0.1"])
def test_points_far_out_are_refused_as_typed(files, tmp_path, capsys, point):
    code, _, err = run(capsys, "retarget", files / "traj0.h5", "--start", point, "--goal", "0,0.02,0.13",
                       "-o", tmp_path / "x.h5")
    assert code == 2 and "--start" in err and "RuntimeWarning" not in err
    code, _, err = run(capsys, "promp", files / "traj0.h5", files / "traj1.h5", "--via", f"0.5:{point}",
                       "-o", tmp_path / "x.h5")
    assert code == 2 and "--via" in err
    assert not (tmp_path / "x.h5").exists()


def test_promp_refuses_one_file_given_twice(files, tmp_path, capsys):
    code, _, err = run(capsys, "promp", files / "traj0.h5", f"{files}/./traj0.h5", "-o", tmp_path / "p.h5")
    assert code == 2 and "given twice" in err and not (tmp_path / "p.h5").exists()


# ---- tasks ------------------------------------------------------------------------------------
def test_tasks_export_checks_its_output_first(files, tmp_path, capsys):
    code, _, err = run(capsys, "tasks", files / "lib", "export", tmp_path / "nodir" / "s.zip")
    assert code == 2 and "does not exist" in err
    code, _, err = run(capsys, "tasks", files / "lib", "export", tmp_path)
    assert code == 2 and "is a directory" in err
    out = tmp_path / "s.tasks.zip"
    assert run(capsys, "tasks", files / "lib", "export", out)[0] == 0
    old = digest(out)
    code, _, err = run(capsys, "tasks", files / "lib", "export", out)
    assert code == 2 and "pass --force" in err and digest(out) == old
    assert run(capsys, "tasks", files / "lib", "export", out, "--force")[0] == 0
    if os.path.isdir("/proc"):  # an unwritable place: one line naming it, no temporary file name
        code, _, err = run(capsys, "tasks", files / "lib", "export", "/proc/s.zip")
        assert code == 2 and "not writable" in err and ".tmp" not in err


def test_tasks_library_in_an_unwritable_place(files, tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    code, _, err = run(capsys, "tasks", tmp_path / "f", "add", "a", files / "traj0.h5")
    assert code == 2 and "LIB" in err and "not a directory" in err
    code, _, err = run(capsys, "tasks", tmp_path / "f" / "lib", "add", "a", files / "traj0.h5")
    assert code == 2 and "Errno" not in err
    code, _, err = run(capsys, "tasks", files / "lib", "add", "b", files / "traj1.h5", "--toy-grams", "nan")
    assert code == 2 and "--toy-grams" in err


# ---- identify ---------------------------------------------------------------------------------
def test_identify_never_writes_over_its_firmware_and_checks_before_the_device(tmp_path, capsys, monkeypatch):
    from falconlfd.cli import _device

    def never(*a, **k):
        raise AssertionError("the device was opened")

    monkeypatch.setattr(_device, "_open_device", never)
    fw = tmp_path / "fw.bin"
    fw.write_bytes(b"\0" * 4096)
    code, _, err = run(capsys, "identify", "--device", "emulated", "--firmware", fw, "-o",
                       f"{tmp_path}/./fw.bin", "--force")
    assert code == 2 and "--firmware" in err and "destroy" in err and fw.read_bytes() == b"\0" * 4096
    (tmp_path / "p.json").write_text("{}")
    code, _, err = run(capsys, "identify", "--device", "emulated", "-o", tmp_path / "p.json")
    assert code == 2 and "pass --force" in err
    code, _, err = run(capsys, "identify", "--device", "emulated", "-o", tmp_path / "no" / "p.json")
    assert code == 2 and "does not exist" in err
    for opt, val in (("--duration", "1e9"), ("--duration", "nan"), ("--mismatch", "-1"), ("--seed", "-1")):
        code, _, err = run(capsys, "identify", "--device", "sim", "-o", tmp_path / "q.json", opt, val)
        assert code == 2 and opt in err
    assert not (tmp_path / "q.json").exists()
    for name in ("x.h5", "falcon.profile", "p.json.bak"):  # a profile is JSON: the name says so
        code, _, err = run(capsys, "identify", "--device", "sim", "-o", tmp_path / name)
        assert code == 2 and f"-o {tmp_path / name}" in err and "ending in .json" in err
        assert not (tmp_path / name).exists()


def test_identify_help_states_its_caps(capsys):
    code, out, _ = run(capsys, "identify", "--help")
    assert code == 0 and "[5 to 60 s]" in flat(out) and "[0 to 0.5]" in flat(out)


# as at a terminal (tests/test_cli_signals.py): Python's Ctrl-C handler, whatever the suite inherited
_CLI = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "from falconlfd.cli import main; sys.exit(main(sys.argv[1:]))")


def _signal_after(argv, marker: bytes, sig, timeout=300):
    """Start the CLI, wait for ``marker`` on stderr, send ``sig``; (exit code, stderr)."""
    p = subprocess.Popen([sys.executable, "-c", _CLI, *map(str, argv)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    err = b""
    while marker not in err:
        b = p.stderr.read1(4096)
        if not b:
            break
        err += b
    assert marker in err, err.decode(errors="replace")
    p.send_signal(sig)
    rest = p.communicate(timeout=timeout)[1]
    return p.returncode, (err + rest).decode(errors="replace")


def test_identify_sigterm_exits_143_and_writes_nothing(tmp_path):
    code, err = _signal_after(["identify", "--device", "sim", "--duration", "60", "-o", tmp_path / "p.json"],
                              b"identifying", signal.SIGTERM)
    assert code == 143 and "SIGTERM" in err and "Ctrl-C" not in err and "Traceback" not in err
    assert not (tmp_path / "p.json").exists()


# ---- study robustness ----------------------------------------------------------------------------
@pytest.mark.parametrize(("args", "match"), [
    (["--toys", "nan"], "--toys"), (["--toys", "1e9"], "--toys"), (["--toys", "0,0"], "more than once"),
    (["--mismatch", "-1"], "--mismatch"), (["--noise", "inf"], "--noise"), (["--noise", "x"], "--noise"),
    (["--plants", "sim,sim"], "more than once"), (["--plants", "moon"], "--plants"),
    (["--workers", "1000"], "--workers"), (["--seeds", "100", "--toys", ",".join(map(str, range(100)))],
                                           "above the cap of 20000"),
])
def test_study_refuses_values_before_any_work(tmp_path, capsys, args, match):
    code, _, err = run(capsys, "study", "robustness", "-o", tmp_path / "s", *args)
    assert code == 2 and match in err and "study toys" not in err
    assert not (tmp_path / "s").exists()


def test_study_output_places(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    code, _, err = run(capsys, "study", "robustness", "-o", tmp_path / "f")
    assert code == 2 and "not a directory" in err
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "grid.json").write_text("{broken")
    code, _, err = run(capsys, "study", "robustness", "-o", tmp_path / "s")
    assert code == 2 and "grid.json" in err


def test_study_without_plots_removes_the_earlier_figures(tmp_path, capsys):
    s = tmp_path / "s"
    s.mkdir()
    (s / "robustness_noise.png").write_bytes(b"an earlier run's figure")
    argv = ["study", "robustness", "-o", s, "--toys", "0", "--mismatch", "1", "--noise", "0", "--seeds", "1",
            "--plants", "sim", "--identification", "without", "--workers", "1", "--no-plots"]
    assert run(capsys, *argv)[0] == 0
    assert (s / "table.md").exists() and not (s / "robustness_noise.png").exists()


# ---- experiment: stale outputs -------------------------------------------------------------------
def test_experiment_leaves_no_stale_outputs(tmp_path, capsys):
    out = tmp_path / "e"
    base = ["experiment", "paper", "-o", out, "--controllers", "pd"]
    assert run(capsys, *base)[0] == 0
    figures = sorted(p.name for p in out.glob("*.png"))
    assert figures
    out2 = tmp_path / "e2"
    out2.mkdir()
    for f in figures:  # figures only: --no-plots would not replace them
        (out2 / f).write_bytes((out / f).read_bytes())
    code, _, err = run(capsys, "experiment", "paper", "-o", out2, "--controllers", "pd", "--no-plots")
    assert code == 2 and "earlier run" in err and "--force" in err
    # one forced run finds both kinds of stale output: the figures (--no-plots) and the run log of a
    # controller this run does not replay
    (out / "run_adaptive.h5").write_bytes(b"an earlier run with --controllers adaptive")
    assert run(capsys, *base, "--force", "--no-plots")[0] == 0
    assert not list(out.glob("*.png")) and (out / "metrics.json").exists()
    assert not (out / "run_adaptive.h5").exists()


# ---- play -----------------------------------------------------------------------------------------
def test_play_never_writes_over_its_script(files, tmp_path, capsys):
    log = tmp_path / "log"
    log.mkdir()
    script = log / "session.h5"
    script.write_text((files / "ev.csv").read_text())
    before = digest(script)
    code, _, err = run(capsys, "play", files / "lib", "--no-realtime", "--input", f"script:{script}",
                       "--mode", "timed", "--until", "1", "--log", log, "--force")
    assert code == 2 and "destroy the input" in err and digest(script) == before


def _listing(d) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in pathlib.Path(d).rglob("*"))


def test_play_refuses_a_log_inside_a_task_library(files, tmp_path, capsys):
    lib = files / "lib"
    before = _listing(lib)
    for log in (lib, lib / "logs", lib / "files" / "x", f"{lib}/./sessions/../logs"):
        code, _, err = run(capsys, "play", lib, "--no-realtime", "--input", f"script:{files / 'ev.csv'}",
                           "--mode", "timed", "--until", "1", "--log", log, "--force")
        assert code == 2 and f"--log {pathlib.Path(log)} is inside the task library {lib.resolve()}" in err
        assert "choose a place outside" in err and _listing(lib) == before
    # any other output too: a fitted trajectory written into the library's files
    code, _, err = run(capsys, "fit", files / "demo0.h5", "-o", lib / "files" / "t.h5")
    assert code == 2 and "inside the task library" in err and _listing(lib) == before
    # a log beside the library is fine
    code, _, _ = run(capsys, "play", lib, "--no-realtime", "--input", f"script:{files / 'ev.csv'}",
                     "--mode", "timed", "--until", "1", "--log", tmp_path / "log")
    assert code == 0 and (tmp_path / "log" / "session.h5").is_file() and _listing(lib) == before


def test_tasks_check_reports_foreign_entries_in_the_library_folder(files, tmp_path, capsys):
    lib = tmp_path / "lib"
    assert run(capsys, "tasks", lib, "add", "reach", files / "traj0.h5")[0] == 0
    (lib / "drafts").mkdir()  # the app's folders belong there
    (lib / "sessions").mkdir()
    code, out, _ = run(capsys, "tasks", lib, "check")
    assert code == 0 and "healthy" in out
    (lib / "run.h5").write_bytes(b"x")  # e.g. a run log written there before the CLI refused it
    (lib / "logs").mkdir()
    code, out, _ = run(capsys, "tasks", lib, "check")
    assert code == 1 and f"file {lib / 'run.h5'} is not part of the library" in out
    assert f"folder {lib / 'logs'} is not part of the library" in out and f"move it out of {lib}" in out
    (lib / "run.h5").unlink()
    (lib / "logs").rmdir()
    assert run(capsys, "tasks", lib, "check")[0] == 0


@pytest.mark.parametrize(("args", "match"), [
    (["--switch-filter", "2:acceptance=nan"], "--switch-filter"),
    (["--switch-filter", "2:lockout=1e300"], "--switch-filter"),
    (["--switch-filter", "2:debounce=-1"], "--switch-filter"),
    (["--until", "99999999999999999999"], "--until"),
    (["--stop-switch", "99"], "--stop-switch"),
    (["--log", "/proc/x"], "--log"),
])
def test_play_refuses_values_before_anything_moves(files, capsys, args, match):
    code, _, err = run(capsys, "play", files / "lib", "--no-realtime", "--input",
                       f"script:{files / 'ev.csv'}", *args)
    assert code == 2 and match in err


def test_play_sigterm_exits_143_and_keeps_the_session_log(files, tmp_path):
    log = tmp_path / "log"
    code, err = _signal_after(["play", files / "lib", "--input", f"script:{files / 'ev.csv'}", "--mode",
                               "timed", "--log", log], b"play:", signal.SIGTERM)
    assert code == 143 and "SIGTERM" in err and "Traceback" not in err
    if (log / "session.h5").exists():  # the signal can land before the log was opened
        assert main(["show", str(log / "session.h5")]) == 0


# ---- app -------------------------------------------------------------------------------------------
def test_app_checks_its_options_before_the_device(tmp_path, capsys):
    code, _, err = run(capsys, "app", tmp_path / "lib", "--device", "sim", "--firmware", tmp_path / "fw.bin")
    assert code == 2 and "--firmware" in err
    code, _, err = run(capsys, "app", tmp_path / "lib", "--device", "sim", "--serial", "X")
    assert code == 2 and "--serial" in err
    (tmp_path / "f").write_text("x")
    code, _, err = run(capsys, "app", tmp_path / "f" / "lib", "--device", "sim")
    assert code == 2 and "Errno" not in err
    code, _, err = run(capsys, "app", tmp_path / "lib", "--device", "sim", "--port", "70000")
    assert code == 2 and "--port" in err
    assert not (tmp_path / "lib").exists()


def test_play_reports_the_payload_estimate_in_grams(files, tmp_path, capsys):
    # the summary and `show` of the session log give the toy estimate in grams, not gamma_hat
    log = tmp_path / "log"
    code, out, err = run(capsys, "play", files / "lib", "--no-realtime", "--input",
                         f"script:{files / 'ev.csv'}", "--mode", "timed", "--until", "1", "--log", log)
    assert code == 0, err
    line = next(ln for ln in out.splitlines() if ln.startswith("payload estimate at the end"))
    grams = float(line.split("toy ")[1].split(" g")[0])
    assert abs(grams) < 1000.0 and "gamma_hat" in line
    code, shown, err = run(capsys, "show", log)
    assert code == 0, err
    task_lines = [ln for ln in shown.splitlines() if ln.lstrip().startswith("#")]
    assert task_lines and all(" g -> " in ln and " g, " in ln for ln in task_lines)


def _serve_once(monkeypatch):
    """``AppServer.serve_forever`` returns at once (closing what it would close at Ctrl-C)."""
    from falconlfd.app._serve import AppServer

    def once(self):
        self.socket.close()
        self.station.close()

    monkeypatch.setattr(AppServer, "serve_forever", once)


def test_app_refuses_a_library_that_does_not_exist_unless_create(files, tmp_path, capsys, monkeypatch):
    _serve_once(monkeypatch)
    typo = tmp_path / "kids" / "anna"
    (tmp_path / "kids").mkdir()
    code, _, err = run(capsys, "app", typo, "--device", "sim", "--port", "0")
    assert code == 2 and f"LIB {typo} does not exist" in err and "--create" in err
    assert not typo.exists()
    typo.mkdir()  # an empty folder is no library either
    code, _, err = run(capsys, "app", typo, "--device", "sim", "--port", "0")
    assert code == 2 and "empty folder" in err and "--create" in err and not any(typo.iterdir())
    (typo / "notes.txt").write_text("x")  # a folder of something else
    code, _, err = run(capsys, "app", typo, "--device", "sim", "--port", "0")
    assert code == 2 and "not a task library" in err and sorted(os.listdir(typo)) == ["notes.txt"]
    # an existing library opens; --create starts a new one
    before = digest(files / "lib" / "library.db")
    code, out, _ = run(capsys, "app", files / "lib", "--device", "sim", "--port", "0")
    assert code == 0 and "Open this address" in out and digest(files / "lib" / "library.db") == before
    new = tmp_path / "kids" / "ana"
    code, out, _ = run(capsys, "app", new, "--device", "sim", "--port", "0", "--create")
    assert code == 0 and (new / "library.db").is_file()
    assert main(["tasks", str(new), "list"]) == 0


# ---- help ------------------------------------------------------------------------------------------
def _all_commands(cmd, path=()):
    sub = getattr(cmd, "commands", None)
    if not sub:
        yield list(path)
        return
    for name, c in sub.items():
        yield from _all_commands(c, (*path, name))


def test_help_shows_no_value_placeholder_on_flags(capsys):
    """A flag (``--force``, ``--realtime/--no-realtime``, ``--help``) takes no value: its help
    row shows none (typer printed ``<bool>``); options that take one still show their type."""
    from falconlfd.cli import _command

    commands = list(_all_commands(_command()))
    assert ["play"] in commands and ["tasks", "check"] in commands
    for path in commands:
        argv = [*path[:1], "LIB", *path[1:]] if path[0] == "tasks" else path
        code, out, _ = run(capsys, *argv, "--help")
        text = flat(out)
        assert code == 0 and "--help" in text, path
        assert "<bool>" not in out and "BOOLEAN" not in out, (path, out)
        assert "``" not in out, (path, out)  # reST markup of a docstring shown raw (replay's)
    code, out, _ = run(capsys, "play", "--help")
    assert "--force Replace" in flat(out) and "--realtime --no-realtime sim/mujoco" in flat(out)
    assert "--log <path>" in flat(out)
