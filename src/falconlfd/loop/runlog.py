"""The run log: every cycle of one run as numpy columns, saved to and loaded from HDF5."""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .._io import atomic_path
from ..errors import InputError

__all__ = [
    "RunLog",
    "PHASE_APPROACH",
    "PHASE_TRAJECTORY",
    "PHASE_SETTLE",
    "PHASE_WAITING",
    "PHASE_RECORDING",
]

#: Row phases of a replay log.
PHASE_APPROACH, PHASE_TRAJECTORY, PHASE_SETTLE = 0, 1, 2
#: Row phases of a record log (waiting for the start trigger, recording).
PHASE_WAITING, PHASE_RECORDING = 0, 1

#: name -> (per-row shape, dtype, unit, description)
_COLUMNS: dict[str, tuple[tuple[int, ...], Any, str, str]] = {
    "t": ((), np.float64, "s", "reference time; in a replay the trajectory's own time"),
    "phase": ((), np.int8, "1", "replay: 0 approach, 1 trajectory, 2 settle; record: 0 waiting, 1 recording"),
    "plant_t": ((), np.float64, "s", "Reading.t of the plant"),
    "ticks": ((3,), np.int32, "count", "encoder counts"),
    "buttons": ((), np.uint8, "1", "grip buttons bitmask"),
    "x_d": ((3,), np.float64, "m", "desired position"),
    "xd_d": ((3,), np.float64, "m/s", "desired velocity"),
    "xdd_d": ((3,), np.float64, "m/s^2", "desired acceleration"),
    "x": ((3,), np.float64, "m", "position estimate (controller state)"),
    "v": ((3,), np.float64, "m/s", "velocity estimate (controller state)"),
    "e": ((3,), np.float64, "m", "tracking error x - x_d"),
    "s": ((3,), np.float64, "m/s", "sliding variable e_dot + Lambda e"),
    "tau": ((3,), np.float64, "count", "torque commanded (model counts, before the firmware clamp)"),
    "gamma_hat": ((), np.float64, "1", "payload estimate, m_hat = gamma_hat m_bar"),
    "m_hat": ((), np.float64, "count s^2/m^2", "mass used by the controller"),
    "wall": ((), np.float64, "s", "wall-clock start of the cycle, from the first cycle"),
    "period": ((), np.float64, "s", "wall[k] - wall[k-1] (NaN in row 0)"),
    "overrun": ((), np.bool_, "1", "the cycle's work ended after the next deadline"),
    "compute": ((), np.float64, "s", "duration of the cycle's work (plant step, controller, log)"),
}
_TRUTH_COLUMNS: dict[str, tuple[tuple[int, ...], Any, str, str]] = {
    "truth_x": ((3,), np.float64, "m", "true position (simulated plants only)"),
    "truth_v": ((3,), np.float64, "m/s", "true velocity (simulated plants only)"),
    "truth_payload": ((), np.float64, "as Reading.truth['payload']", "true payload (simulated plants only)"),
}


def _fill(dtype) -> Any:
    if np.issubdtype(dtype, np.floating):
        return np.nan
    return 0


