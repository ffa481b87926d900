"""Drive cycles as data: segment tables in `data/*.csv`, composed into cycles."""

from isg_hil.cycles.cycle import CYCLES, CycleError, DriveCycle, Segment, load_cycle, parse_segments, sample_segments

__all__ = ["CYCLES", "CycleError", "DriveCycle", "Segment", "load_cycle", "parse_segments", "sample_segments"]
