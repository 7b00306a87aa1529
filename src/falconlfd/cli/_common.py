"""What every command shares: output checks, ``--force``, range-checked numbers, signals.

Use these in every command that writes a file or takes a number, so each behaviour holds
everywhere, not in the commands someone remembered:

- :func:`check_outputs` before any work (before reading big inputs, before the device
  moves): no output names one of the command's inputs, whatever the spelling (``./``,
  ``..``, symlinks, hard links); no two outputs name the same file; each output's directory
  exists and is writable; an existing output is refused unless ``--force`` was given (the
  message names ``--force``); no output lies inside a task library's folder. The write
  itself then goes through
  :func:`falconlfd._io.atomic_path`, so the old file stays until the new one is complete.
- :func:`check_output_dir` the same for a directory of outputs (figures).
- :func:`bounded` as an option's ``callback``: refuses NaN, infinities and values outside
  a stated range, in the option's own unit, before anything is allocated; put the range in
  the help with :func:`caps`.
- :func:`signal_exit_code` and :func:`handle_signals`: SIGTERM and SIGHUP end a command
  the way Ctrl-C does (``KeyboardInterrupt``), and the exit code follows the shell's
  convention (130 SIGINT, 143 SIGTERM, 129 SIGHUP).

Errors are :class:`~falconlfd.errors.InputError` (the entry point prints ``error: ...``
and exits 2) or ``typer.BadParameter`` (usage error, exit 2).
"""

from __future__ import annotations

import contextlib
import math
import os
import pathlib
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Annotated

import typer

from ..errors import InputError

__all__ = [
    "Force",
    "FORCE_HELP",
    "same_file",
    "check_outputs",
    "check_output_dir",
    "library_holding",
    "bounded",
    "caps",
    "signal_exit_code",
    "handle_signals",
    "parse_list",
]

FORCE_HELP = ("Replace output files that already exist (each is replaced atomically, once the new "
              "one is complete).")
#: The ``--force`` option, identical in every command: ``force: Force = False``.
Force = Annotated[bool, typer.Option("--force", help=FORCE_HELP)]

Named = tuple[str, "pathlib.Path | str | os.PathLike[str] | None"]


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether two spellings name the same file: resolved paths (symlinks, ``./``, ``..``)
    are equal, or both exist and are the same inode (hard links, bind mounts)."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _writable_dir(d: pathlib.Path) -> bool:
    """Whether a file can be created in ``d``: permissions, then a real probe (a read-only
    file system, or root's permissions, fool ``os.access``)."""
    if not os.access(d, os.W_OK | os.X_OK):
        return False
    try:
        fd, probe = tempfile.mkstemp(prefix=".falconlfd-probe.", dir=d)
    except OSError:
        return False
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)
    return True


def check_outputs(outputs: Sequence[Named], inputs: Sequence[Named] = (), *, force: bool = False) -> None:
    """Refuse outputs that would destroy an input or an existing file, or cannot be written.

    Parameters
    ----------
    outputs, inputs : sequence of (name, path)
        ``name`` is what the user typed for it (``"-o"``, ``"--csv"``, ``"DEMO"``); entries
        whose path is None are skipped.
    force : bool
        Whether ``--force`` was given (an existing output may then be replaced).

    Raises
    ------
    InputError
        Naming the option, the path and what to do instead.
    """
    outs = [(n, os.fspath(p), pathlib.Path(p)) for n, p in outputs if p is not None]
    ins = [(n, os.fspath(p), pathlib.Path(p)) for n, p in inputs if p is not None]
    for name, typed, out in outs:
        for in_name, in_typed, src in ins:
            if same_file(out, src):
                where = "" if in_typed == typed else f" ({in_typed})"
                raise InputError(f"{name} {typed} is the input {in_name}{where}: writing it would destroy "
                                 f"the input; choose another {name}")
    for i, (name, typed, out) in enumerate(outs):
        for other, _, out2 in outs[i + 1:]:
            if same_file(out, out2):
                raise InputError(f"{name} and {other} name the same file ({typed}); choose two different "
                                 "files")
    for name, typed, out in outs:
        if out.is_dir():
            raise InputError(f"{name} {typed} is a directory; give a file name")
        _refuse_inside_library(name, typed, out)
        parent = out.parent if str(out.parent) else pathlib.Path(".")
        if not parent.is_dir():
            raise InputError(f"{name} {typed}: directory {parent} does not exist")
        if not _writable_dir(parent):
            raise InputError(f"{name} {typed}: directory {parent} is not writable")
        if (out.exists() or out.is_symlink()) and not force:
            raise InputError(f"{name} {typed} already exists; pass --force to replace it, or choose "
                             f"another {name}")


def library_holding(path: str | os.PathLike[str]) -> pathlib.Path | None:
    """The task library folder that ``path`` lies inside (its nearest ancestor holding the
    library's database), or None. The path itself is not counted: ``tasks LIB`` is no output
    inside LIB."""
    from ..library import DB_NAME

    for anc in pathlib.Path(os.path.realpath(path)).parents:
        if (anc / DB_NAME).is_file():
            return anc
    return None


def _refuse_inside_library(name: str, typed: str, path: pathlib.Path) -> None:
    """A task library's folder holds only the library's own files (``tasks check`` reports
    anything else): no command writes an output into one, ``--force`` or not."""
    lib = library_holding(path)
    if lib is not None:
        raise InputError(f"{name} {typed} is inside the task library {lib}: a library's folder holds only "
                         f"the library's own files; choose a place outside {lib}")


