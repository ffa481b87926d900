"""The compiled loop's data: one record of parameters and one of state per run (numpy structured
dtypes, which numba reads and writes by field name).

`parameters_of` fills a parameter record from a calibration and the run options. It builds the
readable Python models first (`EngineModel`, `VehicleModel`, ...) and copies what they derived
(m_v, the E-line, the speed ratios), so that the compiled loop computes with the very numbers the
Python loop uses. `initial_state` is the state both loops start from (`sim.build_car`).
"""

from __future__ import annotations

import math

import numpy as np

from isg_hil import config
from isg_hil.driver.rule_based import H3
from isg_hil.hcu import VARIANTS
from isg_hil.hcu.pedal import PedalInterpreter
from isg_hil.hcu.regen import RegenStrategy
from isg_hil.maps import Curve
from isg_hil.plant import Battery, EngineModel, IsgModel, VehicleModel
from isg_hil.signals import ClutchState, EngineState

MAX_POINTS = 64          # breakpoints of a curve
MAX_PEDAL = 16           # alpha and speed breakpoints of the pedal map
MAX_GEARS = 8
MAX_HISTORY = 1024       # controller cycles of the look-ahead driver's past speeds (t_ad / cycle + 1)
MAX_DELAY = 1024         # controller cycles of the driver's perception dead time + 1

DRIVERS = {"pi": 0, "lookahead": 1}
LAWS = {"speed": 0, "2dof": 1, "error": 2, "pid": 3}
REGEN = {"off": 0, "reg1": 1, "reg2": 2, "reg3": 3}


def _curve(name: str) -> list:
    return [(f"{name}_n", "i8"), (f"{name}_x", "f8", (MAX_POINTS,)), (f"{name}_y", "f8", (MAX_POINTS,))]


def _scalars(kind: str, names: str) -> list:
    return [(n, kind) for n in names.split()]


PARAMS = np.dtype(
    _scalars("f8", "cycle_s dt")
    + _scalars("i8", "steps log_every driver law regen has_isg stop_start torque_split knows_pedal_map blended")
    # driver (common, look-ahead, conventional PI)
    + _scalars("f8", "alpha_zero_plus beta_zero_plus beta_standstill lag_gain")
    + _scalars("i8", "delay_len n_ad")
    + _scalars("f8", "la_p la_i t_ad c_pass c_reg c_1reg margin pi_kp pi_ki")
    # vehicle (eq. 2-4, 15)
    + _scalars("f8", "mass_v air_k roll_force brake_force_max J_e")
    + _scalars("i8", "gears")
    + [("speed_ratio", "f8", (MAX_GEARS + 1,)), ("m_star", "f8", (MAX_GEARS + 1,))]
    # engine and EMS
    + _scalars("f8", "c0 c1 c2 knee enrichment_loss lhv idle_speed fuel_cut_min idle_kp idle_ki speed_kp firing_speed")
    + _curve("full_load") + _curve("efficiency") + _curve("eline")
    # ISG, battery, BMS
    + _scalars("f8", "isg_torque_base isg_power_max isg_crank_torque capacity_J eta_charge eta_discharge")
    + _scalars("f8", "soc_hard_min soc_hard_max charge_max discharge_max power_taper")
    # TCU and the clutch (eq. 5, 6, 13)
    + _scalars("f8", "clutch_max launch_kp launch_ki lock_slip open_step static_friction stick_band")
    # HCU: pedal map (figure 5a), SoC control (eq. 11, 12), regeneration (figure 6), stop-start
    + _scalars("f8", "released_below brake_switch_above")
    + _scalars("i8", "pedal_na pedal_ns")
    + [("pedal_alpha", "f8", (MAX_PEDAL,)), ("pedal_speed", "f8", (MAX_PEDAL,)),
       ("pedal_phi", "f8", (MAX_PEDAL, MAX_PEDAL))]
    + _scalars("f8", "soc_low soc_high k_low k_high hard_low hard_high dod_top dod_taper pedal_gain")
    + _curve("phase1") + _curve("phase2")
    + _scalars("f8", "stop_speed stop_soc_min min_run_s soc_initial"),
    align=True)

STATE = np.dtype(
    # plant (eq. 1-8) and its integrals
    _scalars("f8", "omega v soc clutch_torque slip fuel_kg distance_m")
    + _scalars("i8", "stuck")
    + _scalars("f8", "e_air e_roll e_engine_loss e_mech_brake e_regen e_clutch_slip e_isg_motoring e_isg_generating")
    # driver: pedals (after the lag), state, integrator, past speeds, perception buffer
    + _scalars("f8", "alpha beta lag_alpha lag_beta integral")
    + _scalars("i8", "driver_state base correction history_head history_count delay_head delay_count")
    + [("history", "f8", (MAX_HISTORY,)), ("delayed", "f8", (MAX_DELAY,))]
    # HCU
    + _scalars("i8", "engine_wanted")
    + _scalars("f8", "run_time")
    # EMS, MCU, BMS, TCU
    + _scalars("i8", "engine_state stalls contactor_closed gear clutch_state")
    + _scalars("f8", "idle_integral combustion_torque brake_torque fuel_rate fuel_per_joule isg_torque")
    + _scalars("f8", "clutch_demand slip_integral")
    # this cycle's actuators (for the log) and the run's figures (for a sweep's row)
    + _scalars("i8", "act_gear")
    + _scalars("f8", "act_brake_force act_isg_torque")
    + _scalars("f8", "error_squares outside_cycles")
    + _scalars("i8", "pedal_class switches cycles_done"),
    align=True)

