"""Which safe-state events of a bus run the machine caused: a bench stall or an HCU kept off its core.

A peer timeout (3 missed cycles) on a shared machine is often not the HCU's fault: the plant process
itself started late (`bus.bench_stalls`, runs of plant steps 1 ms or more late), the relay waited for
a CPU (`bus.relay_cpu_waits`), the HCU was ready to send and waited for one (`bus.hcu_cpu_waits`), or
a CPU was unavailable to every task (`bus.machine_freezes`: the host took it, `realtime.freeze`).
An event counts as the machine's when such a stretch of at least two HCU cycles of wall time began
before the plant entered its safe state and ended (its lateness caught up in simulated time) at most
the timeout window earlier. `by_chance_pct` is the share of the run's timeline that the same rule
would put down to the machine: the attribution means something only where that share is well below
the share of events explained.
"""

from __future__ import annotations

import numpy as np

TIMEOUT_CYCLES = 3          # the DBC's SafeStateOnTimeout: 3 missed cycles
WINDOW_SLACK_CYCLES = 2     # the detection runs once per cycle, and a stall delays it further
MIN_STRETCH_CYCLES = 2.0    # as the harness's [bench] limits: a shorter stretch cannot starve a receiver alone


def _covered(stretches, min_ms: float, window: float, catch_up_scale: float) -> np.ndarray:
    """Intervals [start, end] of simulated time whose events such a stretch would explain, merged.
    A plant stall's lateness is caught up afterwards in simulated time (`catch_up_scale`: the time
    scale); a CPU wait is already a stretch of the run's own time (0)."""
    a = np.array([s for s in stretches if s[2] >= min_ms], dtype=float).reshape(-1, 3)
    if not a.size:
        return np.empty((0, 2))
    spans = np.column_stack([a[:, 0], a[:, 1] + a[:, 2] / 1e3 * catch_up_scale + window])
    spans = spans[np.argsort(spans[:, 0])]
    merged = [list(spans[0])]
    for start, end in spans[1:]:
        if start <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], end)
        else:
            merged.append([start, end])
    return np.array(merged)


def _inside(t: np.ndarray, spans: np.ndarray) -> np.ndarray:
    if not spans.size:
        return np.zeros(t.shape, dtype=bool)
    i = np.searchsorted(spans[:, 0], t, side="right") - 1
    return (i >= 0) & (t <= spans[np.maximum(i, 0), 1])


def explain_safe_states(events, stalls, relay_waits, hcu_waits, hcu_cycle_s: float, time_scale: float,
                        duration_s: float | None = None, min_cycles: float = MIN_STRETCH_CYCLES,
                        machine_freezes=()) -> dict:
    """Count the safe-state `events` ([entered, left], simulated s) that follow a plant stall, a relay
    or an HCU CPU wait, or a freeze of a CPU (`realtime.freeze`) ([t_from, t_to, ms], simulated s) of
    at least `min_cycles` HCU cycles of wall time; each event is put down to the first of these that
    explains it."""
    min_ms = min_cycles * hcu_cycle_s / time_scale * 1e3
    window = (TIMEOUT_CYCLES + WINDOW_SLACK_CYCLES) * hcu_cycle_s
    t = np.array([e[0] for e in events], dtype=float)
    grid = np.arange(0.0, duration_s, hcu_cycle_s) if duration_s else None
    out = {"events": len(events)}
    left = np.ones(t.shape, dtype=bool)
    chance = np.zeros(grid.shape, dtype=bool) if grid is not None else None
    for name, stretches, catch_up in (("after_plant_stall", stalls, time_scale),
                                      ("after_relay_cpu_wait", relay_waits, 0.0),
                                      ("after_hcu_cpu_wait", hcu_waits, 0.0),
                                      ("after_machine_freeze", machine_freezes, 0.0)):
        spans = _covered(stretches, min_ms, window, catch_up)
        hit = _inside(t, spans) & left
        out[name] = int(hit.sum())
        left &= ~hit
        if grid is not None:
            chance |= _inside(grid, spans)
    out["unexplained"] = int(left.sum())
    out["min_stretch_ms"] = round(min_ms, 3)
    if grid is not None:
        out["by_chance_pct"] = round(100.0 * float(chance.mean()), 1)
    return out
