"""What the simple model G(s) = Km/(s(Tm s+1)) misses, computed (the report's section II).

From any test (a log or a simulation) :func:`explain_mismatch` measures

* **encoder quantisation**: a residual whose samples lie within one encoder count
  (:data:`ENCODER_STEP_DEG`) at 95 % is the whole-degree rounding (0.29 deg RMS alone), and
  nothing else is blamed for it;
* **reversals** (backlash, friction changing sign): the residual's share and its sign-aligned
  step (the reversal lag) in the windows that follow each command reversal within one
  experiment; gear play and friction are named only for a lag beyond one encoder count;
* **dead zone** (Coulomb friction against a firmware duty offset): steady speeds at two
  or more command levels fit ``speed = k (u - u0)`` with a 95 % interval of ``u0`` (from the
  regression and, as its floor, each speed's own 1-degree quantisation); friction is named
  only where the interval lies above 0; ``u0`` > 0 is why Km rises with Vm
  (``Km(Vm) = k (1 - u0/Vm)``);
* **saturation**: the share of samples at the command limit (the linear model has none);
* **battery sag / drift**: Km fitted on each half of the test with Tm held;
* **left/right spread**: the wheels' Km and Tm and the fit the shared pair gives up.

With the simulator configuration it also runs an **ablation**: the same test on the detailed
robot with each effect removed in turn (backlash, friction, firmware offset, battery sag, motor
spread, and each issue-17 effect the robot has on: stick-slip, direction asymmetry, battery
discharge, centre-of-mass offset, caster friction, tyre slip; then all of them), refits,
and reports what each effect costs in fit figure and Km; the
residual differences are the part of the residual each effect causes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ev3drive.display import Item, PlotMixin, Summary, num
from ev3drive.encoding import jsonable
from ev3drive.ident.data import IdentData
from ev3drive.ident.fit import IdentResult, identify, t_quantile_975
from ev3drive.ident.response import simulate_model

__all__ = ["MismatchItem", "Ablation", "MismatchReport", "explain_mismatch", "ABLATIONS",
           "steady_speeds", "dead_zone_fit", "ENCODER_STEP_DEG"]

_TINY = 1e-9
#: One count of the EV3 encoder, deg: its rounding alone leaves 1/sqrt(12) = 0.29 deg RMS.
ENCODER_STEP_DEG = 1.0
_ROUNDING_RMS_DEG = ENCODER_STEP_DEG / math.sqrt(12.0)
#: Effects the ablation removes: name -> {batch parameter: value, or "left" to copy the left
#: motor's value} (backlash and Coulomb friction must stay > 0 in the engine).
ABLATIONS: dict[str, dict[str, Any]] = {
    "no backlash": {"robot.left.backlash_deg": 1e-6, "robot.right.backlash_deg": 1e-6},
    "no friction": {"robot.left.coulomb_n_m": _TINY, "robot.right.coulomb_n_m": _TINY,
                    "robot.body.rolling_load_n_m": 0.0},
    "no firmware offset": {"robot.firmware.pwm_offset_pct": 0.0},
    "no battery sag": {"robot.battery.internal_resistance_ohm": 0.0},
    "identical motors": {f"robot.right.{k}": "left" for k in
                         ("resistance_ohm", "ke_v_s_rad", "inertia_kg_m2", "coulomb_n_m")},
}


@dataclass(frozen=True, repr=False)
class MismatchItem(Summary):
    """One effect: a headline figure, what it means, and the numbers behind it."""

    effect: str
    value: float | None
    unit: str
    explanation: str
    evidence: dict[str, Any] = field(default_factory=dict)

    def _summary_items(self) -> list[Item]:
        return [Item("effect", self.effect, False),
                Item("value", f"{num(self.value)} {self.unit}".strip(), False)]

    def _detail_items(self) -> list[Item]:
        return [Item("explanation", self.explanation)]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"effect": self.effect, "value": self.value, "unit": self.unit,
                "explanation": self.explanation, "evidence": jsonable(self.evidence)}


@dataclass(frozen=True, eq=False, repr=False)
class Ablation(Summary):
    """The test refitted on the robot with one effect removed."""

    name: str
    km: tuple[float, ...]
    tm_s: tuple[float, ...]
    fit_pct: tuple[float, ...]
    residual_deg: np.ndarray = field(repr=False)

    def _summary_items(self) -> list[Item]:
        return [Item("without", self.name, False),
                Item("Km", "/".join(f"{v:.3g}" for v in self.km)),
                Item("Tm", "/".join(f"{v:.3g}" for v in self.tm_s) + " s"),
                Item("fit", "/".join(f"{v:.1f}" for v in self.fit_pct) + " %")]


@dataclass(frozen=True, eq=False, repr=False)
class MismatchReport(Summary, PlotMixin):
    """Items of the account plus the arrays the residual figure shows.

    ``repr`` names the effects with their headline figures; ``.plot()`` the residual with the
    reversal windows, the dead zone and the ablations.
    """

    items: tuple[MismatchItem, ...]
    wheels: tuple[str, ...]
    time_s: np.ndarray = field(repr=False)
    residual_deg: np.ndarray = field(repr=False)
    reversal_times_s: np.ndarray = field(repr=False)
    window_s: float = 0.0
    ablations: tuple[Ablation, ...] = ()
    levels_pct: np.ndarray | None = field(default=None, repr=False)
    speeds_deg_s: np.ndarray | None = field(default=None, repr=False)
    left_out_s: tuple[tuple[float, float], ...] = ()

    def item(self, effect: str) -> MismatchItem:
        """Return the item named ``effect``."""
        for it in self.items:
            if it.effect == effect:
                return it
        raise KeyError(effect)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (items and ablation table; no arrays)."""
        return {
            "items": [it.to_dict() for it in self.items],
            "ablations": [{"name": a.name, "km": dict(zip(self.wheels, a.km, strict=True)),
                           "tm_s": dict(zip(self.wheels, a.tm_s, strict=True)),
                           "fit_pct": dict(zip(self.wheels, a.fit_pct, strict=True))}
                          for a in self.ablations],
        }

    def text(self) -> str:
        """The account as short paragraphs, one per effect."""
        return "\n".join(f"- {it.effect}: {it.explanation}" for it in self.items)

    def _summary_items(self) -> list[Item]:
        items = [Item(it.effect, f"{num(it.value)} {it.unit}".strip()) for it in self.items[:3]]
        if len(self.items) > 3:
            items.append(Item("more", f"and {len(self.items) - 3} more effects", False))
        return items

    def _detail_items(self) -> list[Item]:
        return [Item(it.effect, it.explanation) for it in self.items]