COMMANDS = np.dtype(                     # `signals.HcuCommands`
    _scalars("f8", "engine_torque_request engine_speed_request isg_torque_request driver_demand_torque")
    + _scalars("i8", "engine_mode engine_start_request isg_mode gear_request clutch_request contactor_request"),
    align=True)

ENERGY_FIELDS = {"air": "e_air", "roll": "e_roll", "engine_loss": "e_engine_loss", "mech_brake": "e_mech_brake",
                 "regen": "e_regen", "clutch_slip": "e_clutch_slip", "isg_motoring": "e_isg_motoring",
                 "isg_generating": "e_isg_generating"}

_engines: dict[str, EngineModel] = {}


def engine_model(engine: config.Engine, ems: config.Ems) -> EngineModel:
    """The engine model, built once per calibration (deriving the E-line costs milliseconds, which a
    sweep of a thousand vehicle-mass variants would otherwise pay a thousand times)."""
    key = repr((engine, ems))
    if key not in _engines:
        _engines[key] = EngineModel(engine, ems)
    return _engines[key]


def unsupported(cal: config.Calibration, opts) -> str | None:
    """Why this run cannot take the compiled loop (it then takes the Python loop), or None."""
    la, common = cal.driver.lookahead, cal.driver.common
    if len(cal.tcu.gear_ratios) > MAX_GEARS:
        return f"more than {MAX_GEARS} gears"
    if int(round(la.lookahead_time_s / opts.cycle_s)) + 1 > MAX_HISTORY:
        return "the look-ahead time is too long for the compiled driver's history"
    if int(round(common.reaction_delay_s / opts.cycle_s)) + 1 > MAX_DELAY:
        return "the reaction delay is too long for the compiled driver's buffer"
    p = cal.hcu.pedal
    if len(p.map_alpha) > MAX_PEDAL or len(p.map_speed_rpm) > MAX_PEDAL:
        return f"a pedal map larger than {MAX_PEDAL} x {MAX_PEDAL}"
    if max(len(cal.hcu.regen.speed_rpm), len(cal.ems.engine_1300.full_load_speed_rpm),
           len(cal.ems.engine_1600.full_load_speed_rpm), len(cal.ems.engine_1300.efficiency_speed_rpm),
           len(cal.ems.engine_1600.efficiency_speed_rpm)) > MAX_POINTS:
        return f"a curve of more than {MAX_POINTS} points"
    return None


def _set_curve(p, name: str, curve: Curve) -> None:
    n = len(curve.xs)
    p[f"{name}_n"] = n
    p[f"{name}_x"][:n] = curve.xs
    p[f"{name}_y"][:n] = curve.ys


