"""Deliberately faulty HCUs: our HCU with one requirement broken, for testing the harness.

    python tests/hcus/faulty_hcu.py --fault NAME

joins the bus given by python-can's environment (CAN_INTERFACE, CAN_CHANNEL, as `isg-hil run
--hcu-cmd` and the harness pass it) at the time scale in ISG_HIL_TIME_SCALE, and is otherwise
a normal HCU. NAME:

- ignore_soc_window: the strategy never sees the real SoC (it plans as if the SoC sat in the
  middle of its window), so it drains or overcharges the battery;
- frozen_counter: the alive counter of every command message never moves;
- bad_crc: every third command frame carries a wrong CRC;
- regen_from_pedal_travel: under REG3, the regenerative torque with the brake switch on grows
  with the brake pedal travel (as REG1 would), instead of depending on engine speed only;
- slow_cycle: the command frames leave every 15 ms instead of every 10 ms;
- stall: the HCU freezes once, for 50 ms of wall time, 3 s of simulated time after it starts
  commanding (the bench keeps time meanwhile: a failure of the HCU, not an overrun of the bench);
- dtc_never_confirmed: the fault memory needs 255 operation cycles to confirm a DTC (a wrong
  calibration of its confirmation threshold): DTCs stay pending;
- dtc_without_debounce: a lost-communication DTC is confirmed in the first HCU cycle after the
  peer's timeout, without the debounce time the specification asks for;
- clear_kept: 0x14 ClearDiagnosticInformation is answered positively but the memory is kept.

Each has our diagnostics (UDS on the DBC's IDs, the fault memory in ISG_HIL_HCU_MEMORY).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

from isg_hil import config, sim
from isg_hil.bus.codec import BusContract
from isg_hil.diag.ecu import DiagnosticServer
from isg_hil.diag.memory_file import default_memory_path
from isg_hil.shell.common import StopFlag
from isg_hil.shell.hcu import BusLost, HcuNode
from isg_hil.shell.run import join_bus
from isg_hil.signals import IsgMode

FAULTS = ("ignore_soc_window", "frozen_counter", "bad_crc", "regen_from_pedal_travel", "slow_cycle", "stall",
          "dtc_never_confirmed", "dtc_without_debounce", "clear_kept")
STALL_AFTER_CYCLES, STALL_S = 300, 0.05


class FaultyStrategy:
    def __init__(self, strategy, fault: str, soc_mid: float):
        self.strategy, self.fault, self.soc_mid = strategy, fault, soc_mid
        self.regen_mode = strategy.regen_mode

    def reset(self):
        self.strategy.reset()

    def step(self, status):
        if self.fault == "ignore_soc_window":
            real = status.soc
            status.soc = self.soc_mid
            cmd = self.strategy.step(status)
            status.soc = real
            return cmd
        cmd = self.strategy.step(status)
        if self.fault == "regen_from_pedal_travel" and status.brake_switch and cmd.isg_mode == IsgMode.REGEN:
            cmd.isg_torque_request *= min(2.5, status.brake_pedal / 0.1)
            cmd.isg_torque_request = max(cmd.isg_torque_request, -status.isg_generator_limit)
        return cmd


class FaultyNode(HcuNode):
    fault = ""

    def step(self) -> bool:
        if self.fault == "stall" and self.cycles == STALL_AFTER_CYCLES:
            time.sleep(STALL_S)
        return super().step()

    def command_frames(self, commands):
        frames = super().command_frames(commands)      # counters[k]: message k's next alive counter
        if self.fault == "frozen_counter":
            self.counters -= 1
        elif self.fault == "bad_crc":
            frames = [(frame_id, bytes([payload[0] ^ 0xFF]) + payload[1:]) if self.counters[k] % 3 == 0
                      else (frame_id, payload) for k, (frame_id, payload) in enumerate(frames)]
        return frames


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fault", required=True, choices=FAULTS)
    args = p.parse_args()
    stop = StopFlag().install()
    time_scale = float(os.environ.get("ISG_HIL_TIME_SCALE", "1"))
    cal = config.load_calibration(None)
    opts = sim.RunOptions()
    soc = cal.hcu.soc
    strategy = FaultyStrategy(sim.Hcu(cal, opts), args.fault, 0.5 * (soc.low + soc.high))
    bus, _ = join_bus(None, None)
    node = FaultyNode(bus, BusContract(None), strategy, opts.cycle_s, time_scale, stop=stop)
    node.fault = args.fault
    contract = node.contract
    settings = config.load_table(None, "hcu", "diagnostics", config.HcuDiagnostics)
    if args.fault == "dtc_never_confirmed":
        settings = dataclasses.replace(settings, confirm_cycles=255)
    if args.fault == "dtc_without_debounce":
        settings = dataclasses.replace(settings, lost_communication=dataclasses.replace(
            settings.lost_communication, fail_cycles=1))
    node.diag = DiagnosticServer(contract, settings, default_memory_path(), node.send_diagnostic)
    if args.fault == "clear_kept":
        node.diag.memory.clear = lambda group=0xFFFFFF: None
    print(f"faulty hcu ({args.fault}) at time scale {time_scale:g}", file=sys.stderr, flush=True)
    try:
        node.run(period_s=0.015 if args.fault == "slow_cycle" else None)
    except BusLost as exc:
        print(f"faulty hcu: {exc}", file=sys.stderr)
    finally:
        node.diag.close()
        try:
            bus.shutdown()
        except Exception:
            pass
        print(node.report(), file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
