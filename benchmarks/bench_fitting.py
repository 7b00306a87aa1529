"""Fitting figures (ISSUE 3): speed of the automatic fit, scipy's GCV beside it, accuracy.

* Speed: a 10 s demonstration at 1 kHz (10,000 samples, three axes), fitted with
  automatic smoothing, all samples (``trim=False``); target 50 ms. The same data through
  ``scipy.interpolate.make_smoothing_spline`` with GCV (``lam=None``), timed once.
* Agreement with scipy's GCV: scipy does not return its lambda, so it is read back from
  its curve (the residual of a smoothing spline is ``lambda Q gamma``, gamma its second
  derivatives at the knots); both are scored on the same GCV function, and the fitted
  curves compared.
* Accuracy on scripted demonstrations with known truth: RMS error of velocity and
  acceleration over the reach, from the automatic fit, from the GCV fit and from plain
  finite differences (``numpy.gradient`` of the same samples with their true times),
  and the automatic fit against the best fixed lambda (chosen knowing the truth).
"""

from __future__ import annotations

import time

import numpy as np

from _harness import Row, once, verdict
from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration
from falconlfd.fitting import _reinsch, fit_trajectory, gcv_score, smoothing_spline

START, END = (0.005, -0.052, 0.108), (0.0, 0.05, 0.14)
#: Fixed lambdas (s^3) scanned for the best error attainable knowing the truth.
ORACLE_LAMBDAS = np.logspace(-8, -2, 25)


def _scipy_lambda(t, Y, spl, c: int) -> float:
    """scipy's lambda of column ``c``, read back from its curve (residual = lambda Q gamma)."""
    n = t.shape[0]
    hbar = (t[-1] - t[0]) / (n - 1)
    al, be, ga = _reinsch.structure(np.diff(t) / hbar)[5:]
    gam = spl(t, 2)[1:-1, c]
    Qg = np.zeros(n)
    Qg[:-2] += al * gam
    Qg[1:-1] += be * gam
    Qg[2:] += ga * gam
    Qg /= hbar
    r = Y[:, c] - spl(t)[:, c]
    return float(r @ Qg / (Qg @ Qg))


def _rms(a) -> float:
    return float(np.sqrt(np.mean(np.asarray(a) ** 2)))


def _accuracy(reach, demo, truth, smoothing):
    traj = fit_trajectory(demo, smoothing=smoothing, rest_to_rest=True)
    t = traj.t + traj.meta["t_offset"]
    m = (t >= reach.t_start) & (t <= reach.t_end)
    ev = _rms(traj.xd[m] - reach.velocity(t[m]))
    ea = _rms(traj.xdd[m] - reach.acceleration(t[m]))
    return ev, ea


def _finite_differences(reach, demo, truth):
    v = np.gradient(demo.x, demo.t, axis=0)
    a = np.gradient(v, demo.t, axis=0)
    m = (demo.t >= reach.t_start) & (demo.t <= reach.t_end)
    return _rms(v[m] - truth.xd[m]), _rms(a[m] - truth.xdd[m])