def check_output_dir(name: str, path: str | os.PathLike[str] | None, *, force: bool = False,
                     files: Iterable[str] = (), inputs: Sequence[Named] = ()) -> None:
    """Check a directory of outputs before any work: it exists and is writable, or it can
    be created (its nearest existing ancestor is a writable directory); none of ``files``
    (the names the command will write in it) exists unless ``force``; none is an input."""
    if path is None:
        return
    d = pathlib.Path(path)
    if d.exists() and not d.is_dir():
        raise InputError(f"{name} {d} is a file, not a directory")
    # the directory inside a library, or a library itself that files would be written into
    _refuse_inside_library(name, os.fspath(path), d / "_" if files else d)
    if d.is_dir():
        if not _writable_dir(d):
            raise InputError(f"{name} {d} is not writable")
        check_outputs([(name, d / f) for f in files], inputs, force=force)
        return
    anc = d.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise InputError(f"{name} {d}: {anc} is not a directory")
    if not _writable_dir(anc):
        raise InputError(f"{name} {d} cannot be created: {anc} is not writable")


def _num(v: float) -> str:
    """A bound as help text: whole numbers in full (a seed's 4294967295, not 4.29497e+09)."""
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else f"{v:g}"


def caps(lo: float | None, hi: float | None, unit: str = "", *, lo_open: bool = False) -> str:
    """The range as help text: ``"[0.001 to 600 s]"``, ``"(above 0, at most 1 s)"``.

    A range that does not start with a number is put in parentheses: rich, which renders the
    help, takes ``[word ...]`` for a markup tag and drops it."""
    u = f" {unit}" if unit else ""
    if lo is not None and lo_open:
        return f"(above {_num(lo)}{u}" + (f", at most {_num(hi)}{u})" if hi is not None else ")")
    if lo is not None and hi is not None:
        return f"[{_num(lo)} to {_num(hi)}{u}]"
    if lo is not None:
        return f"(at least {_num(lo)}{u})"
    if hi is not None:
        return f"(at most {_num(hi)}{u})"
    return ""


def bounded(lo: float | None = None, hi: float | None = None, unit: str = "", *,
            lo_open: bool = False, allow_none: bool = True) -> Callable:
    """An option ``callback`` that refuses NaN, infinities and values outside [lo, hi].

    ``lo_open`` makes the lower bound exclusive (``--lambda`` must be > 0). The message
    speaks the option's unit: ``Invalid value for '--rate': 1e+09 Hz is above the cap of
    10000 Hz``.
    """
    u = f" {unit}" if unit else ""

    def check(value):
        if value is None:
            if allow_none:
                return value
            raise typer.BadParameter("a value is needed")
        vals = value if isinstance(value, list | tuple) else [value]
        for v in vals:
            if not math.isfinite(v):
                raise typer.BadParameter(f"{v} is not a finite number" + (f" (the unit is{u})" if u else ""))
            if lo is not None and (v < lo or (lo_open and v == lo)):
                rel = "greater than" if lo_open else "at least"
                raise typer.BadParameter(f"{v:g}{u} is too small: it must be {rel} {lo:g}{u}")
            if hi is not None and v > hi:
                raise typer.BadParameter(f"{v:g}{u} is above the cap of {hi:g}{u}")
        return value

    return check


def parse_list(text: str, what: str) -> list[str]:
    """Split a comma-separated option value into its stripped, non-empty items."""
    items = [s.strip() for s in str(text).split(",")]
    if not text.strip() or any(not s for s in items):
        raise InputError(f"{what}: expected a comma-separated list, got {text!r}")
    return items


# ----------------------------------------------------------------------------- signals
_SIGNAL_CODES = {"SIGINT": 130, "SIGTERM": 143, "SIGHUP": 129}


def signal_exit_code(exc: BaseException) -> int:
    """Exit code for a ``KeyboardInterrupt``: 128 + the signal number (130 SIGINT, 143
    SIGTERM, 129 SIGHUP). The loop and :func:`handle_signals` raise ``KeyboardInterrupt
    ("signal SIGTERM")``; a bare one is Ctrl-C."""
    text = str(exc.args[0]) if getattr(exc, "args", None) else ""
    for name, code in _SIGNAL_CODES.items():
        if name in text:
            return code
    return 130


def signal_name(exc: BaseException) -> str:
    """``"Ctrl-C"``, ``"SIGTERM"`` or ``"SIGHUP"``: what interrupted, for a message. A command
    that calls it has said what the interruption kept; the entry point then adds nothing."""
    code = signal_exit_code(exc)
    last_signal["reported"] = "yes"
    return {143: "SIGTERM", 129: "SIGHUP"}.get(code, "Ctrl-C")


#: The last signal :func:`handle_signals` turned into ``KeyboardInterrupt`` (its name), so the
#: entry point can give 143 or 129 where typer only says 130.
last_signal: dict[str, str | None] = {"name": None, "reported": None}


@contextlib.contextmanager
def handle_signals() -> Iterator[None]:
    """While a command runs, SIGTERM and SIGHUP raise ``KeyboardInterrupt("signal NAME")``
    (main thread only), so they take the same clean exit path as Ctrl-C (the loop's
    :func:`~falconlfd.loop._realtime.signals_as_interrupt`, remembering the signal's name)."""
    from ..loop._realtime import signals_as_interrupt

    last_signal["name"] = None
    last_signal["reported"] = None

    def note(name: str) -> None:
        last_signal["name"] = name

    with signals_as_interrupt(note):
        yield
