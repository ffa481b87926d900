"""The ECMS torque split: the equivalent consumption minimisation strategy, adaptive in the SoC.

Each HCU cycle, with the gas pedal pressed and the clutch locked, the ISG torque u is chosen on an
even grid between the generating limit and the motoring capability (eq. 12's T^_isg_max), plus 0, to
minimise the equivalent fuel flow

    m_eq(u) = m_f(omega, T_dem - u) + s(SoC) P_batt(u omega) / H_lhv,   s(SoC) = s0 + k (SoC_target - SoC)

with m_f the engine's fuel flow (`engine.fuel_rate`, the map the HCU is calibrated with), P_batt the
battery power of eq. 7 and s >= 0 the equivalence factor with its SoC feedback (A-ECMS). The engine
torque stays within [0, T_ice^max]: while the driver asks for torque the engine does not drag.
Regenerative braking (REG1/2/3) and stop-start are the rule-based HCU's: ECMS replaces eq. 9-10 only.
"""

from __future__ import annotations

from isg_hil.jit import compiled
from isg_hil.plant.battery import battery_power
from isg_hil.plant.engine import fuel_rate, linspace_point


@compiled
def equivalence(p, soc):
    """s(SoC) = s0 + k (SoC_target - SoC), at least 0."""
    return max(0.0, p.hcu_ecms_equivalence_factor + p.hcu_ecms_soc_gain * (p.hcu_ecms_soc_target - soc))


@compiled
def ecms_split(p, demand, omega, soc, engine_max, isg_capability, generator_limit):
    """(T_ice, T_isg) of the least equivalent fuel flow for the driver demand `demand` (N m)."""
    s_eq = equivalence(p, soc) / p.ems_fuel_lhv_J_per_kg
    n = int(p.hcu_ecms_torque_points)
    best, best_ice, best_isg = 1e30, min(max(demand, 0.0), engine_max), 0.0
    for i in range(n + 1):
        u = 0.0 if i == n else linspace_point(-generator_limit, isg_capability, n, i)
        t_ice = demand - u
        if t_ice < 0.0 or t_ice > engine_max:
            continue
        cost = fuel_rate(p, omega, t_ice) + s_eq * battery_power(p, u * omega)
        if cost < best:
            best, best_ice, best_isg = cost, t_ice, u
    if best >= 1e30:                  # no torque on the grid meets the demand: eq. 10's saturation
        best_isg = max(min(demand - best_ice, isg_capability), -generator_limit)
    return best_ice, best_isg