def parameters_of(cal: config.Calibration, opts) -> np.ndarray:
    """The parameter record (a 0-d structured array) of one run."""
    variant = VARIANTS[opts.variant]
    regen_mode = variant.effective_regen(opts.regen)
    engine = engine_model(getattr(cal.ems, variant.engine), cal.ems)
    isg = IsgModel(cal.mcu)
    vehicle = VehicleModel(cal.vehicle, cal.tcu, engine.inertia, isg.inertia if variant.has_isg else 0.0)
    battery = Battery(cal.bms, cal.mcu)
    regen = RegenStrategy(regen_mode, cal.hcu, cal.vehicle.brake_force_max_N)
    pedal = PedalInterpreter(cal.hcu.pedal)
    la, common, ems, bms, clutch = cal.driver.lookahead, cal.driver.common, cal.ems, cal.bms, cal.tcu.clutch
    soc, stop = cal.hcu.soc, cal.hcu.stop_start

    p = np.zeros((), dtype=PARAMS)
    p["cycle_s"], p["dt"] = opts.cycle_s, opts.dt
    p["steps"] = int(round(opts.cycle_s / opts.dt))
    p["log_every"] = max(1, int(round(opts.log_every_s / opts.cycle_s)))
    p["driver"], p["law"], p["regen"] = DRIVERS[opts.driver], LAWS[la.law], REGEN[regen_mode]
    p["has_isg"], p["stop_start"], p["torque_split"] = variant.has_isg, variant.stop_start, variant.torque_split
    p["knows_pedal_map"] = common.knows_pedal_map
    p["blended"] = regen_mode in ("reg1", "reg2")

    p["alpha_zero_plus"], p["beta_zero_plus"] = common.alpha_zero_plus, common.beta_zero_plus
    p["beta_standstill"] = common.beta_standstill
    p["lag_gain"] = 1.0 - math.exp(-opts.cycle_s / common.pedal_lag_s) if common.pedal_lag_s > 0.0 else 1.0
    p["delay_len"] = int(round(common.reaction_delay_s / opts.cycle_s)) + 1
    p["n_ad"] = max(1, int(round(la.lookahead_time_s / opts.cycle_s)))
    p["la_p"], p["la_i"], p["t_ad"] = la.p_gain, la.i_gain, la.lookahead_time_s
    p["c_pass"], p["c_reg"], p["c_1reg"], p["margin"] = la.c_pass, la.c_reg, la.c_1reg, la.undershoot_margin_m_s
    p["pi_kp"], p["pi_ki"] = cal.driver.conventional_pi.kp_per_m_s, cal.driver.conventional_pi.ki_per_m

    p["mass_v"], p["air_k"], p["roll_force"] = vehicle.mass_v, vehicle.air_k, vehicle.roll_force
    p["brake_force_max"], p["J_e"] = vehicle.brake_force_max, vehicle.engine_inertia
    p["gears"] = len(vehicle.gear_ratios)
    for g in range(len(vehicle.gear_ratios) + 1):
        p["speed_ratio"][g] = vehicle.speed_ratio(g)
        p["m_star"][g] = vehicle.total_equivalent_mass(g)

    p["c0"], p["c1"], p["c2"] = engine.c0, engine.c1, engine.c2
    p["knee"], p["enrichment_loss"], p["lhv"] = engine.knee, engine.enrichment_loss, engine.lhv
    p["idle_speed"], p["fuel_cut_min"] = ems.idle_speed_rad_s, ems.fuel_cut_min_speed_rad_s
    p["idle_kp"], p["idle_ki"] = ems.idle_kp_Nm_per_rad_s, ems.idle_ki_Nm_per_rad
    p["speed_kp"] = ems.speed_kp_Nm_per_rad_s
    p["firing_speed"] = ems.firing_speed_rad_s
    _set_curve(p, "full_load", engine.full_load)
    _set_curve(p, "efficiency", engine.efficiency)
    _set_curve(p, "eline", engine.eline)

    p["isg_torque_base"], p["isg_power_max"], p["isg_crank_torque"] = isg.torque_base, isg.power_max, isg.crank_torque
    p["capacity_J"], p["eta_charge"], p["eta_discharge"] = battery.capacity_J, battery.eta_charge, battery.eta_discharge
    p["soc_hard_min"], p["soc_hard_max"] = bms.soc_hard_min, bms.soc_hard_max
    p["charge_max"], p["discharge_max"] = bms.charge_power_max_W, bms.discharge_power_max_W
    p["power_taper"] = bms.power_taper_soc

    p["clutch_max"] = clutch.torque_max_Nm
    p["launch_kp"], p["launch_ki"] = clutch.launch_kp_Nm_per_rad_s, clutch.launch_ki_Nm_per_rad
    p["lock_slip"], p["open_step"] = clutch.lock_slip_rad_s, clutch.open_rate_Nm_s * opts.cycle_s
    p["static_friction"], p["stick_band"] = clutch.static_friction_factor, clutch.stick_band_rad_s

    p["released_below"], p["brake_switch_above"] = pedal.released_below, pedal.brake_switch_above
    na, ns = len(pedal.phi.xs), len(pedal.phi.ys)
    p["pedal_na"], p["pedal_ns"] = na, ns
    p["pedal_alpha"][:na], p["pedal_speed"][:ns] = pedal.phi.xs, pedal.phi.ys
    for i, row in enumerate(pedal.phi.rows):
        p["pedal_phi"][i, :na] = row.ys
    p["soc_low"], p["soc_high"], p["k_low"], p["k_high"] = soc.low, soc.high, soc.k_low, soc.k_high
    p["hard_low"], p["hard_high"] = soc.hard_low, soc.hard_high
    p["dod_top"], p["dod_taper"], p["pedal_gain"] = regen.dod_top, regen.dod_taper, regen.pedal_gain
    _set_curve(p, "phase1", regen.phase1)
    _set_curve(p, "phase2", regen.phase2)
    p["stop_speed"], p["stop_soc_min"], p["min_run_s"] = stop.stop_speed_m_s, stop.soc_min, stop.min_run_s
    p["soc_initial"] = bms.soc_initial if opts.soc_initial is None else opts.soc_initial
    return p


def initial_state(p: np.ndarray) -> np.ndarray:
    """The state record at t = 0: engine idling, car at rest, clutch locked in neutral, brake held
    (the initial values of `sim.build_car` and the Python models)."""
    s = np.zeros((), dtype=STATE)
    s["omega"], s["soc"] = p["idle_speed"], p["soc_initial"]
    s["driver_state"], s["base"] = H3, H3
    s["engine_wanted"], s["engine_state"], s["contactor_closed"] = 1, EngineState.RUNNING, 1
    s["clutch_demand"], s["clutch_state"] = p["clutch_max"], ClutchState.LOCKED
    s["pedal_class"] = -1
    return s
