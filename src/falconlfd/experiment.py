"""The paper's experiment (section V), reproduced without hardware, with numbers.

Pipeline: a scripted demonstration from (0.005, -0.052, 0.108) to (0, 0.05, 0.14) m
without a toy (minimum-jerk reach with tremor, quantised encoder ticks), the automatic
smoothing-spline fit (rest to rest), then a replay of the fitted trajectory with each
controller in the simulator while a toy is added at 1.5 s and removed at 5 s.

Metrics (``metrics.json``), per controller, measured on the simulator's true state against
the demonstrated (fitted) trajectory over the whole replay:

* ``rms_position_error_m``, ``max_position_error_m``, ``rms_velocity_error_m_s``;
* ``rms_position_error_measured_m``: the same from the controller's own position estimate
  (what a real Falcon would report, including the encoder quantisation);
* ``rms_velocity_estimate_error_m_s``: the controller's velocity estimate (FOAW) against
  the true velocity, beside ``rms_velocity_difference_error_m_s``, plain differencing of
  the same measured positions;
* for the adaptive controller, ``mass_settle_time_s``: after each payload change, the time
  from which the mass estimate ``m_hat = gamma_hat m_bar`` stays within 5 % of the true
  effector mass (Table 1's m plus the toy) until the next change or the end (``null`` if
  it is outside the band at the end); ``mass_first_within_5pct_s``: when it first enters
  that band; and ``mass_error_end_of_phase``: the relative error of ``m_hat`` at the end of
  each phase (before the toy, with the toy, after it).

The same seed gives the same ``metrics.json`` (the simulation is deterministic given the
seed); wall-clock timings go to ``timings.json`` beside it.
"""

from __future__ import annotations

import itertools
import json
import math
import pathlib
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ._io import atomic_path
from .control import CONTROLLERS, make_controller
from .control.controllers import DEFAULT_DEAD_ZONE, DEFAULT_LAMBDA, DEFAULT_RATE_FILTER_HZ, DEFAULT_REST_SPEED
from .dynamics import PAPER_PARAMETERS, DynamicParameters
from .errors import InputError
from .sim import FalconSimulator, PayloadSchedule, SimConfig
from .units import GRAMS_PER_MASS_UNIT

__all__ = ["Scenario", "ControllerRun", "ExperimentResult", "run_experiment", "settle_time",
           "REPLAY_CONTROLLERS"]

#: Controllers the experiment can replay with (gravity compensation does not track).
REPLAY_CONTROLLERS = tuple(c for c in CONTROLLERS if c != "gravity")


