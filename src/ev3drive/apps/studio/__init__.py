"""Design studio: the lab as a live page in the browser (``ev3drive studio``).

Every control change re-simulates the detailed robot (a millisecond a run) and the linear model,
and the page redraws Bode, root locus, responses, command, XY path, the three specs on both models,
the feasible Kc interval and the identification test; on request it rechecks the design under
on-brick timing, certifies a controller family over the box and draws a precomputed pass-rate
map (:mod:`ev3drive.apps.studio.mapview`). The server is Starlette on uvicorn
(:mod:`ev3drive.apps.studio.server`); the page is HTML, CSS and JavaScript with the vendored uPlot
plotting library, all served by the package itself, so it needs no internet.
"""

from __future__ import annotations

from ev3drive.apps.studio.controls import Controls, parse_controls
from ev3drive.apps.studio.server import StudioServer, make_server, start_background
from ev3drive.apps.studio.views import update_views

__all__ = ["Controls", "parse_controls", "StudioServer", "make_server", "start_background",
           "update_views"]
