"""Drive cycles as data: segment tables in `data/*.csv`, composed into cycles."""

from isg_hil.cycles.cycle import CYCLES, CycleError, DriveCycle, load_cycle

__all__ = ["CYCLES", "CycleError", "DriveCycle", "load_cycle"]
