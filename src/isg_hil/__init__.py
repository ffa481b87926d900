"""isg-hil: CAN-bus hardware-in-the-loop harness for an ISG hybrid powertrain.

The physics, the HCU strategy and the driver models follow Shen, Zhang, Chen, Zhong, Thornton,
"ISG hybrid powertrain: a rule-based driver model incorporating look-ahead information",
Vehicle System Dynamics 48(3), 2010. Equation numbers in docstrings are the paper's.
"""

__version__ = "0.1.0"


def sweep(grid, cycle: str = "nedc", repeat: int = 1, t_from=None, t_to=None, executor=None, ecus=None):
    """Run the points of a parameter grid on the closed loop; one summary row each (`isg_hil.sweeps`)."""
    from isg_hil.sweeps import sweep as run_sweep

    return run_sweep(grid, cycle, repeat, t_from, t_to, executor, ecus)
