"""The vehicle variants of Table 3 and which hybrid functions each one has."""

from __future__ import annotations

from dataclasses import dataclass

REGEN_MODES = ("off", "reg1", "reg2", "reg3")


@dataclass(frozen=True)
class Variant:
    name: str
    engine: str           # table of ems.toml
    has_isg: bool         # the ISG is fitted (its inertia is on the crank)
    stop_start: bool      # IdleStop: engine off at standstill, restarted by the ISG
    torque_split: bool    # eq. 9-12 and regenerative braking

    def effective_regen(self, regen: str) -> str:
        """Regeneration is a hybrid function: variants without torque split do not regenerate."""
        return regen if self.torque_split else "off"


VARIANTS = {
    "base16": Variant("base16", "engine_1600", has_isg=False, stop_start=False, torque_split=False),
    "base13": Variant("base13", "engine_1300", has_isg=True, stop_start=False, torque_split=False),
    "stopstart": Variant("stopstart", "engine_1300", has_isg=True, stop_start=True, torque_split=False),
    "torquesplit": Variant("torquesplit", "engine_1300", has_isg=True, stop_start=True, torque_split=True),
}
