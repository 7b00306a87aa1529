"""Exception hierarchy of falconlfd.

Every error the package raises on purpose derives from :class:`FalconError` and from the
builtin exception a caller would naturally catch (``ValueError`` for bad input,
``RuntimeError`` for a numerical or device failure), so ``except ValueError`` keeps working
for code that does not know this package (the pattern of python-control's
``ControlArgument(TypeError)``).
"""

from __future__ import annotations

__all__ = [
    "FalconError",
    "UnreachableError",
    "ConvergenceError",
    "InputError",
]


class FalconError(Exception):
    """Base class of every error falconlfd raises on purpose."""


class InputError(FalconError, ValueError):
    """An argument, a field or a file does not have the expected form or value."""


class UnreachableError(FalconError, ValueError):
    """A Cartesian point lies outside the reach of the Falcon's legs.

    Attributes
    ----------
    point : tuple of float
        The first offending point, in metres.
    count : int
        How many points of the batch were out of reach.
    """

    def __init__(self, point: tuple[float, float, float], count: int = 1, detail: str = "") -> None:
        self.point = tuple(float(v) for v in point)
        self.count = int(count)
        where = "({:.6g}, {:.6g}, {:.6g}) m".format(*self.point)
        msg = f"point {where} is out of the Falcon's reach"
        if detail:
            msg += f" ({detail})"
        if count > 1:
            msg += f"; {count} points of the batch are out of reach"
        super().__init__(msg)


class ConvergenceError(FalconError, RuntimeError):
    """An iterative solver (forward kinematics) did not converge.

    Attributes
    ----------
    residual : float
        Largest joint-angle residual (rad) at the last iterate.
    iterations : int
        Iterations performed.
    """

    def __init__(self, message: str, residual: float, iterations: int) -> None:
        self.residual = float(residual)
        self.iterations = int(iterations)
        super().__init__(f"{message} (residual {residual:.3g} rad after {iterations} iterations)")
