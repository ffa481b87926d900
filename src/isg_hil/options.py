"""What a run is asked to be, besides the calibration: the driver model, the regeneration mode,
the vehicle variant of Table 3, the steps. Each choice is named once here and becomes an integer
enum once, when the parameter record is built (`records.parameters`)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from isg_hil.errors import UserError


class SimulationError(ValueError, UserError):
    """Options that cannot run (one-line message)."""


class DriverModel(IntEnum):
    PI = 0              # the conventional PI driver of section 3 (eq. 18)
    LOOKAHEAD = 1       # the rule-based look-ahead driver of section 4 (eq. 34-53)


class RegenMode(IntEnum):
    OFF = 0
    REG1 = 1            # brake pedal travel, ISG capacity limited
    REG2 = 2            # REG1 within the DoD window
    REG3 = 3            # engine speed, phases 1 and 2 (figure 6)


def names(enum) -> tuple[str, ...]:
    """The command-line names of an enum's members: 'pi', 'lookahead', ..."""
    return tuple(member.name.lower() for member in enum)


DRIVERS = names(DriverModel)
REGEN_MODES = names(RegenMode)


@dataclass(frozen=True)
class VehicleVariant:
    """A vehicle of Table 3 and which hybrid functions it has."""

    name: str
    engine: str           # table of ems.toml
    has_isg: bool         # the ISG is fitted (its inertia is on the crank)
    stop_start: bool      # IdleStop: engine off at standstill, restarted by the ISG
    torque_split: bool    # eq. 9-12 and regenerative braking

    def effective_regen(self, regen: str) -> str:
        """Regeneration is a hybrid function: variants without torque split do not regenerate."""
        return regen if self.torque_split else "off"


VARIANTS = {
    "base16": VehicleVariant("base16", "engine_1600", has_isg=False, stop_start=False, torque_split=False),
    "base13": VehicleVariant("base13", "engine_1300", has_isg=True, stop_start=False, torque_split=False),
    "stopstart": VehicleVariant("stopstart", "engine_1300", has_isg=True, stop_start=True, torque_split=False),
    "torquesplit": VehicleVariant("torquesplit", "engine_1300", has_isg=True, stop_start=True, torque_split=True),
}


@dataclass
class RunOptions:
    driver: str = "lookahead"
    regen: str = "reg3"
    variant: str = "torquesplit"
    dt: float = 0.001             # the plant step (s)
    cycle_s: float = 0.01         # the controller cycle of the driver, the HCU and the ECUs (s)
    log_every_s: float = 0.05     # the timeseries' sample (s)
    soc_initial: float | None = None


def check_options(opts: RunOptions) -> int:
    """The plant steps per controller cycle, or a one-line SimulationError for options that cannot run."""
    if opts.variant not in VARIANTS:
        raise SimulationError(f"unknown variant '{opts.variant}' (known: {', '.join(VARIANTS)})")
    if isinstance(opts.dt, bool) or not isinstance(opts.dt, (int, float)):
        raise SimulationError(f"dt {opts.dt!r} is not a number of seconds")
    if not 0 < opts.dt <= opts.cycle_s:
        raise SimulationError(f"--dt must be > 0 and at most the controller cycle {opts.cycle_s:g} s, got {opts.dt:g}")
    ratio = opts.cycle_s / opts.dt
    if abs(ratio - round(ratio)) > 1e-6:
        raise SimulationError(f"--dt {opts.dt:g} s must divide the controller cycle {opts.cycle_s:g} s")
    if opts.driver not in DRIVERS:
        raise SimulationError(f"unknown driver '{opts.driver}' (known: {', '.join(DRIVERS)})")
    if opts.regen not in REGEN_MODES:
        raise SimulationError(f"unknown regeneration '{opts.regen}' (known: {', '.join(REGEN_MODES)})")
    return int(round(ratio))
