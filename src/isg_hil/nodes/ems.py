"""EMS: engine states, torque and speed control, the idle speed governor, fuel cut.

The idle governor is always active as a floor under the requested torque: it only lifts the
combustion torque when the crank speed falls towards idle (section 3: at low engine speed the
idle speed control takes over and the regeneration is inhibited). Fuel cut is honoured only above
the re-entry speed. Safe state when HCU commands are lost: no torque request, idle control.
"""

from __future__ import annotations

from isg_hil import config
from isg_hil.plant.engine import EngineModel
from isg_hil.signals import EngineMode, EngineState, HcuCommands


class EmsNode:
    def __init__(self, engine: EngineModel, ems: config.Ems, cycle_s: float):
        self.engine = engine
        self.idle_speed = ems.idle_speed_rad_s
        self.fuel_cut_min = ems.fuel_cut_min_speed_rad_s
        self.kp, self.ki = ems.idle_kp_Nm_per_rad_s, ems.idle_ki_Nm_per_rad
        self.speed_kp = ems.speed_kp_Nm_per_rad_s
        self.firing_speed = ems.firing_speed_rad_s
        self.dt = cycle_s
        self.state = EngineState.RUNNING
        self.idle_integral = 0.0
        self.combustion_torque = 0.0
        self.brake_torque = 0.0
        self.fuel_rate_kg_s = 0.0
        self.fuel_per_joule = 0.0
        self.stalls = 0

    def step(self, cmd: HcuCommands, omega: float) -> tuple[float, float]:
        """One EMS cycle: returns (combustion torque N m, fuel kg per J of combustion work)."""
        eng = self.engine
        friction = eng.friction(omega)
        if cmd.engine_mode == EngineMode.STOP:
            self.state = EngineState.STOPPED
        elif self.state in (EngineState.STOPPED, EngineState.CRANKING):
            if cmd.engine_start_request:
                self.state = EngineState.RUNNING if omega >= self.firing_speed else EngineState.CRANKING
                self.idle_integral = friction
            else:
                self.state = EngineState.STOPPED
        elif omega < 0.5 * self.firing_speed:
            self.state = EngineState.STOPPED          # stalled
            self.stalls += 1

        if self.state in (EngineState.STOPPED, EngineState.CRANKING):
            self.combustion_torque = 0.0
        else:
            t_max = eng.max_torque(omega) + friction
            error = self.idle_speed - omega
            self.idle_integral = min(max(self.idle_integral + self.ki * error * self.dt, 0.0), t_max)
            # the governor acts only near idle (within 20 rad/s above it); far above idle it is no floor
            idle_floor = friction + self.kp * error + self.idle_integral if error > -20.0 else 0.0
            if cmd.engine_mode == EngineMode.FUEL_CUT and omega > self.fuel_cut_min:
                requested = 0.0
            elif cmd.engine_mode == EngineMode.SPEED:
                requested = friction + self.speed_kp * (cmd.engine_speed_request - omega)
            elif cmd.engine_mode == EngineMode.FUEL_CUT:
                requested = 0.0                        # below re-entry: the idle governor decides
            else:
                requested = friction + cmd.engine_torque_request
            self.combustion_torque = min(max(requested, idle_floor, 0.0), t_max)
            self.state = EngineState.FUEL_CUT if self.combustion_torque == 0.0 else EngineState.RUNNING
        self.brake_torque = self.combustion_torque - friction
        if self.combustion_torque > 0.0:
            self.fuel_per_joule = eng.fuel_per_joule(omega, self.brake_torque)
        else:
            self.fuel_per_joule = 0.0
        self.fuel_rate_kg_s = self.combustion_torque * omega * self.fuel_per_joule
        return self.combustion_torque, self.fuel_per_joule

    @property
    def running(self) -> bool:
        return self.state in (EngineState.RUNNING, EngineState.FUEL_CUT)
