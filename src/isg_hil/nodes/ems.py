"""EMS: engine states, torque and speed control, the idle speed governor, fuel cut.

The idle governor is always active as a floor under the requested torque: it only lifts the
combustion torque when the crank speed falls towards idle (section 3: at low engine speed the
idle speed control takes over and the regeneration is inhibited). Fuel cut is honoured only above
the re-entry speed. Safe state when HCU commands are lost: no torque request, idle control.
"""

from __future__ import annotations

from isg_hil.jit import compiled
from isg_hil.plant.engine import friction, fuel_per_joule
from isg_hil.signals import EngineMode, EngineState


@compiled
def running(s):
    return s.engine_state == EngineState.RUNNING or s.engine_state == EngineState.FUEL_CUT


@compiled
def ems_step(p, s, c, omega, engine_max):
    """One EMS cycle at T_ice^max(omega) = `engine_max`: the engine state machine and the
    combustion torque (`s.combustion_torque`, `s.fuel_per_joule`, `s.fuel_rate`)."""
    loss = friction(p, omega)
    firing = p.ems_firing_speed_rad_s
    if c.engine_mode == EngineMode.STOP:
        s.engine_state = EngineState.STOPPED
    elif s.engine_state == EngineState.STOPPED or s.engine_state == EngineState.CRANKING:
        if c.engine_start_request:
            s.engine_state = EngineState.RUNNING if omega >= firing else EngineState.CRANKING
            s.idle_integral = loss
        else:
            s.engine_state = EngineState.STOPPED
    elif omega < 0.5 * firing:
        s.engine_state = EngineState.STOPPED          # stalled
        s.stalls += 1

    if s.engine_state == EngineState.STOPPED or s.engine_state == EngineState.CRANKING:
        s.combustion_torque = 0.0
    else:
        t_max = engine_max + loss
        error = p.ems_idle_speed_rad_s - omega
        s.idle_integral = min(max(s.idle_integral + p.ems_idle_ki_Nm_per_rad * error * p.cycle_s, 0.0), t_max)
        # the governor acts only near idle; far above idle it is no floor
        idle_floor = (loss + p.ems_idle_kp_Nm_per_rad_s * error + s.idle_integral
                      if error > -p.ems_idle_governor_band_rad_s else 0.0)
        if c.engine_mode == EngineMode.FUEL_CUT and omega > p.ems_fuel_cut_min_speed_rad_s:
            requested = 0.0
        elif c.engine_mode == EngineMode.SPEED:
            requested = loss + p.ems_speed_kp_Nm_per_rad_s * (c.engine_speed_request - omega)
        elif c.engine_mode == EngineMode.FUEL_CUT:
            requested = 0.0                        # below re-entry: the idle governor decides
        else:
            requested = loss + c.engine_torque_request
        s.combustion_torque = min(max(requested, idle_floor, 0.0), t_max)
        s.engine_state = EngineState.FUEL_CUT if s.combustion_torque == 0.0 else EngineState.RUNNING
    s.brake_torque = s.combustion_torque - loss
    if s.combustion_torque > 0.0:
        s.fuel_per_joule = fuel_per_joule(p, omega, s.brake_torque, engine_max)
    else:
        s.fuel_per_joule = 0.0
    s.fuel_rate = s.combustion_torque * omega * s.fuel_per_joule
