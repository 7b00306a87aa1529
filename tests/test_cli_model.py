"""CLI basics: the walkthrough runs; misuse exits 2 without a traceback."""

from __future__ import annotations

from falconlfd.cli import main


def test_walkthrough_runs(capsys):
    assert main(["walkthrough"]) == 0
    out = capsys.readouterr().out
    assert "0.282533" in out and "Holding torque" in out


def test_unknown_command_exits_2(capsys):
    assert main(["no-such-command"]) == 2
    err = capsys.readouterr().err
    assert "No such command" in err and "Traceback" not in err


def test_help_exits_0(capsys):
    assert main(["--help"]) == 0
    assert "walkthrough" in capsys.readouterr().out


def test_atomic_files_get_the_usual_mode(tmp_path):
    import os

    from falconlfd._io import atomic_path

    target = tmp_path / "out.bin"
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"x")
    mask = os.umask(0)
    os.umask(mask)
    assert (target.stat().st_mode & 0o777) == (0o666 & ~mask)
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]  # no temporary left behind
