"""Robustness study: the paper's replay over toys, mismatch, noise, seeds and plants, on dask.

``falconlfd study robustness --out DIR`` sweeps

* toys (grams) added at 1.5 s and removed at 5 s of the paper's trajectory,
* parameter mismatch: every dynamic parameter of the plant times a factor (the simulator's
  c_m, c_I, c_d, c_s, m; the MuJoCo model's link masses, rotor inertia, damping and
  friction),
* encoder noise (ticks RMS), seeds, plants (``sim``, ``mujoco``),
* with and without identification: the controllers use Table 1, or the parameters
  :func:`falconlfd.identification.identify` finds on that very plant (same mismatch, same
  noise) before the replay,

and replays with the adaptive controller and with computed torque on the same model.

Cases run on dask.distributed: a :class:`distributed.LocalCluster` on this machine's cores
by default, an existing scheduler with ``scheduler=ADDRESS``. Each identification and each
finished case is stored as a JSON file under ``DIR/cases`` and ``DIR/identified`` as soon
as it arrives, so an interrupted study resumes where it stopped. At the end ``DIR`` holds
``cases.csv`` (one row per case and controller), ``table.md`` (the issue's targets with the
measured worst cases) and the plots.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import itertools
import json
import math
import pathlib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from ._io import atomic_path
from .errors import InputError
from .units import GRAMS_PER_MASS_UNIT

__all__ = ["StudyGrid", "Case", "cases_of", "run_case", "identify_case", "run_study", "summarize",
           "TARGETS"]

PLANTS = ("sim", "mujoco")


@dataclass(frozen=True)
class StudyGrid:
    """The sweep. Every combination of the tuples is one case (per identification choice)."""

    toys: tuple[float, ...] = (0.0, 40.0, 80.0, 150.0)
    mismatch: tuple[float, ...] = (0.8, 1.0, 1.2)
    noise: tuple[float, ...] = (0.0, 0.5, 1.0)
    seeds: tuple[int, ...] = (0, 1)
    plants: tuple[str, ...] = PLANTS
    identified: tuple[bool, ...] = (False, True)
    identify_duration: float = 20.0

    def __post_init__(self) -> None:
        if not self.toys or any(not (math.isfinite(t) and 0 <= t <= 400) for t in self.toys):
            raise InputError(f"study toys must be grams in [0, 400], got {self.toys!r}")
        if not self.mismatch or any(not (0.5 <= f <= 1.5) for f in self.mismatch):
            raise InputError(f"study mismatch factors must be in [0.5, 1.5], got {self.mismatch!r}")
        if not self.noise or any(not (0 <= n <= 5) for n in self.noise):
            raise InputError(f"study noise must be in [0, 5] ticks RMS, got {self.noise!r}")
        bad = [p for p in self.plants if p not in PLANTS]
        if bad or not self.plants:
            raise InputError(f"study plants must be among {', '.join(PLANTS)}, got {self.plants!r}")
        if not self.seeds or not self.identified:
            raise InputError("a study needs at least one seed and one identification choice")
        if not (5.0 <= self.identify_duration <= 60.0):
            raise InputError(f"identify_duration must be in [5, 60] s, got {self.identify_duration!r}")


@dataclass(frozen=True)
class Case:
    """One replay setting."""

    plant: str
    toy_g: float
    mismatch: float
    noise: float
    seed: int
    identified: bool
    identify_duration: float = 20.0

    @property
    def key(self) -> str:
        d = json.dumps(asdict(self), sort_keys=True)
        return hashlib.sha1(d.encode()).hexdigest()[:16]

    @property
    def plant_key(self) -> str:
        """What identifies the plant (identification is shared by the toys)."""
        d = json.dumps([self.plant, self.mismatch, self.noise, self.seed, self.identify_duration])
        return hashlib.sha1(d.encode()).hexdigest()[:16]


def cases_of(grid: StudyGrid) -> list[Case]:
    return [Case(p, float(t), float(f), float(n), int(s), bool(i), float(grid.identify_duration))
            for p, i, n, f, t, s in itertools.product(grid.plants, grid.identified, grid.noise, grid.mismatch,
                                                      grid.toys, grid.seeds)]


# --------------------------------------------------------------------------------------
# one case (runs on a worker)
@functools.lru_cache(maxsize=8)
def _trajectory(seed: int):
    from .experiment import Scenario, _demonstrate

    return _demonstrate(Scenario(seed=seed))[2]


def _make_plant(case: Case, *, payload=None, start=None, seed: int | None = None):
    if case.plant == "sim":
        from .dynamics import PAPER_PARAMETERS
        from .sim import FalconSimulator, SimConfig

        f = case.mismatch
        p = PAPER_PARAMETERS
        params = replace(p, c_m=p.c_m * f, c_I=p.c_I * f, c_d=p.c_d * f, c_s=p.c_s * f, m=p.m * f)
        return FalconSimulator(SimConfig(params=params, noise_ticks=case.noise), payload=payload, seed=seed,
                               start=start)
    from .mujoco_plant import MujocoConfig, MujocoFalcon

    cfg = replace(MujocoConfig().scaled(case.mismatch), noise_ticks=case.noise)
    return MujocoFalcon(cfg, payload=payload, seed=seed, start=start)


def identify_case(case: Case) -> dict[str, Any]:
    """Identify the case's plant (its mismatch and noise); the parameters as a dict."""
    from .identification import IdentificationError, identify

    plant = _make_plant(case, seed=1000 + case.seed)
    try:
        res = identify(plant, duration=case.identify_duration, seed=case.seed)
    except IdentificationError as exc:
        return {"ok": False, "error": str(exc)}
    return {"ok": True, "params": asdict(res.params), "heldout_rms": res.heldout_rms,
            "table1_heldout_rms": res.table1_heldout_rms}


