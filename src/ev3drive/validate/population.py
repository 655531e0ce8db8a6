"""The robot population a probabilistic certificate is stated over, explicit and documented.

A certificate ("fails on fewer than 1 robot in 1000, with confidence 1 - 1e-6") means nothing
without the distribution the robots are drawn from. :class:`RobotPopulation` names every
parameter that varies, its law, its range and where the range comes from; anything not listed
keeps the built-in robot's value. :func:`default_population` is the population of
:func:`ev3drive.validate.verify.sample_robots` (its random robots):

==================================  ========  =====================  ==============================
parameter                           law       range                  source
==================================  ========  =====================  ==============================
``battery_v``                       uniform   7.0 to 8.2 V           :data:`ROBOT_BATTERY_V`: six
                                                                     AA cells from nearly flat to
                                                                     fresh (the lab's battery
                                                                     level)
``mass_kg``                         uniform   0.7 to 1.3 kg          :data:`ROBOT_MASS_KG`: the
                                                                     brick and wheels alone up to a
                                                                     loaded chassis
``robot.{left,right}.resistance_ohm``  scale  x (1 -/+ spread)       motor-to-motor spread of the
``robot.{left,right}.ke_v_s_rad``      scale  x (1 -/+ spread)       EV3 large motor, +/-5 % by
``robot.{left,right}.inertia_kg_m2``   scale  x (1 -/+ spread)       default
``robot.{left,right}.coulomb_n_m``     scale  x (1 -/+ 4 spread)     friction varies more (+/-20 %)
==================================  ========  =====================  ==============================

:func:`preset_population` adds, for the ``bench`` preset, each motor's **speed factor**
(``robot.{left,right}.speed_factor``, uniform in :data:`~ev3drive.model.presets.SPEED_SPREAD_100`,
0.7 to 1.3: the public datasets' +/-30 % spread of the free speed at 100 %). A speed factor is
not an engine parameter: :meth:`RobotPopulation.draw` and :meth:`~RobotPopulation.sample`
apply it to the motor's fields as
:func:`~ev3drive.model.presets.scale_motor_speed` does (after that motor's other draws), so the
drawn motor runs ``f`` times as fast with its time constant, dead zone and breakaway kept.

Laws (``low``, ``high`` always bound the value or the factor):

==================  ==========================  ============================================
law                 fields                      the value drawn
==================  ==========================  ============================================
``uniform``         ``low``, ``high``           uniform in ``[low, high]``
``scale``           ``low`` > 0, ``high``       the robot's own value times a factor uniform
                                                in ``[low, high]``
``normal``          ``low`` < ``high``,         N(``mean``, ``sd``) truncated to
                    ``mean``, ``sd`` > 0        ``[low, high]``
``scale_normal``    0 < ``low`` < ``high``,     the robot's own value times a factor
                    ``mean``, ``sd`` > 0        N(``mean``, ``sd``) truncated to
                                                ``[low, high]``
==================  ==========================  ============================================

* ``uniform``: every value of the range equally likely (what a range with nothing known
  inside it says).
* ``scale``: as ``uniform``, on a factor of the robot's value, so a population file stays valid
  for another robot.
* ``normal``: a measured mean and spread (e.g. batteries measured at the start of a lab), cut
  to the range the robots can have; ``mean`` may lie outside ``[low, high]``, but the range's
  nearer end may be at most :data:`MAX_TAIL_SD` standard deviations from it.
* ``scale_normal``: as ``normal``, on a factor of the robot's value (``mean`` 1 centres it on
  the robot).

``mean`` and ``sd`` are required by the normal laws and refused by the uniform ones. A
population can be read from TOML or JSON (:func:`load_population`)::

    description = "class robots, spring term"
    [[parameter]]
    name = "battery_v"
    law = "normal"
    mean = 7.7
    sd = 0.25
    low = 7.2
    high = 8.2
    source = "batteries measured at the start of the lab"

Every law draws its value from **one** uniform ``u`` in ``[0, 1)`` by its inverse CDF
(:meth:`PopulationParameter.ppf`: ``low + (high - low) u`` for the uniform laws,
``mean + sd ndtri(Phi(a) + (Phi(b) - Phi(a)) u)`` clipped to ``[low, high]`` for the normal
ones, with ``a``, ``b`` the range's ends in standard deviations; a range above the mean is drawn
on its mirror image, where ``ndtr`` keeps its digits). So robot ``i``'s parameter ``k`` is a
function of its ``k``-th uniform only, whatever the other parameters' laws.

Two streams of uniforms:

* :meth:`RobotPopulation.draw` (certificates, maps, grades): counter-based. Robot ``i`` of the run
  seeded ``seed`` takes its ``P`` uniforms (``P`` parameters) from numpy's ``Philox`` generator
  keyed by ``SeedSequence(seed)`` with its counter at ``i * ceil(P / 4)`` (Philox gives four
  64-bit words per counter step, one word per uniform), so a robot depends on (seed, its index)
  only and any split of N robots into chunks draws the same N robots.
* :meth:`RobotPopulation.sample` (``verify --robots N`` and the workshop's robustness study):
  numpy's PCG64 generator of a :class:`numpy.random.SeedSequence`, parameter by parameter in the
  listed order (``n`` uniforms each), as before the normal laws, so those results are unchanged.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.model.params import RobotParams
from ev3drive.model.presets import SPEED_FACTOR_EXPONENTS, SPEED_SPREAD_100
from ev3drive.validate.verify import _MOTOR_SPREAD, ROBOT_BATTERY_V, ROBOT_MASS_KG, WHEELS

__all__ = ["LAWS", "MAX_TAIL_SD", "NORMAL_LAWS", "STREAM", "PopulationParameter",
           "RobotPopulation", "default_population", "load_population", "preset_population",
           "robustness_population"]

#: The laws a parameter may follow (see the module docstring).
LAWS = ("uniform", "scale", "normal", "scale_normal")
#: The laws that take ``mean`` and ``sd``.
NORMAL_LAWS = ("normal", "scale_normal")
#: The laws that multiply the robot's own value.
_SCALE_LAWS = ("scale", "scale_normal")
#: How far (in standard deviations) a normal law's range may lie from its mean: beyond about
#: 37 sd the range's probability underflows double precision and every draw would land on one
#: end; 30 sd keeps the mirrored CDF values above 1e-197, with all their digits.
MAX_TAIL_SD = 30.0
#: The name of :meth:`RobotPopulation.draw`'s stream, stated in a certificate store's manifest so
#: a store of another stream (the per-chunk seeds of earlier versions) is never resumed into.
STREAM = "philox4x64 keyed by SeedSequence(seed); robot i at counter i*ceil(P/4)"
#: Names a population may vary besides the per-wheel motor fields.
_TOP_NAMES = ("battery_v", "mass_kg")


def _known_names() -> set[str]:
    return {*_TOP_NAMES, *(f"robot.{w}.{f}" for w in WHEELS
                           for f in (*_MOTOR_SPREAD, "speed_factor"))}


def _is_number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float) and bool(np.isfinite(v))


@dataclass(frozen=True)
class PopulationParameter:
    """One varying parameter of a :class:`RobotPopulation`.

    Attributes
    ----------
    name : str
        A variation name :func:`ev3drive.sim.run.simulate_batch` accepts (``"battery_v"``,
        ``"mass_kg"``, ``"robot.left.resistance_ohm"``, ...).
    law : {"uniform", "scale", "normal", "scale_normal"}
        ``uniform``: value in ``[low, high]``; ``scale``: the robot's value times a factor in
        ``[low, high]``; ``normal``: value N(``mean``, ``sd``) truncated to ``[low, high]``;
        ``scale_normal``: the robot's value times a factor N(``mean``, ``sd``) truncated to
        ``[low, high]`` (module docstring).
    low, high : float
    source : str
        Where the range comes from, for the certificate's statement.
    mean, sd : float, optional
        The normal laws' mean and standard deviation (of the value, or of the factor), before
        the truncation; required by those laws and refused by the uniform ones.

    Raises
    ------
    ParameterError
        Naming the field (``population battery_v.sd``): an unknown name or law, a bound,
        ``mean`` or ``sd`` that is not a finite number, ``low > high`` (``low >= high`` for a
        normal law), a scale law's ``low <= 0``, ``sd <= 0``, ``mean``/``sd`` missing for a
        normal law or given for a uniform one, or a range more than :data:`MAX_TAIL_SD` sd from
        the mean.
    """

    name: str
    law: str
    low: float
    high: float
    source: str = ""
    mean: float | None = None
    sd: float | None = None

    def __post_init__(self) -> None:
        if self.name not in _known_names():
            raise ParameterError("population parameter", self.name,
                                 f"unknown; one of {sorted(_known_names())}")
        if self.law not in LAWS:
            raise ParameterError(f"population {self.name}.law", self.law, f"one of {list(LAWS)}")
        for what, v in (("low", self.low), ("high", self.high)):
            if not _is_number(v):
                raise ParameterError(f"population {self.name}.{what}", v, "must be a finite "
                                     "number")
        normal = self.law in NORMAL_LAWS
        for what, v in (("mean", self.mean), ("sd", self.sd)):
            if normal and v is None:
                raise ParameterError(f"population {self.name}.{what}", v,
                                     f"required by law {self.law!r}")
            if not normal and v is not None:
                raise ParameterError(f"population {self.name}.{what}", v,
                                     f"only laws {list(NORMAL_LAWS)} take it, not "
                                     f"{self.law!r}")
            if normal and not _is_number(v):
                raise ParameterError(f"population {self.name}.{what}", v, "must be a finite "
                                     "number")
        if self.low > self.high:
            raise ParameterError(f"population {self.name}", (self.low, self.high),
                                 "low must not exceed high")
        if self.law in _SCALE_LAWS and self.low <= 0:
            raise ParameterError(f"population {self.name}.low", self.low,
                                 "a scale factor must be > 0")
        if not normal:
            return
        assert self.mean is not None and self.sd is not None
        if self.low == self.high:  # a normal cut to one point has no density to draw from
            raise ParameterError(f"population {self.name}", (self.low, self.high),
                                 f"low must be below high for law {self.law!r}")
        if self.sd <= 0:
            raise ParameterError(f"population {self.name}.sd", self.sd, "must be > 0")
        a, b = (self.low - self.mean) / self.sd, (self.high - self.mean) / self.sd
        if min(abs(a), abs(b)) > MAX_TAIL_SD and a * b > 0:
            raise ParameterError(f"population {self.name}.mean", self.mean,
                                 f"[{self.low:g}, {self.high:g}] lies more than "
                                 f"{MAX_TAIL_SD:g} sd ({self.sd:g}) from it: too far in the "
                                 "tail to draw from")

    def nominal(self, robot: RobotParams) -> float:
        """The robot's own value of this parameter."""
        if self.name == "battery_v":
            return robot.battery.open_circuit_v
        if self.name == "mass_kg":
            return robot.body.mass_kg
        _, wheel, f = self.name.split(".")
        if f == "speed_factor":
            return 1.0  # the preset's own motor
        return float(getattr(getattr(robot, wheel), f))

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """The law's inverse CDF: the value (or, for the scale laws, the factor) of uniforms
        ``u`` in ``[0, 1)``, one uniform per draw.

        Parameters
        ----------
        u : ndarray
            Uniforms in ``[0, 1)``.

        Returns
        -------
        ndarray
            Same shape, in ``[low, high]`` (the normal laws are clipped to it: the inverse CDF
            can round a hair outside).
        """
        u = np.asarray(u, dtype=float)
        if self.law not in NORMAL_LAWS:
            return self.low + (self.high - self.low) * u
        from scipy.special import ndtr, ndtri

        assert self.mean is not None and self.sd is not None
        a, b = (self.low - self.mean) / self.sd, (self.high - self.mean) / self.sd
        if a > 0:
            # the range lies above the mean: Phi(a) and Phi(b) would both round towards 1 and
            # lose their difference, so draw the mirror image -Z in [-b, -a], where ndtr keeps
            # its digits; 1 - u keeps the value increasing with u
            lo, hi = ndtr(-b), ndtr(-a)
            z = -ndtri(lo + (hi - lo) * (1.0 - u))
        else:
            lo, hi = ndtr(a), ndtr(b)
            z = ndtri(lo + (hi - lo) * u)
        return np.clip(self.mean + self.sd * z, self.low, self.high)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (``mean`` and ``sd`` for the normal laws only)."""
        out: dict[str, Any] = {"name": self.name, "law": self.law, "low": self.low,
                               "high": self.high, "source": self.source}
        if self.law in NORMAL_LAWS:
            out |= {"mean": self.mean, "sd": self.sd}
        return out

    def describe(self) -> str:
        """The law in words (one entry of :meth:`RobotPopulation.describe`)."""
        times = "x " if self.law in _SCALE_LAWS else ""
        if self.law in NORMAL_LAWS:
            return (f"{self.name} {times}normal (mean {self.mean:g}, sd {self.sd:g}) truncated "
                    f"to [{self.low:g}, {self.high:g}]")
        return f"{self.name} {times}uniform {'' if times else 'in '}[{self.low:g}, {self.high:g}]"


@dataclass(frozen=True)
class RobotPopulation:
    """The distribution robots are drawn from: the parameters that vary, nothing else does.

    Attributes
    ----------
    parameters : tuple of PopulationParameter
        Drawn independently, in this order.
    description : str
    """

    parameters: tuple[PopulationParameter, ...]
    description: str = ""
    _names: tuple[str, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = tuple(p.name for p in self.parameters)
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ParameterError("population", dup, "each parameter may appear once")
        object.__setattr__(self, "_names", names)

    @property
    def block(self) -> int:
        """Philox counter steps per robot in :meth:`draw`: ``ceil(P / 4)``."""
        return -(-len(self.parameters) // 4)

    def uniforms(self, seed: int, start: int, n: int) -> np.ndarray:
        """The uniforms of robots ``start`` to ``start + n - 1`` of the run seeded ``seed``.

        Robot ``i``'s row is the first ``P`` doubles of numpy's ``Philox`` generator keyed by
        ``SeedSequence(seed)`` with its counter set to ``i * ceil(P / 4)`` (module docstring),
        so it is the same whether the robot is drawn alone or inside any block.

        Parameters
        ----------
        seed : int
            The run's seed (>= 0).
        start : int
            The first robot's index (>= 0).
        n : int
            Number of robots (>= 1).

        Returns
        -------
        ndarray, shape (n, P)
            In ``[0, 1)``; column ``k`` is parameter ``k``'s.
        """
        for what, v, least in (("seed", seed, 0), ("start", start, 0), ("robots", n, 1)):
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < least:
                raise ParameterError(what, v, f"must be a whole number >= {least}")
        block = self.block
        key = np.random.SeedSequence(int(seed)).generate_state(2, np.uint64)
        # Philox advances its counter before each 4-word block and Generator.random takes one
        # word per double, so counter i*block yields robot i's words i*4*block onwards and one
        # generator started at robot `start` runs through the robots that follow it in order
        rng = np.random.Generator(np.random.Philox(key=key, counter=int(start) * block))
        return rng.random((n, 4 * block))[:, :len(self.parameters)]

    def draw(self, seed: int, start: int, n: int,
             robot: RobotParams | None = None) -> dict[str, np.ndarray]:
        """Robots ``start`` to ``start + n - 1`` of the run seeded ``seed``, as
        :func:`~ev3drive.sim.run.simulate_batch` variations (certificates, maps, grades).

        Each robot is a function of (``seed``, its index) only (:meth:`uniforms`), so splitting
        the robots into chunks of any size draws the same robots.

        Parameters
        ----------
        seed : int
            The run's seed (>= 0).
        start : int
            The first robot's index (>= 0).
        n : int
            Number of robots (>= 1).
        robot : RobotParams, optional
            The robot the scale laws multiply (default: the built-in robot).

        Returns
        -------
        dict of str to ndarray
            Parameter name -> ``n`` values.
        """
        u = self.uniforms(seed, start, n)
        return self._values([p.ppf(u[:, k]) for k, p in enumerate(self.parameters)], n, robot)

    def sample(self, n: int, seed: np.random.SeedSequence,
               robot: RobotParams | None = None) -> dict[str, np.ndarray]:
        """Draw ``n`` robots from PCG64 as :func:`~ev3drive.sim.run.simulate_batch` variations
        (``verify --robots N``'s and the workshop's random robots).

        Parameter by parameter, ``n`` uniforms each, in the listed order (module docstring); a
        certificate draws with :meth:`draw` instead, whose robots do not depend on how many
        are drawn at once.

        Parameters
        ----------
        n : int
            Number of robots (>= 1).
        seed : numpy.random.SeedSequence
            The generator's seed.
        robot : RobotParams, optional
            The robot the scale laws multiply (default: the built-in robot).

        Returns
        -------
        dict of str to ndarray
            Parameter name -> ``n`` values.
        """
        if n < 1:
            raise ParameterError("robots", n, "must be >= 1")
        rng = np.random.Generator(np.random.PCG64(seed))
        # the uniform laws keep Generator.uniform, the call these robots were drawn with before
        # the normal laws, so verify_robustness and the workshop's numbers stay bit for bit
        draws = [p.ppf(rng.random(n)) if p.law in NORMAL_LAWS else rng.uniform(p.low, p.high,
                                                                                size=n)
                 for p in self.parameters]
        return self._values(draws, n, robot)

    def _values(self, draws: Sequence[np.ndarray], n: int,
                robot: RobotParams | None) -> dict[str, np.ndarray]:
        """Variations from each parameter's draw (a value, or a scale law's factor)."""
        robot = robot or RobotParams()
        out: dict[str, np.ndarray] = {}
        for p, d in zip(self.parameters, draws, strict=True):
            out[p.name] = d * p.nominal(robot) if p.law in _SCALE_LAWS else d
        for wheel in WHEELS:  # speed factors act on the motor as drawn (module docstring)
            factor = out.pop(f"robot.{wheel}.speed_factor", None)
            if factor is None:
                continue
            motor = getattr(robot, wheel)
            for f, e in SPEED_FACTOR_EXPONENTS.items():
                key = f"robot.{wheel}.{f}"
                base = out.get(key, np.full(n, float(getattr(motor, f))))
                out[key] = base * factor ** e
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (what the certificate states it is about)."""
        return {"description": self.description,
                "parameters": [p.to_dict() for p in self.parameters],
                "fixed": "every other parameter keeps the robot's value"}

    def describe(self) -> str:
        """One sentence per parameter, for the certificate in words."""
        return "; ".join(p.describe() for p in self.parameters)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], name: str = "population") -> RobotPopulation:
        """Build a population from the mapping a TOML/JSON file holds (module docstring)."""
        if not isinstance(data, Mapping):
            raise ParameterError(name, type(data).__name__, "must hold a table")
        unknown = sorted(set(data) - {"description", "parameter"})
        if unknown:
            raise ParameterError(name, unknown, "unknown keys (use 'description', 'parameter')")
        rows = data.get("parameter")
        if not isinstance(rows, Sequence) or isinstance(rows, str) or not rows:
            raise ParameterError(name, rows, "needs a non-empty list 'parameter'")
        params = []
        for i, row in enumerate(rows):
            if not isinstance(row, Mapping):
                raise ParameterError(f"{name} parameter #{i}", row, "must be a table")
            extra = sorted(set(row) - {"name", "law", "low", "high", "source", "mean", "sd"})
            missing = sorted({"name", "law", "low", "high"} - set(row))
            if extra or missing:
                raise ParameterError(f"{name} parameter #{i}", dict(row),
                                     f"unknown keys {extra}" if extra else f"missing {missing}")
            try:
                params.append(PopulationParameter(str(row["name"]), str(row["law"]), row["low"],
                                                  row["high"], str(row.get("source", "")),
                                                  row.get("mean"), row.get("sd")))
            except ParameterError as exc:
                # name the file (or document) as well as the field: "population file 'p.toml'
                # battery_v.sd" rather than a bare "population battery_v.sd"
                raise ParameterError(name + exc.name.removeprefix("population"), exc.value,
                                     exc.reason) from None
        return cls(tuple(params), str(data.get("description", "")))


