"""The HCU: one `step` per HCU cycle, from `VehicleStatus` to `HcuCommands`.

Functions (section 2.4): (i) interpret the pedal as a driver demand torque, (ii) split it between
engine and ISG, (iii) decide the regenerative braking; plus stop-start, the gear request from the
driver's selection, the clutch request, and speed synchronisation during gear changes.
"""

from __future__ import annotations

from isg_hil import config
from isg_hil.hcu.pedal import PedalInterpreter
from isg_hil.hcu.regen import RegenStrategy
from isg_hil.hcu.torque_split import isg_capability, soc_factor, split
from isg_hil.hcu.variants import Variant
from isg_hil.maps import Curve
from isg_hil.signals import ClutchRequest, ClutchState, EngineMode, EngineState, HcuCommands, IsgMode, VehicleStatus


class HcuStrategy:
    def __init__(self, cal: config.Calibration, variant: Variant, regen: str, eline: Curve, cycle_s: float = 0.01):
        self.variant = variant
        self.regen_mode = variant.effective_regen(regen)
        self.pedal = PedalInterpreter(cal.hcu.pedal)
        self.regen = RegenStrategy(self.regen_mode, cal.hcu, cal.vehicle.brake_force_max_N)
        self.soc_cal = cal.hcu.soc
        self.stop_cal = cal.hcu.stop_start
        self.eline = eline
        self.idle_speed = cal.ems.idle_speed_rad_s
        self.speed_ratios = [r * cal.tcu.final_drive_ratio / cal.vehicle.wheel_radius_m for r in cal.tcu.gear_ratios]
        self.dt = cycle_s
        self.engine_wanted = True
        self.run_time = 0.0

    def _speed_ratio(self, gear: int) -> float:
        return self.speed_ratios[gear - 1] if 0 < gear <= len(self.speed_ratios) else 0.0

    def _engine_wanted(self, s: VehicleStatus, released: bool) -> bool:
        """Stop-start: stop at standstill in neutral, restart on any sign that the car will move."""
        if not self.variant.stop_start:
            return True
        c = self.stop_cal
        running = s.engine_state in (EngineState.RUNNING, EngineState.FUEL_CUT)
        self.run_time = self.run_time + self.dt if running else 0.0
        may_stop = (s.vehicle_speed < c.stop_speed_m_s and s.gear_select == 0 and not s.clutch_open_request
                    and released and s.soc >= c.soc_min and s.contactor_closed)
        if self.engine_wanted:
            if may_stop and self.run_time >= c.min_run_s:
                self.engine_wanted = False
        elif not may_stop:
            self.engine_wanted = True
        return self.engine_wanted

    def step(self, s: VehicleStatus) -> HcuCommands:
        cmd = HcuCommands()
        omega = s.engine_speed
        alpha_released = self.pedal.released(s.accel_pedal)
        cmd.gear_request = s.gear_select
        cmd.clutch_request = ClutchRequest.OPEN if s.clutch_open_request else ClutchRequest.ENGAGE
        cmd.contactor_request = True

        isg_cap = 0.0
        if self.variant.torque_split:
            isg_cap = min(isg_capability(s.soc, self.soc_cal, s.isg_motor_limit), s.isg_motor_limit)
        demand = self.pedal.demand(s.accel_pedal, omega, isg_cap, s.engine_torque_max)
        cmd.driver_demand_torque = demand

        if not self._engine_wanted(s, alpha_released):
            cmd.engine_mode = EngineMode.STOP
            return cmd
        if s.engine_state in (EngineState.STOPPED, EngineState.CRANKING):
            cmd.engine_start_request = True
            cmd.engine_mode = EngineMode.TORQUE
            if self.variant.has_isg:
                cmd.isg_mode = IsgMode.CRANK
            return cmd
        cmd.engine_start_request = True

        coupled = s.gear_actual > 0 and s.clutch_state == ClutchState.LOCKED and not s.clutch_open_request
        if not coupled:
            sync = self._speed_ratio(s.gear_select) * s.vehicle_speed
            if s.gear_select > 0 and sync > self.idle_speed + 5.0:
                cmd.engine_mode = EngineMode.SPEED          # gear change: match the new gear's speed
                cmd.engine_speed_request = sync
            else:
                cmd.engine_mode = EngineMode.TORQUE         # idle, or launch on the clutch (eq. 13)
                cmd.engine_torque_request = 0.0 if s.clutch_open_request else max(demand, 0.0)
            return cmd

        if alpha_released:
            cmd.engine_mode = EngineMode.FUEL_CUT
            speed_ratio = omega / s.vehicle_speed if s.vehicle_speed > 0.5 else 0.0
            t_reg = self.regen.torque(omega, speed_ratio, True, s.brake_switch, s.brake_pedal,
                                      s.isg_generator_limit, s.soc)
            if t_reg < 0.0:
                cmd.isg_mode = IsgMode.REGEN
                cmd.isg_torque_request = t_reg
            return cmd

        cmd.engine_mode = EngineMode.TORQUE
        if self.variant.torque_split:
            upsilon = soc_factor(s.soc, self.soc_cal, s.engine_torque_max, self.eline(omega))
            t_ice, t_isg = split(demand, self.eline(omega) * upsilon, s.engine_torque_max, isg_cap,
                                 s.isg_generator_limit)
            cmd.engine_torque_request = t_ice
            cmd.isg_torque_request = t_isg
            cmd.isg_mode = IsgMode.TORQUE
        else:
            cmd.engine_torque_request = min(demand, s.engine_torque_max)
        return cmd