def _settle(t, est, truth, t0, t1):
    m = (t >= t0) & (t < t1)
    tol = np.maximum(0.1 * np.abs(truth[m]), 3.0)
    bad = np.abs(est[m] - truth[m]) > tol
    if not bad.any():
        return 0.0
    i = int(np.flatnonzero(bad)[-1])
    return None if i == int(m.sum()) - 1 else float(t[m][i + 1] - t0)


def run_case(case: Case, ident: dict | None = None) -> dict[str, Any]:
    """Replay the paper's trajectory on the case's plant with both controllers; metrics."""
    from .control import make_controller
    from .dynamics import PAPER_PARAMETERS, DynamicParameters
    from .loop import run_replay
    from .sim import PayloadSchedule

    traj = _trajectory(case.seed)
    t0 = float(traj.t[0])
    added, removed = 1.5, 5.0
    if case.identified:
        if not ident or not ident.get("ok"):
            why = str((ident or {}).get("error"))
            return {"case": asdict(case), "error": "identification refused: " + why}
        p = dict(ident["params"])
        p["phi"] = tuple(p["phi"])
        params = DynamicParameters(**p)
    else:
        params = PAPER_PARAMETERS
    out: dict[str, Any] = {"case": asdict(case), "controllers": {}}
    if ident:
        out["identification"] = {k: v for k, v in ident.items() if k != "params"}
    for name in ("adaptive", "computed_torque"):
        sched = (PayloadSchedule.toy(case.toy_g, t0 + added, t0 + removed) if case.toy_g > 0
                 else PayloadSchedule())
        plant = _make_plant(case, payload=sched, start=traj.start, seed=case.seed)
        ctrl = make_controller(name, params=params, points=traj.x)
        try:
            log = run_replay(plant, ctrl, traj, settle=0.5)
        except Exception as exc:  # a diverged or stopped case is a result, not a crash
            out["controllers"][name] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        k0 = log.start_index
        t = log.t[k0:] - t0
        err = np.linalg.norm(log.truth_x[k0:] - log.x_d[k0:], axis=1)
        tau = log.tau[k0:]
        m = {"rms_mm": float(np.sqrt(np.mean(err ** 2)) * 1e3), "max_mm": float(err.max() * 1e3),
             "torque_step_rms": float(np.sqrt(np.mean(np.diff(tau, axis=0) ** 2)))}
        if name == "adaptive":
            est = log.payload_estimate_g[k0:]
            toy = log.truth_payload[k0:] * GRAMS_PER_MASS_UNIT
            i_pre = max(int(np.searchsorted(t, added)) - 1, 0)
            i_toy = max(int(np.searchsorted(t, removed)) - 1, 0)
            m["unloaded_g"] = float(est[i_pre])
            m["toy_error_g"] = float(est[i_toy] - toy[i_toy]) if case.toy_g > 0 else float(est[i_toy])
            m["toy_rel_error"] = float(abs(est[i_toy] - toy[i_toy]) / case.toy_g) if case.toy_g > 0 else 0.0
            m["final_g"] = float(est[-1])
            m["settle_add_s"] = _settle(t, est, toy, added, removed) if case.toy_g > 0 else 0.0
            m["settle_remove_s"] = (_settle(t, est, toy, removed, float(t[-1]) + 1e-9) if case.toy_g > 0
                                    else 0.0)
            m["at_bound_s"] = float(np.count_nonzero(log.payload_flags[k0:] & 12) * log.dt)
        out["controllers"][name] = m
    return out


