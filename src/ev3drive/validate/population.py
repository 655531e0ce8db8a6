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
not an engine parameter: :meth:`RobotPopulation.sample` applies it to the motor's fields as
:func:`~ev3drive.model.presets.scale_motor_speed` does (after that motor's other draws), so the
drawn motor runs ``f`` times as fast with its time constant, dead zone and breakaway kept.

Laws: ``uniform`` draws the value in ``[low, high]``; ``scale`` multiplies the robot's own value
by a factor drawn uniformly in ``[low, high]`` (so a population file stays valid for another
robot). A population can be read from TOML or JSON (:func:`load_population`)::

    description = "class robots, spring term"
    [[parameter]]
    name = "battery_v"
    law = "uniform"
    low = 7.2
    high = 8.2
    source = "batteries measured at the start of the lab"

Draws use numpy's PCG64 generator of a given :class:`numpy.random.SeedSequence`, parameter by
parameter in the listed order, so a seed reproduces a chunk of robots exactly.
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

__all__ = ["LAWS", "PopulationParameter", "RobotPopulation", "default_population",
           "load_population", "preset_population", "robustness_population"]

#: The laws a parameter may follow (see the module docstring).
LAWS = ("uniform", "scale")
#: Names a population may vary besides the per-wheel motor fields.
_TOP_NAMES = ("battery_v", "mass_kg")


def _known_names() -> set[str]:
    return {*_TOP_NAMES, *(f"robot.{w}.{f}" for w in WHEELS
                           for f in (*_MOTOR_SPREAD, "speed_factor"))}


@dataclass(frozen=True)
class PopulationParameter:
    """One varying parameter of a :class:`RobotPopulation`.

    Attributes
    ----------
    name : str
        A variation name :func:`ev3drive.sim.run.simulate_batch` accepts (``"battery_v"``,
        ``"mass_kg"``, ``"robot.left.resistance_ohm"``, ...).
    law : {"uniform", "scale"}
        ``uniform``: value in ``[low, high]``; ``scale``: the robot's value times a factor in
        ``[low, high]``.
    low, high : float
    source : str
        Where the range comes from, for the certificate's statement.
    """

    name: str
    law: str
    low: float
    high: float
    source: str = ""

    def __post_init__(self) -> None:
        if self.name not in _known_names():
            raise ParameterError("population parameter", self.name,
                                 f"unknown; one of {sorted(_known_names())}")
        if self.law not in LAWS:
            raise ParameterError(f"population {self.name}.law", self.law, f"one of {list(LAWS)}")
        for what, v in (("low", self.low), ("high", self.high)):
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
                raise ParameterError(f"population {self.name}.{what}", v, "must be a finite "
                                     "number")
        if self.low > self.high:
            raise ParameterError(f"population {self.name}", (self.low, self.high),
                                 "low must not exceed high")
        if self.law == "scale" and self.low <= 0:
            raise ParameterError(f"population {self.name}.low", self.low,
                                 "a scale factor must be > 0")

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

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"name": self.name, "law": self.law, "low": self.low, "high": self.high,
                "source": self.source}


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

    def sample(self, n: int, seed: np.random.SeedSequence,
               robot: RobotParams | None = None) -> dict[str, np.ndarray]:
        """Draw ``n`` robots as :func:`~ev3drive.sim.run.simulate_batch` variations.

        Parameters
        ----------
        n : int
            Number of robots (>= 1).
        seed : numpy.random.SeedSequence
            The chunk's seed (see :func:`ev3drive.validate.certificate.chunk_seed`).
        robot : RobotParams, optional
            The robot the ``scale`` laws multiply (default: the built-in robot).

        Returns
        -------
        dict of str to ndarray
            Parameter name -> ``n`` values.
        """
        if n < 1:
            raise ParameterError("robots", n, "must be >= 1")
        robot = robot or RobotParams()
        rng = np.random.Generator(np.random.PCG64(seed))
        out: dict[str, np.ndarray] = {}
        for p in self.parameters:
            draw = rng.uniform(p.low, p.high, size=n)
            out[p.name] = draw * p.nominal(robot) if p.law == "scale" else draw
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
        parts = []
        for p in self.parameters:
            if p.law == "uniform":
                parts.append(f"{p.name} uniform in [{p.low:g}, {p.high:g}]")
            else:
                parts.append(f"{p.name} x uniform [{p.low:g}, {p.high:g}]")
        return "; ".join(parts)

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
            extra = sorted(set(row) - {"name", "law", "low", "high", "source"})
            missing = sorted({"name", "law", "low", "high"} - set(row))
            if extra or missing:
                raise ParameterError(f"{name} parameter #{i}", dict(row),
                                     f"unknown keys {extra}" if extra else f"missing {missing}")
            params.append(PopulationParameter(str(row["name"]), str(row["law"]), row["low"],
                                              row["high"], str(row.get("source", ""))))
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
        "free speed at 100 % spread +/-30 % across the public bench datasets (issue 17; "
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
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise Ev3DriveError(f"population file {str(p)!r}: cannot read it ({exc.strerror})"
                            ) from None
    try:
        data = json.loads(text) if p.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise Ev3DriveError(f"population file {str(p)!r}: malformed ({exc})") from None
    return RobotPopulation.from_dict(data, f"population file {str(p)!r}")
