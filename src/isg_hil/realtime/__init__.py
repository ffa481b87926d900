"""The bus shell's hold on time and on the machine: drift-free deadlines on a monotonic clock with
wakes by the bus (`loop`), bounded-memory percentiles (`quantiles`), and what the machine did to a run:
run-queue waits (`schedstat`), resident memory (`memory`), both watched from a process of their
own (`watch`); the scheduling class of an HCU under test (`schedclass`).

The package itself imports nothing: the watchers (`watch`, `freeze`) run as processes of their own,
one per CPU and per bench, and need only the standard library; numpy (for `quantiles`) would
triple their start-up.
"""