def run() -> list[Row]:
    rows: list[Row] = []
    tag = "numba" if _reinsch.JIT else "plain Python (numba absent)"
    # ---------------------------------------------------------------- speed, 10,000 samples
    reach = MinimumJerkReach(START, END, 9.0, t_start=0.5, seed=0)
    demo, truth = scripted_demonstration(reach, idle_before=0.5, idle_after=0.4995, drop_rate=0.0, seed=1)
    n = demo.n_samples
    fit_trajectory(demo, trim=False)  # warm up (load compiled kernels)
    t_auto = once(lambda: fit_trajectory(demo, trim=False), repeat=7)
    t_gcv = once(lambda: fit_trajectory(demo, trim=False, smoothing="gcv"), repeat=7)
    t_core = once(lambda: smoothing_spline(demo.t, demo.x, "gcv"), repeat=7)
    rows.append(Row("fitting", f"fit_trajectory, {n} samples x 3 axes, auto [{tag}]", t_auto * 1e3, "ms",
                    "", "<= 50 ms", verdict(t_auto * 1e3, 50.0)))
    rows.append(Row("fitting", f"fit_trajectory, {n} samples x 3 axes, GCV", t_gcv * 1e3, "ms",
                    "", "<= 50 ms", verdict(t_gcv * 1e3, 50.0)))

    from scipy.interpolate import make_smoothing_spline

    t0 = time.perf_counter()
    ref = make_smoothing_spline(demo.t, demo.x)  # lam=None: GCV per axis
    t_scipy = time.perf_counter() - t0
    rows.append(Row("fitting", f"GCV smoothing spline core, {n} x 3", t_core * 1e3, "ms",
                    f"scipy make_smoothing_spline(lam=None) {t_scipy:.1f} s",
                    "", f"{t_scipy / t_core:.0f}x faster"))
    rows.append(Row("fitting", "speed-up of fit_trajectory (GCV) over scipy's GCV spline", t_scipy / t_gcv,
                    "x", f"scipy {t_scipy:.1f} s vs {t_gcv * 1e3:.1f} ms"))

    # ---------------------------------------------------------------- agreement with scipy
    # scipy searches lambda on (0, n) with an absolute tolerance of 1e-5 (s^3 here), so it
    # cannot resolve the small lambdas of 1 kHz data: the scaling pitfall. The same samples
    # with time in milliseconds scale every lambda by 1e9 (lambda has the unit time^3) and
    # put the minimum where scipy's search resolves it: then both must agree.
    ours = smoothing_spline(demo.t, demo.x, "gcv")
    lam_s = np.array([_scipy_lambda(demo.t, demo.x, ref, c) for c in range(3)])
    t_ms = (demo.t - demo.t[0]) * 1e3
    ref_ms = make_smoothing_spline(t_ms, demo.x)
    lam_ms = np.array([_scipy_lambda(t_ms, demo.x, ref_ms, c) for c in range(3)]) * 1e-9
    for label, lam_ref in (("time in s (as given)", lam_s), ("same data, time in ms", lam_ms)):
        dlog = np.log10(lam_ref / ours.lam)
        excess = gcv_score(demo.t, demo.x, lam_ref) / ours.gcv - 1.0
        rows.append(Row("fitting", f"GCV lambda, scipy / ours, {label}", float(np.max(np.abs(dlog))),
                        "decades (max)",
                        "log10 ratio x,y,z " + ", ".join(f"{v:+.3f}" for v in dlog)
                        + "; GCV score at scipy's lambda vs ours " + ", ".join(f"{v:+.1e}" for v in excess)))
    diff = ours(demo.t) - ref_ms(t_ms)
    resid = demo.x - ours(demo.t)
    rows.append(Row("fitting", "fitted curves, ours vs scipy (time in ms): max |difference|",
                    float(np.abs(diff).max()) * 1e6, "um",
                    f"RMS residual of the fit {_rms(resid) * 1e6:.2f} um; one count ~40 um"))
    rows.append(Row("fitting", "our GCV lambda per axis x, y, z", float(ours.lam[0]), "s^3",
                    ", ".join(f"{v:.3g}" for v in ours.lam) + " s^3; cut-off "
                    + ", ".join(f"{v:.0f}" for v in ours.cutoff_hz) + " Hz"))

    # ---------------------------------------------------------------- accuracy vs truth
    cases = (("paper reach 1.5 s", 1.5, 2e-5), ("paper reach 6.5 s, 50 um tremor", 6.5, 5e-5))
    for label, T, tremor in cases:
        evs, eas, gvs, gas, fvs, fas, ovs, oas = [], [], [], [], [], [], [], []
        for seed in range(3):
            r = MinimumJerkReach(START, END, T, t_start=0.5, tremor_amplitude=tremor, seed=seed)
            d, tr = scripted_demonstration(r, seed=100 + seed)
            ev, ea = _accuracy(r, d, tr, "auto")
            gv, ga = _accuracy(r, d, tr, "gcv")
            fv, fa = _finite_differences(r, d, tr)
            scan = np.array([_accuracy(r, d, tr, f"lambda={lam}") for lam in ORACLE_LAMBDAS])
            ovs.append(scan[:, 0].min())
            oas.append(scan[:, 1].min())
            evs.append(ev)
            eas.append(ea)
            gvs.append(gv)
            gas.append(ga)
            fvs.append(fv)
            fas.append(fa)
        ev, ea, gv, ga, fv, fa, ov, oa = (float(np.mean(v)) for v in (evs, eas, gvs, gas, fvs, fas, ovs, oas))
        rows.append(Row("fitting", f"velocity RMS error, auto fit ({label}, 3 seeds)", ev * 1e3, "mm/s",
                        f"finite differences {fv * 1e3:.2f} mm/s; GCV fit {gv * 1e3:.2f} mm/s",
                        "beat FD", f"{fv / ev:.0f}x better"))
        rows.append(Row("fitting", f"acceleration RMS error, auto fit ({label})", ea, "m/s^2",
                        f"finite differences {fa:.2f} m/s^2; GCV fit {ga:.3f} m/s^2",
                        "beat FD", f"{fa / ea:.0f}x better"))
        rows.append(Row("fitting", f"auto fit error / best fixed lambda's, velocity ({label})", ev / ov, "",
                        f"acceleration {ea / oa:.2f}; best of {len(ORACLE_LAMBDAS)} lambdas "
                        f"(one for all axes, chosen knowing the truth)"))
    return rows
