"""The clock of the bus shell: drift-free deadline scheduling on a monotonic clock."""

from isg_hil.realtime.loop import DeadlineClock, LoopStats

__all__ = ["DeadlineClock", "LoopStats"]
