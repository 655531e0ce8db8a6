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

# The slowest files first (measured with --durations): `make test` runs the files on two workers
# (pytest-xdist, --dist loadfile), each file going to the next free worker in collection order;
# collected alphabetically, test_workshop.py (its fixture runs two workshops) would start last
# and run alone at the end. Within a file the order is kept (the sort is stable).
_SLOW_FILES = ("test_workshop.py", "test_studio_e2e.py", "test_notebooks.py",
               "test_interrupt.py", "test_engine_variants.py", "test_fidelity.py",
               "test_report.py", "test_map_grade.py", "test_studio_api.py")


def pytest_collection_modifyitems(items: list) -> None:
    rank = {name: i for i, name in enumerate(_SLOW_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