class RunLog:
    """Every cycle of one run, as numpy columns (see the symbol table of :mod:`falconlfd.loop`).

    While the run lasts the columns are preallocated buffers of which the first ``n`` rows
    are valid (an ``on_cycle`` callback reads row ``k``); when it ends they are trimmed to
    ``n`` rows. ``truth_x``, ``truth_v``, ``truth_payload`` exist only when the plant
    reported ``Reading.truth``.

    Attributes
    ----------
    n : int
        Rows written.
    dt : float
        Control period (s).
    realtime : bool
        Whether the run held wall-clock time.
    start_index : int
        First row of the trajectory part of a replay (after the approach); 0 otherwise.
    meta : dict
        Plant and controller names, scheduler facts, ``stop_reason``, ``error``.
    """

    t: np.ndarray
    phase: np.ndarray
    plant_t: np.ndarray
    ticks: np.ndarray
    buttons: np.ndarray
    x_d: np.ndarray
    xd_d: np.ndarray
    xdd_d: np.ndarray
    x: np.ndarray
    v: np.ndarray
    e: np.ndarray
    s: np.ndarray
    tau: np.ndarray
    gamma_hat: np.ndarray
    m_hat: np.ndarray
    wall: np.ndarray
    period: np.ndarray
    overrun: np.ndarray
    compute: np.ndarray

    def __init__(self, capacity: int, dt: float, realtime: bool, meta: dict | None = None) -> None:
        self.n = 0
        self.dt = float(dt)
        self.realtime = bool(realtime)
        self.start_index = 0
        self.meta: dict[str, Any] = dict(meta or {})
        self.has_truth = False
        self._capacity = max(int(capacity), 16)
        for name, (shape, dtype, _, _) in _COLUMNS.items():
            setattr(self, name, np.full((self._capacity, *shape), _fill(dtype), dtype=dtype))

    # ---- filling (the loop) ------------------------------------------------------------
    @property
    def columns(self) -> tuple[str, ...]:
        """Names of the columns present."""
        names = tuple(_COLUMNS)
        return names + tuple(_TRUTH_COLUMNS) if self.has_truth else names

    def _ensure(self, k: int) -> None:
        if k < self._capacity:
            return
        new = max(2 * self._capacity, k + 1)
        for name in self.columns:
            old = getattr(self, name)
            buf = np.full((new, *old.shape[1:]), _fill(old.dtype), dtype=old.dtype)
            buf[: self._capacity] = old[: self._capacity]
            setattr(self, name, buf)
        self._capacity = new

    def _add_truth(self) -> None:
        for name, (shape, dtype, _, _) in _TRUTH_COLUMNS.items():
            setattr(self, name, np.full((self._capacity, *shape), _fill(dtype), dtype=dtype))
        self.has_truth = True

    def _trim(self) -> None:
        for name in self.columns:
            setattr(self, name, getattr(self, name)[: self.n].copy())
        self._capacity = self.n

    # ---- reading -------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.n

    def rows(self, phase: int) -> np.ndarray:
        """Boolean mask of the rows of one phase (for example :data:`PHASE_TRAJECTORY`)."""
        return self.phase[: self.n] == phase

    def period_stats(self) -> dict[str, float]:
        """Period statistics of the run, in seconds (``missed`` and ``cycles`` are counts).

        ``error_*`` are statistics of ``|period - dt|`` over rows 1..n-1; ``missed`` counts
        the cycles whose work ended after the next deadline. In virtual time the periods are
        compute times, not a schedule, and ``missed`` is 0 by definition.
        """
        n = self.n
        per = self.period[1:n]
        out: dict[str, float] = {"cycles": float(n), "dt": self.dt, "realtime": float(self.realtime)}
        if per.size == 0:
            return out | {k: math.nan for k in ("period_p50", "period_p99", "period_max", "error_p50",
                                                "error_p99", "error_max", "compute_p50",
                                                "compute_p99", "compute_max")} | {"missed": 0.0}
        err = np.abs(per - self.dt)
        comp = self.compute[:n]
        out.update(
            period_p50=float(np.percentile(per, 50)), period_p99=float(np.percentile(per, 99)),
            period_max=float(per.max()),
            error_p50=float(np.percentile(err, 50)), error_p99=float(np.percentile(err, 99)),
            error_max=float(err.max()),
            compute_p50=float(np.percentile(comp, 50)), compute_p99=float(np.percentile(comp, 99)),
            compute_max=float(comp.max()),
            missed=float(np.count_nonzero(self.overrun[:n])) if self.realtime else 0.0,
        )
        return out

    # ---- files ---------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the log to HDF5 (atomically): one dataset per column with ``unit`` and
        ``description`` attributes; ``dt``, ``realtime``, ``start_index`` and ``meta`` as
        attributes of the root."""
        import h5py

        with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
            f.attrs["format"] = "falconlfd.runlog"
            f.attrs["version"] = 1
            f.attrs["dt"] = self.dt
            f.attrs["realtime"] = self.realtime
            f.attrs["start_index"] = self.start_index
            for key, val in self.meta.items():
                f.attrs[f"meta.{key}"] = val if isinstance(val, int | float | bool | str) else repr(val)
            specs = _COLUMNS | (_TRUTH_COLUMNS if self.has_truth else {})
            for name, (_, _, unit, desc) in specs.items():
                ds = f.create_dataset(name, data=getattr(self, name)[: self.n], compression="gzip",
                                      compression_opts=4, shuffle=True)
                ds.attrs["unit"] = unit
                ds.attrs["description"] = desc

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> RunLog:
        """Read a log written by :meth:`save`."""
        import h5py

        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != "falconlfd.runlog":
                raise InputError(f"{path}: not a falconlfd run log (format attribute missing)")
            n = int(f["t"].shape[0])
            log = cls(n, float(f.attrs["dt"]), bool(f.attrs["realtime"]))
            log.start_index = int(f.attrs["start_index"])
            log.meta = {k[5:]: (v.item() if hasattr(v, "item") else v)
                        for k, v in f.attrs.items() if k.startswith("meta.")}
            if "truth_x" in f:
                log._add_truth()
            for name in log.columns:
                if name in f:
                    getattr(log, name)[:n] = f[name][...]
            log.n = n
        log._trim()
        return log
