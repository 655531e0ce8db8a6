"""How many robots a randomised certificate needs, and what it will then say.

For robots drawn independently from a population (Tempo, Bai and Dabbene, 1996; Tempo,
Calafiore and Dabbene, *Randomized Algorithms for Analysis and Control of Uncertain Systems*):

* **worst-case** bound: if all N robots pass, then P(a robot fails) <= E with confidence
  1 - D, provided N >= ln(1/D) / ln(1/(1 - E)) (:func:`worst_case_n`; E 0.001 and D 1e-6 need
  13,809 robots). One failure voids it.
* **estimate** bound: the observed pass rate is within +/- E of the true one with confidence
  1 - D, provided N >= ln(2/D) / (2 E^2) (Hoeffding, :func:`estimate_n`; E 0.01 and D 1e-6 need
  72,544 robots); the Clopper-Pearson interval (:func:`clopper_pearson`) of the observed rate is
  stated with it.

:class:`CertificatePlan` is one bound at one (E, D): its N, its formula and its claim in words,
before any robot runs (``verify --dry-run``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from ev3drive.errors import ParameterError

__all__ = ["BOUNDS", "Bound", "worst_case_n", "estimate_n", "required_robots",
           "clopper_pearson", "CertificatePlan"]

Bound = Literal["worst-case", "estimate"]
BOUNDS: tuple[str, ...] = ("worst-case", "estimate")


def _check_eps_delta(epsilon: float, delta: float) -> None:
    for name, v in (("--epsilon", epsilon), ("--delta", delta)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v < 1:
            raise ParameterError(name, v, "must be strictly between 0 and 1")


def worst_case_n(epsilon: float, delta: float) -> int:
    """Robots needed for the worst-case bound: ``ceil(ln(1/delta) / ln(1/(1 - epsilon)))``.

    Parameters
    ----------
    epsilon : float
        The violation probability bounded, in (0, 1).
    delta : float
        One minus the confidence, in (0, 1).

    Returns
    -------
    int
        13,809 for epsilon 0.001, delta 1e-6.
    """
    _check_eps_delta(epsilon, delta)
    # log1p keeps ln(1 - E) exact for small E (1 - 1e-9 would lose half its digits)
    return math.ceil(math.log(1.0 / delta) / -math.log1p(-epsilon))


def estimate_n(epsilon: float, delta: float) -> int:
    """Robots needed for the estimate bound (Hoeffding): ``ceil(ln(2/delta) / (2 epsilon^2))``.

    Returns
    -------
    int
        72,544 for epsilon 0.01, delta 1e-6.
    """
    _check_eps_delta(epsilon, delta)
    return math.ceil(math.log(2.0 / delta) / (2.0 * epsilon * epsilon))


def required_robots(bound: str, epsilon: float, delta: float) -> int:
    """:func:`worst_case_n` or :func:`estimate_n` by ``bound``."""
    if bound == "worst-case":
        return worst_case_n(epsilon, delta)
    if bound == "estimate":
        return estimate_n(epsilon, delta)
    raise ParameterError("--bound", bound, f"must be one of {list(BOUNDS)}")


def clopper_pearson(failures: int, n: int, confidence: float) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided interval of a binomial proportion.

    Parameters
    ----------
    failures : int
        Observed count (0 <= failures <= n).
    n : int
        Trials (>= 1).
    confidence : float
        In (0, 1), e.g. ``1 - delta``.

    Returns
    -------
    (low, high) : tuple of float
        ``beta.ppf(a/2, k, n-k+1)`` and ``beta.ppf(1-a/2, k+1, n-k)``, 0 and 1 at the ends.
    """
    from scipy.stats import beta

    if n < 1 or not 0 <= failures <= n:
        raise ParameterError("failures", (failures, n), "need 0 <= failures <= n, n >= 1")
    if not 0 < confidence < 1:
        raise ParameterError("confidence", confidence, "must be strictly between 0 and 1")
    a = 1.0 - confidence
    lo = 0.0 if failures == 0 else float(beta.ppf(a / 2, failures, n - failures + 1))
    hi = 1.0 if failures == n else float(beta.ppf(1 - a / 2, failures + 1, n - failures))
    return lo, hi


def _pct(x: float) -> str:
    return f"{100 * x:.4g} %"


@dataclass(frozen=True)
class CertificatePlan:
    """What a certificate will state, before any robot runs (``verify --dry-run``).

    Attributes
    ----------
    bound : {"worst-case", "estimate"}
    epsilon, delta : float
    n_robots : int
        Robots the bound needs.
    """

    bound: str
    epsilon: float
    delta: float
    n_robots: int

    @classmethod
    def make(cls, bound: str, epsilon: float, delta: float) -> CertificatePlan:
        """The plan of ``bound`` at (``epsilon``, ``delta``), with its N."""
        return cls(bound, float(epsilon), float(delta), required_robots(bound, epsilon, delta))

    def formula(self) -> str:
        """The sample-size rule and its value."""
        if self.bound == "worst-case":
            return (f"N >= ln(1/D) / ln(1/(1 - E)) = ln(1/{self.delta:g}) / "
                    f"ln(1/(1 - {self.epsilon:g})), so N = {self.n_robots}")
        return (f"N >= ln(2/D) / (2 E^2) = ln(2/{self.delta:g}) / (2 x {self.epsilon:g}^2), "
                f"so N = {self.n_robots}")

    def statement(self) -> str:
        """The claim the run will support if it succeeds, in words."""
        conf = f"with confidence 1 - {self.delta:g}"
        if self.bound == "worst-case":
            return (f"If all {self.n_robots} random robots pass, a robot of the population fails "
                    f"with probability at most {self.epsilon:g} ({_pct(self.epsilon)}), {conf}.")
        return (f"The observed pass rate over {self.n_robots} random robots is within "
                f"+/- {self.epsilon:g} of the population's pass rate, {conf}.")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready plan."""
        return {"bound": self.bound, "epsilon": self.epsilon, "delta": self.delta,
                "confidence": 1.0 - self.delta, "n_robots": self.n_robots,
                "formula": self.formula(), "statement": self.statement()}