def default_population(spread: float = 0.05) -> RobotPopulation:
    """The random robots of :func:`ev3drive.validate.verify.sample_robots` as a population.

    Parameters
    ----------
    spread : float
        Relative motor-to-motor spread of resistance, back-EMF constant and inertia (Coulomb
        friction gets 4 x ``spread``).
    """
    if not 0 <= spread < 0.25:
        raise ParameterError("spread", spread, "must be in [0, 0.25) (friction gets 4x)")
    (b_lo, b_hi), (m_lo, m_hi) = ROBOT_BATTERY_V, ROBOT_MASS_KG
    params = [PopulationParameter("battery_v", "uniform", b_lo, b_hi,
                                  "six AA cells, nearly flat to fresh (ROBOT_BATTERY_V)"),
              PopulationParameter("mass_kg", "uniform", m_lo, m_hi,
                                  "brick and wheels alone to a loaded chassis (ROBOT_MASS_KG)")]
    for w in WHEELS:
        for f in _MOTOR_SPREAD:
            s = 4 * spread if f == "coulomb_n_m" else spread
            params.append(PopulationParameter(
                f"robot.{w}.{f}", "scale", 1 - s, 1 + s,
                f"motor-to-motor spread +/-{100 * s:g} % of the built-in EV3 large motor"))
    return RobotPopulation(tuple(params), f"sample_robots' random robots (spread {spread:g})")


