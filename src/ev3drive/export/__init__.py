"""Programs for the real EV3: identification test and control loop, generated from a design.

:func:`build_spec` turns one of ev3drive's controllers (P = Kc, the Tustin C_OL, any num/den,
a family design with its feedforward and anti-windup) into an :class:`ExportSpec`;
:func:`programs` / :func:`write_programs` produce the Pybricks, ev3dev2 or C (ev3dev sysfs)
programs; :mod:`ev3drive.export.sil` runs them in the loop against stand-ins of the brick's APIs
fed with simulated encoder angles; :mod:`ev3drive.export.vectors` gives saturating test vectors
of a controller from the simulator.
"""

from __future__ import annotations

from ev3drive.export.programs import MANIFEST, programs, write_programs
from ev3drive.export.spec import PORTS, TARGETS, ExportSpec, build_spec

__all__ = ["MANIFEST", "PORTS", "TARGETS", "ExportSpec", "build_spec", "programs",
           "write_programs"]
