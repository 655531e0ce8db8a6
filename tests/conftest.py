"""Shared test setup: headless plotting and a hypothesis profile that keeps the suite quick."""

from __future__ import annotations

import os

import matplotlib
from hypothesis import settings

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

# derandomize: the same examples on every run, so CI cannot fail on a lucky draw; the
# examples still span the strategies (hypothesis picks them from a fixed seed)
settings.register_profile("ev3drive", max_examples=25, deadline=None, derandomize=True)
settings.load_profile("ev3drive")
