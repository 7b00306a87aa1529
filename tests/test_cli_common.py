"""The shared CLI helpers (falconlfd.cli._common): path checks, --force, ranges, signals."""

from __future__ import annotations

import os

import pytest
import typer

from falconlfd.cli._common import (
    bounded,
    check_output_dir,
    check_outputs,
    same_file,
    signal_exit_code,
)
from falconlfd.errors import InputError


def test_same_file_spellings(tmp_path, monkeypatch):
    f = tmp_path / "a.h5"
    f.write_bytes(b"x")
    (tmp_path / "link.h5").symlink_to(f)
    os.link(f, tmp_path / "hard.h5")
    monkeypatch.chdir(tmp_path)
    for other in ("./a.h5", "a.h5", str(f), "link.h5", "hard.h5", f"../{tmp_path.name}/a.h5"):
        assert same_file("a.h5", other), other
    assert not same_file("a.h5", "b.h5")


def test_check_outputs_refuses_an_input(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "T.h5").write_bytes(b"x")
    with pytest.raises(InputError, match=r"-o ./T.h5 is the input FILE"):
        check_outputs([("-o", "./T.h5")], [("FILE", "T.h5")], force=True)
    with pytest.raises(InputError, match="--csv and -o name the same file"):
        check_outputs([("--csv", "x.csv"), ("-o", "./x.csv")])


def test_check_outputs_existing_needs_force(tmp_path):
    out = tmp_path / "out.h5"
    out.write_bytes(b"old")
    with pytest.raises(InputError, match="already exists; pass --force"):
        check_outputs([("-o", out)])
    check_outputs([("-o", out)], force=True)
    assert out.read_bytes() == b"old"


def test_check_outputs_directories(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        check_outputs([("-o", tmp_path / "nowhere" / "x.h5")])
    with pytest.raises(InputError, match="is a directory"):
        check_outputs([("-o", tmp_path)])
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as root: permissions are not enforced")
        with pytest.raises(InputError, match="not writable"):
            check_outputs([("-o", ro / "x.h5")])
        with pytest.raises(InputError, match="cannot be created"):
            check_output_dir("--figures", ro / "figs")
    finally:
        ro.chmod(0o700)


def test_check_output_dir(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(InputError, match="is a file, not a directory"):
        check_output_dir("--figures", f)
    d = tmp_path / "figs"
    d.mkdir()
    (d / "paths.png").write_bytes(b"png")
    with pytest.raises(InputError, match="--force"):
        check_output_dir("--figures", d, files=["paths.png"])
    check_output_dir("--figures", d, files=["paths.png"], force=True)
    check_output_dir("--figures", tmp_path / "new" / "deeper")


@pytest.mark.parametrize("value, match", [(float("nan"), "not a finite"), (float("inf"), "not a finite"),
                                          (0.0, "greater than 0"), (2e4, "cap of 10000 Hz")])
def test_bounded(value, match):
    check = bounded(0.0, 1e4, "Hz", lo_open=True)
    with pytest.raises(typer.BadParameter, match=match):
        check(value)
    assert check(500.0) == 500.0
    assert check(None) is None


def test_signal_exit_codes():
    assert signal_exit_code(KeyboardInterrupt()) == 130
    assert signal_exit_code(KeyboardInterrupt("signal SIGTERM")) == 143
    assert signal_exit_code(KeyboardInterrupt("signal SIGHUP")) == 129


def test_atomic_write_errors_name_the_target_not_the_temporary_file(tmp_path):
    from falconlfd._io import atomic_path

    target = tmp_path / "out.h5"
    with pytest.raises(OSError, match=r"out\.h5: No space left") as info, atomic_path(target) as tmp:
        raise OSError(28, "No space left on device", str(tmp))
    assert ".tmp" not in str(info.value) and not list(tmp_path.iterdir())


def test_atomic_write_errors_without_strerror_name_the_target(tmp_path):
    from falconlfd._io import atomic_path

    target = tmp_path / "out.h5"
    with pytest.raises(OSError) as info, atomic_path(target) as tmp:
        raise OSError(f"Unable to create file (unable to open file: name = '{tmp}', errno = 28)")
    assert ".tmp" not in str(info.value) and str(target) in str(info.value)


def test_every_stated_range_survives_the_help_renderer():
    # rich takes "[word ...]" for a markup tag and drops it: a range must start with a number
    import re

    from falconlfd.cli import _command

    def walk(cmd):
        yield cmd
        for sub in getattr(cmd, "commands", {}).values():
            yield from walk(sub)

    for cmd in walk(_command()):
        for p in getattr(cmd, "params", []):
            text = getattr(p, "help", None) or ""
            assert not re.search(r"\[[A-Za-z]", text), (cmd.name, p.name, text)


def test_stated_ranges_give_whole_bounds_in_full(capsys):
    """record's --seed said "[0 to 4.29497e+09]" in --help (a bound nobody can type back)."""
    from falconlfd.cli import main
    from falconlfd.cli._common import caps

    assert caps(0, 2**32 - 1) == "[0 to 4294967295]"
    assert caps(0.001, 600, "s") == "[0.001 to 600 s]" and caps(0.5, None, "s") == "(at least 0.5 s)"
    assert main(["record", "--help"]) == 0
    out = capsys.readouterr().out
    assert "e+09" not in out and "4294967295" in out.replace("\n", "").replace("│", "").replace(" ", "")


@pytest.fixture(scope="module")
def _profile_dir_seen_by_a_module_fixture():
    import os

    return os.environ.get("FALCONLFD_PROFILE_DIR")


def test_module_fixtures_never_see_the_installed_profiles(_profile_dir_seen_by_a_module_fixture,
                                                          tmp_path_factory):
    """The paper experiment's module fixture read ~/.config/falconlfd/profiles: after
    `falconlfd identify --install`, test_same_seed_same_metrics_file failed."""
    assert _profile_dir_seen_by_a_module_fixture == str(tmp_path_factory.getbasetemp() / "profiles")