@dataclass(frozen=True)
class Scenario:
    """Everything that defines one run of the paper's experiment.

    Gains default to the paper's (K_d = 20 I) and this package's documented choices
    (Lambda, friction compensation, the rate filter, the hold at rest, and the payload
    range from the torque limit over the trajectory: ``m_bar``, ``gamma0`` and ``k`` None
    take the controller's defaults, docs/control.md). ``params`` is the controllers' model
    (None: Table 1; a device profile's or an identification's parameters otherwise).
    """

    start: tuple[float, float, float] = (0.005, -0.052, 0.108)
    end: tuple[float, float, float] = (0.0, 0.05, 0.14)
    reach_duration: float = 7.0
    idle: float = 0.5
    tremor_mm: float = 0.05
    toy_grams: float = 40.0
    toy_added: float = 1.5
    toy_removed: float | None = 5.0
    toy_ramp: float = 0.0
    settle: float = 0.5
    controllers: tuple[str, ...] = ("adaptive", "computed_torque", "pd")
    Lambda: float = DEFAULT_LAMBDA
    K_d: float = 20.0
    k: float | None = None
    gamma0: float | None = None
    m_bar: float | None = None
    max_toy_grams: float | None = None
    rate_filter_hz: float = DEFAULT_RATE_FILTER_HZ
    rest_speed: float = DEFAULT_REST_SPEED
    params: DynamicParameters | None = None
    law: str = "consistent"
    dead_zone: float = DEFAULT_DEAD_ZONE
    friction_eps: float = 0.05
    friction_correction_eps: float | None = 0.1
    friction_compensation: str = "blended"
    estimator: str = "foaw"
    sim: SimConfig = field(default_factory=SimConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        bad = [c for c in self.controllers if c not in REPLAY_CONTROLLERS]
        if bad or not self.controllers or len(set(self.controllers)) != len(self.controllers):
            raise InputError(f"controllers must be a non-empty selection of {', '.join(REPLAY_CONTROLLERS)}, "
                             f"each once, got {', '.join(self.controllers) or 'none'}")
        if not (math.isfinite(self.Lambda) and self.Lambda > 0):
            raise InputError(f"Lambda must be a positive rate (1/s), got {self.Lambda!r}")
        if not (self.toy_grams >= 0 and math.isfinite(self.toy_grams)):
            raise InputError(f"toy mass must be a non-negative number of grams, got {self.toy_grams!r}")
        m0 = (self.params or PAPER_PARAMETERS).m
        if self.m_bar is not None and self.toy_grams / GRAMS_PER_MASS_UNIT + m0 > self.m_bar:
            raise InputError(f"a {self.toy_grams:g} g toy exceeds m_bar = {self.m_bar:g} mass units "
                             f"({self.m_bar * GRAMS_PER_MASS_UNIT:g} g including the effector): raise m_bar")
        if self.max_toy_grams is not None and self.toy_grams > self.max_toy_grams:
            raise InputError(f"a {self.toy_grams:g} g toy exceeds --max-toy-grams {self.max_toy_grams:g}")
        if self.toy_removed is not None and self.toy_removed <= self.toy_added:
            raise InputError(f"the toy must be removed after it is added, got added at {self.toy_added} s "
                             f"and removed at {self.toy_removed} s")
        if self.reach_duration <= 0 or self.idle < 0 or self.settle < 0:
            raise InputError("reach_duration must be positive, idle and settle non-negative")

    def payload(self) -> PayloadSchedule:
        return PayloadSchedule.toy(self.toy_grams, self.toy_added, self.toy_removed, ramp=self.toy_ramp)

    def controller_options(self, name: str, points=None) -> dict[str, Any]:
        """Options of :func:`~falconlfd.control.make_controller` (``points``: the trajectory's
        positions, for the payload range)."""
        base = {"params": self.params or PAPER_PARAMETERS}
        if name == "pd":
            return {**base, "estimator": self.estimator}
        return {**base, "Lambda": self.Lambda, "K_d": self.K_d, "k": self.k, "gamma0": self.gamma0,
                "m_bar": self.m_bar, "max_toy_grams": self.max_toy_grams, "points": points,
                "rate_filter_hz": self.rate_filter_hz, "rest_speed": self.rest_speed,
                "law": self.law, "dead_zone": self.dead_zone,
                "friction_eps": self.friction_eps, "friction_correction_eps": self.friction_correction_eps,
                "friction": self.friction_compensation,
                "estimator": self.estimator}

    def settings(self) -> dict[str, Any]:
        d = asdict(self)
        d["sim"] = {k: v for k, v in asdict(self.sim).items() if k != "params"}
        d["sim"]["params"] = asdict(self.sim.params)  # before any mismatch is drawn
        d["payload_schedule"] = self.payload().describe()
        d["params"] = asdict(self.params) if self.params is not None else "Table 1"
        d["units"] = {"Lambda": "1/s", "K_d": "count s/m^2", "m_bar": "mass unit (0.1 g)",
                      "toy_grams": "g", "times": "s"}
        return d


@dataclass
class ControllerRun:
    """One replay: its log and metrics."""

    name: str
    log: Any
    metrics: dict[str, Any]


@dataclass
class ExperimentResult:
    scenario: Scenario
    demonstration: Any
    truth: Any
    trajectory: Any
    runs: dict[str, ControllerRun]
    timings: dict[str, float]
    m_true: float
    plant_params: Any = None
    files: list[pathlib.Path] = field(default_factory=list)

    def metrics(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario.settings(),
            "trajectory": {"duration_s": float(self.trajectory.duration),
                           "samples": int(len(self.trajectory.t)),
                           "smoothing": _jsonable(self.trajectory.meta.get("smoothing"))},
            "plant_parameters": asdict(self.plant_params) if self.plant_params is not None else None,
            "controllers": {n: r.metrics for n, r in self.runs.items()},
        }


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def settle_time(t: np.ndarray, estimate: np.ndarray, truth: np.ndarray, t_change: float, t_end: float,
                tol: float = 0.05) -> float | None:
    """Time after ``t_change`` from which ``estimate`` stays within ``tol`` (relative) of
    ``truth`` until ``t_end``; None if it is outside the band at ``t_end``."""
    m = (t >= t_change) & (t < t_end)
    if not np.any(m):
        return None
    tt = t[m]
    bad = np.abs(estimate[m] - truth[m]) > tol * np.abs(truth[m])
    if not bad.any():
        return 0.0
    i = int(np.flatnonzero(bad)[-1])
    if i == len(tt) - 1:
        return None
    return float(tt[i + 1] - t_change)


def first_within(t: np.ndarray, estimate: np.ndarray, truth: np.ndarray, t_change: float, t_end: float,
                 tol: float = 0.05) -> float | None:
    """Time after ``t_change`` at which ``estimate`` first comes within ``tol`` of ``truth``."""
    m = (t >= t_change) & (t < t_end)
    ok = np.abs(estimate[m] - truth[m]) <= tol * np.abs(truth[m])
    return float(t[m][np.argmax(ok)] - t_change) if ok.any() else None


def _metrics(name: str, log, scenario: Scenario, m_true_base: float, ctrl=None) -> dict[str, Any]:
    k0 = int(getattr(log, "start_index", 0))
    t = np.asarray(log.t)[k0:]
    x = np.asarray(log.truth_x)[k0:]
    v = np.asarray(log.truth_v)[k0:]
    x_d = np.asarray(log.x_d)[k0:]
    xd_d = np.asarray(log.xd_d)[k0:]
    x_est = np.asarray(log.x)[k0:]
    err = np.linalg.norm(x - x_d, axis=1)
    verr = np.linalg.norm(v - xd_d, axis=1)
    # the controller's velocity estimate, and plain differencing of the same measured positions
    v_est = np.asarray(log.v)[k0:]
    v_diff = np.diff(x_est, axis=0) / np.diff(t)[:, None]
    out: dict[str, Any] = {
        "rms_position_error_m": float(np.sqrt(np.mean(err ** 2))),
        "max_position_error_m": float(err.max()),
        "rms_velocity_error_m_s": float(np.sqrt(np.mean(verr ** 2))),
        "rms_position_error_measured_m": float(np.sqrt(np.mean(np.linalg.norm(x_est - x_d, axis=1) ** 2))),
        "rms_velocity_estimate_error_m_s": float(np.sqrt(np.mean(np.sum((v_est - v) ** 2, axis=1)))),
        "rms_velocity_difference_error_m_s": float(np.sqrt(np.mean(np.sum((v_diff - v[1:]) ** 2, axis=1)))),
        "max_torque_counts": float(np.abs(np.asarray(log.tau)[k0:]).max()),
        "rms_torque_step_counts": float(np.sqrt(np.mean(np.diff(np.asarray(log.tau)[k0:], axis=0) ** 2))),
    }
    if name == "adaptive":
        m_hat = np.asarray(log.m_hat)[k0:]
        m_true = m_true_base + np.asarray(log.truth_payload)[k0:]
        changes = [scenario.toy_added] + ([scenario.toy_removed] if scenario.toy_removed is not None else [])
        bounds = [*changes, float(t[-1]) + 1e-9]
        out["mass_settle_time_s"] = [settle_time(t, m_hat, m_true, a, b)
                                     for a, b in itertools.pairwise(bounds)]
        out["mass_first_within_5pct_s"] = [first_within(t, m_hat, m_true, a, b)
                                           for a, b in itertools.pairwise(bounds)]
        ends = [*changes, float(t[-1])]
        phase_err = []
        for te in ends:
            i = max(int(np.searchsorted(t, te)) - 1, 0)
            phase_err.append(float(abs(m_hat[i] - m_true[i]) / m_true[i]))
        out["mass_error_end_of_phase"] = phase_err
        out["mass_phases"] = ["before toy", "with toy", "after toy"][: len(phase_err)]
        out["gamma_hat_final"] = float(np.asarray(log.gamma_hat)[-1])
        from .loop.runlog import bound_message, time_at_bounds

        lo = getattr(ctrl, "gamma_lo", 0.0) if ctrl is not None else 0.0
        bound = time_at_bounds(np.asarray(log.gamma_hat)[k0:], log.dt, lo=lo, hi=1.0, t=t)
        bound["message"] = bound_message(bound, lo=lo, hi=1.0)
        out["gamma_hat_at_bound"] = bound
        m_bar = ctrl.m_bar if ctrl is not None else scenario.m_bar
        out["gamma_true_final"] = float(m_true[-1] / m_bar)
        out.update(_gram_metrics(t, log, k0, changes, float(t[-1]), ctrl))
    return out


def _gram_metrics(t, log, k0: int, changes, t_end: float, ctrl) -> dict[str, Any]:
    """The payload estimate in grams of toy: at the end of each phase, against the true toy,
    the settling (within 10 % or 3 g) after each change, and the time at a bound."""
    est = np.asarray(log.payload_estimate_g)[k0:]
    toy = np.asarray(log.truth_payload)[k0:] * GRAMS_PER_MASS_UNIT
    flags = np.asarray(log.payload_flags)[k0:]
    bounds = [*changes, t_end + 1e-9]
    ends = [*changes, t_end]
    at_end, err_end = [], []
    for te in ends:
        i = max(int(np.searchsorted(t, te)) - 1, 0)
        at_end.append(float(est[i]))
        err_end.append(float(est[i] - toy[i]))
    tol = np.maximum(0.1 * np.abs(toy), 3.0)
    settle = []
    for a, b in itertools.pairwise(bounds):
        m = (t >= a) & (t < b)
        bad = np.abs(est[m] - toy[m]) > tol[m]
        if not bad.any():
            settle.append(0.0)
        else:
            i = int(np.flatnonzero(bad)[-1])
            settle.append(None if i == int(m.sum()) - 1 else float(t[m][i + 1] - a))
    out = {"payload_estimate_g_end_of_phase": at_end, "payload_error_g_end_of_phase": err_end,
           "payload_settle_10pct_or_3g_s": settle,
           "payload_at_bound_s": float(np.count_nonzero(flags & 12) * log.dt),
           "payload_uncertain_s": float(np.count_nonzero(flags & 2) * log.dt)}
    if ctrl is not None and hasattr(ctrl, "max_toy_grams"):
        out["max_toy_grams"] = float(ctrl.max_toy_grams)
    return out


def _demonstrate(scenario: Scenario):
    from .demonstrator import MinimumJerkReach, scripted_demonstration
    from .fitting import fit_trajectory

    reach = MinimumJerkReach(scenario.start, scenario.end, scenario.reach_duration, t_start=scenario.idle,
                             tremor_amplitude=scenario.tremor_mm * 1e-3, seed=scenario.seed)
    demo, truth = scripted_demonstration(reach, idle_before=scenario.idle, idle_after=scenario.idle,
                                         seed=scenario.seed)
    traj = fit_trajectory(demo, rest_to_rest=True)
    return demo, truth, traj


def run_experiment(scenario: Scenario | None = None, out: str | pathlib.Path | None = None, *,
                   figures: bool = True, progress: Callable[[str, float], None] | None = None
                   ) -> ExperimentResult:
    """Run the whole pipeline; write ``metrics.json``, the figures and the data to ``out``.

    ``progress(stage, fraction)`` is called as the replays advance (for a progress bar).
    """
    from .loop import run_replay

    scenario = scenario or Scenario()
    if out is not None:
        out = pathlib.Path(out)
        if out.exists() and not out.is_dir():
            raise InputError(f"output {out} exists and is not a directory")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    demo, truth, traj = _demonstrate(scenario)
    timings["demonstration_and_fit"] = time.perf_counter() - t0
    run_end = float(traj.duration) + scenario.settle
    for what, t_toy in (("added", scenario.toy_added), ("removed", scenario.toy_removed)):
        if t_toy is not None and t_toy > run_end:
            raise InputError(f"the toy is {what} at {t_toy:g} s, after the replay ends ({run_end:.3f} s of "
                             "trajectory and settling)")
    runs: dict[str, ControllerRun] = {}
    t_sim = time.perf_counter()
    n_total = len(scenario.controllers)
    for i, name in enumerate(scenario.controllers):
        sim = FalconSimulator(scenario.sim, payload=scenario.payload(), seed=scenario.seed, start=traj.start)
        ctrl = make_controller(name, **scenario.controller_options(name, points=traj.x))
        top = getattr(ctrl, "max_toy_grams", None)
        if top is not None and scenario.toy_grams > top + 1e-9:
            raise InputError(f"a {scenario.toy_grams:g} g toy is heavier than the {top:.0f} g the torque "
                             "limit holds on this trajectory with the margin (docs/control.md); choose a "
                             "lighter toy or set --max-toy-grams")
        n_rows = int(round((traj.duration + scenario.settle) / sim.dt)) + 1
        cb = None
        if progress is not None:
            every = max(n_rows // 50, 1)

            def cb(log, k, _i=i, _every=every, _n=n_rows):
                if k % _every == 0:
                    progress("replay", (_i + min(k / _n, 1.0)) / n_total)

        tw = time.perf_counter()
        log = run_replay(sim, ctrl, traj, approach=None, settle=scenario.settle, on_cycle=cb)
        timings[f"replay_{name}"] = time.perf_counter() - tw
        runs[name] = ControllerRun(name, log, _metrics(name, log, scenario, sim.true_params.m, ctrl))
    timings["simulations"] = time.perf_counter() - t_sim
    timings["simulated_time_per_controller"] = float(traj.duration + scenario.settle)
    result = ExperimentResult(scenario, demo, truth, traj, runs, timings, m_true=sim.true_params.m,
                              plant_params=sim.true_params)
    if progress is not None:
        progress("replay", 1.0)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)  # only now: a run refused earlier leaves nothing behind
        _write(result, out, figures)
    timings["total"] = time.perf_counter() - t0
    if out is not None:
        _write_metrics(result, pathlib.Path(out))
    return result


def _write_metrics(result: ExperimentResult, out: pathlib.Path) -> None:
    """``metrics.json`` (deterministic for a seed) and ``timings.json`` (wall times, which vary)."""
    for name, data in (("metrics.json", result.metrics()), ("timings.json", {"wall_s": result.timings})):
        path = out / name
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(_jsonable(data), indent=2) + "\n")
        if path not in result.files:
            result.files.append(path)


