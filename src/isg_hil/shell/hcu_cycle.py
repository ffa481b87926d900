"""The HCU process's cycle from received frames to command payloads in one compiled call.

An HCU cycle is short (about ten frames in, one `hcu_step`, four frames out), but it starts from a
10 ms sleep, and a process woken from a sleep pays for every piece of code it touches as if for the
first time: each distinct numpy operation or numba call costs it 10-35 us of CPU where the same
call in a hot loop costs 1-3 us (BENCHMARKS.md, "HCU cycle in process after a 10 ms sleep"). So the whole cycle is
one compiled call: check and decode the status frames (`bus.supervision.receive_records`), tick
the supervision, write the last valid values into the status record, plan without the ISG when a
peer it needs is lost, run the strategy (`loop.hcu_cycle`, the `hcu_step` every offline run calls)
and encode the command frames with their counters and CRCs (`bus.packing.pack_frames`). Python
only reads the socket, sends the payloads and serves the diagnostics.

The status and commands records (`records.STATUS`, `records.COMMANDS`) are read and written here
through views of their bytes (`bus.fields`).
A strategy that is not the compiled one (a Python object with `step(VehicleStatus) ->
HcuCommands`) runs between `hcu_inputs` and `command_payloads`, the same two halves.
"""

from __future__ import annotations

from isg_hil import loop
from isg_hil.bus.fields import pack_fields, put_fields
from isg_hil.bus.supervision import receive_records, tick_messages
from isg_hil.jit import compiled
from isg_hil.signals import IsgMode

ISG_OFF = int(IsgMode.OFF)
# hcu_inputs' results, in this order
FOREIGN_RECORDS, ESTABLISHED, ISG_LOST = range(RESULTS := 3)


@compiled
def hcu_inputs(records, slot_of_id, frames, crc_tables, first, end, layout, conversion, counts, times, values,
               foreign, verdicts, dt, valid, isg_needs, rows, table, floats, ints, bools, statuses, results):
    """Supervise the status `records` (`receive_records`), tick every message by `dt`, write the
    last valid values into the status record, and zero its ISG limits when the peers are established
    but one the ISG needs (`isg_needs`) is not valid. `results`: FOREIGN_RECORDS (how many went to
    `foreign`), ESTABLISHED (every message valid once), ISG_LOST."""
    results[FOREIGN_RECORDS] = receive_records(records, slot_of_id, frames, crc_tables, first, end, layout,
                                               conversion, counts, values, foreign, verdicts)
    established = tick_messages(counts, times, dt, 0, valid.size, valid) == valid.size
    put_fields(values, rows, table, floats, ints, bools)
    isg_lost = False
    if established:
        for m in isg_needs:
            isg_lost |= not valid[m]
    if isg_lost:                       # plan without the ISG: the engine takes the whole demand
        statuses[0]["isg_motor_limit"] = 0.0
        statuses[0]["isg_generator_limit"] = 0.0
    results[ESTABLISHED] = established
    results[ISG_LOST] = isg_lost


@compiled
def command_payloads(isg_lost, commands, table, floats, ints, bools, values, signals, messages, crc_tables,
                     chosen, counters, out):
    """Encode the command messages `chosen` (all, in order) from the commands record (`pack_fields`);
    with `isg_lost` the ISG is commanded off first. Returns -1, or the signal row whose value is not
    finite (nothing is then sent)."""
    if isg_lost:
        commands[0]["isg_mode"] = ISG_OFF
        commands[0]["isg_torque_request"] = 0.0
    return pack_fields(table, floats, ints, bools, values, signals, messages, crc_tables, chosen, counters, out)


@compiled
def hcu_frames_cycle(records, slot_of_id, frames, crc_tables, first, end, layout, conversion, counts, times, values,
                     foreign, verdicts, dt, valid, isg_needs, rows, table, floats, ints, bools, statuses, results,
                     params, hcus, commands, command_table, command_floats, command_ints, command_bools,
                     command_values, signals, messages, command_crc_tables, chosen, counters, out):
    """A whole cycle of the compiled HCU: `hcu_inputs`, then, once the peers are established,
    `loop.hcu_cycle` and `command_payloads`. Returns -2 while waiting for the peers, else what
    `command_payloads` returns."""
    hcu_inputs(records, slot_of_id, frames, crc_tables, first, end, layout, conversion, counts, times, values,
               foreign, verdicts, dt, valid, isg_needs, rows, table, floats, ints, bools, statuses, results)
    if not results[ESTABLISHED]:
        return -2
    loop.hcu_cycle(params, hcus, statuses, commands)
    return command_payloads(results[ISG_LOST] != 0, commands, command_table, command_floats, command_ints,
                            command_bools, command_values, signals, messages, command_crc_tables, chosen, counters,
                            out)
