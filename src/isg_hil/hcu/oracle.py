"""The oracle HCU: the torque split of a given ISG torque over time (the DP's optimum, replayed).

With the clutch locked the ISG gives the table's torque for the current time (held over each step
of the table), within its limits: with the gas pedal pressed the engine gives the rest of the
driver demand within [0, T_ice^max]; with it released (fuel cut) the table's generating torque is
the regeneration, blended with the friction brake as REG1 blends (the replay runs with REG1, so
that the brake pedal still commands the total braking). Stop-start stays the rule-based HCU's.
Only offline runs have a table (`sim.run(oracle=...)`).
"""

from __future__ import annotations

from isg_hil.jit import compiled


@compiled
def oracle_torque(p, h):
    """The table's ISG torque at HCU cycle `h.cycles` (held over each step of the table)."""
    return p.oracle_isg[min(int(h.cycles * p.cycle_s / p.oracle_step_s), p.oracle_n - 1)]


@compiled
def oracle_regen(p, h, generator_limit):
    """With the gas released: the table's generating torque (<= 0), within the generating limit."""
    return max(min(oracle_torque(p, h), 0.0), -generator_limit)


@compiled
def oracle_split(p, h, demand, engine_max, isg_capability, generator_limit):
    """(T_ice, T_isg): the table's ISG torque at HCU cycle `h.cycles`, the engine the rest."""
    t_isg = min(max(oracle_torque(p, h), -generator_limit), isg_capability)
    t_ice = min(max(demand - t_isg, 0.0), engine_max)
    return t_ice, max(min(demand - t_ice, isg_capability), -generator_limit)
