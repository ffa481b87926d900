"""What crosses the bus between the HCU and the rest of the car, as plain data.

`VehicleStatus` is everything the HCU may know: the status frames of the chassis/driver, EMS,
MCU, TCU and BMS. `HcuCommands` is everything it may command. The offline loop passes these
objects directly; the bus shell encodes and decodes the same fields as DBC signals, so the HCU
strategy cannot tell the two shells apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class EngineMode(IntEnum):
    """HCU -> EMS request."""
    STOP = 0        # cut fuel and let the engine spin down (IdleStop)
    TORQUE = 1      # deliver the requested brake torque (idle governor as a floor)
    SPEED = 2       # govern the crank to the requested speed (gear-change synchronisation)
    FUEL_CUT = 3    # cut fuel if the speed allows, else idle control


class EngineState(IntEnum):
    """EMS -> HCU status."""
    STOPPED = 0
    CRANKING = 1
    RUNNING = 2
    FUEL_CUT = 3


class IsgMode(IntEnum):
    """HCU -> MCU request."""
    OFF = 0
    TORQUE = 1      # motoring or generating on the torque request
    REGEN = 2       # regenerative braking on the torque request
    CRANK = 3       # crank the engine for a start


class ClutchRequest(IntEnum):
    OPEN = 0
    ENGAGE = 1


class ClutchState(IntEnum):
    OPEN = 0
    SLIPPING = 1
    LOCKED = 2


@dataclass(slots=True)
class VehicleStatus:
    """The HCU's view of the car (all in SI units: m/s, rad/s, N m, W, V, A)."""

    # chassis / driver
    accel_pedal: float = 0.0          # alpha, 0..1
    brake_pedal: float = 0.0          # beta, 0..1
    brake_switch: bool = False
    vehicle_speed: float = 0.0
    gear_select: int = 0              # the driver's (cycle's) gear selection, 0 = neutral
    clutch_open_request: bool = False # the cycle asks for the clutch disengaged
    # EMS
    engine_speed: float = 0.0
    engine_torque: float = 0.0        # actual brake torque
    engine_torque_max: float = 0.0    # T_ice^max at the current speed
    engine_torque_min: float = 0.0    # T_ice^min (fuel-cut drag, negative)
    engine_state: int = EngineState.RUNNING
    fuel_rate: float = 0.0            # g/s
    # MCU
    isg_speed: float = 0.0
    isg_torque: float = 0.0
    isg_motor_limit: float = 0.0      # >= 0, machine and battery limited
    isg_generator_limit: float = 0.0  # >= 0 (magnitude)
    # TCU
    gear_actual: int = 0
    clutch_state: int = ClutchState.LOCKED
    clutch_slip: float = 0.0
    # BMS
    soc: float = 0.6
    battery_voltage: float = 0.0
    battery_current: float = 0.0
    charge_power_limit: float = 0.0
    discharge_power_limit: float = 0.0
    contactor_closed: bool = True


@dataclass(slots=True)
class HcuCommands:
    engine_torque_request: float = 0.0
    engine_mode: int = EngineMode.TORQUE
    engine_speed_request: float = 0.0
    engine_start_request: bool = False
    isg_torque_request: float = 0.0
    isg_mode: int = IsgMode.OFF
    gear_request: int = 0
    clutch_request: int = ClutchRequest.ENGAGE
    driver_demand_torque: float = 0.0   # for the TCU's launch control, eq. 13
    contactor_request: bool = True
