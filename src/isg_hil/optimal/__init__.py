"""The fuel lower bound of a cycle by dynamic programming over the SoC (`dp.py`)."""
