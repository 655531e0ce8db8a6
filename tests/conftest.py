"""Shared test setup: headless plotting and a hypothesis profile that keeps the suite quick."""

from __future__ import annotations

import os

import matplotlib
from hypothesis import settings

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

settings.register_profile("ev3drive", max_examples=25, deadline=None)
settings.load_profile("ev3drive")