def robustness_population(name: str | None) -> RobotPopulation | None:
    """The population a robustness study of preset ``name`` draws from, or ``None`` for the
    lab robot (and no preset), whose random robots stay :func:`sample_robots`' own."""
    return None if name in (None, "lab") else preset_population(str(name))


def preset_population(name: str) -> RobotPopulation:
    """The population of preset ``name``'s random robots (``lab``: :func:`default_population`).

    ``bench`` adds each motor's speed factor, uniform in
    :data:`~ev3drive.model.presets.SPEED_SPREAD_100`, to the default population (module
    docstring).

    Raises
    ------
    ParameterError
        For an unknown preset.
    """
    from ev3drive.model.presets import preset

    preset(name)  # an unknown name is refused with the known ones
    pop = default_population()
    if name != "bench":
        return pop
    lo, hi = SPEED_SPREAD_100
    extra = tuple(PopulationParameter(
        f"robot.{w}.speed_factor", "uniform", lo, hi,
        "free speed at 100 % spread +/-30 % across the public bench datasets ("
        "model/presets.py SPEED_SPREAD_100)") for w in WHEELS)
    return RobotPopulation(pop.parameters + extra,
                           "bench motors: sample_robots' spread and the datasets' +/-30 % "
                           "speed spread")


def load_population(path: str | Path) -> RobotPopulation:
    """Read a population from a ``.toml`` or ``.json`` file (see the module docstring).

    Raises
    ------
    Ev3DriveError
        Unreadable or malformed file, unknown parameter or law, bad range.
    """
    from ev3drive.io.files import read_user_text

    p = Path(path)
    text = read_user_text(p, option="--population", kind="population file")
    try:
        data = json.loads(text) if p.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise Ev3DriveError(f"population file {str(p)!r}: malformed ({exc})") from None
    return RobotPopulation.from_dict(data, f"population file {str(p)!r}")
