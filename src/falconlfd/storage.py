"""Files: demonstrations and trajectories in HDF5, CSV export, and crash-safe live recording.

One format for both (schema in ``docs/trajectory-format.md``): an HDF5 file whose root
says ``format = "falconlfd"``, ``schema_version = 1`` and ``kind`` (``"demonstration"``
or ``"trajectory"``); a ``/demonstration`` group (the samples) and/or a ``/trajectory``
group (the fit), every dataset with its ``units`` attribute, metadata as a JSON string
attribute ``meta``. A trajectory file may embed the demonstration it was fitted to.
MATLAB reads it with ``h5read`` / ``h5readatt`` (and ``jsondecode`` for ``meta``).

Every write goes through :func:`falconlfd._io.atomic_path`: a crash never leaves a
half-written file in place. Every load validates the file and raises
:class:`TrajectoryFileError` naming the file and the problem.

Live recording: :class:`DemonstrationRecorder` appends samples in memory at 1 kHz and
streams them to a journal (``<target>.journal``, fixed-size binary records, written
every ~50 ms), so an interrupted recording (Ctrl-C, crash, unplugged device) keeps every
sample flushed so far; :func:`recover_recording` reads a journal back.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import pathlib
import struct
import time
from typing import Any

import numpy as np

from . import __version__
from ._io import atomic_h5, atomic_path
from .demonstration import Demonstration
from .errors import InputError
from .kinematics import WORKSPACE_BOX, in_workspace, ticks_to_angles
from .trajectory import Trajectory

__all__ = [
    "SCHEMA_VERSION",
    "TrajectoryFileError",
    "save_demonstration",
    "load_demonstration",
    "save_trajectory",
    "load_trajectory",
    "file_kind",
    "export_csv",
    "DemonstrationRecorder",
    "recover_recording",
    "journal_path_for",
    "journal_in_use",
    "MAX_SPAN",
]

#: Version of the HDF5 schema written (and the only one read).
SCHEMA_VERSION = 1
_FORMAT = "falconlfd"
#: falconlfd's other HDF5 files, by their root ``format``: what a user may give by mistake.
_OTHER_FILES = {
    "falconlfd.runlog": "a run log (from replay -o or record --log; `falconlfd show` and `export` read it)",
    "falconlfd.session": "a play session's log (`falconlfd show` reads it)",
}

_DEMO_FIELDS = {  # name: (trailing shape, units, kind, columns)
    "t": ((), "s", "float", ""),
    "ticks": ((3,), "count", "int", "leg1,leg2,leg3"),
    "q": ((3,), "rad", "float", "leg1,leg2,leg3"),
    "x": ((3,), "m", "float", "x,y,z"),
    "buttons": ((), "bitmask", "int", ""),
}
_TRAJ_FIELDS = {
    "t": ((), "s", "float", ""),
    "x": ((3,), "m", "float", "x,y,z"),
    "xd": ((3,), "m/s", "float", "x,y,z"),
    "xdd": ((3,), "m/s^2", "float", "x,y,z"),
    "q": ((3,), "rad", "float", "leg1,leg2,leg3"),
    "qd": ((3,), "rad/s", "float", "leg1,leg2,leg3"),
    "qdd": ((3,), "rad/s^2", "float", "leg1,leg2,leg3"),
}
_DESCRIPTION = {
    "t": "sample time", "ticks": "encoder counts", "q": "actuated angles theta1",
    "x": "end-effector position", "buttons": "grip-button bitmask", "xd": "velocity",
    "xdd": "acceleration", "qd": "joint rates", "qdd": "joint accelerations",
}
#: Tolerance (rad) between stored angles and the angles of the stored counts.
_Q_TOL = 1e-9
#: Longest span of sample times a file may hold (s): the recorder's own cap (10 minutes).
#: A longer or absurd span (``t = 1e300``) would make a fit or a replay allocate without bound.
MAX_SPAN = 600.0
#: Shortest time between two samples (s): 10 us, ten times faster than any Falcon reading.
MIN_SPACING = 1e-5
#: Most samples a file may hold (the span at the cap of the fit's rate, 10 kHz).
MAX_SAMPLES = int(MAX_SPAN * 1e4) + 1
#: Relative tolerance between a trajectory's ``rate`` attribute and its sample times.
_RATE_TOL = 1e-6


class TrajectoryFileError(InputError):
    """A demonstration, trajectory or journal file is missing, unreadable or invalid.

    Attributes
    ----------
    path : str
        The file.
    problem : str
        What is wrong with it.
    """

    def __init__(self, path: str | os.PathLike[str], problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


# ----------------------------------------------------------------------------- helpers
def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, pathlib.PurePath):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _meta_json(meta: dict[str, Any], what: str) -> str:
    clean = {k: v for k, v in meta.items() if k != "source_file"}
    try:
        return json.dumps(clean, default=_json_default, allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} metadata cannot be stored: {exc}") from None


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _write_group(f, name: str, fields: dict, arrays: dict[str, np.ndarray], meta: dict) -> None:
    g = f.create_group(name)
    g.attrs["meta"] = _meta_json(meta, name)
    g.attrs["n_samples"] = int(arrays["t"].shape[0])
    for key, (_, units, _kind, columns) in fields.items():
        data = arrays[key]
        if key == "ticks":
            data = data.astype(np.int32)
        elif key == "buttons":
            data = data.astype(np.uint8)
        ds = g.create_dataset(key, data=data)
        ds.attrs["units"] = units
        ds.attrs["description"] = _DESCRIPTION[key]
        if columns:
            ds.attrs["columns"] = columns


def _demo_arrays(demo: Demonstration) -> dict[str, np.ndarray]:
    if np.any(demo.ticks > np.iinfo(np.int32).max) or np.any(demo.ticks < np.iinfo(np.int32).min):
        raise InputError("encoder counts do not fit in 32 bits")
    if np.any(demo.buttons < 0) or np.any(demo.buttons > 255):
        raise InputError("button states must be in 0..255")
    return {k: getattr(demo, k) for k in _DEMO_FIELDS}


def _write_root(f, kind: str) -> None:
    f.attrs["format"] = _FORMAT
    f.attrs["schema_version"] = SCHEMA_VERSION
    f.attrs["kind"] = kind
    f.attrs["created"] = _now()
    f.attrs["software"] = f"falconlfd {__version__}"


# ----------------------------------------------------------------------------- saving
def save_demonstration(demo: Demonstration, path: str | os.PathLike[str]) -> pathlib.Path:
    """Write ``demo`` to an HDF5 file at ``path`` atomically; returns the path."""

    if not isinstance(demo, Demonstration):
        raise InputError(f"demo must be a Demonstration, got {type(demo).__name__}")
    arrays = _demo_arrays(demo)
    with atomic_h5(path) as f:
        _write_root(f, "demonstration")
        _write_group(f, "demonstration", _DEMO_FIELDS, arrays, demo.meta)
    return pathlib.Path(path)


def save_trajectory(traj: Trajectory, path: str | os.PathLike[str], *,
                    source: Demonstration | None = None) -> pathlib.Path:
    """Write ``traj`` (and optionally its ``source`` demonstration) to ``path`` atomically."""

    if not isinstance(traj, Trajectory):
        raise InputError(f"traj must be a Trajectory, got {type(traj).__name__}")
    if source is not None and not isinstance(source, Demonstration):
        raise InputError(f"source must be a Demonstration, got {type(source).__name__}")
    arrays = {k: getattr(traj, k) for k in _TRAJ_FIELDS}
    src = _demo_arrays(source) if source is not None else None
    with atomic_h5(path) as f:
        _write_root(f, "trajectory")
        _write_group(f, "trajectory", _TRAJ_FIELDS, arrays, traj.meta)
        f["trajectory"].attrs["rate"] = float(traj.rate)
        if src is not None:
            _write_group(f, "demonstration", _DEMO_FIELDS, src, source.meta)
    return pathlib.Path(path)


# ----------------------------------------------------------------------------- loading
def _open(path):
    import h5py

    p = pathlib.Path(path)
    if not p.exists():
        raise TrajectoryFileError(p, "no such file")
    if p.is_dir():
        raise TrajectoryFileError(p, "is a directory, not a file")
    try:
        return h5py.File(p, "r")
    except OSError as exc:
        raise TrajectoryFileError(p, f"not a readable HDF5 file ({exc.__class__.__name__}: {exc})") from None


def _root_kind(f, path) -> str:
    a = f.attrs
    fmt = a.get("format")
    if fmt != _FORMAT:
        other = _OTHER_FILES.get(fmt if isinstance(fmt, str) else "")
        if other:  # a falconlfd file of another kind: say which, and what is expected here
            raise TrajectoryFileError(path, f"is {other}, not a trajectory or demonstration")
        raise TrajectoryFileError(path, "not a falconlfd file (root attribute 'format' is not 'falconlfd')")
    version = a.get("schema_version")
    try:
        version_i = int(version)
    except (TypeError, ValueError):
        raise TrajectoryFileError(path, f"schema_version {version!r} is not a number") from None
    if version_i != SCHEMA_VERSION:
        raise TrajectoryFileError(path, f"schema version {version_i} is not supported "
                                        f"(this falconlfd {__version__} reads version {SCHEMA_VERSION})")
    kind = a.get("kind")
    if kind not in ("demonstration", "trajectory"):
        raise TrajectoryFileError(path, f"unknown kind {kind!r} (expected 'demonstration' or 'trajectory')")
    return str(kind)


def _read_group(f, path, name: str, fields: dict, min_samples: int) -> tuple[dict[str, np.ndarray], dict]:
    if name not in f:
        raise TrajectoryFileError(path, f"missing group /{name}")
    g = f[name]
    out: dict[str, np.ndarray] = {}
    n = None
    for key, (tail, units, kind, _) in fields.items():
        where = f"/{name}/{key}"
        if key not in g:
            raise TrajectoryFileError(path, f"missing dataset {where}")
        ds = g[key]
        if not hasattr(ds, "shape") or not hasattr(ds, "dtype"):
            raise TrajectoryFileError(path, f"{where} is not a dataset")
        u = ds.attrs.get("units")
        if u is not None and str(u) != units:
            raise TrajectoryFileError(path, f"{where} has units {str(u)!r}, expected {units!r}")
        if ds.dtype.kind not in ("iu" if kind == "int" else "iuf"):
            raise TrajectoryFileError(path, f"{where} has dtype {ds.dtype}, expected "
                                            f"{'integers' if kind == 'int' else 'numbers'}")
        want = "(N" + "".join(f", {d}" for d in tail) + ")"
        shape = tuple(ds.shape)
        if len(shape) >= 1 and shape[0] > MAX_SAMPLES:
            raise TrajectoryFileError(path, f"{where} holds {shape[0]} samples, more than the {MAX_SAMPLES} "
                                            f"a file may hold ({MAX_SPAN:g} s at 10 kHz)")
        if len(shape) != 1 + len(tail) or shape[1:] != tail or (n is not None and shape[0] != n):
            size = "" if n is None else f" with N = {n}"
            raise TrajectoryFileError(path, f"{where} has shape {tuple(ds.shape)}, expected {want}{size}")
        arr = ds[()]
        if n is None:
            n = arr.shape[0]
            if n < min_samples:
                raise TrajectoryFileError(path, f"/{name} holds {n} sample(s); at least {min_samples} needed")
        if kind == "float" and not np.all(np.isfinite(arr)):
            row = int(np.argwhere(~np.isfinite(arr))[0][0])
            raise TrajectoryFileError(path, f"{where} holds NaN or infinite values (first at row {row})")
        out[key] = arr
    t = out["t"]
    d = np.diff(t)
    if not np.all(d > 0.0):
        i = int(np.flatnonzero(~(d > 0.0))[0])
        raise TrajectoryFileError(path, f"/{name}/t is not strictly increasing: t[{i + 1}] = "
                                        f"{float(t[i + 1])!r} <= t[{i}] = {float(t[i])!r}")
    if abs(float(t[0])) > 1e6:
        raise TrajectoryFileError(path, f"/{name}/t starts at {float(t[0]):.6g} s; times must be within "
                                        "1e6 s of zero")
    span = float(t[-1] - t[0])
    if span > MAX_SPAN:
        raise TrajectoryFileError(path, f"/{name}/t spans {span:.6g} s, longer than the {MAX_SPAN:g} s a "
                                        "file may hold")
    if d.min() < MIN_SPACING:
        i = int(np.argmin(d))
        raise TrajectoryFileError(path, f"/{name}/t has samples {float(d[i]):.3g} s apart (rows {i} and "
                                        f"{i + 1}); at least {MIN_SPACING:g} s is expected")
    raw = g.attrs.get("meta", "{}")
    try:
        meta = json.loads(raw if isinstance(raw, str) else bytes(raw).decode())
    except (ValueError, TypeError):
        raise TrajectoryFileError(path, f"/{name} attribute 'meta' is not valid JSON") from None
    if not isinstance(meta, dict):
        raise TrajectoryFileError(path, f"/{name} attribute 'meta' is not a JSON object")
    x = out["x"]
    inside = np.asarray(in_workspace(x, margin=0.0))
    if not np.all(inside):
        row = int(np.flatnonzero(~inside)[0])
        p = ", ".join(f"{v:.6g}" for v in x[row])
        raise TrajectoryFileError(path, f"/{name}/x leaves the Falcon's workspace at row {row}: ({p}) m "
                                        f"(box {WORKSPACE_BOX} m, and within the legs' reach)")
    return out, meta


def _demo_from(f, path) -> Demonstration:
    a, meta = _read_group(f, path, "demonstration", _DEMO_FIELDS, 2)
    q_ticks = ticks_to_angles(a["ticks"])
    bad = np.abs(q_ticks - a["q"]) > _Q_TOL
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise TrajectoryFileError(path, f"/demonstration/q does not match the encoder counts at row {row}")
    meta["source_file"] = str(path)
    try:
        return Demonstration(a["t"], a["ticks"], a["q"], a["x"], a["buttons"], meta)
    except InputError as exc:
        raise TrajectoryFileError(path, str(exc)) from None


def file_kind(path: str | os.PathLike[str]) -> str:
    """``"demonstration"`` or ``"trajectory"``: what a falconlfd file holds (validates the root)."""
    with _open(path) as f:
        return _root_kind(f, path)


def load_demonstration(path: str | os.PathLike[str]) -> Demonstration:
    """Read and validate a demonstration.

    A trajectory file that embeds its source demonstration yields that demonstration.
    ``meta["source_file"]`` is set to ``path``.

    Raises
    ------
    TrajectoryFileError
        Missing file, not HDF5, not a falconlfd file, unknown schema version, missing
        fields, wrong shapes or dtypes, NaN or infinite values, non-increasing times, too
        few samples, points out of the workspace, angles not matching the counts.
    """
    with _open(path) as f:
        kind = _root_kind(f, path)
        if kind == "trajectory" and "demonstration" not in f:
            raise TrajectoryFileError(path, "holds a trajectory without its source demonstration")
        return _demo_from(f, path)


def load_trajectory(path: str | os.PathLike[str]) -> Trajectory:
    """Read and validate a fitted trajectory (errors as :func:`load_demonstration`)."""
    with _open(path) as f:
        kind = _root_kind(f, path)
        if kind != "trajectory":
            raise TrajectoryFileError(path, f"holds a {kind}, not a trajectory (fit it first: "
                                            f"falconlfd fit {path} -o TRAJ.h5)")
        a, meta = _read_group(f, path, "trajectory", _TRAJ_FIELDS, 2)
        _check_rate(f["trajectory"].attrs.get("rate"), a["t"], path)
    meta["source_file"] = str(path)
    try:
        return Trajectory(meta=meta, **a)
    except InputError as exc:
        raise TrajectoryFileError(path, str(exc)) from None


def _check_rate(rate, t: np.ndarray, path) -> None:
    """The ``rate`` attribute (if any) must be a positive number matching the sample times."""
    if rate is None:
        return
    try:
        r = float(np.asarray(rate).reshape(()))
    except (TypeError, ValueError):
        raise TrajectoryFileError(path, f"/trajectory attribute 'rate' is {rate!r}, not a number") from None
    if not (math.isfinite(r) and r > 0.0):
        raise TrajectoryFileError(path, f"/trajectory attribute 'rate' is {r!r}; a positive rate in Hz is "
                                        "expected")
    period = float(t[-1] - t[0]) / (t.shape[0] - 1)
    if abs(r * period - 1.0) > _RATE_TOL:
        raise TrajectoryFileError(path, f"/trajectory attribute 'rate' says {r:.6g} Hz but the samples are "
                                        f"{period * 1e3:.6g} ms apart ({1.0 / period:.6g} Hz)")


# ----------------------------------------------------------------------------- CSV
def _is_run_log(obj) -> bool:
    from .loop.runlog import RunLog

    return isinstance(obj, RunLog)


def _run_log_columns(log) -> list:
    """CSV columns of a run log: every column, a vector as three (``x [m]`` -> ``x_x [m]``...)."""
    from .loop.runlog import _COLUMNS, _TRUTH_COLUMNS

    specs = _COLUMNS | (_TRUTH_COLUMNS if log.has_truth else {})
    cols = []
    for name, (shape, dtype, unit, _) in specs.items():
        arr = np.asarray(getattr(log, name))[: log.n]
        u = f" [{unit}]" if unit not in ("1", "") else ""
        fmt = "%d" if np.issubdtype(dtype, np.integer) or dtype is np.bool_ else "%.12g"
        if shape == (3,):
            sub = "123" if name == "ticks" else "xyz"
            cols.append((",".join(f"{name}_{c}{u}" for c in sub), arr, fmt))
        else:
            cols.append((f"{name}{u}", arr[:, None].astype(float), fmt))
    return cols


def export_csv(obj, path: str | os.PathLike[str]) -> pathlib.Path:
    """Write a demonstration, trajectory or run log as CSV (one header row with units),
    atomically. A run log's NaN (a quantity its controller does not have) is written empty."""
    if isinstance(obj, Demonstration):
        cols = [("t [s]", obj.t[:, None], "%.9f"), ("tick1,tick2,tick3", obj.ticks, "%d"),
                ("q1 [rad],q2 [rad],q3 [rad]", obj.q, "%.12g"), ("x [m],y [m],z [m]", obj.x, "%.12g"),
                ("buttons", obj.buttons[:, None], "%d")]
    elif isinstance(obj, Trajectory):
        cols = [("t [s]", obj.t[:, None], "%.9f"), ("x [m],y [m],z [m]", obj.x, "%.12g"),
                ("xd [m/s],yd [m/s],zd [m/s]", obj.xd, "%.12g"),
                ("xdd [m/s^2],ydd [m/s^2],zdd [m/s^2]", obj.xdd, "%.12g"),
                ("q1 [rad],q2 [rad],q3 [rad]", obj.q, "%.12g"),
                ("qd1 [rad/s],qd2 [rad/s],qd3 [rad/s]", obj.qd, "%.12g"),
                ("qdd1 [rad/s^2],qdd2 [rad/s^2],qdd3 [rad/s^2]", obj.qdd, "%.12g")]
    elif _is_run_log(obj):
        cols = _run_log_columns(obj)
    else:
        raise InputError(f"export_csv takes a Demonstration, a Trajectory or a RunLog, got "
                         f"{type(obj).__name__}")
    header = ",".join(c[0] for c in cols)
    data = np.hstack([np.asarray(c[1], dtype=float) for c in cols])  # counts are exact in float64
    fmt = ",".join(",".join([c[2]] * c[1].shape[1]) for c in cols)
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        fh.write(header + "\n")
        for row in data:
            if np.all(np.isfinite(row)):
                fh.write(fmt % tuple(row) + "\n")
            else:  # NaN: an empty field, which spreadsheets read as missing
                fh.write(",".join("" if not math.isfinite(v) else (f % v) for f, v in
                                  zip(fmt.split(","), row, strict=True)) + "\n")
    return pathlib.Path(path)


