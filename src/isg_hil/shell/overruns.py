"""Which safe-state events of a bus run the machine caused: a bench stall or an HCU kept off its core.

A peer timeout (3 missed cycles) on a shared machine is often not the HCU's fault: the plant process
itself started late (`bus.bench_stalls`, runs of plant steps 1 ms or more late), or the HCU was ready
to send and waited for a CPU (`bus.hcu_cpu_waits`, from its run-queue wait). An event counts as
the machine's when such a stretch of at least one HCU cycle of wall time ends within the timeout
window before the plant entered its safe state.
"""

from __future__ import annotations

TIMEOUT_CYCLES = 3          # the DBC's SafeStateOnTimeout: 3 missed cycles
WINDOW_SLACK_CYCLES = 2     # the detection runs once per cycle, and a stall delays it further


def explain_safe_states(events, stalls, waits, hcu_cycle_s: float, time_scale: float) -> dict:
    """Count the safe-state `events` ([entered, left], simulated s) that follow a bench stall or an HCU
    CPU wait ([t_from, t_to, ms], simulated s) of at least one HCU cycle of wall time."""
    min_ms = hcu_cycle_s / time_scale * 1e3
    window = (TIMEOUT_CYCLES + WINDOW_SLACK_CYCLES) * hcu_cycle_s

    def near(t: float, stretches) -> bool:
        return any(ms >= min_ms and t - window <= t_to + (ms / 1e3) * time_scale and t_from <= t
                   for t_from, t_to, ms in stretches)

    bench = hcu = 0
    for entered, _ in events:
        if near(entered, stalls):
            bench += 1
        elif near(entered, waits):
            hcu += 1
    return {"events": len(events), "after_bench_stall": bench, "after_hcu_cpu_wait": hcu,
            "unexplained": len(events) - bench - hcu, "min_stretch_ms": round(min_ms, 3)}
