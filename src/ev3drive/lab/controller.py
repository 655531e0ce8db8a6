"""A chosen controller as the user gave it (a Kc, C_OL's parameters, coefficients or a family
design), before it is discretised at the run's Ts."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ev3drive.errors import ParameterError

if TYPE_CHECKING:
    from ev3drive.model.controllers import DiscreteController

__all__ = ["Controller"]


@dataclass(frozen=True)
class Controller:
    """A chosen controller, as the user gave it.

    Attributes
    ----------
    kind : {"closed-loop", "open-loop"}
        On the angle error (feedback) or on the reference (C_OL).
    form : {"p", "tf", "col", "family"}
        A gain Kc, a discrete transfer function, the lab's C_OL, or a family design.
    kc : float, optional
        The gain of ``p``.
    km0, tm0_s, to_s : float, optional
        C_OL's nominal plant and roll-off.
    num, den : tuple of float, optional
        The transfer function of ``tf``, powers of z^-1.
    family : mapping, optional
        The ``design`` entry of a family design.json.
    """

    kind: str
    form: str
    kc: float | None = None
    km0: float | None = None
    tm0_s: float | None = None
    to_s: float | None = None
    num: tuple[float, ...] | None = None
    den: tuple[float, ...] | None = None
    ff_num: tuple[float, ...] = ()
    aw_beta: float = 0.0
    family: Mapping[str, Any] | None = field(default=None, compare=False)

    def describe(self) -> str:
        """One line: ``Kc = 3.8``, ``C_OL Km0 7.41, Tm0 0.095 s, To 0.02 s``, ..."""
        if self.form == "p":
            return f"Kc = {self.kc:.4g}"
        if self.form == "col":
            return (f"C_OL Km0 = {self.km0:.4g}, Tm0 = {self.tm0_s:.4g} s, To = "
                    f"{self.to_s:.4g} s")
        if self.form == "tf":
            return (f"C(z) num = [{', '.join(f'{v:g}' for v in self.num or ())}], den = "
                    f"[{', '.join(f'{v:g}' for v in self.den or ())}] on the "
                    + ("error" if self.kind == "closed-loop" else "reference"))
        fam = self.family or {}
        params = ", ".join(f"{k} {v:.4g}" for k, v in (fam.get("parameters") or {}).items()
                           if isinstance(v, int | float))
        return f"{fam.get('family', 'family')} design" + (f" ({params})" if params else "")

    def discrete(self, ts_s: float) -> DiscreteController:
        """The discrete controller at sample period ``ts_s``."""
        from ev3drive.model.controllers import (
            DiscreteController,
            discrete_tf,
            open_loop_inverse,
            proportional,
        )

        if self.form == "p":
            return proportional(float(self.kc))  # type: ignore[arg-type]
        if self.form == "col":
            return open_loop_inverse(float(self.km0), float(self.tm0_s),  # type: ignore[arg-type]
                                     float(self.to_s), ts_s)  # type: ignore[arg-type]
        if self.form == "tf" and not self.ff_num:
            return discrete_tf(list(self.num or ()), list(self.den or ()),
                               on="error" if self.kind == "closed-loop" else "reference")
        if self.form == "tf":
            return DiscreteController(tuple(self.num or ()), tuple(self.den or ()), "error",
                                      ff_num=self.ff_num, aw_beta=self.aw_beta)
        fam = self.family or {}
        try:
            return DiscreteController(tuple(fam["num_z"]), tuple(fam["den_z"]), "error",
                                      ff_num=tuple(fam.get("ff_num_z") or ()),
                                      aw_beta=float(fam.get("aw_beta") or 0.0))
        except (KeyError, TypeError) as exc:
            raise ParameterError("--design", fam.get("family"), f"is not a family design "
                                 f"({exc})") from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the form and its numbers."""
        d: dict[str, Any] = {"kind": self.kind, "form": self.form, "text": self.describe()}
        for k in ("kc", "km0", "tm0_s", "to_s"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        if self.num is not None:
            d |= {"num": list(self.num), "den": list(self.den or ())}
        if self.ff_num:
            d |= {"ff_num": list(self.ff_num), "aw_beta": self.aw_beta}
        if self.family is not None:
            d["family"] = dict(self.family)
        return d
