r"""Cubic smoothing splines in O(n) with automatic (GCV) smoothing: :func:`smoothing_spline`.

The spline minimises, per column of the data,

.. math::
    \sum_i (y_i - f(t_i))^2 + \lambda \int_{t_0}^{t_{n-1}} f''(t)^2\,dt ,

which is the criterion of scipy's ``make_smoothing_spline`` (unit weights), so a given
``lambda`` gives the same curve. The solution is the natural cubic spline with a knot at
every sample, computed in Reinsch's form (:mod:`falconlfd.fitting._reinsch`): one
pentadiagonal factorisation per trial ``lambda``, shared by all columns.

Automatic smoothing selects :math:`\lambda` per column (axis) by one of two criteria,
both computed exactly in O(n) per trial value (the trace by Hutchinson & de Hoog 1985):

* **GCV** (Craven & Wahba 1979), scipy's criterion: minimise

  .. math::
      V(\lambda) = \frac{n \, \lVert (I - A(\lambda)) y \rVert^2}{\mathrm{tr}(I - A(\lambda))^2}.

* **Discrepancy principle** (Morozov 1966; the criterion of Reinsch 1967), when the noise
  standard deviation :math:`\sigma` is known: choose :math:`\lambda` so that the spline's
  own residual-variance estimate equals it,

  .. math::
      \hat\sigma^2(\lambda) = \frac{\lVert (I - A(\lambda)) y \rVert^2}{\mathrm{tr}(I - A(\lambda))}
      = \sigma^2 .

  GCV assumes independent errors. Encoder quantisation breaks that: while the grip moves
  slowly (the start and end of every reach, a still hand) successive samples share a
  count, so the error is a correlated staircase that GCV takes for signal, and it
  undersmooths by two to four decades of :math:`\lambda`: on the paper's reach its
  velocity error is 3 to 5 times, and its acceleration error 27 to 36 times, that of the
  discrepancy choice. The quantisation level is known, though, so the discrepancy
  principle applies, and it lands within a factor 1.0-1.44 (velocity) and 1.04-1.11
  (acceleration) of the best single :math:`\lambda` chosen knowing the truth
  (``make bench``; docs/trajectory-format.md, "Choice of the criterion").

The search runs over :math:`\log_{10}\mu`, :math:`\mu = \lambda / \bar h^3`: a coarse scan
on a fixed grid (one decade apart by default; all columns in one kernel call per grid
point), then, within the bracket the scan found, a bounded Brent minimisation per column
(GCV) or an Illinois root search run for all columns in lockstep, each at its own
:math:`\mu`, again one kernel call per step (discrepancy). The scan guards against the
local minima GCV curves can have.

Symbols
-------
==========  ===========================================  ==========  =====
symbol      meaning                                      shape       unit
==========  ===========================================  ==========  =====
``t``       sample times (knots)                         (n,)        s
``Y``       samples, one column per axis                 (n, k)      any
``lam``     smoothing parameter :math:`\lambda`          (k,)        s^3
``mu``      scaled parameter :math:`\lambda/\bar h^3`    (k,)        1
``g``       fitted values :math:`f(t_i)`                 (n, k)      as Y
``M``       second derivatives :math:`f''(t_i)`          (n, k)      Y/s^2
==========  ===========================================  ==========  =====
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ._smoothing import SmoothingSpec, p_from_lam, parse_smoothing
from ._tremor import movement_cutoff, mu_for_cutoff

__all__ = ["SmoothingSpline", "smoothing_spline", "gcv_score", "MIN_SAMPLES"]

#: Fewest samples a smoothing spline is fitted to.
MIN_SAMPLES = 5


@dataclass(frozen=True, eq=False)
class SmoothingSpline:
    """A fitted natural cubic smoothing spline (one or several columns).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Knots (the sample times).
    g : ndarray, shape (n, k)
        Spline values at the knots.
    M : ndarray, shape (n, k)
        Second derivatives at the knots (zero at both ends: natural spline).
    lam : ndarray, shape (k,)
        scipy's lambda of each column (s^3 for t in s).
    mu : ndarray, shape (k,)
        Scaled parameter ``lam / mean_spacing**3``.
    gcv : ndarray, shape (k,)
        GCV score :math:`V(\\lambda)` of each column (same unit as Y squared).
    dof : ndarray, shape (k,)
        Equivalent degrees of freedom :math:`\\mathrm{tr} A(\\lambda)`.
    auto : bool
        Whether lambda was chosen by GCV.
    at_bound : ndarray of bool, shape (k,)
        The selected lambda sits at an end of the search interval (the data may be too
        noisy or too clean for the criterion; consider an explicit lambda).
    criterion : str
        ``"gcv"``, ``"discrepancy"``, ``"smooth"`` or ``"fixed"`` (lambda given).
    noise_std : ndarray, shape (k,), or None
        The noise level the discrepancy criterion matched.
    squeeze : bool
        Whether the data were 1-D (then evaluation returns 1-D arrays).
    info : dict or None
        How ``"smooth"`` chose its cut-off (:func:`~falconlfd.fitting._tremor.movement_cutoff`).
    """

    t: np.ndarray
    g: np.ndarray
    M: np.ndarray
    lam: np.ndarray
    mu: np.ndarray
    gcv: np.ndarray
    dof: np.ndarray
    auto: bool
    at_bound: np.ndarray
    criterion: str = "fixed"
    noise_std: np.ndarray | None = None
    squeeze: bool = False
    info: dict | None = None
    _coef: tuple[np.ndarray, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        h = np.diff(self.t)[:, None]
        g, M = self.g, self.M
        b = (g[1:] - g[:-1]) / h - h * (2.0 * M[:-1] + M[1:]) / 6.0
        c = 0.5 * M[:-1]
        d = (M[1:] - M[:-1]) / (6.0 * h)
        object.__setattr__(self, "_coef", (g[:-1], b, c, d))

    @property
    def p(self) -> np.ndarray:
        """MATLAB csaps ``p = 1 / (1 + lam)`` of each column, shape (k,)."""
        return p_from_lam(self.lam)[0]

    @property
    def one_minus_p(self) -> np.ndarray:
        """``1 - p = lam / (1 + lam)`` at full precision, shape (k,)."""
        return p_from_lam(self.lam)[1]

    @property
    def cutoff_hz(self) -> np.ndarray:
        """Half-gain frequency :math:`1/(2\\pi\\bar h\\mu^{1/4})` of the equivalent filter (Hz)."""
        hbar = (self.t[-1] - self.t[0]) / (self.t.shape[0] - 1)
        with np.errstate(divide="ignore"):
            return 1.0 / (2.0 * math.pi * hbar * self.mu ** 0.25)

    def __call__(self, tq, nu: int = 0) -> np.ndarray:
        """Evaluate the ``nu``-th derivative (0, 1 or 2) at ``tq``; shape (len(tq), k).

        Outside ``[t[0], t[-1]]`` the spline is continued linearly (natural ends).
        """
        return self.evaluate(tq, (nu,))[0]

    def evaluate(self, tq, derivs: tuple[int, ...] = (0, 1, 2)) -> list[np.ndarray]:
        """The derivatives ``derivs`` at times ``tq`` (s), sharing one knot search."""
        tq = np.asarray(tq, dtype=float)
        if tq.ndim != 1:
            raise InputError(f"tq must be 1-D, got shape {tq.shape}")
        if any(nu not in (0, 1, 2) for nu in derivs):
            raise InputError(f"derivative orders must be 0, 1 or 2, got {derivs!r}")
        a, b, c, d = self._coef
        i = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, self.t.shape[0] - 2)
        s = (tq - self.t[i])[:, None]
        a, b, c, d = a[i], b[i], c[i], d[i]
        # linear continuation outside the knots (f'' = 0 there)
        lo = tq < self.t[0]
        hi = tq > self.t[-1]
        if lo.any() or hi.any():
            c = np.where((lo | hi)[:, None], 0.0, c)
            d = np.where((lo | hi)[:, None], 0.0, d)
            if hi.any():
                hN = self.t[-1] - self.t[-2]
                aN, bN, cN, dN = (arr[-1] for arr in self._coef)
                a = np.where(hi[:, None], aN + hN * (bN + hN * (cN + hN * dN)), a)
                b = np.where(hi[:, None], bN + hN * (2.0 * cN + 3.0 * hN * dN), b)
                s = np.where(hi[:, None], (tq - self.t[-1])[:, None], s)
        out = []
        for nu in derivs:
            if nu == 0:
                v = a + s * (b + s * (c + s * d))
            elif nu == 1:
                v = b + s * (2.0 * c + 3.0 * s * d)
            else:
                v = 2.0 * c + 6.0 * s * d
            out.append(v[:, 0] if self.squeeze else v)
        return out


def _check_data(t, Y) -> tuple[np.ndarray, np.ndarray, bool]:
    t = np.asarray(t, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if t.ndim != 1:
        raise InputError(f"t must have shape (n,), got shape {t.shape}")
    squeeze = Y.ndim == 1
    if squeeze:
        Y = Y[:, None]
    if Y.ndim != 2 or Y.shape[0] != t.shape[0]:
        raise InputError(f"Y must have shape (n,) or (n, k) with n = len(t) = {t.shape[0]}, "
                         f"got shape {np.shape(Y)}")
    if t.shape[0] < MIN_SAMPLES:
        raise InputError(f"a smoothing spline needs at least {MIN_SAMPLES} samples, got {t.shape[0]}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(Y))):
        raise InputError("t and Y must be finite")
    if not np.all(np.diff(t) > 0.0):
        i = int(np.flatnonzero(np.diff(t) <= 0.0)[0])
        raise InputError(f"t must be strictly increasing; t[{i + 1}] = {float(t[i + 1])!r} "
                         f"<= t[{i}] = {float(t[i])!r}")
    return t, np.ascontiguousarray(Y), squeeze


class _Problem:
    """Structure shared by all trial lambdas and columns of one data set."""

    def __init__(self, t: np.ndarray, Y: np.ndarray) -> None:
        from . import _reinsch

        self.k = _reinsch
        n, ncol = Y.shape
        self.n = n
        self.hbar = (t[-1] - t[0]) / (n - 1)
        self.bands = _reinsch.structure(np.diff(t) / self.hbar)
        al, be, ga = self.bands[5:]
        self.QtY = np.ascontiguousarray(_reinsch.qt_times(al, be, ga, Y))

    def solve(self, mu, cols=None, trace: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """RSS and tr(I - A) per column, each column at its ``mu`` (scalar: all the same).

        NaNs if a factorisation failed. The solution (scaled second derivatives,
        residuals) stays in ``self._last``.
        """
        QtY = self.QtY if cols is None else np.ascontiguousarray(self.QtY[:, cols])
        m, k = QtY.shape
        mus = np.ascontiguousarray(np.broadcast_to(np.asarray(mu, dtype=float), (k,)))
        G = np.empty((m, k))
        RES = np.empty((self.n, k))
        rss = np.empty(k)
        tr = np.empty(k)
        if self.k.JIT:
            work = (np.empty((m, k)), np.empty((m, k)), np.empty((m, k)))
            ok = self.k.solve_columns(*self.bands, QtY, mus, trace, G, RES, rss, tr, *work)
        else:
            ok = self.k.solve_columns_lapack(*self.bands, QtY, mus, trace, G, RES, rss, tr)
        if not ok:
            return np.full(k, np.nan), np.full(k, np.nan)
        self._last = (G, RES)
        return rss, tr

    def gcv(self, mu, cols=None) -> np.ndarray:
        rss, tr = self.solve(mu, cols)
        return self.n * rss / (tr * tr)


def _brent_log(f, lo: float, hi: float, xtol: float) -> tuple[float, float]:
    from scipy.optimize import minimize_scalar

    r = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": xtol})
    return float(r.x), float(r.fun)


def _noise(noise_std, ncol: int) -> np.ndarray | None:
    if noise_std is None:
        return None
    s = np.broadcast_to(np.asarray(noise_std, dtype=float), (ncol,)).copy()
    if not (np.all(np.isfinite(s)) and np.all(s > 0.0)):
        raise InputError(f"noise_std must be positive and finite, got {noise_std!r}")
    return s


#: Iteration limit of the discrepancy root search (Illinois method, all columns at once).
ROOT_MAX_ITER = 60
#: The root search also stops when log(sigma_hat^2 / sigma^2) is this small.
ROOT_FTOL = 1e-4


def _discrepancy_roots(prob: _Problem, cols: list[int], a: np.ndarray, b: np.ndarray, Fa: np.ndarray,
                       Fb: np.ndarray, s2: np.ndarray, xtol: float) -> np.ndarray:
    """Roots in log10(mu) of F = log(RSS / (sigma^2 tr(I - A))) for columns ``cols``.

    Each root is bracketed by ``[a, b]`` (F(a) < 0 <= F(b)).

    The Illinois variant of regula falsi (Dowell & Jarratt 1971), run for all columns
    in lockstep so that one kernel call (each column at its own mu) serves every column.
    """
    a, b, Fa, Fb = a.copy(), b.copy(), Fa.copy(), Fb.copy()
    x = 0.5 * (a + b)
    side = np.zeros(a.shape, dtype=int)
    done = np.zeros(a.shape, dtype=bool)
    for _ in range(ROOT_MAX_ITER):
        x = np.where(done, x, b - Fb * (b - a) / (Fb - Fa))
        rss, tr = prob.solve(10.0 ** x, cols)
        F = np.log(np.maximum(rss, 1e-300) / (s2 * tr))
        left = F < 0.0
        # Illinois: halve the function value of the end kept twice in a row
        Fb = np.where(left & (side == -1), 0.5 * Fb, Fb)
        Fa = np.where(~left & (side == 1), 0.5 * Fa, Fa)
        a, Fa = np.where(left, x, a), np.where(left, F, Fa)
        b, Fb = np.where(left, b, x), np.where(left, Fb, F)
        side = np.where(left, -1, 1)
        done |= (np.abs(F) < ROOT_FTOL) | (b - a < xtol)
        if done.all():
            break
    return x


def _select(prob: _Problem, spec: SmoothingSpec, criterion: str, sigma: np.ndarray | None):
    """log10(mu) per column and whether it sits at an end of the search interval."""
    ncol = prob.QtY.shape[1]
    lo, hi = (math.log10(v) for v in spec.mu_bounds)
    grid = np.arange(lo, hi + 0.5 * spec.grid_step, spec.grid_step)
    grid[-1] = min(grid[-1], hi)
    RSS = np.empty((grid.shape[0], ncol))
    TR = np.empty((grid.shape[0], ncol))
    for j, e in enumerate(grid):
        RSS[j], TR[j] = prob.solve(10.0 ** e)
    valid = np.isfinite(TR) & (TR > 0.0)
    if not valid.any():
        raise InputError("automatic smoothing failed: no trial lambda gave a valid fit")
    logmu = np.empty(ncol)
    if criterion == "gcv":
        score = np.where(valid, prob.n * RSS / np.where(valid, TR, 1.0) ** 2, np.inf)
        for c in range(ncol):
            j = int(np.argmin(score[:, c]))
            a, b = grid[max(j - 1, 0)], grid[min(j + 1, grid.shape[0] - 1)]

            def f(e: float, c: int = c) -> float:
                v = prob.gcv(10.0 ** e, [c])[0]
                return v if np.isfinite(v) else math.inf

            e, v = _brent_log(f, a, b, spec.xtol)
            logmu[c] = e if v <= score[j, c] else grid[j]  # never worse than the scan
    else:
        s2 = sigma ** 2
        F = np.where(valid, np.log(np.maximum(RSS, 1e-300) / (s2 * np.where(valid, TR, 1.0))), np.nan)
        bracket = []
        for c in range(ncol):
            above = np.flatnonzero(valid[:, c] & (F[:, c] >= 0.0))
            if above.size == 0:  # smoother than the noise level even at the top: smoothest fit
                logmu[c] = grid[np.flatnonzero(valid[:, c])[-1]]
            elif above[0] == 0 or not valid[above[0] - 1, c]:
                logmu[c] = grid[above[0]]
            else:
                bracket.append((c, int(above[0])))
        if bracket:
            cols = [c for c, _ in bracket]
            j = np.array([jj for _, jj in bracket])
            logmu[cols] = _discrepancy_roots(prob, cols, grid[j - 1], grid[j], F[j - 1, cols], F[j, cols],
                                             s2[cols], spec.xtol)
    at_bound = (logmu - lo < 2 * spec.xtol) | (hi - logmu < 2 * spec.xtol)
    return logmu, at_bound


def smoothing_spline(t, Y, smoothing: str | SmoothingSpec | None = "auto", *,
                     noise_std=None) -> SmoothingSpline:
    """Fit a natural cubic smoothing spline to each column of ``Y``.

    Parameters
    ----------
    t : array-like, shape (n,)
        Strictly increasing sample times (s); need not be uniform (jitter, gaps).
    Y : array-like, shape (n,) or (n, k)
        Samples; each column is smoothed on its own.
    smoothing : str or SmoothingSpec
        ``"auto"``, ``"gcv"``, ``"noise=..."``, ``"p=..."``, ``"lambda=..."`` or a
        :class:`SmoothingSpec`; see :mod:`falconlfd.fitting._smoothing`.
    noise_std : float or array-like of shape (k,), optional
        Known noise standard deviation of each column (unit of ``Y``): with it,
        ``"auto"`` uses the discrepancy principle; without it, GCV. A ``noise_std`` in
        the spec takes precedence.

    Returns
    -------
    SmoothingSpline

    Raises
    ------
    InputError
        Bad shapes, fewer than :data:`MIN_SAMPLES` samples, non-finite values, times not
        strictly increasing, or the discrepancy criterion without a noise level.

    Notes
    -----
    Cost O(n) per kernel call; automatic mode makes 14 calls for the scan and about 6
    (discrepancy) or 3 x 12 (GCV) for the refinement. With numba (the ``fast`` extra),
    10,000 samples and three columns take about 13 ms (discrepancy) or 18 ms (GCV).
    """
    spec = parse_smoothing(smoothing)
    t, Y, squeeze = _check_data(t, Y)
    ncol = Y.shape[1]
    sigma = _noise(spec.noise_std if spec.noise_std is not None else noise_std, ncol)
    criterion = spec.criterion
    if criterion == "auto":
        criterion = "discrepancy" if sigma is not None else "gcv"
    if spec.auto and criterion == "discrepancy" and sigma is None:
        raise InputError("the discrepancy criterion needs the noise level (noise_std)")
    prob = _Problem(t, Y)
    h3 = prob.hbar ** 3
    info = None
    if spec.auto and criterion == "smooth":
        fc, info = movement_cutoff(lambda f: _derivs_at(prob, t, Y, mu_for_cutoff(f, prob.hbar)), spec)
        mu = np.full(ncol, mu_for_cutoff(fc, prob.hbar))
        at_bound = np.zeros(ncol, dtype=bool)
        if sigma is not None:  # never less smooth than the discrepancy principle
            logmu_d, _ = _select(prob, spec, "discrepancy", sigma)
            info["discrepancy_lambda"] = (10.0 ** logmu_d * h3).tolist()
            mu = np.maximum(mu, 10.0 ** logmu_d)
    elif spec.auto:
        logmu, at_bound = _select(prob, spec, criterion, sigma)
        mu = 10.0 ** logmu
    else:
        criterion = "fixed"
        mu = np.full(ncol, spec.lam / h3)
        at_bound = np.zeros(ncol, dtype=bool)
    # final solve: every column at its own lambda, in one pass
    rss, tr = prob.solve(mu)
    if not np.all(np.isfinite(tr)):
        raise InputError(f"the smoothing spline system is not positive definite at "
                         f"lambda = {np.array2string(mu * h3, precision=3)}")
    G, RES = prob._last
    g = Y - RES
    M = np.zeros_like(Y)
    M[1:-1] = G / prob.hbar ** 2
    gcv = np.where(tr > 0, prob.n * rss / np.where(tr > 0, tr * tr, 1.0), np.nan)
    dof = prob.n - tr
    return SmoothingSpline(t=t, g=g, M=M, lam=mu * h3, mu=mu, gcv=gcv, dof=dof, auto=spec.auto,
                           at_bound=at_bound, criterion=criterion,
                           noise_std=sigma if criterion in ("discrepancy", "smooth") else None,
                           squeeze=squeeze, info=info)


def _derivs_at(prob: _Problem, t: np.ndarray, Y: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration at the knots of the spline at one ``mu`` (all columns)."""
    ncol = Y.shape[1]
    prob.solve(np.full(ncol, mu), trace=False)
    G, RES = prob._last
    M = np.zeros_like(Y)
    M[1:-1] = G / prob.hbar ** 2
    spl = SmoothingSpline(t=t, g=Y - RES, M=M, lam=np.full(ncol, mu * prob.hbar ** 3), mu=np.full(ncol, mu),
                          gcv=np.full(ncol, np.nan), dof=np.full(ncol, np.nan), auto=False,
                          at_bound=np.zeros(ncol, dtype=bool))
    return spl(t, 1), spl(t, 2)


def gcv_score(t, Y, lam) -> np.ndarray:
    """GCV score :math:`V(\\lambda)` at scipy's ``lam``, to compare lambdas chosen elsewhere.

    Parameters
    ----------
    t : array-like, shape (n,)
    Y : array-like, shape (n,) or (n, k)
    lam : float or array-like
        For 1-D ``Y``, any number of lambdas (the result has their shape); for 2-D ``Y``,
        one lambda for all columns or one per column.

    Returns
    -------
    ndarray
        Scores, shape of ``lam`` (1-D ``Y``) or (k,).
    """
    t, Y, squeeze = _check_data(t, Y)
    lam = np.asarray(lam, dtype=float)
    if not (np.all(np.isfinite(lam)) and np.all(lam >= 0.0)):
        raise InputError(f"lam must be finite and >= 0, got {lam!r}")
    prob = _Problem(t, Y)
    if squeeze:
        flat = [prob.gcv(v / prob.hbar ** 3, [0])[0] for v in lam.reshape(-1)]
        return np.array(flat).reshape(lam.shape)
    lam = np.broadcast_to(lam, (Y.shape[1],))
    return np.array([prob.gcv(lam[c] / prob.hbar ** 3, [c])[0] for c in range(Y.shape[1])])
