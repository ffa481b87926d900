"""Scripted pedals: a test manoeuvre takes the pedals out of the driver model's feet for a while.

A bench scenario (coast-down, a brake application of fixed travel) holds the accelerator and the
brake at given positions over given windows of simulated time; outside the windows the driver
model drives the cycle as usual. The gear and clutch selection always come from the cycle.
"""

from __future__ import annotations

from dataclasses import dataclass

from isg_hil.driver.base import DriverOutput, pedal_state_index


@dataclass(frozen=True)
class PedalWindow:
    from_s: float
    to_s: float
    alpha: float         # accelerator travel 0..1 held over [from_s, to_s)
    beta: float          # brake travel 0..1


class ScriptedPedals:
    """Wraps a driver model; inside a window the pedals are the window's, not the driver's."""

    def __init__(self, driver, windows: list[PedalWindow], cycle_s: float, zero_plus: float = 0.0):
        self.driver, self.windows, self.cycle_s, self.zero_plus = driver, windows, cycle_s, zero_plus

    def step(self, k: int, v: float) -> DriverOutput:
        out = self.driver.step(k, v)
        t = k * self.cycle_s
        for w in self.windows:
            if w.from_s <= t < w.to_s:
                out.alpha, out.beta = w.alpha, w.beta
                out.state = pedal_state_index(w.alpha, w.beta, self.zero_plus)
                break
        return out
