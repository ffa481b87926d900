"""The bus shell's hold on time and on the machine: drift-free deadline scheduling on a monotonic
clock (`loop`), bounded-memory percentiles (`quantiles`), and what the machine did to a run:
run-queue waits (`schedstat`), resident memory (`memory`), both watched from a process of their
own (`watch`); the scheduling class of an HCU under test (`schedclass`)."""

from isg_hil.realtime.loop import DeadlineClock, LoopStats

__all__ = ["DeadlineClock", "LoopStats"]
