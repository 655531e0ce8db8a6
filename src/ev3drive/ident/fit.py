"""Identification of G(s) = Km / (s (Tm s + 1)) from motor tests: by hand and by least squares.

The model is the handout's green block, driven by the logged command exactly as the brick applies
it (zero-order hold), simulated by :mod:`ev3drive.gmodel`: the exact discretisation at the data's
sample period, an exact fractional delay, and step by step for logs whose time stamps jitter.

Fit figures follow MATLAB's ``compare``: ``fit = 100 (1 - ||y - yhat|| / ||y - mean(y)||)`` in %.

Every fit estimates, per wheel, ``Km``, ``Tm``, the delay (optional), the initial angle (encoder
offset) and optionally an initial speed; standard errors come from the Jacobian at the optimum with
a Newey-West (Bartlett) correction for autocorrelated residuals, so the intervals stay honest
when the residual is model error rather than white noise. The shared pair that matches both wheels
"equally well" is the minimax pair: it maximises the worse of the two fit figures.

scipy's ``optimize`` and ``special`` are imported by the functions that use them: a figure
process that only unpickles an :class:`IdentResult` to draw it then loads neither (0.2-0.3 s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ev3drive.display import Item, PlotMixin, Summary, ms, num
from ev3drive.encoding import finite_or_none
from ev3drive.errors import ParameterError, check_positive
from ev3drive.ident.data import IdentData, rough_gain
from ev3drive.ident.response import _frozen, _unit_response, fit_percent, simulate_model
from ev3drive.model.motor import zoh_coefficients

__all__ = [
    "minimax_km",
    "IdentData",
    "WheelFit",
    "SharedFit",
    "IdentResult",
    "CompareResult",
    "zoh_coefficients",
    "simulate_model",
    "fit_percent",
    "compare_by_hand",
    "fit_wheel",
    "fit_shared",
    "identify",
    "SHARED_CRITERION",
]


def t_quantile_975(dof: int) -> float:
    """Student's t quantile at 0.975 for ``max(dof, 1)`` degrees of freedom (a 95 % two-sided
    interval): ``scipy.stats.t.ppf(0.975, dof)``, which is ``scipy.special.stdtrit`` (the same
    value; scipy.stats itself costs 0.3-0.7 s to import, more than the whole fit)."""
    from scipy import special  # here, not at the top (the module docstring says why)

    return float(special.stdtrit(max(int(dof), 1), 0.975))

#: The criterion of the shared pair, recorded in every result.
SHARED_CRITERION = "minimax: maximise the worse of the wheels' fit figures (NRMSE %)"


def _ci(lo_hi: tuple[float, float], digits: int) -> str:
    return f"({num(lo_hi[0], digits)}, {num(lo_hi[1], digits)})"


@dataclass(frozen=True, eq=False, repr=False)
class CompareResult(Summary, PlotMixin):
    """Measured against modelled angles for given Km, Tm (the handout's trial-and-error loop).

    ``.plot()`` overlays measured and modelled angles with the residuals.

    Attributes
    ----------
    km, tm_s, delay_s : float
        The model tried.
    time_s : ndarray, shape (K,)
        Sample times from the first sample, s.
    model_angle_deg, residual_deg : ndarray, shape (K, M)
        Model angle (starting at each wheel's first measured angle) and measured minus model.
    fit_pct : tuple of float
        Fit figure per wheel, %.
    """

    km: float
    tm_s: float
    delay_s: float
    wheels: tuple[str, ...]
    time_s: np.ndarray = field(repr=False)
    model_angle_deg: np.ndarray = field(repr=False)
    residual_deg: np.ndarray = field(repr=False)
    fit_pct: tuple[float, ...] = ()

    def _summary_items(self) -> list[Item]:
        items = [Item("model", f"by hand Km {self.km:g}, Tm {self.tm_s:g} s", False)]
        if self.delay_s:
            items.append(Item("delay", ms(self.delay_s)))
        items += [Item(f"fit {w}", f"{f:.1f} %") for w, f in zip(self.wheels, self.fit_pct,
                                                                 strict=True)]
        return items

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready summary (no arrays)."""
        return {"km": self.km, "tm_s": self.tm_s, "delay_s": self.delay_s,
                "fit_pct": dict(zip(self.wheels, self.fit_pct, strict=True)),
                "worst_fit_pct": min(self.fit_pct),
                "rms_residual_deg": {w: float(np.sqrt(np.nanmean(self.residual_deg[:, i] ** 2)))
                                     for i, w in enumerate(self.wheels)}}


@dataclass(frozen=True, eq=False, repr=False)
class WheelFit(Summary):
    """The least-squares fit of one wheel.

    Attributes
    ----------
    km, tm_s, delay_s : float
        Estimates: gain deg/(s %), time constant s, input delay s.
    km_se, tm_se_s, delay_se_s : float
        Standard errors (Newey-West corrected); ``nan`` for a parameter held fixed or at a bound.
    km_ci95, tm_ci95_s, delay_ci95_s : tuple of float
        95 % confidence intervals (Student t).
    offset_deg, speed0_deg_s : float
        Fitted initial angle and initial speed (0 unless fitted).
    corr_km_tm : float
        Correlation of the Km and Tm estimates.
    fit_pct, rms_deg : float
        Fit figure (%) and RMS residual (deg).
    model_angle_deg, residual_deg : ndarray, shape (K,)
        Fitted model angle and residual (measured minus model).
    """

    wheel: str
    km: float
    tm_s: float
    delay_s: float
    offset_deg: float
    speed0_deg_s: float
    km_se: float
    tm_se_s: float
    delay_se_s: float
    km_ci95: tuple[float, float]
    tm_ci95_s: tuple[float, float]
    delay_ci95_s: tuple[float, float]
    corr_km_tm: float
    fit_pct: float
    rms_deg: float
    n_samples: int
    nfev: int
    model_angle_deg: np.ndarray = field(repr=False)
    residual_deg: np.ndarray = field(repr=False)
    #: ``(name, bound)`` of each estimate that sits at a fitter bound (``"Km"``, ``"Tm"``,
    #: ``"delay"`` at its upper bound; a delay at 0 is no measurable delay, not a bound).
    at_bound: tuple[tuple[str, float], ...] = ()

    def _summary_items(self) -> list[Item]:
        items = [Item("wheel", self.wheel, False),
                 Item("Km", f"{self.km:.4g} {_ci(self.km_ci95, 4)}"),
                 Item("Tm", f"{self.tm_s:.3g} s {_ci(self.tm_ci95_s, 3)}")]
        if self.delay_s:
            items.append(Item("delay", ms(self.delay_s)))
        items.append(Item("fit", f"{self.fit_pct:.2f} %"))
        return items

    def _detail_items(self) -> list[Item]:
        return [Item("intervals", "95 % (Student t, Newey-West standard errors)"),
                Item("corr(Km, Tm)", num(self.corr_km_tm)),
                Item("RMS residual", f"{num(self.rms_deg)} deg"),
                Item("initial angle", f"{num(self.offset_deg)} deg"),
                Item("samples", str(self.n_samples))]

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready summary (no arrays; undefined errors become ``None``)."""
        num = finite_or_none
        return {
            "km": self.km, "km_se": num(self.km_se), "km_ci95": [num(v) for v in self.km_ci95],
            "tm_s": self.tm_s, "tm_se_s": num(self.tm_se_s),
            "tm_ci95_s": [num(v) for v in self.tm_ci95_s],
            "delay_s": self.delay_s, "delay_se_s": num(self.delay_se_s),
            "delay_ci95_s": [num(v) for v in self.delay_ci95_s],
            "offset_deg": self.offset_deg, "speed0_deg_s": self.speed0_deg_s,
            "corr_km_tm": num(self.corr_km_tm), "fit_pct": self.fit_pct,
            "rms_residual_deg": self.rms_deg, "n_samples": self.n_samples,
            "at_bound": {n: b for n, b in self.at_bound},
        }


@dataclass(frozen=True, eq=False, repr=False)
class SharedFit(Summary):
    """One (Km, Tm) for all wheels, by the minimax criterion :data:`SHARED_CRITERION`.

    Each wheel keeps its own delay (from its own fit) and its own initial angle.
    """

    km: float
    tm_s: float
    wheels: tuple[str, ...]
    fit_pct: tuple[float, ...]
    criterion: str
    model_angle_deg: np.ndarray = field(repr=False)

    @property
    def worst_fit_pct(self) -> float:
        """The worse wheel's fit figure, %."""
        return min(self.fit_pct)

    def _summary_items(self) -> list[Item]:
        return [Item("Km", f"{self.km:.4g}"), Item("Tm", f"{self.tm_s:.3g} s"),
                *(Item(f"fit {w}", f"{f:.2f} %")
                  for w, f in zip(self.wheels, self.fit_pct, strict=True)),
                Item("criterion", "minimax", False)]

    def _detail_items(self) -> list[Item]:
        return [Item("criterion", self.criterion)]

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready summary."""
        return {"km": self.km, "tm_s": self.tm_s, "criterion": self.criterion,
                "fit_pct": dict(zip(self.wheels, self.fit_pct, strict=True)),
                "worst_fit_pct": self.worst_fit_pct}


@dataclass(frozen=True, eq=False, repr=False)
class IdentResult(Summary, PlotMixin):
    """Fits of every wheel of a test and the shared pair (``None`` for a one-wheel log).

    ``repr`` gives each wheel's Km, Tm and fit figure and the shared pair; ``.plot()`` the
    measured angles with the fits and the residuals.
    """

    data: IdentData = field(repr=False)
    wheels: tuple[WheelFit, ...]
    shared: SharedFit | None

    def _summary_items(self) -> list[Item]:
        items = [Item(w.wheel, f"Km {w.km:.3g}, Tm {w.tm_s:.3g} s, fit {w.fit_pct:.1f} %")
                 for w in self.wheels]
        if self.shared is not None:
            sh = self.shared
            items.append(Item("shared", f"Km {sh.km:.3g}, Tm {sh.tm_s:.3g} s, worst fit "
                                        f"{sh.worst_fit_pct:.1f} %"))
        return items

    def _detail_items(self) -> list[Item]:
        d = self.data
        rows = [Item(f"{w.wheel} 95 % intervals", f"Km {_ci(w.km_ci95, 4)}, Tm "
                     f"{_ci(w.tm_ci95_s, 3)} s") for w in self.wheels]
        rows += [Item("data", f"{d.n_samples} samples over {d.duration_s:g} s at Ts "
                              f"{ms(d.ts_s)}"),
                 Item("source", d.source or "n/a")]
        return rows

    def wheel(self, name: str) -> WheelFit:
        """Return the fit of the wheel called ``name``."""
        for w in self.wheels:
            if w.wheel == name:
                return w
        raise ParameterError("wheel", name, f"not in {[w.wheel for w in self.wheels]}")

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready summary of the fits and the data they came from."""
        d = self.data
        return {
            "model": "G(s) = Km/(s(Tm s+1)) with an input delay (delay_s), no dead zone",
            "data": {"source": d.source, "n_samples": d.n_samples, "ts_s": d.ts_s,
                     "duration_s": d.duration_s, "uniform_sampling": d.uniform,
                     "restarts": list(d.restarts), "notes": list(d.notes),
                     "left_out": [lo.to_dict() for lo in d.left_out],
                     "samples_left_out": int(np.count_nonzero(~d.kept))},
            "wheels": {w.wheel: w.to_dict() for w in self.wheels},
            "shared": None if self.shared is None else self.shared.to_dict(),
        }


def compare_by_hand(data: IdentData, km: float, tm_s: float, *,
                    delay_s: float = 0.0) -> CompareResult:
    """Overlay the model G(s) with the given Km, Tm on every wheel of ``data`` (no fitting).

    The model starts from each wheel's first measured angle and from rest, as the green block
    does in the handout's Simulink model.

    Parameters
    ----------
    data : IdentData
        The test.
    km : float
        Gain, deg/(s %), > 0.
    tm_s : float
        Time constant, s, > 0.
    delay_s : float
        Input delay, s, >= 0.

    Returns
    -------
    CompareResult
    """
    km = check_positive("km", km)
    tm_s = check_positive("tm_s", tm_s)
    delay_s = check_positive("delay_s", delay_s, allow_zero=True)
    y = data.angle_deg
    model = np.empty_like(y)
    for i in range(y.shape[1]):
        model[:, i] = simulate_model(data.time_s, data.command_pct[:, i], km, tm_s,
                                     delay_s=delay_s, theta0_deg=float(y[0, i]))
    kept = data.kept
    fits = tuple(fit_percent(y[kept[:, i], i], model[kept[:, i], i]) for i in range(y.shape[1]))
    return CompareResult(km, tm_s, delay_s, data.wheels, _frozen(data.time_s - data.time_s[0]),
                         _frozen(model), _frozen(np.where(kept, y - model, np.nan)), fits)


def part_response(data: IdentData, u: np.ndarray, tm: float, delay: float) -> np.ndarray:
    """Response to ``u`` of G with Km = 1, each part of ``data`` (:attr:`IdentData.parts`, one
    experiment each) from zero state with the command before its first sample 0: no state is
    carried from one test into the next."""
    t = np.asarray(data.time_s)
    if len(data.parts) == 1:
        return _unit_response(t, u, tm, delay, data.ts_s, data.uniform)
    out = np.empty(t.size)
    for a, b in data.parts:
        out[a:b] = _unit_response(t[a:b], u[a:b], tm, delay, data.ts_s, data.uniform)
    return out


def part_nuisance(data: IdentData, wheel: int, tm: float, *, speed0: bool = False,
                  rows: np.ndarray | None = None) -> tuple[np.ndarray, list[str]]:
    """The columns each part's own start state adds, and their names: an encoder offset per
    part (per block of ``rows``, by default :attr:`IdentData.kept`, within it: a fresh one
    after a stretch left out) and, for a part that starts in motion
    (:attr:`IdentData.moving_start`; the first part also when ``speed0``), its initial speed's
    free response ``Tm (1 - exp(-t/Tm))``."""
    t = np.asarray(data.time_s)
    used = np.asarray(data.kept[:, wheel]) if rows is None else rows
    cols: list[np.ndarray] = []
    names: list[str] = []
    for j, (a, b) in enumerate(data.parts):
        new = np.concatenate([[True], ~used[a:b - 1] & used[a + 1:b]])
        block = np.cumsum(new) - 1
        for blk in range(int(block.max()) + 1):
            c = np.zeros(t.size)
            c[a:b][block == blk] = 1.0
            cols.append(c)
            names.append(f"offset{j + 1}_deg" if blk == 0 else f"offset{j + 1}.{blk}_deg")
        if data.moving_start[j, wheel] or (j == 0 and speed0):
            c = np.zeros(t.size)
            c[a:b] = tm * -np.expm1(-(t[a:b] - t[a]) / tm)
            cols.append(c)
            names.append(f"speed{j + 1}_deg_s")
    return np.column_stack(cols), names


class _Problem:
    """One wheel's residual function over p = [Km, Tm, delay?, then each part's own start
    state: its encoder offset and, for a part that starts in motion, its initial speed]."""

    def __init__(self, data: IdentData, i: int, fit_delay: bool, fit_speed0: bool) -> None:
        self.data = data
        self.i = i
        self.t = np.asarray(data.time_s)
        self.u = np.asarray(data.command_pct[:, i])
        self.y = np.asarray(data.angle_deg[:, i])
        self.ts = data.ts_s
        self.uniform = data.uniform
        self.fit_delay = fit_delay
        self.fit_speed0 = fit_speed0
        # the samples every output uses (a stretch left out, e.g. a stuck encoder, is not data)
        self.rows = np.asarray(data.kept[:, i])
        _, nui = part_nuisance(data, i, 0.1, speed0=fit_speed0)
        self.nui_names = nui
        self.names = ["km", "tm_s"] + (["delay_s"] if fit_delay else []) + nui
        self.n_nui = len(nui)
        self.n_seg = len(data.parts) - 1

    def nuisance(self, tm: float) -> np.ndarray:
        return part_nuisance(self.data, self.i, tm, speed0=self.fit_speed0)[0]

    def unpack(self, p: np.ndarray) -> tuple[float, float, float, float, float]:
        km, tm = float(p[0]), float(p[1])
        d = float(p[2]) if self.fit_delay else 0.0
        base = 2 + self.fit_delay
        th0 = float(p[base])
        w0 = float(p[base + 1]) if "speed1_deg_s" in self.nui_names else 0.0
        return km, tm, d, th0, w0

    def unit(self, tm: float, d: float) -> np.ndarray:
        return part_response(self.data, self.u, tm, d)

    def model(self, p: np.ndarray) -> np.ndarray:
        km, tm, d = float(p[0]), float(p[1]), float(p[2]) if self.fit_delay else 0.0
        return km * self.unit(tm, d) + self.nuisance(tm) @ p[2 + self.fit_delay:]

    def residual(self, p: np.ndarray) -> np.ndarray:
        return (self.model(p) - self.y)[self.rows]

    def jac(self, p: np.ndarray) -> np.ndarray:
        return self._jac(p)[self.rows]

    def _jac(self, p: np.ndarray) -> np.ndarray:
        km, tm, d = float(p[0]), float(p[1]), float(p[2]) if self.fit_delay else 0.0
        c = p[2 + self.fit_delay:]
        cols = [self.unit(tm, d)]
        htm = 1e-5 * tm
        dm = (self.unit(tm + htm, d) - self.unit(tm - htm, d)) / (2 * htm) * km
        dm = dm + (self.nuisance(tm + htm) - self.nuisance(tm - htm)) / (2 * htm) @ c
        cols.append(dm)
        if self.fit_delay:
            hd = 1e-3 * self.ts
            cols.append(km * (self.unit(tm, d + hd) - self.unit(tm, d - hd)) / (2 * hd))
        return np.column_stack([*cols, self.nuisance(tm)])

    def profile(self, tm: float, d: float) -> tuple[float, np.ndarray]:
        """Best linear parameters [Km, start states] for fixed Tm, delay; return (cost, p)."""
        a = np.column_stack([self.unit(tm, d), self.nuisance(tm)])[self.rows]
        coef, *_ = np.linalg.lstsq(a, self.y[self.rows], rcond=None)
        r = a @ coef - self.y[self.rows]
        return float(r @ r), coef


def _newey_west_cov(jac: np.ndarray, r: np.ndarray, dof: int) -> np.ndarray:
    """Sandwich covariance of least-squares estimates with Bartlett-weighted autocovariances."""
    n = r.size
    jtj_inv = np.linalg.pinv(jac.T @ jac)
    rc = r - r.mean()
    var = float(rc @ rc)
    lag = 1
    if var > 0:  # bandwidth: twice the lag where the residual autocorrelation falls below 0.1
        spec = np.fft.rfft(rc, 2 * n)
        acf = np.fft.irfft(spec * np.conj(spec))[:n] / var
        below = np.flatnonzero(acf < 0.1)
        lag = int(min(2 * (below[0] if below.size else n), n // 4))
        lag = max(lag, 1)
    g = jac * r[:, None]
    s = g.T @ g
    for ell in range(1, lag + 1):
        gam = g[ell:].T @ g[:-ell]
        s += (1.0 - ell / (lag + 1.0)) * (gam + gam.T)
    cov = jtj_inv @ s @ jtj_inv * (n / max(dof, 1))
    return cov


def _quantisation_cov(jac: np.ndarray, yhat: np.ndarray, npar: int, step: float = 1.0,
                      n_phase: int = 32) -> np.ndarray:
    """Covariance of the first ``npar`` estimates that the encoder's rounding to ``step``
    causes: the linearised shift ``pinv(J) e`` of the rounding error ``e`` of the fitted angle
    ``yhat`` at each of ``n_phase`` sub-count phases of the encoder (evenly spread: the phase
    of a real encoder is unknown), as the mean of its outer products."""
    a = np.linalg.pinv(jac)[:npar]
    c = (np.arange(n_phase) + 0.5) / n_phase - 0.5
    z = yhat[None, :] / step + c[:, None]
    e = step * (np.round(z) - z)  # (n_phase, K)
    dp = e @ a.T  # (n_phase, npar)
    return dp.T @ dp / n_phase


def fit_wheel(data: IdentData, wheel: int | str = 0, *, fit_delay: bool = True,
              fit_speed0: bool = False, max_delay_s: float = 0.2) -> WheelFit:
    """Fit Km, Tm (and delay, initial angle, optionally initial speed) of one wheel.

    Nonlinear least squares (:func:`scipy.optimize.least_squares`, trust region reflective) on
    the exact ZOH model, started from the best point of a grid over Tm and delay with the linear
    parameters profiled out.

    Parameters
    ----------
    data : IdentData
        The test.
    wheel : int or str
        Column index or wheel name.
    fit_delay : bool
        Estimate an input delay in ``[0, max_delay_s]`` (otherwise 0).
    fit_speed0 : bool
        Estimate an initial speed (for logs that start in motion).
    max_delay_s : float
        Upper bound of the delay, s.

    Returns
    -------
    WheelFit
    """
    i = data.wheels.index(wheel) if isinstance(wheel, str) else int(wheel)
    prob = _Problem(data, i, fit_delay, fit_speed0)
    ts = data.ts_s
    tms = np.geomspace(max(0.5 * ts, 1e-3), 3.0, 14)
    delays = [0.25 * ts, 2.0 * ts, 6.0 * ts] if fit_delay else [0.0]
    delays = [min(d, 0.5 * max_delay_s) for d in delays]
    best = (math.inf, 0.1, 0.0, np.zeros(1 + prob.n_nui))
    for tm in tms:
        for d in delays:
            cost, coef = prob.profile(float(tm), d)
            if cost < best[0] and coef[0] > 0:
                best = (cost, float(tm), d, coef)
    _, tm0, d0, coef = best
    km0 = float(coef[0]) if coef[0] > 0 else max(rough_gain(prob.t, prob.u, prob.y), 1e-3)
    p0 = [km0, tm0] + ([d0] if fit_delay else []) + [float(c) for c in coef[1:]]
    lo = [1e-6, 1e-4] + ([0.0] if fit_delay else []) + [-np.inf] * prob.n_nui
    hi = [np.inf, 30.0] + ([max_delay_s] if fit_delay else []) + [np.inf] * prob.n_nui
    if fit_delay:
        p0[2] = min(max(p0[2], 1e-9), max_delay_s * (1 - 1e-9))
    from scipy import optimize  # here, not at the top (the module docstring says why)

    sol = optimize.least_squares(prob.residual, np.array(p0), jac=prob.jac, bounds=(lo, hi),
                                 method="trf", x_scale="jac", xtol=1e-10, ftol=1e-10,
                                 gtol=1e-10, max_nfev=200)
    p = sol.x.copy()
    if fit_delay and sol.active_mask[2] < 0:
        p[2] = 0.0  # at the lower bound: no delay detected
    r = prob.residual(p)
    jac = prob.jac(p)
    n, npar = r.size, p.size
    free = sol.active_mask == 0
    se = np.full(npar, np.nan)
    corr = np.nan
    if free[:2].all():
        cov = _newey_west_cov(jac[:, free], r, n - int(free.sum()))
        yk = prob.y[prob.rows]
        if np.all(yk == np.round(yk)):  # whole-degree counts: their rounding's own share
            cov = cov + _quantisation_cov(jac[:, free], r + yk, int(free.sum()))
        se_free = np.sqrt(np.clip(np.diag(cov), 0, None))
        se[free] = se_free
        if se_free[0] > 0 and se_free[1] > 0:
            corr = float(cov[0, 1] / (se_free[0] * se_free[1]))
    tq = t_quantile_975(n - npar)  # 95 % two-sided
    km, tm, d, th0, w0 = prob.unpack(p)

    def ci(v: float, s: float, lower: float = -np.inf) -> tuple[float, float]:
        if not math.isfinite(s):
            return (math.nan, math.nan)
        return (max(v - tq * s, lower), v + tq * s)

    yhat = prob.model(p)
    rows = prob.rows
    dse = float(se[2]) if fit_delay else math.nan
    return WheelFit(
        wheel=data.wheels[i], km=km, tm_s=tm, delay_s=d, offset_deg=th0, speed0_deg_s=w0,
        km_se=float(se[0]), tm_se_s=float(se[1]), delay_se_s=dse,
        km_ci95=ci(km, float(se[0])), tm_ci95_s=ci(tm, float(se[1])),
        delay_ci95_s=ci(d, dse, 0.0) if fit_delay else (0.0, 0.0), corr_km_tm=corr,
        fit_pct=fit_percent(prob.y[rows], yhat[rows]), rms_deg=float(np.sqrt(np.mean(r ** 2))),
        n_samples=n, nfev=int(sol.nfev), model_angle_deg=_frozen(yhat),
        # nan where a stretch is left out: no output reads a residual there
        residual_deg=_frozen(np.where(rows, prob.y - yhat, np.nan)),
        at_bound=_at_bound(sol.active_mask, p, lo, hi, fit_delay))


def _at_bound(active: np.ndarray, p: np.ndarray, lo: list[float], hi: list[float],
              fit_delay: bool) -> tuple[tuple[str, float], ...]:
    """``(name, bound)`` of Km, Tm and (at its upper bound) the delay where the fit stopped at
    a bound (active, or within 0.1 % of the bound's own value: judged relative to the bound)."""
    names = ["Km", "Tm"] + (["delay"] if fit_delay else [])
    out = []
    for k, name in enumerate(names):
        near_lo = math.isfinite(lo[k]) and (active[k] < 0 or abs(p[k] - lo[k]) <= 1e-3 * abs(
            lo[k]))
        near_hi = math.isfinite(hi[k]) and (active[k] > 0 or abs(hi[k] - p[k]) <= 1e-3 * abs(
            hi[k]))
        if near_hi:
            out.append((name, float(hi[k])))
        elif near_lo and name != "delay":
            out.append((name, float(lo[k])))
    return tuple(out)


def minimax_km(q: list[tuple[float, float, float]]) -> tuple[float, float]:
    """Minimise ``max_i (A_i k^2 - 2 B_i k + C_i)`` over k > 0; return (k, max value).

    The maximum of convex parabolas is smallest at one parabola's vertex or where two cross.
    """
    cand = [b / a for a, b, _ in q if a > 0]
    for i in range(len(q)):
        for j in range(i + 1, len(q)):
            da, db, dc = q[i][0] - q[j][0], q[i][1] - q[j][1], q[i][2] - q[j][2]
            if abs(da) < 1e-300:
                if db != 0:
                    cand.append(dc / (2 * db))
                continue
            disc = db * db - da * dc
            if disc >= 0:
                r = math.sqrt(disc)
                cand += [(db + r) / da, (db - r) / da]
    best = (math.nan, math.inf)
    for k in cand:
        if k > 0:
            v = max(a * k * k - 2 * b * k + c for a, b, c in q)
            if v < best[1]:
                best = (k, v)
    return best


def fit_shared(data: IdentData, fits: Sequence[WheelFit], *,
               fit_speed0: bool = False) -> SharedFit:
    """Return the (Km, Tm) pair that matches every wheel equally well (minimax fit figure).

    Minimises the worse wheel's normalised error ``||y - yhat|| / ||y - mean(y)||`` (maximises
    the worse fit figure). Each wheel keeps the delay of its own fit; its initial angle (and
    speed) are re-fitted for every candidate pair. For fixed Tm every wheel's squared error is a
    parabola in Km, so the inner minimax over Km is exact; the outer search over Tm is a bounded
    Brent search on log Tm around the wheels' own Tm.

    Parameters
    ----------
    data : IdentData
        The test (two or more wheels).
    fits : sequence of WheelFit
        The per-wheel fits, in the order of ``data.wheels``.
    fit_speed0 : bool
        Re-fit an initial speed per wheel.

    Returns
    -------
    SharedFit
    """
    probs = [_Problem(data, i, False, fit_speed0) for i in range(len(data.wheels))]
    delays = [f.delay_s for f in fits]

    def project(pr: _Problem, tm: float, v: np.ndarray) -> np.ndarray:
        """``v`` on the kept samples less its best fit by the wheel's start states."""
        v = v[pr.rows]
        if pr.n_nui == 1:
            return v - v.mean()
        a = pr.nuisance(tm)[pr.rows]  # each part's own offset and, moving at its start, speed
        coef, *_ = np.linalg.lstsq(a, v, rcond=None)
        return v - a @ coef

    ybar = [pr.y[pr.rows] - pr.y[pr.rows].mean() for pr in probs]
    norms2 = [float(v @ v) for v in ybar]

    def inner(log_tm: float) -> tuple[float, float]:
        tm = math.exp(log_tm)
        q = []
        for j, pr in enumerate(probs):
            s = project(pr, tm, pr.unit(tm, delays[j]))
            yy = project(pr, tm, pr.y)
            q.append((float(s @ s) / norms2[j], float(s @ yy) / norms2[j],
                      float(yy @ yy) / norms2[j]))
        return minimax_km(q)

    tms = [f.tm_s for f in fits]
    lo, hi = math.log(0.5 * min(tms)), math.log(2.0 * max(tms))
    from scipy import optimize

    sol = optimize.minimize_scalar(lambda x: inner(x)[1], bounds=(lo, hi), method="bounded",
                                   options={"xatol": 1e-7})
    cands = [float(sol.x)] + [math.log(t) for t in tms]
    log_tm = min(cands, key=lambda x: inner(x)[1])
    km, tm = inner(log_tm)[0], math.exp(log_tm)
    model = np.empty_like(np.asarray(data.angle_deg))
    for j, pr in enumerate(probs):
        base = km * pr.unit(tm, delays[j])
        nui = pr.nuisance(tm)
        coef, *_ = np.linalg.lstsq(nui[pr.rows], (pr.y - base)[pr.rows], rcond=None)
        model[:, j] = base + nui @ coef
    fitp = tuple(fit_percent(pr.y[pr.rows], model[pr.rows, j]) for j, pr in enumerate(probs))
    return SharedFit(km, tm, data.wheels, fitp, SHARED_CRITERION, _frozen(model))


def identify(data: IdentData, *, fit_delay: bool = True, fit_speed0: bool = False,
             max_delay_s: float = 0.2) -> IdentResult:
    """Fit every wheel of ``data`` and, with two or more wheels, the shared minimax pair.

    Parameters
    ----------
    data : IdentData
        The test.
    fit_delay, fit_speed0, max_delay_s
        As for :func:`fit_wheel`.

    Returns
    -------
    IdentResult
    """
    fits = tuple(fit_wheel(data, i, fit_delay=fit_delay, fit_speed0=fit_speed0,
                           max_delay_s=max_delay_s) for i in range(len(data.wheels)))
    shared = fit_shared(data, fits, fit_speed0=fit_speed0) if len(fits) > 1 else None
    return IdentResult(data, fits, shared)
