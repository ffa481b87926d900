"""Driver models (section 4): the conventional PI speed controller, and the rule-based
look-ahead driver (eq. 17, 34-38, 42-53). The driver sits on the plant side: it reads the drive
cycle and the vehicle speed and produces pedal positions and the cycle's gear selection."""

from isg_hil.driver.base import DriverOutput
from isg_hil.driver.conventional import ConventionalPiDriver
from isg_hil.driver.knowledge import DriverKnowledge
from isg_hil.driver.rule_based import RuleBasedDriver

DRIVERS = ("pi", "lookahead")

__all__ = ["DRIVERS", "ConventionalPiDriver", "DriverKnowledge", "DriverOutput", "RuleBasedDriver"]
