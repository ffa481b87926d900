"""isg-hil: CAN-bus hardware-in-the-loop harness for an ISG hybrid powertrain.

The physics, the HCU strategy and the driver models follow Shen, Zhang, Chen, Zhong, Thornton,
"ISG hybrid powertrain: a rule-based driver model incorporating look-ahead information",
Vehicle System Dynamics 48(3), 2010. Equation numbers in docstrings are the paper's.
"""

__version__ = "0.1.0"
