"""What a run log says, in a few lines: used by ``falconlfd show`` and the end of a replay.

Only quantities the run has are listed: a PD replay has no payload estimate and no
sliding variable, a recording has no tracking error.
"""

from __future__ import annotations

import numpy as np

from .runlog import PHASE_APPROACH, PHASE_TRAJECTORY, RunLog, bound_message, time_at_bounds

__all__ = ["run_log_summary", "tracking_error", "payload_bounds", "link_line", "meta_number"]


def tracking_error(log: RunLog) -> tuple[float, float, str] | None:
    """RMS and max distance (m) between the grip and the reference on the trajectory rows,
    and what the grip position is (``"true"`` from a simulated plant, else ``"measured"``)."""
    if log.meta.get("mode") != "replay":
        return None
    sl = log.rows(PHASE_TRAJECTORY)
    if not sl.any():
        return None
    x = log.truth_x[sl] if log.has_truth and np.all(np.isfinite(log.truth_x[sl])) else log.x[sl]
    err = np.linalg.norm(x - log.x_d[sl], axis=1)
    err = err[np.isfinite(err)]
    if not err.size:
        return None
    what = "true" if log.has_truth else "measured"
    return float(np.sqrt(np.mean(err ** 2))), float(err.max()), what


def payload_bounds(log: RunLog) -> dict | None:
    """:func:`~falconlfd.loop.runlog.time_at_bounds` of gamma_hat over the run, or None when
    the controller has no payload estimate (NaN throughout) or does not adapt it."""
    g = np.asarray(log.gamma_hat)[: log.n]
    fin = g[np.isfinite(g)]
    if not fin.size or np.ptp(fin) == 0.0:
        return None
    return time_at_bounds(g, log.dt, t=np.asarray(log.t)[: log.n])


