"""Plant-side ECUs: each turns the HCU's latest command and the plant state into actuator
inputs, and reports its status. They run at their own cycle time (10 ms by default)."""

from isg_hil.nodes.bms import BmsNode
from isg_hil.nodes.brakes import BrakeNode
from isg_hil.nodes.ems import EmsNode
from isg_hil.nodes.mcu import McuNode
from isg_hil.nodes.tcu import TcuNode

__all__ = ["BmsNode", "BrakeNode", "EmsNode", "McuNode", "TcuNode"]