# ----------------------------------------------------------------------------- journal
#: Journal layout: magic, uint32 little-endian header length L, L bytes of JSON header,
#: then fixed-size records (t float64, three int32 counts, uint8 buttons, 3 pad bytes).
JOURNAL_MAGIC = b"FLFDJRNL"
_RECORD = struct.Struct("<d3iB3x")
_RECORD_DTYPE = np.dtype([("t", "<f8"), ("ticks", "<i4", (3,)), ("buttons", "u1"), ("pad", "V3")])
_HEADER_LEN = struct.Struct("<I")


def _lock(fh) -> None:
    """Take the advisory lock (``flock``) a live recorder holds on its journal."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return
    with contextlib.suppress(OSError):
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)


def journal_in_use(path: str | os.PathLike[str]) -> bool:
    """Whether a running recorder (in any process) still holds the journal's lock."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return False
    try:
        fh = open(path, "rb")
    except OSError:
        return False
    with fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        except OSError:
            return False
        fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
    return False


def journal_path_for(path: str | os.PathLike[str]) -> pathlib.Path:
    """The journal that records into ``path`` use: ``<path>.journal`` beside it."""
    p = pathlib.Path(path)
    return p.with_name(p.name + ".journal")


class DemonstrationRecorder:
    """Record a demonstration live, keeping every sample if the process is interrupted.

    Parameters
    ----------
    path : str or PathLike
        The HDF5 file :meth:`close` writes (atomically).
    meta : dict, optional
        Demonstration metadata (``device``, ``notes`` ...; completed by
        :func:`falconlfd.demonstration.default_meta`).
    flush_samples : int
        Write the journal after at most this many new samples ...
    flush_interval : float
        ... or this many seconds (whichever comes first), default 50 samples / 50 ms.
    fsync_interval : float or None
        Also ask the OS to put the journal on disk at most this often (s); ``None``
        never (then only a crash of the whole machine can lose flushed samples).

    Notes
    -----
    :meth:`append` costs about a microsecond: it packs the sample into an in-memory
    buffer and, every ``flush_samples`` samples, hands the new bytes to the OS
    (``write``), so the samples survive the death of the process. Nothing touches HDF5
    until :meth:`close`. If the process dies, the journal ``<path>.journal`` stays
    behind; :func:`recover_recording` (or ``falconlfd recover``) turns it into a
    demonstration. Starting a new recording over an unrecovered journal is refused.

    Use it as a context manager: the recording is closed on exit, also when the block
    raises (including ``KeyboardInterrupt``); if closing fails the journal is kept.

    Examples
    --------
    >>> with DemonstrationRecorder("demo.h5", {"device": "Falcon 0"}) as rec:
    ...     for reading in readings:
    ...         rec.append(reading.t, reading.ticks, reading.buttons)
    >>> demo = rec.demonstration
    """

    def __init__(self, path: str | os.PathLike[str], meta: dict[str, Any] | None = None, *,
                 flush_samples: int = 50, flush_interval: float = 0.05,
                 fsync_interval: float | None = 1.0) -> None:
        self.path = pathlib.Path(path)
        self.journal_path = journal_path_for(self.path)
        if int(flush_samples) < 1:
            raise InputError(f"flush_samples must be >= 1, got {flush_samples!r}")
        if not (math.isfinite(flush_interval) and flush_interval > 0.0):
            raise InputError(f"flush_interval must be > 0 s, got {flush_interval!r}")
        if fsync_interval is not None and not (math.isfinite(fsync_interval) and fsync_interval >= 0.0):
            raise InputError(f"fsync_interval must be >= 0 s or None, got {fsync_interval!r}")
        meta = dict(meta or {})
        header = json.dumps({"schema_version": SCHEMA_VERSION, "record": _RECORD.format,
                             "record_size": _RECORD.size, "target": str(self.path), "started": _now(),
                             "software": f"falconlfd {__version__}", "meta": meta},
                            default=_json_default).encode()
        parent = self.path.parent if str(self.path.parent) else pathlib.Path(".")
        if not parent.is_dir():
            raise TrajectoryFileError(self.path, f"directory {parent} does not exist")
        try:
            self._fh = open(self.journal_path, "xb")
        except FileExistsError:
            raise TrajectoryFileError(
                self.journal_path, "an unfinished recording is here; recover it first "
                f"(falconlfd recover {self.journal_path}) or delete it") from None
        _lock(self._fh)  # held while this recorder lives: recover refuses a journal still recorded
        self._fh.write(JOURNAL_MAGIC + _HEADER_LEN.pack(len(header)) + header)
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.meta = meta
        self._buf = bytearray()
        self._written = 0
        self._n = 0
        self._n_flushed = 0
        self._last_t = -math.inf
        self._flush_samples = int(flush_samples)
        self._flush_interval = float(flush_interval)
        self._fsync_interval = fsync_interval
        self._last_flush = self._last_fsync = time.monotonic()
        self._closed = False
        self.demonstration: Demonstration | None = None

    @property
    def n_samples(self) -> int:
        """Samples appended so far."""
        return self._n

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` or :meth:`discard` has run."""
        return self._closed

    def append(self, t: float, ticks, buttons: int = 0) -> None:
        """Add one sample: time ``t`` (s, increasing), three encoder counts, button mask."""
        if self._closed:
            raise InputError("the recorder is closed")
        if not t > self._last_t:  # also rejects NaN
            raise InputError(f"sample times must increase: got t = {t!r} after {self._last_t!r}")
        try:
            self._buf += _RECORD.pack(t, ticks[0], ticks[1], ticks[2], buttons)
        except (struct.error, TypeError, IndexError) as exc:
            raise InputError(f"bad sample (t={t!r}, ticks={ticks!r}, buttons={buttons!r}): {exc}") from None
        self._last_t = t
        self._n += 1
        if self._n - self._n_flushed >= self._flush_samples:
            self.flush()
        elif time.monotonic() - self._last_flush >= self._flush_interval:
            self.flush()

    def flush(self, fsync: bool = False) -> None:
        """Hand the samples not yet written to the OS; ``fsync`` also forces them to disk."""
        if self._closed:
            return
        if self._written < len(self._buf):
            self._fh.write(memoryview(self._buf)[self._written:])
            self._fh.flush()
            self._written = len(self._buf)
            self._n_flushed = self._n
        now = time.monotonic()
        self._last_flush = now
        if fsync or (self._fsync_interval is not None and now - self._last_fsync >= self._fsync_interval):
            os.fsync(self._fh.fileno())
            self._last_fsync = now

    def close(self) -> Demonstration:
        """Write the demonstration file atomically, remove the journal, return the demonstration.

        Raises
        ------
        InputError
            With no samples (the empty journal is removed) or one sample; the journal is
            kept whenever there is something to keep and writing failed.
        """
        if self._closed:
            if self.demonstration is None:
                kept = (f"; its samples are in {self.journal_path}" if self.journal_path.exists() else "")
                raise InputError(f"the recorder was discarded or could not write {self.path}{kept}")
            return self.demonstration
        self.flush(fsync=True)
        if self._n == 0:
            self.discard()
            raise InputError(f"no samples were recorded for {self.path}")
        rec = np.frombuffer(bytes(self._buf), dtype=_RECORD_DTYPE)
        demo = Demonstration.from_ticks(rec["t"].copy(), rec["ticks"].astype(np.int64),
                                        rec["buttons"].astype(np.int64), self.meta)
        try:
            save_demonstration(demo, self.path)
        except BaseException:  # keep the journal, but no longer hold its lock: it can be recovered
            self._fh.close()
            self._closed = True
            raise
        self._fh.close()
        self._closed = True
        self.journal_path.unlink()
        self.demonstration = demo
        return demo

    def discard(self) -> None:
        """Stop without writing a file and delete the journal."""
        if not self._closed:
            self._fh.close()
            self._closed = True
            with contextlib.suppress(FileNotFoundError):
                self.journal_path.unlink()

    def __enter__(self) -> DemonstrationRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._closed:
            return False
        if exc is None:
            self.close()
            return False
        if self._n == 0:
            self.discard()
            return False
        try:
            self.close()
        except Exception as close_exc:  # keep the journal; report both
            if isinstance(exc, BaseException) and hasattr(exc, "add_note"):
                exc.add_note(f"the recording could not be closed ({close_exc}); its samples are in "
                             f"{self.journal_path} (falconlfd recover {self.journal_path})")
            self.flush(fsync=True)
        return False

    def __repr__(self) -> str:
        state = "closed" if self._closed else "recording"
        return f"DemonstrationRecorder({str(self.path)!r}, {self._n} samples, {state})"


def recover_recording(journal_path: str | os.PathLike[str]) -> Demonstration:
    """Read an interrupted recording's journal back as a demonstration.

    A partly written last record (the process died mid-write) is dropped. The journal is
    left in place: save the result (:func:`save_demonstration`) and then delete it, as
    ``falconlfd recover`` does. ``meta["recovered_from"]`` names the journal.

    Raises
    ------
    TrajectoryFileError
        Missing or unreadable journal, wrong magic or header, no complete sample, or
        samples a demonstration cannot hold (times not increasing ...).
    """
    p = pathlib.Path(journal_path)
    if p.is_dir():
        raise TrajectoryFileError(p, "is a directory, not a journal")
    if journal_in_use(p):
        raise TrajectoryFileError(p, "a recording is still writing to this journal (its recorder holds "
                                     "the lock); stop that recording first: it writes its own file")
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise TrajectoryFileError(p, "no such journal") from None
    except OSError as exc:
        raise TrajectoryFileError(p, f"cannot be read ({exc})") from None
    if not raw.startswith(JOURNAL_MAGIC) or len(raw) < len(JOURNAL_MAGIC) + _HEADER_LEN.size:
        raise TrajectoryFileError(p, "not a falconlfd recording journal (bad magic)")
    off = len(JOURNAL_MAGIC)
    (hlen,) = _HEADER_LEN.unpack_from(raw, off)
    off += _HEADER_LEN.size
    if hlen > len(raw) - off:
        raise TrajectoryFileError(p, f"journal header claims {hlen} bytes; the file holds {len(raw) - off}")
    try:
        header = json.loads(raw[off:off + hlen].decode())
    except (ValueError, UnicodeDecodeError):
        raise TrajectoryFileError(p, "journal header is damaged") from None
    if not isinstance(header, dict) or not isinstance(header.get("meta") or {}, dict):
        raise TrajectoryFileError(p, "journal header is damaged (not a JSON object with a 'meta' object)")
    if header.get("schema_version") != SCHEMA_VERSION or header.get("record_size") != _RECORD.size:
        raise TrajectoryFileError(p, f"journal schema {header.get('schema_version')!r} / record size "
                                     f"{header.get('record_size')!r} not supported")
    body = raw[off + hlen:]
    n = len(body) // _RECORD.size
    if n == 0:
        raise TrajectoryFileError(p, "holds no complete sample")
    rec = np.frombuffer(body[:n * _RECORD.size], dtype=_RECORD_DTYPE)
    t = rec["t"]
    if n >= 2 and np.all(np.isfinite(t)) and np.all(np.diff(t) > 0):
        span, step = float(t[-1] - t[0]), float(np.diff(t).min())
        if abs(float(t[0])) > 1e6 or span > MAX_SPAN or step < MIN_SPACING:
            raise TrajectoryFileError(p, f"journal sample times span {span:.6g} s from "
                                         f"{float(t[0]):.6g} s, outside what a recording holds "
                                         f"(at most {MAX_SPAN:g} s, samples at least {MIN_SPACING:g} s "
                                         "apart)")
    meta = dict(header.get("meta") or {})
    meta["recovered_from"] = str(p)
    notes = meta.get("notes")
    notes = notes if isinstance(notes, str) else ""
    meta["notes"] = (notes + " " if notes else "") + \
        f"recovered from an interrupted recording ({n} samples, started {header.get('started')})"
    try:
        return Demonstration.from_ticks(rec["t"].copy(), rec["ticks"].astype(np.int64),
                                        rec["buttons"].astype(np.int64), meta)
    except InputError as exc:
        raise TrajectoryFileError(p, str(exc)) from None
