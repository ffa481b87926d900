"""Deterministic dynamic programming of the torque split over a known cycle: the fuel lower bound.

The quasi-static model is the forward plant's own functions, evaluated with the car exactly on
the cycle (no second copy of any equation):

    crank torque demand   T_dem = (m* a + F_load(v)) / r_v               (eq. 1, 2 with omega = r_v v, eq. 15, 3)
    engine                T_ice = T_dem - T_isg,  T_ice^min <= T_ice <= T_ice^max(omega)
                          fuel  = m_f(omega, T_ice) dt                    (`engine.fuel_rate`, the EMS's Willans line)
    battery               SoC' = SoC - P_batt(T_isg omega) dt / C_batt     (eq. 7, 8)
    limits                ISG envelope and BMS power limits at this SoC    (`nodes.mcu.mcu_limits`, `nodes.bms.power_limits`)

per step of `dt` (1 s by default: the cycles' own resolution), with the step's mean speed and
acceleration. Modes per step (`step_demands`): 0 = engine off (standstill in neutral, where the
stop-start rule stops it), 1 = declutched (idling, or synchronising a gear change: the wheels get
nothing, the ISG may load the idling engine), 2 = coupled (in gear, clutch closed or slipping at a
launch; the engine turns at max(r_v v, omega_idle)). Coupled, T_ice^min is the fuel cut's
-T_f(omega) at and above the fuel-cut speed and 0 below it (the idle governor); a demand below
what the engine and the ISG absorb goes to the friction brake. The control is the ISG torque on an
even grid between the generating and the motoring limit (plus zero); the state the SoC on an even
grid over the BMS's hard limits. Cost-to-go is interpolated linearly in SoC; the forward pass
re-optimises at the exact SoC with the cost-to-go (`forward`).
"""

from __future__ import annotations

from isg_hil.jit import compiled
from isg_hil.nodes.bms import power_limits
from isg_hil.nodes.mcu import mcu_limits
from isg_hil.plant.battery import battery_power
from isg_hil.plant.engine import friction, fuel_rate, linspace_point, max_torque
from isg_hil.plant.vehicle import road_load

OFF, DECLUTCHED, COUPLED = 0, 1, 2
INFEASIBLE = 1e30


@compiled
def step_demands(p, speed, gear, clutch_open, gear_change, per_step, omega, demand, mode):
    """The crank speed, crank torque demand and mode of each step of `per_step` cycle samples."""
    n = omega.shape[0]
    dt = per_step * p.cycle_s
    for j in range(n):
        k0, k1 = j * per_step, (j + 1) * per_step
        mid = k0 + per_step // 2
        v0, v1 = speed[k0], speed[k1]
        v, a = 0.5 * (v0 + v1), (v1 - v0) / dt
        g = gear[mid]
        if v0 <= 0.0 and v1 <= 0.0 and g == 0 and not clutch_open[mid] and p.stop_start:
            mode[j], omega[j], demand[j] = OFF, 0.0, 0.0
        elif g == 0 or clutch_open[mid] or gear_change[mid] or v <= 0.0:
            mode[j], omega[j], demand[j] = DECLUTCHED, p.ems_idle_speed_rad_s, 0.0
        else:
            r_v = p.speed_ratio[g]
            mode[j] = COUPLED
            omega[j] = max(r_v * v, p.ems_idle_speed_rad_s)
            demand[j] = (p.m_star[g] * a + road_load(p, v)) / r_v


@compiled
def stage(p, omega, demand, mode, u):
    """(fuel kg/s, battery power W) of ISG torque `u` in one step; fuel INFEASIBLE if it cannot be."""
    if mode == OFF:
        return (0.0 if u == 0.0 else INFEASIBLE), 0.0
    t_min = -friction(p, omega) if mode == COUPLED and omega >= p.ems_fuel_cut_min_speed_rad_s else 0.0
    t_ice = demand - u
    if t_ice > max_torque(p, omega):
        return INFEASIBLE, 0.0
    if t_ice < t_min:
        if u > 0.0 or mode != COUPLED:
            return INFEASIBLE, 0.0          # motoring against the brake, or more load than the idling engine gives
        t_ice = t_min                        # the friction brake takes the rest
    return fuel_rate(p, omega, t_ice), battery_power(p, u * omega)


@compiled
def set_limits(p, s, soc, omega):
    """The ISG's (motoring, generating) torque limits at this SoC and speed, into `s` (as the MCU has them)."""
    s.soc = soc
    s.contactor_closed = True
    power_limits(p, s)
    mcu_limits(p, s, omega)


@compiled
def interpolate(values, lo, step, x):
    """Linear interpolation on the even grid lo + i step; INFEASIBLE outside it."""
    f = (x - lo) / step
    n = values.shape[0]
    if f < -1e-9 or f > n - 1 + 1e-9:
        return INFEASIBLE
    i = min(max(int(f), 0), n - 2)
    w = min(max(f - i, 0.0), 1.0)
    return values[i] * (1.0 - w) + values[i + 1] * w


@compiled
def best_control(p, s, cost_next, soc_lo, soc_step, soc, omega, demand, mode, dt, n_u):
    """(cost, u, fuel kg, next SoC) of the best ISG torque from `soc` in one step."""
    best, best_u, best_fuel, best_next = INFEASIBLE, 0.0, 0.0, soc
    if mode != OFF:
        set_limits(p, s, soc, omega)
    for i in range(n_u + 1):
        if mode == OFF:
            u = 0.0
        else:                                # n_u even steps from the generating to the motoring limit, then zero
            u = 0.0 if i == n_u else linspace_point(-s.generator_limit, s.motor_limit, n_u, i)
        fuel, p_batt = stage(p, omega, demand, mode, u)
        if fuel >= INFEASIBLE:
            continue
        nxt = soc - p_batt * dt / p.capacity_J
        cost = fuel * dt + interpolate(cost_next, soc_lo, soc_step, nxt)
        if cost < best:
            best, best_u, best_fuel, best_next = cost, u, fuel * dt, nxt
        if mode == OFF:
            break
    return best, best_u, best_fuel, best_next


@compiled
def backward(params, states, omega, demand, mode, dt, soc_lo, soc_step, n_u, cost):
    """Bellman's recursion: cost[j, i] = the least fuel (kg) from step j at SoC lo + i step to the
    end; the caller sets cost[n] (the terminal constraint)."""
    p, s = params[0], states[0]
    n, n_soc = omega.shape[0], cost.shape[1]
    for j in range(n - 1, -1, -1):
        for i in range(n_soc):
            cost[j, i] = best_control(p, s, cost[j + 1], soc_lo, soc_step, soc_lo + i * soc_step, omega[j], demand[j],
                                      mode[j], dt, n_u)[0]


@compiled
def forward(params, states, omega, demand, mode, dt, soc_lo, soc_step, n_u, cost, soc0, soc_out, u_out, fuel_out):
    """The optimal trajectory from soc0: SoC at each step's start (and the end), ISG torque, fuel (kg)."""
    p, s = params[0], states[0]
    soc = soc0
    for j in range(omega.shape[0]):
        soc_out[j] = soc
        _, u, fuel, soc = best_control(p, s, cost[j + 1], soc_lo, soc_step, soc, omega[j], demand[j], mode[j], dt, n_u)
        u_out[j], fuel_out[j] = u, fuel
    soc_out[omega.shape[0]] = soc