# --------------------------------------------------------------------------------------
# the study (runs on the client)
def _store(path: pathlib.Path, data: dict) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1, default=float) + "\n")


def _load(path: pathlib.Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # missing or torn: recompute


def _ignoring_sigint(start):
    """``start()`` with SIGINT ignored (from the main thread; nothing otherwise). Used to start
    the local cluster, whose worker processes inherit the ignored SIGINT, and to shut it down
    (a second Ctrl-C then would leave it half closed, with a traceback)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return start()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return start()
    finally:
        signal.signal(signal.SIGINT, old)


def _holding_signals(start):
    """``start()`` with SIGINT ignored and SIGTERM and SIGHUP held: return ``(result, signum)``,
    ``signum`` the first SIGTERM or SIGHUP that came meanwhile (or None), for the caller to raise
    again (:func:`signal.raise_signal`: the handler that was there, the CLI's clean exit) once it
    can shut down what ``start`` made. Used to start the local cluster: its worker processes
    inherit the ignored SIGINT (a terminal's Ctrl-C goes to the whole process group; they died
    mid-start with pages of tracebacks), so a Ctrl-C in the few seconds of the start is not seen
    (press it again). A SIGTERM there raised inside the cluster's start and left it half made: a
    traceback at exit (``AssertionError: Status.init`` from distributed's ``close_clusters``).
    SIGTERM is held by a handler, not blocked (the processes started meanwhile get the default
    handler, as before; the nannies stop their workers with it). A signal ignored already stays
    ignored. From the main thread only (else ``start()`` as it is)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return start(), None
    held: list[int] = []
    sigs = [s for s in (getattr(signal, n, None) for n in ("SIGTERM", "SIGHUP"))
            if s is not None and signal.getsignal(s) is not signal.SIG_IGN]
    old = {s: signal.signal(s, lambda signum, frame: held.append(signum)) for s in sigs}
    try:
        result = _ignoring_sigint(start)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return result, (held[0] if held else None)


class _NoHeartbeatLossAtShutdown:
    """Logging filter for a local worker: drops the error (with a page of traceback) a worker
    logs when its heartbeat finds the scheduler gone. The study closes the scheduler as it ends
    or is interrupted, and a worker whose heartbeat came due in between printed it on the
    user's terminal (1 interrupted study in 10 in the test)."""

    def filter(self, record) -> bool:
        return not record.getMessage().startswith("Failed to communicate with scheduler during heartbeat")


def _quiet_worker_logs() -> None:
    """Run on each worker of the local cluster: a case still running when the study ends or is
    interrupted is cancelled as the cluster closes, which each worker logged as a warning with
    the task's coroutine; that is expected, so those workers log errors only there. A lost
    heartbeat as the scheduler closes is not logged either (:class:`_NoHeartbeatLossAtShutdown`)."""
    import logging
    import signal
    import threading

    logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
    worker_log = logging.getLogger("distributed.worker")
    if not any(isinstance(f, _NoHeartbeatLossAtShutdown) for f in worker_log.filters):
        worker_log.addFilter(_NoHeartbeatLossAtShutdown())
    if threading.current_thread() is threading.main_thread():  # (inherited already; a restarted worker too)
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C is for the study, not its cases


def _shut_down(client, cluster) -> None:
    """Close the client and the cluster, without the scheduler's and nannies' shutdown chatter
    (a worker still in a case when the study ends or is interrupted is killed: expected)."""
    import logging

    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        # a second Ctrl-C while the workers end (a case in compiled code takes up to the
        # nannies' 4 s) would leave the cluster half closed with a traceback: not taken here
        _ignoring_sigint(lambda: (client.close(), cluster.close(timeout=20) if cluster is not None else None))
    finally:
        log.setLevel(level)


def run_study(grid: StudyGrid, out: str | pathlib.Path, *, scheduler: str | None = None,
              workers: int | None = None, progress: Callable[[int, int], None] | None = None,
              plots: bool = True) -> dict[str, Any]:
    """Run (or resume) the study into ``out``; return :func:`summarize`'s result.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running dask scheduler; default a LocalCluster of ``workers``
        processes (default: this machine's cores), one thread each.
    progress : callable, optional
        ``progress(done, total)`` as cases finish (stored ones count as done).
    """
    from distributed import Client, LocalCluster, as_completed

    out = pathlib.Path(out)
    (out / "cases").mkdir(parents=True, exist_ok=True)
    (out / "identified").mkdir(parents=True, exist_ok=True)
    _store(out / "grid.json", asdict(grid))
    cases = cases_of(grid)
    results: dict[str, dict] = {}
    for c in cases:
        r = _load(out / "cases" / f"{c.key}.json")
        if r is not None:
            results[c.key] = r
    todo = [c for c in cases if c.key not in results]
    total = len(cases)
    if progress:
        progress(total - len(todo), total)
    if todo:
        import os

        cluster = None
        if scheduler is None:
            n = workers or max(os.cpu_count() or 1, 1)

            def start():
                c = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0")
                cl = Client(c)
                cl.run(_quiet_worker_logs)
                return c, cl

            # a terminal's Ctrl-C goes to the whole process group: workers spawned while SIGINT
            # is ignored inherit that (they died mid-case with pages of tracebacks); one pressed
            # in the few seconds of the start is not seen (press it again), one later is this
            # process's alone, and its shutdown is quiet; a SIGTERM in the start is held and
            # raised once the cluster exists, inside the try that shuts it down
            (cluster, client), held = _holding_signals(start)
        else:
            client, held = Client(scheduler), None
        try:
            if held is not None:
                import signal

                signal.raise_signal(held)  # the handler that was there (the CLI's: KeyboardInterrupt)
            idents: dict[str, Any] = {}
            for c in todo:
                if c.identified and c.plant_key not in idents:
                    stored = _load(out / "identified" / f"{c.plant_key}.json")
                    idents[c.plant_key] = stored if stored is not None else client.submit(
                        identify_case, c, key=f"identify-{c.plant_key}", pure=False)
            futures = {}
            for c in todo:
                ident = idents.get(c.plant_key) if c.identified else None
                futures[client.submit(run_case, c, ident, key=f"case-{c.key}", pure=False)] = c
            stored_idents = set()
            done = total - len(todo)
            for fut in as_completed(list(futures)):
                c = futures[fut]
                r = fut.result()
                _store(out / "cases" / f"{c.key}.json", r)
                if c.identified and c.plant_key not in stored_idents:
                    ident = idents[c.plant_key]
                    val = ident.result() if hasattr(ident, "result") else ident
                    _store(out / "identified" / f"{c.plant_key}.json", val)
                    stored_idents.add(c.plant_key)
                results[c.key] = r
                done += 1
                if progress:
                    progress(done, total)
        finally:
            _shut_down(client, cluster)
    summary = summarize([results[c.key] for c in cases], out)
    if plots:
        _plots([results[c.key] for c in cases], out)
    return summary


# --------------------------------------------------------------------------------------
# table and plots
#: The issue's targets: (name, condition on the case, metric, limit, what).
TARGETS = (
    ("adaptive RMS <= 0.5 mm", "noise<=0.5", "adaptive", "rms_mm", 0.5),
    ("adaptive max <= 2 mm", "noise<=0.5", "adaptive", "max_mm", 2.0),
    ("toy within 10 % or 3 g (end of toy phase)", "noise<=0.5", "adaptive", "toy_ok", 1.0),
    ("toy within 10 % or 3 g within 1.5 s of each change", "noise<=0.5", "adaptive", "settle_ok", 1.0),
    ("unloaded estimate within 3 g", "noise<=0.5", "adaptive", "abs_unloaded_g", 3.0),
    ("at 1 tick: toy within 20 %", "noise==1", "adaptive", "toy_ok20", 1.0),
    ("at 1 tick: torque change per step < 200 counts RMS", "noise==1", "adaptive", "torque_step_rms", 200.0),
)


def _rows(results: Sequence[dict]) -> list[dict]:
    rows = []
    for r in results:
        c = r["case"]
        for name, m in r.get("controllers", {}).items():
            row = {**c, "controller": name, **m}
            if "error" in r:
                row["error"] = r["error"]
            if name == "adaptive" and "toy_error_g" in m:
                tol = max(0.1 * c["toy_g"], 3.0)
                row["abs_unloaded_g"] = abs(m["unloaded_g"])
                row["toy_ok"] = 1.0 if abs(m["toy_error_g"]) <= tol else 0.0
                row["toy_ok20"] = 1.0 if abs(m["toy_error_g"]) <= max(0.2 * c["toy_g"], 3.0) else 0.0
                sa, sr = m["settle_add_s"], m["settle_remove_s"]
                settled = sa is not None and sa <= 1.5 and sr is not None and sr <= 1.5
                row["settle_ok"] = 1.0 if settled else 0.0
            rows.append(row)
        if "error" in r and not r.get("controllers"):
            rows.append({**c, "controller": "-", "error": r["error"]})
    return rows


def _select(rows, cond: str):
    if cond == "noise<=0.5":
        return [r for r in rows if r["noise"] <= 0.5 + 1e-9]
    return [r for r in rows if abs(r["noise"] - 1.0) < 1e-9]


def summarize(results: Sequence[dict], out: pathlib.Path | None = None) -> dict[str, Any]:
    """``cases.csv`` and ``table.md``: per plant and identification choice, the worst case of
    each target metric (and how many cases meet it), with computed torque beside."""
    rows = _rows(results)
    table = []
    groups = sorted({(r["plant"], r["identified"]) for r in rows})
    for plant, ident in groups:
        g = [r for r in rows if r["plant"] == plant and r["identified"] == ident]
        for label, cond, ctrl, metric, limit in TARGETS:
            sel = [r for r in _select(g, cond) if r["controller"] == ctrl and metric in r]
            if not sel:
                continue
            vals = np.array([float(r[metric]) for r in sel])
            if metric.endswith("_ok") or metric.endswith("ok20"):
                met = int(vals.sum())
                worst = f"{met}/{len(vals)} cases"
                ok = met == len(vals)
            else:
                met = int(np.count_nonzero(vals <= limit))
                worst = f"{vals.max():.3g} (median {np.median(vals):.3g})"
                ok = met == len(vals)
            table.append({"plant": plant, "model": "identified" if ident else "Table 1", "target": label,
                          "measured": worst, "met": f"{met}/{len(vals)}", "ok": ok})
        ct = [r for r in _select(g, "noise<=0.5") if r["controller"] == "computed_torque" and "rms_mm" in r]
        if ct:
            table.append({"plant": plant, "model": "identified" if ident else "Table 1",
                          "target": "computed torque, same model: RMS (mm), max (mm)",
                          "measured": (f"{max(r['rms_mm'] for r in ct):.3g}, "
                                       f"{max(r['max_mm'] for r in ct):.3g}"),
                          "met": "-", "ok": None})
    errors = [r for r in rows if "error" in r]
    summary = {"rows": rows, "table": table, "errors": len(errors)}
    if out is not None:
        out = pathlib.Path(out)
        keys = sorted({k for r in rows for k in r})
        with atomic_path(out / "cases.csv") as tmp, open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            for r in rows:
                w.writerow(r)
        lines = ["| plant | model | target | worst case measured | cases meeting it |",
                 "| --- | --- | --- | --- | --- |"]
        for t in table:
            lines.append(f"| {t['plant']} | {t['model']} | {t['target']} | {t['measured']} | {t['met']} |")
        if errors:
            lines.append("")
            lines.append(f"{len(errors)} case rows ended in an error (see cases.csv).")
        with atomic_path(out / "table.md") as tmp:
            tmp.write_text("\n".join(lines) + "\n")
    return summary


def _plots(results: Sequence[dict], out: pathlib.Path) -> list[pathlib.Path]:
    from .figures import _plt, _save

    plt = _plt()
    rows = [r for r in _rows(results) if r["controller"] == "adaptive" and "rms_mm" in r]
    files = []
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for (plant, ident), marker in zip(sorted({(r["plant"], r["identified"]) for r in rows}), "os^v",
                                      strict=False):
        g = [r for r in rows if r["plant"] == plant and r["identified"] == ident]
        lab = f"{plant}, {'identified' if ident else 'Table 1'}"
        noise = sorted({r["noise"] for r in g})
        axes[0].plot(noise, [max(r["rms_mm"] for r in g if r["noise"] == n) for n in noise], marker=marker,
                     label=lab)
        axes[1].plot(noise, [max(abs(r["toy_error_g"]) for r in g if r["noise"] == n) for n in noise],
                     marker=marker, label=lab)
        axes[2].plot(noise, [max(r["torque_step_rms"] for r in g if r["noise"] == n) for n in noise],
                     marker=marker, label=lab)
    axes[0].set_ylabel("worst RMS position error (mm)")
    axes[1].set_ylabel("worst |toy estimate error| (g)")
    axes[2].set_ylabel("worst torque change per step (counts RMS)")
    for ax in axes:
        ax.set_xlabel("encoder noise (ticks RMS)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Adaptive controller: worst case over toys, mismatch and seeds")
    fig.tight_layout()
    files.append(_save(fig, out / "robustness_noise.png"))
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4))
    for (plant, ident), marker in zip(sorted({(r["plant"], r["identified"]) for r in rows}), "os^v",
                                      strict=False):
        g = [r for r in rows if r["plant"] == plant and r["identified"] == ident and r["noise"] <= 0.5]
        ax.scatter([r["toy_g"] + (2 if ident else -2) for r in g], [r["toy_error_g"] for r in g],
                   marker=marker, s=14, label=f"{plant}, {'identified' if ident else 'Table 1'}")
    ax.set_xlabel("toy (g)")
    ax.set_ylabel("toy estimate error at the end of the toy phase (g)")
    ax.axhline(0, color="k", lw=0.6)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Toy estimate, noise up to 0.5 tick")
    fig.tight_layout()
    files.append(_save(fig, out / "robustness_toys.png"))
    plt.close(fig)
    return files
