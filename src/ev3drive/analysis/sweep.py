"""What an identification sweep's fits say across its conditions."""

from __future__ import annotations

import numpy as np

from ev3drive.ident.sweep import SweepResult

__all__ = ["km_correlation"]


def km_correlation(sweep: SweepResult, column: str = "vm_pct") -> float:
    """The correlation of the wheels' mean Km with one condition of the sweep.

    Parameters
    ----------
    sweep : SweepResult
    column : str
        A column of :meth:`SweepResult.column` (``vm_pct``, ``freq_hz``, ...).

    Returns
    -------
    float
        Pearson's correlation coefficient, -1 to 1 (``nan`` if the condition does not vary).
    """
    km = np.mean([sweep.column(f"km_{w}") for w in sweep.wheels], axis=0)
    return float(np.corrcoef(sweep.column(column), km)[0, 1])
