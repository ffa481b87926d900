"""The start of a controller cycle in the plant process, in one compiled call.

At each cycle start the plant supervises the HCU's commands and applies them into the commands
record (`bus.supervision.tick_and_apply`), runs the plant side of the closed loop
(`loop.plant_side_cycle`: the driver, the status the frames carry, the ECUs applying the commands)
and packs every status frame due in the cycle from the status record (`bus.fields.pack_fields`).
One call instead of three: the loop's events come after sleeps, and a woken process pays a cold
start for every distinct call it makes (`shell.hcu_cycle` says more).
"""

from __future__ import annotations

from isg_hil import loop
from isg_hil.bus.fields import pack_fields
from isg_hil.bus.supervision import tick_and_apply
from isg_hil.jit import compiled

KEEP = -1                       # `bms_fault_open`: leave the state's flag as it is


@compiled
def plant_cycle_start(counts, times, dt, valid, hold_last, first, end, values, safe, applied, command_rows,
                      command_table, command_floats, command_ints, command_bools,
                      params, states, statuses, commands, k, speed, gears, clutch_open, gear_change, script,
                      band_low, band_high, log, rows, bms_fault_open,
                      status_table, status_floats, status_ints, status_bools, status_values, signals, messages,
                      crc_tables, chosen, counters, out):
    """Controller cycle k begins: the commands supervised and applied (`tick_and_apply` by `dt`),
    the state's `commands_valid` set to whether all are valid (a learning driver learns only from
    the HCU's own commands) and its `bms_fault_open` to the injector's contactor fault (KEEP: no
    injector), the plant side run, and status messages `chosen` packed into `out`.
    Returns (all commands valid, all ever valid, -1 or the status signal row that is not finite)."""
    all_valid, ever = tick_and_apply(counts, times, dt, valid, hold_last, first, end, values, safe, applied,
                                     command_rows, command_table, command_floats, command_ints, command_bools)
    if bms_fault_open != KEEP:
        states[0]["bms_fault_open"] = bms_fault_open != 0
    states[0]["commands_valid"] = all_valid
    loop.plant_side_cycle(params, states, statuses, commands, k, speed, gears, clutch_open, gear_change, script,
                          band_low, band_high, log, rows)
    bad = pack_fields(status_table, status_floats, status_ints, status_bools, status_values, signals, messages,
                      crc_tables, chosen, counters, out)
    return all_valid, ever, bad