def _write(result: ExperimentResult, out: pathlib.Path, figures: bool) -> None:
    from .storage import save_demonstration, save_trajectory

    t = time.perf_counter()
    save_demonstration(result.demonstration, out / "demonstration.h5")
    save_trajectory(result.trajectory, out / "trajectory.h5")
    result.files += [out / "demonstration.h5", out / "trajectory.h5"]
    for name, run in result.runs.items():
        p = out / f"run_{name}.h5"
        run.log.save(p)
        result.files.append(p)
    result.timings["data_files"] = time.perf_counter() - t
    if figures:
        from .figures import paper_figures

        t = time.perf_counter()
        result.files += paper_figures(result.trajectory, {n: r.log for n, r in result.runs.items()}, out,
                                      m_bar=result.scenario.m_bar, m_true=result.m_true,
                                      events=_events(result.scenario))
        result.timings["figures"] = time.perf_counter() - t


def _events(s: Scenario) -> list[tuple[float, str]]:
    ev = [(s.toy_added, f"+{s.toy_grams:g} g")]
    if s.toy_removed is not None:
        ev.append((s.toy_removed, f"-{s.toy_grams:g} g"))
    return ev


def summary_rows(result: ExperimentResult) -> list[list[str]]:
    """Rows of the terminal table: controller, RMS/max position error, RMS velocity error,
    settle times and end-of-phase mass errors."""
    rows = []
    for name, run in result.runs.items():
        m = run.metrics
        settle = m.get("mass_settle_time_s")
        phase = m.get("mass_error_end_of_phase")
        rows.append([
            name,
            f"{m['rms_position_error_m'] * 1e3:.3f}",
            f"{m['max_position_error_m'] * 1e3:.3f}",
            f"{m['rms_velocity_error_m_s'] * 1e3:.2f}",
            ", ".join("never" if s is None else f"{s:.2f}" for s in settle) if settle else "-",
            ", ".join(f"{100 * e:.1f}" for e in phase) if phase else "-",
        ])
    return rows


def controllers_from_text(text: str) -> tuple[str, ...]:
    """The controllers of ``--controllers``: each known, each once."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in REPLAY_CONTROLLERS]
    if bad or not names:
        raise InputError(f"--controllers {text!r}: expected a comma-separated selection of "
                         f"{', '.join(REPLAY_CONTROLLERS)}")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError(f"--controllers {text!r} names {', '.join(twice)} more than once; give each "
                         "controller once")
    return names


def output_names(controllers, figures: bool) -> list[str]:
    """The files :func:`run_experiment` writes into its directory."""
    from .figures import PAPER_FIGURES

    names = ["metrics.json", "timings.json", "demonstration.h5", "trajectory.h5"]
    names += [f"run_{c}.h5" for c in controllers]
    return names + (list(PAPER_FIGURES) if figures else [])

