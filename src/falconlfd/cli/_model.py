"""``falconlfd walkthrough``: a tour of the Falcon's model at a few points."""

from __future__ import annotations

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from . import app


@app.command()
def walkthrough() -> None:
    """Print inverse and forward kinematics, the Jacobian and the dynamic model at a few points."""
    from .. import dynamics as dyn
    from .. import kinematics as kin

    con = Console()
    points = [(0.0, 0.0, 0.11), (0.005, -0.052, 0.108), (0.0, 0.05, 0.14), (0.03, 0.02, 0.12)]
    t = Table(title="Kinematics (m, rad)")
    for col in ("point p", "q = IK(p)", "FK(q) - p", "FK iterations", "cond(J)"):
        t.add_column(col)
    for p in points:
        q = kin.inverse_kinematics(p)
        r = kin.forward_kinematics_result(q)
        J = kin.jacobian(p)
        t.add_row(str(p), np.array2string(q, precision=6), f"{np.abs(r.p - p).max():.1e}",
                  str(r.iterations), f"{np.linalg.cond(J):.2f}")
    con.print(t)
    t = Table(title="Holding torque at rest, Table 1 parameters (counts)")
    for col in ("point p", "tau (unloaded)", "tau (+40 g toy)", "in workspace"):
        t.add_column(col)
    loaded = dyn.PAPER_PARAMETERS.with_mass(dyn.PAPER_PARAMETERS.m + 400.0)
    for p in points:
        z = np.zeros(3)
        t.add_row(str(p), np.array2string(dyn.joint_torque(p, z, z), precision=1),
                  np.array2string(dyn.joint_torque(p, z, z, loaded), precision=1),
                  str(kin.in_workspace(p)))
    con.print(t)
    typer.echo("The full pipeline (demonstration, fit, adaptive replay) is `falconlfd experiment paper`.")
