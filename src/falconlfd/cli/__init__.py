"""The ``falconlfd`` command line.

Each group of commands lives in its own module and registers itself on :data:`app`.
User mistakes (a :class:`~falconlfd.errors.FalconError` or ``OSError`` about a file)
print one clear line and exit with code 2; typer's own usage errors also exit 2.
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
from . import _experiment, _model  # noqa: E402,F401  (they register their commands)


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``error: message`` to stderr and return the Exit to raise."""
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


from . import _fit  # noqa: E402,F401  (fit, show, export, recover; a block of its own for isort)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app, turning user mistakes into exit code 2 without a traceback."""
    try:
        app(args=argv, prog_name="falconlfd")  # standalone: usage errors exit 2 by themselves
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 2)
    except (FalconError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        return 2
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        return 130
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