def meta_number(value) -> float | None:
    """A finite number from the log's metadata, or None (missing or damaged)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


def run_log_summary(log: RunLog) -> list[tuple[str, str]]:
    """(item, value) rows describing a run log."""
    m = log.meta
    n = log.n
    rows = [("mode", str(m.get("mode", "?"))), ("plant", str(m.get("plant", "?"))),
            ("controller", str(m.get("controller", "?"))),
            ("cycles", f"{n} ({n * log.dt:.3f} s at {1.0 / log.dt:.6g} Hz, "
                       f"{'real' if log.realtime else 'virtual'} time)")]
    reason = str(m.get("stop_reason", "?"))
    rows.append(("ended", reason + (f" ({_error_text(str(m['error']))})" if m.get("error") else "")))
    if m.get("mode") == "replay":
        n_app = int(log.rows(PHASE_APPROACH).sum())
        gap = meta_number(m.get("start_gap"))
        planned = meta_number(m.get("approach"))
        spent = n_app * log.dt
        # the planned approach (what replay printed); a time-scaled approach paused in contact
        # spends longer, said apart
        app = f"{planned if planned is not None else spent:.3f} s"
        app += f" from {gap * 1e3:.1f} mm away" if gap is not None else ""
        asked = meta_number(m.get("approach_lengthened_from"))
        if asked is not None:
            app += f" (lengthened from {asked:g} s for a gentle speed)"
        if planned is not None and spent > planned + 2.5 * log.dt:
            app += f"; {spent:.3f} s with its pauses"
        elif planned is not None and spent < planned - 2.5 * log.dt:
            app += f"; {spent:.3f} s of it run"
        rows.append(("approach", app))
    if m.get("mode") == "record" and m.get("samples") is not None:
        rows.append(("samples recorded", str(m["samples"])))
    te = tracking_error(log)
    if te is not None:
        rows.append(("tracking error",
                     f"rms {te[0] * 1e3:.3f} mm, max {te[1] * 1e3:.3f} mm ({te[2]} position)"))
    g = np.asarray(log.gamma_hat)[:n]
    if np.any(np.isfinite(g)):
        fin = np.isfinite(g)
        gf = g[fin]
        grams = np.asarray(log.payload_estimate_g)[:n][fin]
        gg = grams[np.isfinite(grams)]
        if gg.size:  # the estimate as the helper thinks of it: grams of toy
            text = (f"toy {gg[0]:+.1f} g -> {gg[-1]:+.1f} g (range {gg.min():+.1f} to {gg.max():+.1f} g; "
                    f"gamma_hat {gf[0]:.3f} -> {gf[-1]:.3f}, m_hat at the end {log.m_hat[:n][fin][-1]:.0f})")
        else:  # a log written before the grams column
            text = (f"gamma_hat {gf[0]:.3f} -> {gf[-1]:.3f} (range {gf.min():.3f} to "
                    f"{gf.max():.3f}; m_hat at the end {log.m_hat[:n][fin][-1]:.0f})")
        rows.append(("payload estimate", text))
        b = payload_bounds(log)
        msg = bound_message(b) if b is not None else None
        if msg:
            rows.append(("estimate at a bound", msg))
    if m.get("contact_events"):  # the impedance mode (replay --controller impedance)
        text = str(m["contact_events"])
        n_try = meta_number(m.get("retries"))
        if n_try:
            text += (f" ({int(n_try)} {'retry' if n_try == 1 else 'retries'} to resume, "
                     f"{int(meta_number(m.get('retries_blocked')) or 0)} still blocked)")
        rows.append(("contact events", text))
    events = []
    if reason.startswith("safety:"):
        trig = reason[len("safety:"):].strip()
        t_fin = np.asarray(log.t)[:n][np.isfinite(np.asarray(log.t)[:n])]
        events.append(f"stop by {trig} at t = {t_fin[-1]:.3f} s" if t_fin.size else reason)
    lim = meta_number(m.get("torque_limit"))
    tau = np.abs(np.asarray(log.tau)[:n])
    if n and np.any(np.isfinite(tau)):
        peak = float(np.nanmax(tau))
        if lim is not None:
            row_max = np.where(np.isfinite(tau), tau, 0.0).max(axis=1)
            clamped = int(np.count_nonzero(row_max > lim))
            events.append(f"torque clamped at {lim:g} counts in {clamped} cycles (peak {peak:.0f})")
        else:
            events.append(f"peak torque {peak:.0f} counts")
        v = np.asarray(log.truth_v if log.has_truth else log.v)[:n]
        speed = np.linalg.norm(v, axis=1)
        if np.any(np.isfinite(speed)):
            vmax = float(np.nanmax(speed))
            slim = meta_number(m.get("speed_limit"))
            events.append(f"peak speed {vmax * 1e3:.0f} mm/s" + (f" (limit {slim * 1e3:.0f} mm/s)"
                                                               if slim is not None else ""))
    rows.append(("safety", "; ".join(events) if events else "no event"))
    st = log.period_stats()
    if n > 1:
        if log.realtime:
            rows.append(("timing", f"period p50 {st['period_p50'] * 1e3:.3f} ms, error p99 "
                                   f"{st['error_p99'] * 1e6:.0f} us, max {st['error_max'] * 1e6:.0f} us, "
                                   f"missed deadlines {int(st['missed'])} of {int(st['slots'])} "
                                   f"({int(st['skipped'])} skipped)"))
        else:
            rows.append(("timing", f"compute p50 {st['compute_p50'] * 1e6:.0f} us per cycle"))
    if "link_exchanges" in m or (n and (st.get("retries", 0) or st.get("stale", 0) or st.get("lost", 0))):
        rows.append(("link", link_line(log)))
    if m.get("failed_cycle") is not None:  # an interruption is no failure (it read 'failed cycle')
        stopped = str(m.get("error", "")).startswith("KeyboardInterrupt")
        rows.append(("interrupted cycle" if stopped else "failed cycle",
                     f"row {int(m['failed_cycle'])} (kept in the log)"))
    return rows


def _error_text(error: str) -> str:
    """The log's error as a helper says it: an interruption by its signal (``Ctrl-C``,
    ``SIGTERM``), not Python's ``KeyboardInterrupt: ``."""
    kind, _, detail = error.partition(": ")
    if kind == "KeyboardInterrupt":
        detail = detail.strip()
        return detail.removeprefix("signal ").strip() or "Ctrl-C"
    return error


def link_line(log: RunLog) -> str:
    """The device link's counts over a run: re-sends, late replies, lost replies, lag."""
    st = log.period_stats()
    m = log.meta
    text = (f"{int(st.get('retries', 0))} re-sent, {int(st.get('stale', 0))} late replies discarded "
            f"({int(st.get('lagged', 0))} cycles caught up), {int(st.get('lost', 0))} replies lost")
    if "link_malformed" in m:
        text += f"; {int(m['link_malformed'])} malformed packets dropped this session"
    return text