# --------------------------------------------------------------------------------------------
# Measurements on one test
# --------------------------------------------------------------------------------------------


def _segments(u: np.ndarray, restarts: tuple[int, ...] = ()) -> list[tuple[int, int]]:
    """Index ranges [start, stop) over which the command is constant (a restart of the log's
    time ends one too)."""
    edges = np.union1d(np.flatnonzero(np.diff(u) != 0) + 1, np.asarray(restarts, dtype=int))
    bounds = np.concatenate([[0], edges, [u.size]])
    return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


def steady_speeds(data: IdentData, wheel: int, tm_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (command level %, steady speed deg/s) of every constant-command segment.

    The speed is the angle's slope over the second half of a segment, or from ``3 Tm`` after
    its start if that is later (so the transient has died out to 5 %); segments shorter than
    ``5 Tm``, and those with samples :attr:`~ev3drive.ident.data.IdentData.left_out`, are
    skipped. (The 1 s steps of ``tests/test_real_logs.py`` give a linear fit whose Tm,
    inflated by the dead zone, is 0.13 s: 8 Tm, the earlier rule, skipped every one of them.)
    """
    lv, sp, _ = _steady(data, wheel, tm_s)
    return lv, sp


def _steady(data: IdentData, wheel: int, tm_s: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`steady_speeds` and each speed's standard error from the encoder's rounding
    alone (a slope through samples with 0.29 deg RMS error), deg/s."""
    t, u, y = data.time_s, data.command_pct[:, wheel], data.angle_deg[:, wheel]
    kept = data.kept[:, wheel]
    lv, sp, se = [], [], []
    for a, b in _segments(u, data.restarts):
        if u[a] == 0 or t[b - 1] - t[a] < 5 * tm_s or not kept[a:b].all():
            continue  # at rest, too short, or left out (a stuck encoder says nothing)
        m = max((a + b) // 2, int(np.searchsorted(t, t[a] + 3 * tm_s)))
        if b - m < 5:
            continue
        tt = t[m:b] - t[m]
        slope = np.polyfit(tt, y[m:b], 1)[0]
        lv.append(float(u[a]))
        sp.append(float(slope))
        se.append(_ROUNDING_RMS_DEG / float(np.sqrt(np.sum((tt - tt.mean()) ** 2))))
    return np.array(lv), np.array(sp), np.array(se)


def dead_zone_fit(levels: np.ndarray, speeds: np.ndarray) -> tuple[float, float] | None:
    """Fit ``|speed| = k (|u| - u0)``; return ``(k, u0)`` or None with fewer than 2 levels."""
    a, s = np.abs(levels), np.abs(speeds)
    if np.unique(np.round(a, 6)).size < 2:
        return None
    k, c = np.polyfit(a, s, 1)
    return float(k), float(-c / k)


def _dead_zone_interval(a: np.ndarray, s: np.ndarray, se: np.ndarray | None
                        ) -> tuple[float, float]:
    """95 % interval of ``u0`` in ``|speed| = k (|u| - u0)``: the regression's covariance, its
    residual variance floored by the speeds' own quantisation variance ``se**2`` (with two
    levels the regression has no residual, and the rounding is all that is known)."""
    n = a.size
    x = np.column_stack([a, np.ones(n)])
    coef, *_ = np.linalg.lstsq(x, s, rcond=None)
    k, c = float(coef[0]), float(coef[1])
    rss = float(np.sum((x @ coef - s) ** 2))
    floor = float(np.mean(se ** 2)) if se is not None and se.size else 0.0
    var = max(rss / (n - 2) if n > 2 else 0.0, floor)
    if var == 0.0 or k <= 0:
        return (math.nan, math.nan)
    cov = var * np.linalg.inv(x.T @ x)
    u0 = -c / k
    # delta method for u0 = -c / k
    g = np.array([c / k ** 2, -1.0 / k])
    sd = float(np.sqrt(max(g @ cov @ g, 0.0)))
    q = t_quantile_975(n - 2) if n > 2 and rss / (n - 2) >= floor else 1.96
    return (u0 - q * sd, u0 + q * sd)


def _reversal_item(data: IdentData, result: IdentResult, analysis: Any | None = None
                   ) -> tuple[MismatchItem, np.ndarray, float]:
    """The reversal lag, measured in the dead-zone model's residual where ``analysis`` (a
    :class:`~ev3drive.ident.real.LogAnalysis` of the same data) is given, so friction, fitted
    in each direction, is not mistaken for gear play; else in the G(s) residual, where the
    comparison with the starts that keep the direction separates the two."""
    t = data.time_s
    tm = float(np.median([w.tm_s for w in result.wheels]))
    # here, not at the top: ident.real loads scipy.optimize, which the figure processes that
    # import this module for its result types must not wait for
    from ev3drive.ident.real.evidence import reversal_indices, reversal_lag

    win = max(3.0 * tm, 5 * data.ts_s)
    lags, shares, fracs = [], [], []
    rev_all: set[int] = set()
    for i, w in enumerate(result.wheels):
        u, r = data.command_pct[:, i], np.asarray(w.residual_deg)
        rl = None
        if analysis is not None:  # its own measurement, the one the notes quote
            rw = analysis.wheel(w.wheel)
            r = np.where(rw.used, data.angle_deg[:, i] - rw.model_angle_deg, np.nan)
            rl = rw.reversal
            win = rl.window_s if rl is not None else win
        if rl is None:
            rl = reversal_lag(t, u, r, data.part_index, win, ENCODER_STEP_DEG)
        lags.append(rl)
        rev = reversal_indices(u)
        rev_all.update(rev.tolist())
        mask = np.zeros(t.size, bool)
        for k in rev:
            mask[k:int(np.searchsorted(t, t[k] + win))] = True
        r = np.where(np.isfinite(r), r, 0.0)  # a stretch left out holds no residual
        energy = float(r @ r)
        shares.append(100 * float(r[mask] @ r[mask]) / energy if energy > 0 else math.nan)
        fracs.append(100 * float(mask.mean()))
    rev_t = t[np.array(sorted(rev_all), dtype=int)] if rev_all else np.array([])
    if not rev_all:  # a single step or a one-direction test: nothing to measure, no NaN text
        return (MismatchItem("reversals (friction, backlash)", None, "% of squared residual",
                             "no command reversal in this test: the reversal effects (Coulomb "
                             "friction flipping sign, the gears' free play) are not measured.",
                             {"window_s": win, "n_reversals": 0}), rev_t, win)
    share = float(np.nanmean(shares))
    frac = float(np.mean(fracs))
    q = ENCODER_STEP_DEG
    n = len(rev_t)
    model = ("the dead-zone model (friction fitted in each direction)" if analysis is not None
             else "the model")
    head = (f"{n} reversal{'s' if n != 1 else ''}; the {win:.2f} s after each ({frac:.0f} % "
            f"of the time) hold {share:.0f} % of the squared residual.")
    parts = []
    for w, rl in zip(data.wheels, lags, strict=True):
        who = f"{w}: " if len(lags) > 1 else ""
        lr, ls = rl.mean("reversal"), rl.mean("same")
        nr = len(rl.after_reversal)
        ends = (f"{who}after the {nr} reversal{'s' if nr != 1 else ''} the measured angle ends "
                f"{lr:+.1f} deg (along the new direction) from {model}")
        ns = len(rl.after_same)
        same = (f"after the {ns} start{'s' if ns != 1 else ''} that keep the direction "
                f"{ls:+.1f} deg")
        if rl.verdict == "not_measured":
            parts.append(f"{who}no reversal within one experiment, so no reversal lag is "
                         "measured: gear play and friction changing sign are not named.")
        elif rl.verdict == "none":
            parts.append(ends + f", within one encoder count ({q:g} deg): no reversal lag "
                         "shows, so neither gear play nor friction changing sign is named.")
        elif rl.verdict == "cannot_tell":
            parts.append(ends + f", a lag of {abs(lr):.1f} encoder counts: gear play or "
                         "friction changing sign, which this test cannot tell apart (no start "
                         "that keeps the direction to compare).")
        elif rl.verdict == "gear_play":
            parts.append(ends + f", {same}: gear play of about {rl.play_deg:.1f} deg (the "
                         "reversal lag beyond the starts', per direction"
                         + (f", +- {2 * rl.excess_se_deg:.1f}" if math.isfinite(
                             rl.excess_se_deg) else "")
                         + "), crossed at each reversal; the lag every start shares is "
                         "friction or a dead zone, not gear play.")
        else:
            parts.append(ends + f", {same}: no reversal lag beyond the starts' (the excess per "
                         f"direction, {rl.excess_deg:+.1f} deg, is within one count or its "
                         "scatter), so it is not gear play: every start lags "
                         "alike (static friction or a dead zone; the dead zone item says "
                         "whether friction shows).")
    expl = head + " " + " ".join(p[0].upper() + p[1:] for p in parts)
    ev = {"window_s": win, "n_reversals": len(rev_t),
          "residual_share_pct": dict(zip(data.wheels, shares, strict=True)),
          "time_share_pct": frac,
          "measured_in": "dead-zone model" if analysis is not None else "G(s)",
          "step_after_reversal_deg": {w: rl.mean("reversal") for w, rl in
                                      zip(data.wheels, lags, strict=True)},
          "step_after_same_direction_start_deg": {w: rl.mean("same") for w, rl in
                                                  zip(data.wheels, lags, strict=True)},
          "reversal_lag": {w: rl.to_dict() for w, rl in zip(data.wheels, lags, strict=True)}}
    item = MismatchItem("reversals (friction, backlash)", share, "% of squared residual", expl,
                        ev)
    return item, rev_t, win


def _quantisation_item(result: IdentResult) -> tuple[MismatchItem, bool]:
    """Whether the residual is the encoder's whole-degree rounding: 95 % of its samples within
    one count; the item and that verdict."""
    r = np.concatenate([np.asarray(w.residual_deg) for w in result.wheels])
    r = r[np.isfinite(r)]
    rms = float(np.sqrt(np.mean(r ** 2)))
    p95 = float(np.percentile(np.abs(r), 95))
    within = p95 <= ENCODER_STEP_DEG
    if within:
        expl = (f"the residual, {rms:.2f} deg RMS with 95 % of the samples within "
                f"{p95:.2f} deg, is within the encoder's {ENCODER_STEP_DEG:g}-degree step "
                f"(its rounding alone gives {_ROUNDING_RMS_DEG:.2f} deg RMS): it is the "
                "quantisation; the model misses nothing this test can show beyond it.")
    else:
        expl = (f"the residual, {rms:.2f} deg RMS with 95 % of the samples within {p95:.2f} "
                f"deg, exceeds the encoder's {ENCODER_STEP_DEG:g}-degree step (rounding alone "
                f"gives {_ROUNDING_RMS_DEG:.2f} deg RMS): the model misses more than the "
                "quantisation (the other items say what).")
    return MismatchItem("encoder quantisation", rms, "deg RMS residual", expl,
                        {"rms_residual_deg": rms, "p95_abs_residual_deg": p95,
                         "encoder_step_deg": ENCODER_STEP_DEG,
                         "rounding_rms_deg": _ROUNDING_RMS_DEG,
                         "within_quantisation": within}), within


def _spread_item(result: IdentResult) -> MismatchItem | None:
    if len(result.wheels) < 2 or result.shared is None:
        return None
    km = np.array([w.km for w in result.wheels])
    tm = np.array([w.tm_s for w in result.wheels])
    dkm = 100 * float((km.max() - km.min()) / km.mean())
    dtm = 100 * float((tm.max() - tm.min()) / tm.mean())
    own = [w.fit_pct for w in result.wheels]
    loss = [o - s for o, s in zip(own, result.shared.fit_pct, strict=True)]
    names = [w.wheel for w in result.wheels]
    expl = (f"Km differs by {dkm:.1f} % and Tm by {dtm:.1f} % between the wheels "
            f"({', '.join(f'{n} {k:.2f}' for n, k in zip(names, km, strict=True))}); one shared "
            f"pair costs {max(loss):.1f} points of fit on the worse wheel. An open-loop robot "
            "with equal commands therefore veers.")
    return MismatchItem("left/right spread", dkm, "% Km difference", expl,
                        {"km": dict(zip(names, km.tolist(), strict=True)),
                         "tm_s": dict(zip(names, tm.tolist(), strict=True)),
                         "tm_difference_pct": dtm,
                         "fit_loss_of_shared_pair_pct": dict(zip(names, loss, strict=True))})


def _saturation_item(data: IdentData, limit: float) -> MismatchItem:
    u = np.abs(data.command_pct)
    share = 100 * float(np.mean(u >= limit - 1e-9))
    if share == 0:
        expl = (f"not reached in this test (|u| <= {u.max():g} % < {limit:g} %); the model is "
                f"linear for any command but the brick clips at +/-{limit:g} %, so a controller "
                "that asks for more gets less (the design must keep |u| below it).")
    else:
        expl = (f"{share:.1f} % of the samples sit at the {limit:g} % limit, where the real "
                "response stops growing with the command and the model overshoots.")
    return MismatchItem("saturation", share, "% of samples at the limit", expl,
                        {"limit_pct": limit, "max_abs_command_pct": float(u.max())})


def _drift_item(data: IdentData, result: IdentResult) -> MismatchItem:
    t = data.time_s
    half = t[0] + 0.5 * (t[-1] - t[0])
    drifts = []
    for i, w in enumerate(result.wheels):
        u, y = data.command_pct[:, i], data.angle_deg[:, i]
        s = simulate_model(t, u, 1.0, w.tm_s, delay_s=w.delay_s)
        # Km on each half by least squares on the increments (offset-free), Tm held; none
        # across a restart of the log's time (the encoder was reset in the stitched gap)
        ok = data.continuous & data.kept[1:, i] & data.kept[:-1, i]  # nor a left-out stretch
        ks = []
        for sel in (t <= half, t > half):
            keep = ok & sel[1:] & sel[:-1]
            ds, dy = np.diff(s)[keep], np.diff(y)[keep]
            ks.append(float(ds @ dy / (ds @ ds)) if ds @ ds > 0 else math.nan)
        drifts.append(100 * (ks[1] - ks[0]) / ks[0])
    d = float(np.nanmean(drifts))
    expl = (f"Km of the second half differs by {d:+.1f} % from the first (Tm held): a battery "
            "that sags under load, or a motor warming up, changes the gain the model keeps "
            "constant.")
    return MismatchItem("gain drift (battery sag)", d, "% Km change, 2nd vs 1st half", expl,
                        {"drift_pct": dict(zip(data.wheels, drifts, strict=True))})


# --------------------------------------------------------------------------------------------
# With the simulator
# --------------------------------------------------------------------------------------------


def _ablation_batch(config: Any) -> list[tuple[str, dict[str, float]]]:
    from ev3drive.model.presets import effects_on
    from ev3drive.sim.packing import pack_params  # noqa: F401  (the simulator must be importable)

    robot = config.robot
    left = robot.left
    variants: list[tuple[str, dict[str, float]]] = [("as built", {})]
    for name, changes in ABLATIONS.items():
        resolved = {k: float(getattr(left, k.rsplit(".", 1)[1])) if v == "left" else float(v)
                    for k, v in changes.items()}
        if name == "no friction" and (left.static_friction_n_m > 0
                                      or robot.right.static_friction_n_m > 0):
            resolved.update({f"robot.{w}.static_friction_n_m": 0.0 for w in ("left", "right")})
        variants.append((name, resolved))
    # all removed: copy the left motor first, then remove friction etc. from both
    everything = dict(variants[-1][1]) if variants[-1][0] == "identical motors" else {}
    # the real-motor effects that are on (none in the lab robot), each removed in turn
    variants += [(name, changes) for name, changes, _ in effects_on(robot)]
    for name, resolved in variants[1:]:
        if name != "identical motors":
            everything.update(resolved)
    variants.append(("all removed", everything))
    return variants


def _current(config: Any, key: str) -> float:
    obj: Any = config
    for part in key.split("."):
        obj = getattr(obj, part)
    return float(obj)


def _ablations(config: Any) -> tuple[Ablation, ...]:
    from ev3drive.sim.run import simulate_batch

    variants = _ablation_batch(config)
    keys = sorted({k for _, ch in variants for k in ch})
    var = {k: np.array([ch.get(k, _current(config, k)) for _, ch in variants]) for k in keys}
    batch = simulate_batch(config.replace(mode="identify", disturbance=False), var)
    out = []
    for j, (name, _) in enumerate(variants):
        data = IdentData(batch.time_s, batch.command_pct[j], batch.angle_deg[j])
        res = identify(data, fit_delay=False)
        out.append(Ablation(name, tuple(w.km for w in res.wheels),
                            tuple(w.tm_s for w in res.wheels),
                            tuple(w.fit_pct for w in res.wheels),
                            np.column_stack([w.residual_deg for w in res.wheels])))
    return tuple(out)


def _ablation_item(abl: tuple[Ablation, ...]) -> MismatchItem:
    base = abl[0]

    def rms(a: Ablation) -> float:
        return float(np.sqrt(np.mean(a.residual_deg ** 2)))

    rows: dict[str, Any] = {"as built": {"rms_residual_deg": rms(base), "km": list(base.km),
                                         "tm_s": list(base.tm_s), "fit_pct": list(base.fit_pct)}}
    parts = []
    for a in abl[1:]:
        dfit = float(np.mean(a.fit_pct) - np.mean(base.fit_pct))
        dkm = float(100 * (np.mean(a.km) / np.mean(base.km) - 1))
        dtm = float(100 * (np.mean(a.tm_s) / np.mean(base.tm_s) - 1))
        rows[a.name] = {"fit_gain_pct_points": dfit, "km_change_pct": dkm,
                        "tm_change_pct": dtm, "rms_residual_deg": rms(a),
                        "km": list(a.km), "tm_s": list(a.tm_s), "fit_pct": list(a.fit_pct)}
        parts.append(f"{a.name}: RMS residual {rms(a):.2f} deg, Km {dkm:+.1f} %, "
                     f"Tm {dtm:+.1f} %")
    expl = (f"as built the residual is {rms(base):.2f} deg RMS (1-deg encoder steps alone give "
            "0.29); the same test with each effect removed and refitted gives "
            + "; ".join(parts) + ".")
    return MismatchItem("ablation", rms(base) - rms(abl[-1]),
                        "deg RMS residual caused by the effects together", expl, rows)


def _dead_zone_sim(config: Any, levels: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    from ev3drive.sim.run import simulate_batch

    cfg = config.replace(mode="identify", disturbance=False)
    batch = simulate_batch(cfg, {"lab.vm_pct": np.array(levels)})
    lv, sp = [], []
    for j in range(batch.n_runs):
        data = IdentData(batch.time_s, batch.command_pct[j], batch.angle_deg[j])
        per = [steady_speeds(data, i, 0.1) for i in range(2)]
        lv.append(np.abs(per[0][0]).mean())
        sp.append([np.abs(p[1]).mean() for p in per])
    return np.array(lv), np.array(sp)


def _physics_dead_zone(robot: Any, wheel: str) -> float:
    """Command (%) whose duty just balances Coulomb + rolling friction, from the robot's data."""
    m = getattr(robot, wheel)
    torque = m.coulomb_n_m + robot.body.rolling_load_n_m
    volts = m.resistance_ohm * torque / (m.gear_efficiency * m.ke_v_s_rad)
    duty = 100 * volts / robot.battery.open_circuit_v
    fw = robot.firmware
    return (duty - fw.pwm_offset_pct) / fw.pwm_slope


def _dead_zone_item(levels: np.ndarray, speeds: np.ndarray, wheels: tuple[str, ...],
                    robot: Any | None, offset_pct: float | None,
                    speed_se: np.ndarray | None = None) -> MismatchItem | None:
    """The dead zone per direction, from steady speeds at two or more |command| levels.

    Levels are signed (a log) or positive (the simulator's batch); each direction is fitted on
    its own |command|, and Km at a level is the measured steady speed over |command| there, so
    the text quotes what the data say next to what the straight-line fit gives. ``speed_se``
    (as ``speeds``) is each speed's standard error from the encoder's rounding, the floor of
    ``u0``'s interval; Coulomb friction is named only in a direction whose interval lies above 0.
    """
    per_dir: dict[str, dict[str, Any]] = {}
    parts = []
    for sign, name in ((1.0, "positive"), (-1.0, "negative")):
        sel = np.sign(levels) == sign
        a = np.abs(levels[sel])
        if np.unique(np.round(a, 6)).size < 2:
            continue
        fits = [dead_zone_fit(a, speeds[sel, i]) for i in range(speeds.shape[1])]
        if any(f is None for f in fits):
            continue
        u0 = [f[1] for f in fits]  # type: ignore[index]
        k = [f[0] for f in fits]  # type: ignore[index]
        cis = [_dead_zone_interval(a, np.abs(speeds[sel, i]),
                                   None if speed_se is None else speed_se[sel, i])
               for i in range(speeds.shape[1])]
        u0m, km_ = float(np.mean(u0)), float(np.mean(k))
        lo, hi = float(a.min()), float(a.max())
        measured = np.abs(speeds[sel]).mean(axis=1) / a  # Km = speed / |u|, mean of the wheels
        m_lo, m_hi = float(measured[a == lo].mean()), float(measured[a == hi].mean())
        f_lo, f_hi = km_ * (1 - u0m / lo), km_ * (1 - u0m / hi)
        n_lv = int(np.unique(np.round(a, 6)).size)
        ci_lo = min(c[0] for c in cis)
        ci_hi = max(c[1] for c in cis)
        verdict = ("friction" if ci_lo > 0 else "offset" if ci_hi < 0 else
                   "none" if math.isfinite(ci_lo) else "unknown")
        per_dir[name] = {"u0_pct": dict(zip(wheels, u0, strict=True)),
                         "u0_ci95_pct": dict(zip(wheels, [list(c) for c in cis], strict=True)),
                         "k_deg_s_per_pct": dict(zip(wheels, k, strict=True)),
                         "abs_levels_pct": a.tolist(), "n_levels": n_lv,
                         "km_measured": measured.tolist(),
                         "km_at_lowest": m_lo, "km_at_highest": m_hi, "shows": verdict}
        trend = "rises" if m_hi >= m_lo else "falls"
        per_dir[name]["km_fit_at_lowest"], per_dir[name]["km_fit_at_highest"] = f_lo, f_hi
        ci_txt = (f" (u0 95 %: {ci_lo:+.1f} to {ci_hi:+.1f})" if math.isfinite(ci_lo) else
                  " (u0: no interval)")
        parts.append((name, u0m, ", ".join(f"{w} {v:+.1f}" for w, v in zip(wheels, u0,
                                                                            strict=True)),
                      f"{trend} with |u|: {m_lo:.2f} at {lo:g} % to {m_hi:.2f} at {hi:g} %"
                      + ci_txt, verdict, n_lv))
    if not per_dir:
        return None
    u0_w = {w: float(np.mean([d["u0_pct"][w] for d in per_dir.values()])) for w in wheels}
    k_w = {w: float(np.mean([d["k_deg_s_per_pct"][w] for d in per_dir.values()]))
           for w in wheels}
    u0m = float(np.mean(list(u0_w.values())))
    offset = ("" if offset_pct is None else
              f", partly cancelled by the firmware's duty offset (+{offset_pct:g} %)")
    if len(parts) == 1:  # one direction (the simulator's batch, or a one-sided log)
        name, u0d, per_w, trend, _, _ = parts[0]
        side = "" if name == "positive" else " (negative commands)"
        expl = (f"steady speed grows like k (|u| - u0) with u0 = {u0d:+.1f} %{side} (per wheel "
                f"{per_w}); Km = speed/|u| {trend}.")
    else:
        expl = ("steady speed grows like k (|u| - u0) in each direction: " + "; ".join(
            f"{name} commands u0 = {u0d:+.1f} % ({per_w}), Km = speed/|u| {trend}"
            for name, u0d, per_w, trend, _, _ in parts) + ".")
    by = {v: [(p[0], p[5]) for p in parts if p[4] == v] for v in ("friction", "offset", "none")}

    def which(group: list[tuple[str, int]]) -> str:
        if len(parts) == 1:  # the one direction is named above
            return f"{group[0][1]} levels"
        return " and ".join(f"{n} commands ({lv} levels)" for n, lv in group)

    if by["friction"]:
        u0f = [p[1] for p in parts if p[4] == "friction"]
        eats = (f"{min(u0f):.1f}-{max(u0f):.1f}" if round(min(u0f), 1) != round(max(u0f), 1)
                else f"{u0f[0]:.1f}")
        expl += (f" Coulomb friction shows as a dead zone ({which(by['friction'])}): it eats "
                 f"the first {eats} % of command{offset}; the model's Km is one number.")
    if by["none"]:
        expl += (f" No dead zone shows ({which(by['none'])}): u0's interval includes 0, so "
                 "no friction is named and one Km holds across the levels.")
    if by["offset"]:
        expl += (f" A negative dead zone ({which(by['offset'])}): the motor runs faster than "
                 "proportional at low command (a firmware duty offset outweighing friction).")
    ev: dict[str, Any] = {"u0_pct": u0_w, "k_deg_s_per_pct": k_w,
                          "levels_pct": levels.tolist(), "per_direction": per_dir}
    if robot is not None:
        ev["u0_from_robot_physics_pct"] = {w: _physics_dead_zone(robot, w) for w in wheels}
        expl += (" The robot's friction, resistance and constants predict u0 = "
                 + ", ".join(f"{w} {v:+.1f}" for w, v in ev["u0_from_robot_physics_pct"].items())
                 + " % (static balance, no back-EMF).")
    return MismatchItem("dead zone (friction vs firmware offset)", u0m, "% command", expl, ev)


def explain_mismatch(result: IdentResult, *, config: Any | None = None,
                     dead_zone_levels_pct: tuple[float, ...] = (10, 15, 20, 30, 45, 60, 80),
                     analysis: Any | None = None) -> MismatchReport:
    """Compute the account of what G(s) misses for the test behind ``result``.

    Parameters
    ----------
    result : IdentResult
        The identification of the test (its residuals are analysed).
    config : SimConfig, optional
        The simulator configuration of the test; adds the ablation study and a dead-zone batch
        at ``dead_zone_levels_pct`` (a log can show the dead zone only if it holds two or more
        command levels).
    dead_zone_levels_pct : tuple of float
        Test voltages of the dead-zone batch, %.
    analysis : LogAnalysis, optional
        :func:`~ev3drive.ident.real.analyse_log` of the same data: the reversal lag is then
        measured in its residual (friction fitted in each direction), not in G(s)'s.

    Returns
    -------
    MismatchReport
    """
    data = result.data
    items: list[MismatchItem] = []
    if data.left_out:
        n = int(np.count_nonzero(~data.kept))
        where = "; ".join(f"{lo.wheel} {lo.start_s:.2f}-{lo.stop_s:.2f} s, {lo.n_samples} "
                          f"samples: {lo.message}" for lo in data.left_out)
        items.append(MismatchItem(
            "samples left out", float(n), "samples",
            f"{n} of {data.n_samples * len(data.wheels)} samples are left out of the fit, this "
            f"account and the figures (shaded there): {where}.",
            {"left_out": [lo.to_dict() for lo in data.left_out]}))
    quant, within = _quantisation_item(result)
    if within or config is None:  # with the simulator, the ablation measures it otherwise
        items.append(quant)
    rev_item, rev_t, win = _reversal_item(data, result, analysis)
    items.append(rev_item)
    robot = config.robot if config is not None else None
    speed_se = None
    if config is not None:
        levels, speeds = _dead_zone_sim(config, dead_zone_levels_pct)
    else:
        tm = float(np.median([w.tm_s for w in result.wheels]))
        per = [_steady(data, i, tm) for i in range(len(data.wheels))]
        common = min(p[0].size for p in per)
        levels = per[0][0][:common]
        speeds = np.column_stack([p[1][:common] for p in per]) if common else np.empty((0, 1))
        speed_se = np.column_stack([p[2][:common] for p in per]) if common else None
    dz = _dead_zone_item(levels, speeds, data.wheels, robot,
                         robot.firmware.pwm_offset_pct if robot is not None else None,
                         speed_se) if levels.size else None
    items.append(dz or MismatchItem(
        "dead zone (friction vs firmware offset)", None, "% command",
        "not measurable: fewer than two steady command levels in each direction; run "
        "tests at two or more Vm (the sweep does)."))
    limit = robot.firmware.command_limit_pct if robot is not None else 100.0
    items.append(_saturation_item(data, limit))
    items.append(_drift_item(data, result))
    spread = _spread_item(result)
    if spread is not None:
        items.append(spread)
    abl: tuple[Ablation, ...] = ()
    if config is not None:
        abl = _ablations(config)
        items.append(_ablation_item(abl))
    resid = np.column_stack([w.residual_deg for w in result.wheels])
    return MismatchReport(tuple(items), data.wheels, np.asarray(data.time_s), resid, rev_t, win,
                          abl, levels if levels.size else None,
                          speeds if levels.size else None,
                          tuple((lo.start_s, lo.stop_s) for lo in data.left_out))
