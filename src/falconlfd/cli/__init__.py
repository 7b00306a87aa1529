"""The ``falconlfd`` command line.

Each group of commands lives in its own module and registers itself on :data:`app`.
User mistakes (a :class:`~falconlfd.errors.FalconError` or ``OSError`` about a file)
print one clear line and exit with code 2; typer's own usage errors also exit 2. Ctrl-C,
SIGTERM and SIGHUP end a command cleanly with exit code 130, 143 or 129. What every command
shares (output checks, ``--force``, range-checked options) is in :mod:`._common`.
"""

from __future__ import annotations

import sys

import typer

from ..errors import FalconError

app = typer.Typer(
    name="falconlfd",
    help="Teach the Novint Falcon a movement by showing it; replay it with adaptive payload control.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

@app.callback()
def _root() -> None:
    """Teach the Novint Falcon a movement by showing it; replay it with adaptive payload control."""


from . import _device  # noqa: E402,F401,I001
from . import _retarget  # noqa: E402,F401  (retarget, rescale, promp)
from . import _experiment, _model  # noqa: E402,F401  (they register their commands)

from . import _app  # noqa: E402,F401  (the helper's web app; a block of its own)


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``error: message`` to stderr and return the Exit to raise."""
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


from . import _fit, _identify, _play, _study, _tasks  # noqa: E402,F401  (fit...; identify; play; study; tasks)

_COMMAND: dict = {}


def _flags_show_no_type() -> None:
    """``--help`` shows no ``<bool>`` beside a flag (``--force``, ``--realtime/--no-realtime``):
    a flag takes no value. Recent typer prints every option's type in the rich help, flags'
    too; its plain help already leaves them out."""
    from typer.core import TyperOption

    shown = getattr(TyperOption, "display_type_rich", None)
    if shown is None or getattr(shown, "falconlfd_flags", False):  # an older typer, or done
        return

    def display_type_rich(self, ctx):
        if getattr(self, "is_flag", False) and not getattr(self, "count", False) and self.metavar is None:
            return None
        return shown(self, ctx)

    display_type_rich.falconlfd_flags = True
    TyperOption.display_type_rich = display_type_rich


_flags_show_no_type()


def _command():
    """The click command of :data:`app`, built once per set of registered commands (typer
    rebuilds every command's parameters from its signature on each call: about 0.3 s with
    all the commands, paid on every ``main`` call of a test or a script)."""
    key = (len(app.registered_commands), len(app.registered_groups))
    if _COMMAND.get("key") != key:
        _COMMAND["key"] = key
        _COMMAND["cmd"] = typer.main.get_command(app)
    return _COMMAND["cmd"]


def _interrupt_of(exc: BaseException) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` behind typer's exit (its cause or context chain), if any: the
    control loop's signal handler raises ``KeyboardInterrupt("signal SIGTERM")`` itself."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, KeyboardInterrupt):
            return e
        e = e.__cause__ or e.__context__
    return None


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app, turning user mistakes into exit code 2 without a traceback."""
    from ._common import _SIGNAL_CODES, handle_signals, last_signal, signal_exit_code

    try:
        with handle_signals():  # SIGTERM, SIGHUP: the same clean exit as Ctrl-C
            _command()(args=argv, prog_name="falconlfd")  # standalone: usage errors exit 2 by themselves
    except SystemExit as exc:
        code = exc.code
        code = code if isinstance(code, int) else (0 if code is None else 2)
        if code == 130 and last_signal["name"] in _SIGNAL_CODES:  # typer turns every interrupt into 130
            code = _SIGNAL_CODES[last_signal["name"]]
        elif code == 130 and (ki := _interrupt_of(exc)) is not None:  # the loop's own handler raised it
            code = signal_exit_code(ki)
        if code in (130, 143, 129) and not last_signal["reported"]:  # a command that did not say it
            name = {143: "SIGTERM", 129: "SIGHUP"}.get(code, "Ctrl-C")
            typer.echo(f"interrupted ({name}); files are written whole or not at all", err=True)
        return code
    except (FalconError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        return 2
    except KeyboardInterrupt as exc:
        code = signal_exit_code(exc)
        typer.echo("interrupted" + ("" if code == 130 else f" ({exc})"), err=True)
        return code
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
