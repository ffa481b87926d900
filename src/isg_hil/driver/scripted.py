"""Scripted pedals: a test manoeuvre takes the pedals out of the driver model's feet for a while.

A bench scenario (coast-down, a brake application of fixed travel) holds the accelerator and the
brake at given positions over given windows of simulated time; outside the windows the driver
model drives the cycle as usual. The gear and clutch selection always come from the cycle.
The windows become one (alpha, beta) pair per controller cycle, NaN where the driver drives
(`pedal_script`), which the closed loop applies before the pedal lag (`loop.sense`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PedalWindow:
    from_s: float
    to_s: float
    alpha: float         # accelerator travel 0..1 held over [from_s, to_s)
    beta: float          # brake travel 0..1


def pedal_script(windows, cycle_s: float, n: int) -> np.ndarray:
    """(n, 2) pedals per controller cycle; NaN outside every window; the first window wins."""
    script = np.full((n, 2), np.nan)
    t = np.arange(n) * cycle_s
    for w in reversed(list(windows)):
        script[(w.from_s <= t) & (t < w.to_s)] = (w.alpha, w.beta)
    return script


NO_SCRIPT = np.full((0, 2), np.nan)
