"""What every driver model produces each cycle."""

from __future__ import annotations

from dataclasses import dataclass

STATES = ("H1", "H2,1", "H2,2", "H3")
PEDAL_PRESSED = 0.005        # a pedal travel above this is a pressed pedal (0.5 %)


@dataclass(slots=True)
class DriverOutput:
    alpha: float = 0.0           # accelerator travel 0..1
    beta: float = 0.0            # brake travel 0..1
    gear_select: int = 0         # the cycle's gear (0 = neutral)
    clutch_open: bool = False    # the cycle asks for the clutch disengaged
    state: int = 3               # index into STATES (H3 = braking, also at standstill)


def pedal_state_index(alpha: float, beta: float, zero_plus: float) -> int:
    """H-state label from the pedals, for drivers without explicit states."""
    if alpha > PEDAL_PRESSED:
        return 0
    if beta > PEDAL_PRESSED:
        return 3
    return 1 if alpha >= zero_plus else 2


class PedalLag:
    """The driver's neuromuscular lag: first order, discretised exactly for the driver cycle."""

    __slots__ = ("gain", "alpha", "beta")

    def __init__(self, lag_s: float, cycle_s: float):
        import math

        self.gain = 1.0 - math.exp(-cycle_s / lag_s) if lag_s > 0.0 else 1.0
        self.alpha = 0.0
        self.beta = 0.0

    def __call__(self, out: "DriverOutput") -> "DriverOutput":
        self.alpha += self.gain * (out.alpha - self.alpha)
        self.beta += self.gain * (out.beta - self.beta)
        out.alpha, out.beta = self.alpha, self.beta
        return out


class Perception:
    """The driver sees the vehicle speed `delay_s` late (a pure dead time)."""

    __slots__ = ("buffer",)

    def __init__(self, delay_s: float, cycle_s: float):
        from collections import deque

        self.buffer: deque[float] = deque(maxlen=int(round(delay_s / cycle_s)) + 1)

    def __call__(self, v: float) -> float:
        self.buffer.append(v)
        return self.buffer[0]
