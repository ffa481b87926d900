"""The HCU strategy (sections 2.4 and 3): pedal interpretation, torque split eq. 9-12,
regenerative braking REG1/REG2/REG3, stop-start, gear and clutch requests. Pure: it sees the car
only as a `VehicleStatus` and answers with `HcuCommands`."""

from isg_hil.hcu.strategy import HcuStrategy
from isg_hil.hcu.variants import REGEN_MODES, VARIANTS, Variant

__all__ = ["HcuStrategy", "REGEN_MODES", "VARIANTS", "Variant"]
