"""Controllers beyond P as design objects: lead/lag, PI with anti-windup, PID, 2DOF.

Each family is a frozen dataclass holding its parameters, the sampling period and the
discretisation method. It gives

* its continuous form ``C(s)`` (:meth:`FamilyDesign.continuous`, numerator and denominator in
  descending powers of ``s``; :meth:`FamilyDesign.tf` as a python-control transfer function),
* its discretisation by Tustin (prewarped at ``prewarp_rad_s`` if given), zero-order hold or
  pole-zero matching (:func:`discretise`), as coefficients in powers of ``z^-1`` with
  ``den[0] = 1`` (MATLAB's ``tfdata`` order),
* the difference equation those coefficients mean (:meth:`FamilyDesign.difference_equation`),
* the :class:`~ev3drive.model.controllers.DiscreteController` that the linear loop, the
  simulator and the exporters run (:meth:`FamilyDesign.controller`),
* a rule that designs it from a model box (``from_box``; :mod:`ev3drive.design.optimise`
  searches the parameters for the best worst case).

The families (``C(s)``, gains in %/deg)::

    p      Kc
    lead   K (s/wz + 1) / (s/wp + 1), wp > wz   (phase lead around sqrt(wz wp))
    lag    the same with wp < wz                (DC gain K, high-frequency gain K wp/wz)
    pi     Kp (1 + 1/(Ti s))                    (+ back-calculation anti-windup, aw_beta)
    pid    Kp (1 + 1/(Ti s) + Td s/(Td/N s + 1))
    2dof   C_OL(s) on the reference (the lab's open-loop inverse, Tustin as in the script)
           plus any of the above on the error: u = C_OL r + C_fb (r - y)

The matched method maps every pole and zero by ``z = exp(s Ts)`` and matches the DC gain, as
``control.c2d(..., 'matched')`` does; zeros at infinity are not mapped (they become delays). A
pole at ``s = 0`` (PI, PID) has no DC gain to match, so the integrator-free part is matched
and each integrator becomes ``Ts / (z - 1)`` (the same low-frequency asymptote as ``1/s``).
"""

from __future__ import annotations

import cmath
import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from ev3drive.display import Item, Summary, ms, num
from ev3drive.errors import ParameterError, check_finite, check_positive
from ev3drive.model.controllers import MAX_COEFFS, DiscreteController, tustin_open_loop_coeffs
from ev3drive.model.params import FeedbackSpecs, ModelRanges

__all__ = [
    "METHODS",
    "FAMILIES",
    "Method",
    "discretise",
    "FamilyDesign",
    "Singularity",
    "s_of_z",
    "ProportionalDesign",
    "LeadLagDesign",
    "PIDesign",
    "PIDDesign",
    "TwoDOFDesign",
    "family_from_box",
]

Method = Literal["tustin", "zoh", "matched"]
METHODS: tuple[str, ...] = ("tustin", "zoh", "matched")
#: The ``--controller`` names, in the order the comparison lists them.
FAMILIES: tuple[str, ...] = ("p", "lead", "lag", "pi", "pid", "2dof")


# --------------------------------------------------------------------------------------------
# discretisation


def _trim(p: np.ndarray) -> np.ndarray:
    p = np.trim_zeros(np.asarray(p, dtype=float), "f")
    return p if p.size else np.zeros(1)


def _tustin(num_s: np.ndarray, den_s: np.ndarray, ts_s: float, prewarp_rad_s: float | None
            ) -> tuple[np.ndarray, np.ndarray]:
    # s = c (1 - q) / (1 + q), q = z^-1; multiply through by (1 + q)^n, n = deg den
    c = 2.0 / ts_s if prewarp_rad_s is None else prewarp_rad_s / math.tan(
        prewarp_rad_s * ts_s / 2.0)
    n = den_s.size - 1
    pw = np.polynomial.polynomial.polypow  # ascending coefficients: powers of q = z^-1

    def subst(p: np.ndarray) -> np.ndarray:
        out = np.zeros(n + 1)
        for i, a in enumerate(p):  # p has n + 1 entries; a multiplies s^(n - i)
            k = n - i
            out += a * c**k * np.convolve(pw([1.0, -1.0], k), pw([1.0, 1.0], n - k))
        return out

    return subst(num_s), subst(den_s)


