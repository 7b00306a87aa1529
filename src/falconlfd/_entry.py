"""The ``falconlfd`` command's entry point, light on purpose: a Ctrl-C while the command line
interface and its libraries are still being imported (the first half second) gave a page of
import traceback; it exits as any interrupted command does (130, one line)."""

from __future__ import annotations

import sys


def main() -> int:
    try:
        from .cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("interrupted (Ctrl-C) while starting; nothing was done\n")
        return 130
    return cli_main()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
