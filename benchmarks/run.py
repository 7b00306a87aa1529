"""`make bench`: run every benchmarks/bench_*.py and print one table.

Usage: python benchmarks/run.py [AREA ...]   (areas are the bench_<area> names)
"""

from __future__ import annotations

import importlib
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from _harness import pin_one_core  # noqa: E402


def main(argv: list[str]) -> int:
    pin_one_core()
    names = sorted(p.stem for p in HERE.glob("bench_*.py"))
    if argv:
        wanted = {f"bench_{a}" for a in argv}
        unknown = wanted - set(names)
        if unknown:
            print(f"error: unknown benchmark area(s): {', '.join(sorted(unknown))}; "
                  f"known: {', '.join(n[6:] for n in names)}", file=sys.stderr)
            return 2
        names = [n for n in names if n in wanted]
    con = Console(width=160)
    table = Table(title="falconlfd benchmarks (median; one core)")
    for col in ("area", "what", "value", "unit", "baseline (same run)", "target", "verdict"):
        table.add_column(col, overflow="fold")
    for name in names:
        con.print(f"running {name} ...")
        mod = importlib.import_module(name)
        for r in mod.run():
            table.add_row(r.area, r.what, f"{r.value:.4g}", r.unit, r.baseline, r.target, r.verdict)
    con.print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