def _z_to_zinv(num_z: np.ndarray, den_z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Descending powers of ``z`` (deg num <= deg den) to powers of ``z^-1``."""
    num_z, den_z = _trim(num_z), _trim(den_z)
    if num_z.size > den_z.size:
        raise ParameterError("controller", (num_z.tolist(), den_z.tolist()),
                             "is not proper after discretisation")
    return np.concatenate([np.zeros(den_z.size - num_z.size), num_z]), den_z


def _matched(num_s: np.ndarray, den_s: np.ndarray, ts_s: float
             ) -> tuple[np.ndarray, np.ndarray]:
    zeros = np.roots(num_s) if num_s.size > 1 else np.zeros(0)
    poles = np.roots(den_s) if den_s.size > 1 else np.zeros(0)
    at0 = np.abs(poles) < 1e-12
    n_int = int(at0.sum())
    rest = poles[~at0]
    # the integrator-free part C0(s) = s^n_int C(s): its DC gain is k_s prod(-z) / prod(-p)
    k_s = num_s[0] / den_s[0]
    dc0 = k_s * np.prod(-zeros) / np.prod(-rest)
    zz, zp = np.exp(zeros * ts_s), np.exp(rest * ts_s)
    gain = dc0.real / (np.prod(1.0 - zz) / np.prod(1.0 - zp)).real
    num_z = gain * np.real(np.poly(zz)) if zz.size else np.array([gain])
    den_z = np.real(np.poly(zp)) if zp.size else np.array([1.0])
    for _ in range(n_int):  # each integrator: Ts / (z - 1)
        num_z = num_z * ts_s
        den_z = np.convolve(den_z, [1.0, -1.0])
    return num_z, den_z


def discretise(num_s: Any, den_s: Any, ts_s: float, method: str = "tustin",
               prewarp_rad_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Discretise ``C(s) = num_s / den_s`` (descending powers of ``s``) at ``ts_s``.

    Parameters
    ----------
    num_s, den_s : array_like
        Coefficients of a proper ``C(s)``.
    ts_s : float
        Sampling period, s.
    method : {"tustin", "zoh", "matched"}
        Tustin (bilinear) in closed form, zero-order hold (``scipy.signal.cont2discrete``),
        or pole-zero matching (see the module docstring for integrators).
    prewarp_rad_s : float, optional
        Tustin only: the frequency where the discrete and continuous responses agree exactly
        (below Nyquist ``pi / ts_s``).

    Returns
    -------
    num, den : ndarray
        Powers of ``z^-1``, ``den[0] = 1``, equal lengths.
    """
    _check_discretisation(ts_s, method, prewarp_rad_s)
    return _discretise(num_s, den_s, ts_s, method, prewarp_rad_s)


def _check_discretisation(ts_s: float, method: str, prewarp_rad_s: float | None) -> None:
    """The sampling period, method and prewarping of a discretisation, checked once: by
    :func:`discretise` (the user's numbers) and where a design is built."""
    check_positive("ts_s", ts_s)
    if method not in METHODS:
        raise ParameterError("method", method, f"must be one of {list(METHODS)}")
    if prewarp_rad_s is not None:
        check_positive("prewarp_rad_s", prewarp_rad_s)
        if method != "tustin":
            raise ParameterError("prewarp_rad_s", prewarp_rad_s, "applies to Tustin only")
        if prewarp_rad_s * ts_s >= math.pi:
            raise ParameterError("prewarp_rad_s", prewarp_rad_s,
                                 f"must be below Nyquist {math.pi / ts_s:.4g} rad/s")


def _discretise(num_s: Any, den_s: Any, ts_s: float, method: str,
                prewarp_rad_s: float | None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`discretise` with ``ts_s``, ``method`` and ``prewarp_rad_s`` already checked."""
    ns, ds = _trim(num_s), _trim(den_s)
    # C(s) itself: a design's is computed from its (checked) parameters, the user's is raw
    if not np.any(ds):
        raise ParameterError("den_s", list(ds), "must not be zero")
    if ns.size > ds.size:
        raise ParameterError("num_s", list(ns), "C(s) must be proper (deg num <= deg den)")
    if ds.size == 1:  # a constant gain has no dynamics to map (scipy would return (z-1)/(z-1))
        return np.array([ns[-1] / ds[0]]), np.array([1.0])
    if method == "tustin":
        num, den = _tustin(np.concatenate([np.zeros(ds.size - ns.size), ns]), ds, ts_s,
                           prewarp_rad_s)
    elif method == "zoh":
        # imported here: scipy.signal takes seconds to import, and the CLI reads FAMILIES
        from scipy.signal import cont2discrete

        nz, dz, _ = cont2discrete((ns, ds), ts_s, method="zoh")
        num, den = _z_to_zinv(np.atleast_2d(nz)[0], dz)
    else:
        num, den = _z_to_zinv(*_matched(ns, ds, ts_s))
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    m = max(num.size, den.size)
    num = np.concatenate([num, np.zeros(m - num.size)])
    den = np.concatenate([den, np.zeros(m - den.size)])
    return num / den[0], den / den[0]


# --------------------------------------------------------------------------------------------
# the families


def _fmt_poly(c: tuple[float, ...], sym: str) -> str:
    """``0.5 e[k] - 0.4 e[k-1]`` (zero terms left out)."""
    out = ""
    for i, v in enumerate(c):
        if v == 0.0:
            continue
        term = f"{abs(v):.6g} {sym}[k{'-' + str(i) if i else ''}]"
        out += (("-" if v < 0 else "") + term) if not out else (
            (" - " if v < 0 else " + ") + term)
    return out or "0"


@dataclass(frozen=True, repr=False)
class FamilyDesign:
    """What every controller family shares (see the module docstring).

    Not a :class:`~ev3drive.display.Summary` itself (it is never instantiated); each family
    adds it, so its one-line repr and notebook table come from the items defined here.

    Attributes
    ----------
    ts_s : float
        Sampling period, s.
    method : {"tustin", "zoh", "matched"}
        Discretisation.
    prewarp_rad_s : float or None
        Tustin prewarping frequency (``None``: plain Tustin).
    """

    family: ClassVar[str] = ""
    #: The parameters the optimiser may vary, with the search box each family proposes.
    free: ClassVar[tuple[str, ...]] = ()

    ts_s: float
    method: str = "tustin"
    prewarp_rad_s: float | None = None

    def __post_init__(self) -> None:
        # checked here, where a design is built; coefficients() trusts them
        _check_discretisation(self.ts_s, self.method, self.prewarp_rad_s)
        for name in self.param_names():
            check_finite(name, getattr(self, name))

    # --- to be provided by each family ---
    @classmethod
    def param_names(cls) -> tuple[str, ...]:
        """Names of the family's own parameters (not ``ts_s``, ``method``, ``prewarp_rad_s``)."""
        base = {f.name for f in dataclasses.fields(FamilyDesign)}
        return tuple(f.name for f in dataclasses.fields(cls) if f.name not in base)

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - abstract
        """``C(s)`` numerator and denominator, descending powers of ``s``."""
        raise NotImplementedError

    # --- shared ---
    def parameters(self) -> dict[str, float]:
        """The family's parameters by name."""
        return {n: float(getattr(self, n)) for n in self.param_names()}

    def with_params(self, **changes: float) -> FamilyDesign:
        """A copy with some parameters changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def singularities(self) -> tuple[Singularity, ...]:
        """The zeros and poles of ``C(s)`` a designer may drag (none for P and 2-DOF; the
        integrator's pole at 0 is fixed)."""
        return ()

    def with_singularity_at(self, index: int, s: complex) -> FamilyDesign:
        """A copy whose ``index``-th :meth:`singularities` entry is moved to ``s``.

        A real zero or pole takes the real part of ``s`` (it stays on the real axis); a PID's
        zero moves the pair (with the other zero kept, or as a complex pair when the point is
        off the axis). Raises :class:`~ev3drive.errors.ParameterError` naming the parameter when
        no design of the family has a singularity there.
        """
        return _move(self, index, s)

    def _moved(self, sing: Singularity, index: int, s: complex) -> FamilyDesign:
        raise ParameterError("drag.index", index, f"{self.family} has no draggable zero or pole")

    def at_ts(self, ts_s: float) -> FamilyDesign:
        """The same continuous controller discretised at another sampling period."""
        return dataclasses.replace(self, ts_s=ts_s)

    def tf(self) -> Any:
        """``C(s)`` as a python-control transfer function (imported here)."""
        import control

        return control.tf(*self.continuous())

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """``(num, den)`` of ``C(z)`` in powers of ``z^-1``, ``den[0] = 1``."""
        return _discretise(*self.continuous(), self.ts_s, self.method, self.prewarp_rad_s)

    def aw(self) -> float:
        """Anti-windup weight the controller carries (0 unless the family has one)."""
        return 0.0

    def controller(self) -> DiscreteController:
        """The discrete controller on the error, as the loop and the simulator run it."""
        n, d = self.coefficients()
        if n.size > MAX_COEFFS:
            raise ParameterError("controller", self.family,
                                 f"has order {n.size - 1}, above the simulator's "
                                 f"{MAX_COEFFS - 1}")
        return DiscreteController(tuple(n.tolist()), tuple(d.tolist()), "error",
                                  aw_beta=self.aw())

    def difference_equation(self) -> str:
        """``u[k] = ...`` in the past errors and commands (what the brick computes)."""
        c = self.controller()
        rhs = _fmt_poly(c.num, "e")
        if c.ff_num:
            rhs += " + " + _fmt_poly(c.ff_num, "r")
        past = [(-v, i) for i, v in enumerate(c.den) if i and v != 0.0]
        for v, i in past:
            rhs += (" - " if v < 0 else " + ") + f"{abs(v):.6g} u[k-{i}]"
        return f"u[k] = {rhs}"

    def describe(self) -> str:
        """The parameters in words (for tables and reprs)."""
        return ", ".join(f"{n} {num(v, 4)}" for n, v in self.parameters().items())

    def _summary_items(self) -> list[Item]:
        how = self.method + ("" if self.prewarp_rad_s is None
                             else f" prewarped at {num(self.prewarp_rad_s)} rad/s")
        return [Item("family", self.family, False), Item("", self.describe(), False),
                Item("at Ts", f"{ms(self.ts_s)}, {how}")]

    def _detail_items(self) -> list[Item]:
        n, d = self.coefficients()
        return [Item("num (z^-1)", str([round(v, 6) for v in n])),
                Item("den (z^-1)", str([round(v, 6) for v in d])),
                Item("difference equation", self.difference_equation())]

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict: family, parameters, discretisation, coefficients."""
        c = self.controller()
        ns, ds = self.continuous()
        return {"family": self.family, "parameters": self.parameters(), "ts_s": self.ts_s,
                "method": self.method, "prewarp_rad_s": self.prewarp_rad_s,
                "continuous": {"num_s": ns.tolist(), "den_s": ds.tolist()},
                "num_z": list(c.num), "den_z": list(c.den), "ff_num_z": list(c.ff_num),
                "aw_beta": c.aw_beta, "difference_equation": self.difference_equation()}


@dataclass(frozen=True)
class Singularity:
    """A zero or pole of ``C(s)`` that a designer may drag (its parameter follows).

    Attributes
    ----------
    kind : {"zero", "pole"}
    s : complex
        Where it is, 1/s.
    params : tuple of str
        The parameters that move with it.
    part : {"feedback", "feedforward"}
        Whose it is: the loop's controller on the error (on the root locus), or a 2-DOF
        design's feedforward ``C_OL`` on the reference (off the loop: it shapes the response
        to the reference, not the closed-loop poles).
    """

    kind: str
    s: complex
    params: tuple[str, ...]
    part: str = "feedback"

    def z(self, ts_s: float) -> complex:
        """Where it is in the z-plane at sampling period ``ts_s``: ``exp(s Ts)``, the mapping
        by which the studio shows a sampled pole ``z`` at ``ln(z) / Ts`` on the s-plane."""
        return cmath.exp(self.s * ts_s)

    def to_dict(self, ts_s: float | None = None) -> dict[str, Any]:
        """JSON-ready: ``kind``, ``s`` as ``[re, im]``, ``params``, ``part``, and with
        ``ts_s`` its ``z`` as ``[re, im]`` (:meth:`z`)."""
        out: dict[str, Any] = {"kind": self.kind, "s": [self.s.real, self.s.imag],
                               "params": list(self.params), "part": self.part}
        if ts_s is not None:
            z = self.z(ts_s)
            out["z"] = [z.real, z.imag]
        return out


def s_of_z(z: complex, ts_s: float) -> complex:
    """The s-plane point a z-plane point stands for: ``ln(z) / Ts`` (the principal branch,
    the inverse of :meth:`Singularity.z`).

    Raises
    ------
    ParameterError
        For ``z = 0`` (``ln 0`` is not a point of the s-plane) or a non-finite point.
    """
    z = complex(z)
    if not (math.isfinite(z.real) and math.isfinite(z.imag)) or z == 0:
        raise ParameterError("drag.point", f"z = {z:.4g}", "must be a finite point other than "
                                                          "z = 0 (ln z / Ts)")
    return cmath.log(z) / ts_s


def _real_left(name: str, s: complex) -> float:
    """A real singularity's new place ``-a`` from a dragged point: ``a > 0`` (left half-plane)."""
    a = -float(s.real)
    if not (math.isfinite(a) and a > 0.0):
        raise ParameterError(name, f"Re s = {s.real:.4g}", "must be in the left half-plane "
                                                           "(Re s < 0)")
    return a


def _move(design: FamilyDesign, index: int, s: complex) -> FamilyDesign:
    sing = design.singularities()
    if not 0 <= index < len(sing):
        raise ParameterError("drag.index", index, f"must be in [0, {len(sing) - 1}]: "
                             f"{design.family} has {len(sing)} draggable zeros and poles"
                             if sing else f"{design.family} has no draggable zero or pole")
    return design._moved(sing[index], index, complex(s))


@dataclass(frozen=True, repr=False)
class ProportionalDesign(FamilyDesign, Summary):
    """``C = Kc`` (the handout's law, as a family for the comparison)."""

    family: ClassVar[str] = "p"
    free: ClassVar[tuple[str, ...]] = ("kc",)
    kc: float = 3.4

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive("kc", self.kc)

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([self.kc]), np.array([1.0])

    @classmethod
    def from_box(cls, ranges: ModelRanges, specs: FeedbackSpecs, **kw: Any
                 ) -> ProportionalDesign:
        """The max-min recommendation of :func:`~ev3drive.design.recommendation.recommend_kc`
        (the smallest feasible-looking gain, Kc_min x 1.05, if the interval is empty)."""
        from ev3drive.design.kc_interval import feasible_kc_interval

        iv = feasible_kc_interval(ranges, specs)
        kc = iv.recommended_kc if iv.recommended_kc is not None else 1.05 * iv.kc_min
        return cls(specs.ts_s, kc=float(kc), **kw)


@dataclass(frozen=True, repr=False)
class LeadLagDesign(FamilyDesign, Summary):
    """``C(s) = K (s/wz + 1) / (s/wp + 1)``: lead for ``wp > wz``, lag for ``wp < wz``.

    Attributes
    ----------
    k : float
        DC gain, %/deg (spec 2 reads it: the ramp error is ``speed / (K Km)``).
    zero_rad_s, pole_rad_s : float
        ``wz`` and ``wp``, rad/s.
    """

    family: ClassVar[str] = "lead"
    free: ClassVar[tuple[str, ...]] = ("k", "zero_rad_s", "pole_rad_s")
    k: float = 3.4
    zero_rad_s: float = 10.0
    pole_rad_s: float = 30.0

    def __post_init__(self) -> None:
        super().__post_init__()
        for n in ("k", "zero_rad_s", "pole_rad_s"):
            check_positive(n, getattr(self, n))

    @property
    def kind(self) -> str:
        """``"lead"`` or ``"lag"`` (which way the phase goes)."""
        return "lead" if self.pole_rad_s > self.zero_rad_s else "lag"

    def _summary_items(self) -> list[Item]:
        items = super()._summary_items()
        items[0] = Item("family", self.kind, False)
        return items

    def to_dict(self) -> dict[str, Any]:
        return super().to_dict() | {"family": self.kind}

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        return (self.k * np.array([1.0 / self.zero_rad_s, 1.0]),
                np.array([1.0 / self.pole_rad_s, 1.0]))

    def singularities(self) -> tuple[Singularity, ...]:
        """The zero at ``-zero_rad_s`` and the pole at ``-pole_rad_s``."""
        return (Singularity("zero", complex(-self.zero_rad_s, 0.0), ("zero_rad_s",)),
                Singularity("pole", complex(-self.pole_rad_s, 0.0), ("pole_rad_s",)))

    def _moved(self, sing: Singularity, index: int, s: complex) -> FamilyDesign:
        name = sing.params[0]
        return self.with_params(**{name: _real_left(name, s)})

    @property
    def max_phase_deg(self) -> float:
        """The most phase the network adds (lead, > 0) or takes (lag, < 0), deg."""
        a = self.pole_rad_s / self.zero_rad_s
        return math.degrees(math.asin((a - 1.0) / (a + 1.0)))

    @classmethod
    def lead_from_box(cls, ranges: ModelRanges, specs: FeedbackSpecs, *,
                      phase_margin_deg: float = 50.0, ramp_headroom: float = 0.15,
                      **kw: Any) -> LeadLagDesign:
        """Lead placed for a phase margin at the crossover of the slowest, strongest corner.

        ``K = Kc_min / (1 - ramp_headroom)`` fixes spec 2 with that headroom at ``Km_min``;
        the crossover ``wc`` is where ``|K G(jw)| = 1`` at ``(Km_max, Tm_max)``; the lead adds
        the phase missing there for ``phase_margin_deg`` after the plant's ``-90 - atan(wc
        Tm)`` and the sampling's ``wc Ts (1/2 + delay)`` (clamped to 5..60 deg), centred on
        ``wc``, prewarped there under Tustin.
        """
        k = specs.min_loop_gain_per_s / ranges.km_min / (1.0 - ramp_headroom)
        km, tm = ranges.km_max, ranges.tm_max_s
        kv = k * km
        wc = math.sqrt((-1.0 + math.sqrt(1.0 + 4.0 * tm * tm * kv * kv)) / (2.0 * tm * tm))
        pm_now = 90.0 - math.degrees(math.atan(wc * tm)) - math.degrees(
            wc * specs.ts_s * (0.5 + specs.delay_samples))
        phi = min(max(phase_margin_deg - pm_now, 5.0), 60.0)
        s = math.sin(math.radians(phi))
        alpha = (1.0 - s) / (1.0 + s)
        prewarp = wc if kw.get("method", "tustin") == "tustin" else None
        return cls(specs.ts_s, kw.pop("method", "tustin"), prewarp, k=k,
                   zero_rad_s=wc * math.sqrt(alpha), pole_rad_s=wc / math.sqrt(alpha))

    @classmethod
    def lag_from_box(cls, ranges: ModelRanges, specs: FeedbackSpecs, *,
                     dc_factor: float = 2.0, **kw: Any) -> LeadLagDesign:
        """Lag: the recommended P gain at high frequency, ``dc_factor`` times it at DC.

        The high-frequency gain ``K wp/wz`` equals the P recommendation (so the peak command
        and the stability limit stay near P's) while the DC gain ``K`` is ``dc_factor`` times
        larger (the ramp error shrinks by that factor); the zero sits a decade below the P
        crossover at the nominal plant so the phase lost at the crossover stays small.
        """
        p = ProportionalDesign.from_box(ranges, specs)
        kv = p.kc * ranges.km0
        tm = ranges.tm0_s
        wc = math.sqrt((-1.0 + math.sqrt(1.0 + 4.0 * tm * tm * kv * kv)) / (2.0 * tm * tm))
        wz = wc / 10.0
        return cls(specs.ts_s, kw.pop("method", "tustin"), None, k=dc_factor * p.kc,
                   zero_rad_s=wz, pole_rad_s=wz / dc_factor)


@dataclass(frozen=True, repr=False)
class PIDesign(FamilyDesign, Summary):
    """``C(s) = Kp (1 + 1/(Ti s))`` with back-calculation anti-windup.

    Attributes
    ----------
    kp : float
        Proportional gain, %/deg.
    ti_s : float
        Integral time, s.
    aw_beta : float
        ``Ts / Tt`` of the back-calculation (1: the integrator tracks the clamped command
        within one sample; 0: no anti-windup).
    """

    family: ClassVar[str] = "pi"
    free: ClassVar[tuple[str, ...]] = ("kp", "ti_s")
    kp: float = 3.0
    ti_s: float = 1.0
    aw_beta: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive("kp", self.kp)
        check_positive("ti_s", self.ti_s)
        if not 0.0 <= self.aw_beta <= 1.0:
            raise ParameterError("aw_beta", self.aw_beta, "must be in [0, 1]")

    def aw(self) -> float:
        return float(self.aw_beta)

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        return self.kp * np.array([self.ti_s, 1.0]), np.array([self.ti_s, 0.0])

    def singularities(self) -> tuple[Singularity, ...]:
        """The zero at ``-1/Ti`` (the integrator's pole at 0 stays)."""
        return (Singularity("zero", complex(-1.0 / self.ti_s, 0.0), ("ti_s",)),)

    def _moved(self, sing: Singularity, index: int, s: complex) -> FamilyDesign:
        return self.with_params(ti_s=1.0 / _real_left("ti_s", s))

    @classmethod
    def from_box(cls, ranges: ModelRanges, specs: FeedbackSpecs, *, kp_factor: float = 0.8,
                 ti_crossovers: float = 5.0, **kw: Any) -> PIDesign:
        """``Kp`` = ``kp_factor`` x the P recommendation, ``Ti`` = ``ti_crossovers`` / wc.

        The integrator removes the ramp error altogether (a type-2 loop), so ``Kp`` can sit
        below P's gain to leave room for the peak command; ``wc`` is the crossover of ``Kp G``
        at the nominal plant, and placing ``1/Ti`` ``ti_crossovers`` times below it keeps the
        integrator's phase lag at the crossover near ``atan(1/ti_crossovers)``.
        """
        p = ProportionalDesign.from_box(ranges, specs)
        kp = kp_factor * p.kc
        kv, tm = kp * ranges.km0, ranges.tm0_s
        wc = math.sqrt((-1.0 + math.sqrt(1.0 + 4.0 * tm * tm * kv * kv)) / (2.0 * tm * tm))
        return cls(specs.ts_s, kw.pop("method", "tustin"), None, kp=kp,
                   ti_s=ti_crossovers / wc, aw_beta=kw.pop("aw_beta", 1.0))


@dataclass(frozen=True, repr=False)
class PIDDesign(FamilyDesign, Summary):
    """``C(s) = Kp (1 + 1/(Ti s) + Td s / (Td/N s + 1))`` (filtered derivative).

    ``aw_beta`` applies the same output-history back-calculation as the PI; with the
    derivative filter's pole in the denominator it is no longer exactly a textbook
    back-calculation (only the PI case is tested against one).
    """

    family: ClassVar[str] = "pid"
    free: ClassVar[tuple[str, ...]] = ("kp", "ti_s", "td_s")
    kp: float = 3.0
    ti_s: float = 1.0
    td_s: float = 0.02
    n_filter: float = 8.0
    aw_beta: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        for n in ("kp", "ti_s", "td_s", "n_filter"):
            check_positive(n, getattr(self, n))
        if not 0.0 <= self.aw_beta <= 1.0:
            raise ParameterError("aw_beta", self.aw_beta, "must be in [0, 1]")

    def aw(self) -> float:
        return float(self.aw_beta)

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        # Kp [Ti s (Tf s + 1) + (Tf s + 1) + Ti Td s^2] / [Ti s (Tf s + 1)], Tf = Td / N
        kp, ti, td, tf = self.kp, self.ti_s, self.td_s, self.td_s / self.n_filter
        num = kp * np.array([ti * tf + ti * td, ti + tf, 1.0])
        den = np.array([ti * tf, ti, 0.0])
        return num, den

    def singularities(self) -> tuple[Singularity, ...]:
        """The two zeros (a real pair or a complex pair; each moves ``Ti`` and ``Td``) and the
        derivative filter's pole at ``-N/Td`` (moves ``N``)."""
        z = np.roots(self.continuous()[0])
        z = sorted(z, key=lambda v: (v.real, v.imag))
        zeros = tuple(Singularity("zero", complex(v), ("ti_s", "td_s")) for v in z)
        return (*zeros, Singularity("pole", complex(-self.n_filter / self.td_s, 0.0),
                                    ("n_filter",)))

    def _moved(self, sing: Singularity, index: int, s: complex) -> FamilyDesign:
        if sing.kind == "pole":
            return self.with_params(n_filter=_real_left("n_filter", s) * self.td_s)
        other = self.singularities()[1 - index].s
        # off the axis the zeros are a conjugate pair; on it the other zero stays
        z1, z2 = (s, s.conjugate()) if abs(s.imag) > 1e-9 else (complex(s.real, 0.0),
                                                                 complex(other.real, 0.0)
                                                                 if abs(other.imag) <= 1e-9
                                                                 else complex(s.real, 0.0))
        prod, total = (z1 * z2).real, (z1 + z2).real
        if not (prod > 0.0 and total < 0.0):
            raise ParameterError("ti_s", f"Re s = {s.real:.4g}", "no PID has zeros there: keep "
                                                                "both in the left half-plane")
        # num ~ Ti (Tf + Td) s^2 + (Ti + Tf) s + 1 with Tf = Td/N: its zeros fix
        # Ti + Td/N = -(z1 + z2)/(z1 z2) and Ti Td = N / ((N + 1) z1 z2); Ti is a root of
        # Ti^2 - a Ti + b/N = 0, the one nearer the present Ti
        n = self.n_filter
        a, b = -total / prod, n / ((n + 1.0) * prod)
        disc = a * a - 4.0 * b / n
        if disc < 0.0:
            raise ParameterError("ti_s", f"s = {s:.4g}", f"no PID with the derivative filter "
                                 f"N = {n:g} has these zeros")
        roots = [(a + sign * math.sqrt(disc)) / 2.0 for sign in (1.0, -1.0)]
        ti = min((r for r in roots if r > 0.0), key=lambda r: abs(math.log(r / self.ti_s)))
        return self.with_params(ti_s=ti, td_s=b / ti)

    @classmethod
    def from_box(cls, ranges: ModelRanges, specs: FeedbackSpecs, **kw: Any) -> PIDDesign:
        """The PI rule plus a derivative ``Td = Tm0 / 4`` filtered at ``N = 8``.

        The derivative's lead offsets part of the plant pole's lag (``Tm0``) near the
        crossover; a quarter of it keeps the high-frequency gain ``Kp (1 + N)`` within reach
        of the command limit.
        """
        pi = PIDesign.from_box(ranges, specs)
        return cls(specs.ts_s, kw.pop("method", "tustin"), None, kp=pi.kp, ti_s=pi.ti_s,
                   td_s=ranges.tm0_s / 4.0, n_filter=8.0, aw_beta=pi.aw_beta)


@dataclass(frozen=True, repr=False)
class TwoDOFDesign(FamilyDesign, Summary):
    """The lab's open-loop inverse as reference feedforward plus feedback on the error.

    ``u = C_OL(z) r + C_fb(z) (r - y)`` with ``C_OL(s) = s (Tm0 s + 1) / (Km0 (To s + 1)^2)``
    discretised by Tustin (as ``Robot_model_param.m`` does) and ``C_fb`` one of the other
    families (``feedback``). In the simulator the two share one denominator
    ``D = D_ol D_fb``: ``D u = N_ol D_fb r + N_fb D_ol (r - y)``. The feedforward gives the
    command the nominal plant needs, so the feedback only corrects the model error: its gain
    can be low (margin) while the ramp error stays small.

    Attributes
    ----------
    feedback : FamilyDesign
        The feedback law (its ``ts_s`` must equal this one's).
    km0, tm0_s : float
        The feedforward's model, deg/(s %) and s.
    to_s : float
        The feedforward's roll-off, s (larger: a smaller command spike at the reversals).
    """

    family: ClassVar[str] = "2dof"
    free: ClassVar[tuple[str, ...]] = ("kc", "to_s")
    feedback: FamilyDesign = dataclasses.field(
        default_factory=lambda: ProportionalDesign(0.005, kc=1.0))
    km0: float = 6.95
    tm0_s: float = 0.095
    to_s: float = 0.04

    def __post_init__(self) -> None:
        check_positive("ts_s", self.ts_s)
        for n in ("km0", "tm0_s", "to_s"):
            check_positive(n, getattr(self, n))
        if self.ts_s >= self.to_s:
            raise ParameterError("to_s", self.to_s, f"must be > ts_s = {self.ts_s} s")
        if not math.isclose(self.feedback.ts_s, self.ts_s):
            raise ParameterError("feedback.ts_s", self.feedback.ts_s,
                                 f"must equal ts_s = {self.ts_s}")

    @classmethod
    def param_names(cls) -> tuple[str, ...]:
        return ("km0", "tm0_s", "to_s")

    @property
    def kc(self) -> float:
        """The feedback's gain (``kc``, ``k`` or ``kp`` of the feedback family)."""
        fb = self.feedback
        for n in ("kc", "k", "kp"):
            if hasattr(fb, n):
                return float(getattr(fb, n))
        raise AttributeError("kc")  # pragma: no cover - every family has one of them

    def parameters(self) -> dict[str, float]:
        return {**{f"fb.{k}": v for k, v in self.feedback.parameters().items()},
                "km0": self.km0, "tm0_s": self.tm0_s, "to_s": self.to_s}

    def with_params(self, **changes: float) -> TwoDOFDesign:
        fb_changes = {k[3:]: v for k, v in changes.items() if k.startswith("fb.")}
        if "kc" in changes:  # the feedback's gain under the family's own name
            name = next(n for n in ("kc", "k", "kp") if hasattr(self.feedback, n))
            fb_changes[name] = changes.pop("kc")
        own = {k: v for k, v in changes.items() if not k.startswith("fb.")}
        fb = self.feedback.with_params(**fb_changes) if fb_changes else self.feedback
        return dataclasses.replace(self, feedback=fb, **own)

    def at_ts(self, ts_s: float) -> TwoDOFDesign:
        return dataclasses.replace(self, ts_s=ts_s, feedback=self.feedback.at_ts(ts_s))

    def singularities(self) -> tuple[Singularity, ...]:
        """The feedback's zeros and poles (its parameters named ``fb.NAME``), then the
        feedforward's: ``C_OL``'s zero at ``-1/Tm0`` (moves ``tm0_s``) and its double pole at
        ``-1/To`` (moves ``to_s``); its zero at 0 (the derivative) stays."""
        fb = tuple(dataclasses.replace(sg, params=tuple(f"fb.{p}" for p in sg.params))
                   for sg in self.feedback.singularities())
        return (*fb,
                Singularity("zero", complex(-1.0 / self.tm0_s, 0.0), ("tm0_s",), "feedforward"),
                Singularity("pole", complex(-1.0 / self.to_s, 0.0), ("to_s",), "feedforward"))

    def _moved(self, sing: Singularity, index: int, s: complex) -> FamilyDesign:
        n_fb = len(self.feedback.singularities())
        if index < n_fb:
            return dataclasses.replace(self, feedback=self.feedback.with_singularity_at(index, s))
        name = sing.params[0]
        return self.with_params(**{name: 1.0 / _real_left(name, s)})

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """The feedback's ``C_fb(s)`` (the loop's); :meth:`feedforward_continuous` the other."""
        return self.feedback.continuous()

    def feedforward_continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """``C_OL(s)``, descending powers of ``s``."""
        return (np.array([self.tm0_s, 1.0, 0.0]),
                self.km0 * np.array([self.to_s**2, 2.0 * self.to_s, 1.0]))

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        return self.feedback.coefficients()

    def feedforward_coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """``C_OL(z)``, powers of ``z^-1`` (the script's ``COLnum``, ``COLden``)."""
        n, d = tustin_open_loop_coeffs(self.km0, self.tm0_s, self.to_s, self.ts_s)
        return np.asarray(n, dtype=float), np.asarray(d, dtype=float)

    def aw(self) -> float:
        return self.feedback.aw()

    def controller(self) -> DiscreteController:
        nf, df = self.feedforward_coefficients()
        nb, db = self.feedback.coefficients()
        den = np.convolve(df, db)
        num = np.convolve(nb, df)
        ff = np.convolve(nf, db)
        if den.size > MAX_COEFFS:
            raise ParameterError("feedback", self.feedback.family,
                                 f"gives order {den.size - 1} with C_OL, above "
                                 f"{MAX_COEFFS - 1}")
        return DiscreteController(tuple(num.tolist()), tuple(den.tolist()), "error",
                                  ff_num=tuple(ff.tolist()), aw_beta=self.aw())

    def describe(self) -> str:
        return (f"C_OL(Km0 {num(self.km0, 4)}, Tm0 {num(self.tm0_s, 4)} s, To "
                f"{num(self.to_s, 4)} s) + {self.feedback.family} ({self.feedback.describe()})")

    def to_dict(self) -> dict[str, Any]:
        nf, df = self.feedforward_coefficients()
        return super().to_dict() | {"feedback": self.feedback.to_dict(),
                                    "feedforward": {"num_z": nf.tolist(),
                                                    "den_z": df.tolist()}}

    @classmethod
    def from_box(cls, ranges: ModelRanges, specs: FeedbackSpecs, *, ramp_headroom: float = 0.5,
                 to_s: float = 0.04, **kw: Any) -> TwoDOFDesign:
        """Feedforward on the nominal plant, P feedback just strong enough for spec 2.

        With the feedforward the steady ramp error is ``speed |1 - Km/Km0| / (Kc Km)``; the
        gain meeting it with ``ramp_headroom`` at the worst ``Km`` of the box is the rule's
        ``Kc`` (at least 0.5 %/deg, so pushes are still corrected).
        """
        lim = specs.ramp_error_limit_deg * (1.0 - ramp_headroom)
        kc = max(0.5, max(specs.speed_deg_s * abs(1.0 - km / ranges.km0) / (km * lim)
                          for km in (ranges.km_min, ranges.km_max)))
        return cls(specs.ts_s, feedback=ProportionalDesign(specs.ts_s, kc=kc),
                   km0=ranges.km0, tm0_s=ranges.tm0_s, to_s=to_s)


def family_from_box(name: str, ranges: ModelRanges, specs: FeedbackSpecs,
                    method: str = "tustin") -> FamilyDesign:
    """The design rule of family ``name`` (one of :data:`FAMILIES`) on the box.

    Raises
    ------
    ParameterError
        For an unknown family.
    """
    if name == "p":
        return ProportionalDesign.from_box(ranges, specs, method=method)
    if name == "lead":
        return LeadLagDesign.lead_from_box(ranges, specs, method=method)
    if name == "lag":
        return LeadLagDesign.lag_from_box(ranges, specs, method=method)
    if name == "pi":
        return PIDesign.from_box(ranges, specs, method=method)
    if name == "pid":
        return PIDDesign.from_box(ranges, specs, method=method)
    if name == "2dof":
        d = TwoDOFDesign.from_box(ranges, specs)
        # the feedforward stays Tustin (the lab's C_OL); the method applies to the feedback
        return dataclasses.replace(d, feedback=dataclasses.replace(d.feedback, method=method))
    raise ParameterError("controller", name, f"must be one of {list(FAMILIES)}")
