"""An HCU written from the DBC and the harness's requirements alone, as a team without isg-hil would write it.

    python plain_hcu.py [--dbc dbc/isg_hybrid.dbc] [--pedal KIND:K] [--regen1 NM] [--regen2 NM] [--regen-min-rpm RPM]

It imports nothing from isg-hil: python-can, cantools, and for its diagnostics can-isotp and
udsoncan (plain_uds.py). It opens the bus python-can's configuration names (`can.Bus()`: the
`CAN_INTERFACE`, `CAN_CHANNEL` and `CAN_CONFIG` environment variables, e.g. the embedded bus's
socketcand endpoint), runs its 10 ms cycle `ISG_HIL_TIME_SCALE` times faster than wall time,
and is a different HCU from ours, so that the bench's assumptions about ours are visible:

- a pedal map of its own: demand = Phi(AccelPedal) x (EngineTorqueMax + IsgMotorLimit), Phi linear
  by default (the paper's eq. 45) or `--pedal` progressive:K (alpha^K), regressive:K
  (1 - (1 - alpha)^K), steep:K (min(1, K alpha)) or flat:K (K alpha, K < 1);
- the engine takes the demand up to its full load, the ISG only the rest (no charging);
- with the gas released the engine cuts fuel and the ISG regenerates a fixed torque above a speed
  (a REG3-like rule of its own): `--regen1` N m (default 0) without, `--regen2` (default 20) with
  the brake switch, above `--regen-min-rpm` (default 1100), and only below 64 % SoC (the top of the
  window is 65 %); the ISG boosts only above 45 %;
- stop-start: the engine stops at standstill in neutral with the gas released once it has run 2 s
  (SoC 45 % or more, contactor closed) and is cranked by the ISG as soon as any of that ends;
- gear and clutch follow the driver's GearSelect and ClutchOpenRequest;
- E2E: the CRC of AUTOSAR profile 2 over each message's E2EDataID (cantools), an alive counter;
- supervision: a received frame counts only with the DBC's length, a right CRC, an alive counter
  that moved and every signal inside its DBC range; a message without such a frame for 3 of its
  cycles is missing, and while a message the ISG depends on is missing the ISG is off; the lost
  and invalid-data DTCs of harness/requirements.toml are kept by plain_uds.py.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import time
from pathlib import Path

import can
import cantools
from cantools.autosar.end_to_end import compute_profile2_crc

from plain_uds import FaultMemory, Monitors, UdsServer

CYCLE_S = 0.010
TIMEOUT_CYCLES = 3
SHAPES = {"linear": lambda a, k: a, "progressive": lambda a, k: a ** k, "regressive": lambda a, k: 1.0 - (1.0 - a) ** k,
          "steep": lambda a, k: min(1.0, k * a), "flat": lambda a, k: k * a}
NEEDED = ("EMS_Status", "EMS_Torque", "MCU_Status", "MCU_Limits", "TCU_Status", "BMS_Status", "BMS_Limits",
          "ESC_Status", "APS_Status", "GSL_Status")
ISG_NEEDS = ("EMS_Status", "EMS_Torque", "MCU_Status", "MCU_Limits", "TCU_Status", "BMS_Status", "BMS_Limits")
REGEN_MAX_SOC, BOOST_MIN_SOC, STOP_MIN_SOC = 64.0, 45.0, 45.0      # %
STOP_AFTER_RUN_S, STANDSTILL_KMH = 2.0, 0.2


class Supervision:
    """Per received message: its latest valid values, and the simulated second of its last valid
    frame, of its last frame of any kind and of its last frame failing E2E."""

    def __init__(self, db, names):
        self.messages = {db.get_message_by_name(n).frame_id: db.get_message_by_name(n) for n in names}
        self.timeout = {m.name: TIMEOUT_CYCLES * m.cycle_time / 1000.0 for m in self.messages.values()}
        self.data_id = {m.frame_id: int(m.dbc.attributes["E2EDataID"].value) for m in self.messages.values()}
        self.values: dict[str, dict] = {}
        self.last_valid: dict[str, float] = {}
        self.last_any: dict[str, float] = {}
        self.last_e2e_error: dict[str, float] = {}
        self.counter: dict[str, int] = {}

    def on_frame(self, msg: can.Message, now: float) -> bool:
        m = self.messages.get(msg.arbitration_id)
        if m is None:
            return False
        self.last_any[m.name] = now
        payload = bytes(msg.data)
        if len(payload) != m.length:
            return True
        counter, crc_ok = payload[1] & 0x0F, payload[0] == compute_profile2_crc(payload, self.data_id[m.frame_id])
        if not crc_ok or counter == self.counter.get(m.name):          # corrupt, or its counter froze
            self.last_e2e_error[m.name] = now
            return True
        self.counter[m.name] = counter
        values = m.decode(payload, decode_choices=False)
        if all(s.minimum is None or s.minimum <= values[s.name] <= s.maximum for s in m.signals):
            self.values[m.name], self.last_valid[m.name] = values, now
        return True

    def valid(self, name: str, now: float) -> bool:
        return name in self.last_valid and now - self.last_valid[name] <= self.timeout[name]

    def diagnose(self, monitors: Monitors, now: float) -> None:
        """Each seen message's lost-communication and invalid-data monitors, for this cycle."""
        for name, seen in self.last_any.items():
            monitors.report(("lost", name), now - seen > self.timeout[name], now)
            corrupt = now - self.last_e2e_error.get(name, -1e9) <= self.timeout[name] and not self.valid(name, now)
            monitors.report(("invalid", name), corrupt, now)


class Strategy:
    """The four command messages' signals for one cycle from the latest valid status of each peer."""

    def __init__(self, rules: dict):
        self.rules = rules
        self.engine_wanted, self.running_s = True, 0.0

    def plan(self, s: dict, isg_usable: bool) -> tuple[dict, dict, dict, dict]:
        rules = self.rules
        ems, torque, limits, tcu = s["EMS_Status"], s["EMS_Torque"], s["MCU_Limits"], s["TCU_Status"]
        esc, aps, gsl, bms = s["ESC_Status"], s["APS_Status"], s["GSL_Status"], s["BMS_Status"]
        alpha, rpm, soc = aps["AccelPedal"] / 100.0, ems["EngineSpeed"], bms["Soc"]
        engine_max, motor_limit = max(torque["EngineTorqueMax"], 0.0), limits["IsgMotorLimit"]
        demand = rules["phi"](alpha) * (engine_max + motor_limit)            # its pedal map
        clutch_open = gsl["ClutchOpenRequest"] == 1 or gsl["GearSelect"] == 0
        gas_released = alpha <= 0.004
        contactor = bms["ContactorClosed"] == 1
        engine_mode, engine_nm, isg_mode, isg_nm, start = 1, 0.0, 0, 0.0, 1   # TORQUE, ISG OFF, RUN
        running = ems["EngineState"] in (2, 3)
        self.running_s = self.running_s + CYCLE_S if running else 0.0
        may_stop = (esc["VehicleSpeed"] < STANDSTILL_KMH and gsl["GearSelect"] == 0 and gsl["ClutchOpenRequest"] == 0
                    and gas_released and soc >= STOP_MIN_SOC and contactor and isg_usable)
        if self.engine_wanted and may_stop and self.running_s >= STOP_AFTER_RUN_S:
            self.engine_wanted = False
        elif not self.engine_wanted and not may_stop:
            self.engine_wanted = True
        if not self.engine_wanted:
            engine_mode, start = 0, 0                                         # STOP
        elif not running:                                                     # STOPPED, CRANKING: crank it
            isg_mode = 3 if isg_usable else 0
        elif gas_released:
            engine_mode = 3                                                   # FUEL_CUT
            coupled = tcu["GearActual"] > 0 and tcu["ClutchState"] == 2 and not clutch_open
            regen = rules["regen2"] if esc["BrakeSwitch"] == 1 else rules["regen1"]
            if regen > 0.0 and coupled and rpm > rules["regen_min_rpm"] and soc < REGEN_MAX_SOC and isg_usable \
                    and contactor:
                isg_mode, isg_nm = 2, -min(regen, limits["IsgGeneratorLimit"])
        elif not clutch_open:
            engine_nm = min(demand, engine_max)
            if isg_usable and contactor:
                isg_mode = 1
                if soc > BOOST_MIN_SOC:
                    isg_nm = min(demand - engine_nm, motor_limit)
        return ({"EngineTorqueRequest": engine_nm, "EngineSpeedRequest": 0.0, "EngineMode": engine_mode,
                 "EngineStartRequest": start},
                {"IsgTorqueRequest": isg_nm, "IsgMode": isg_mode},
                {"GearRequest": gsl["GearSelect"], "ClutchRequest": 0 if clutch_open else 1,
                 "DriverDemandTorque": demand},
                {"ContactorRequest": 1})


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dbc", type=Path, default=Path(__file__).resolve().parents[2] / "dbc" / "isg_hybrid.dbc")
    p.add_argument("--pedal", default="linear", metavar="KIND:K", help=f"pedal map: {', '.join(SHAPES)} (default linear)")
    p.add_argument("--regen1", type=float, default=0.0, help="N m regenerated with the gas released (default 0)")
    p.add_argument("--regen2", type=float, default=20.0, help="N m regenerated with the brake switch on (default 20)")
    p.add_argument("--regen-min-rpm", type=float, default=1100.0, help="no regeneration below (default 1100)")
    args = p.parse_args()
    kind, _, k = args.pedal.partition(":")
    if kind not in SHAPES:
        p.error(f"--pedal {args.pedal}: not one of {', '.join(SHAPES)}")
    shape = float(k or 1.0)
    strategy = Strategy({"phi": lambda a: SHAPES[kind](min(max(a, 0.0), 1.0), shape), "regen1": args.regen1,
                         "regen2": args.regen2, "regen_min_rpm": args.regen_min_rpm})
    logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)   # per straddled TCP read
    db = cantools.database.load_file(args.dbc)
    scale = float(os.environ.get("ISG_HIL_TIME_SCALE", "1"))
    commands = [db.get_message_by_name(n) for n in ("HCU_EmsCommand", "HCU_McuCommand", "HCU_TcuCommand",
                                                     "HCU_BmsCommand")]
    data_id = {m.frame_id: int(m.dbc.attributes["E2EDataID"].value) for m in commands}
    counters = {m.frame_id: 0 for m in commands}
    supervision = Supervision(db, NEEDED)
    memory_path = os.environ.get("ISG_HIL_HCU_MEMORY")
    memory = FaultMemory(Path(memory_path) if memory_path else None)
    monitors = Monitors(memory)
    running = True

    def stop(*_):
        nonlocal running
        running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    bus = can.Bus()
    diag = {a: db.get_message_by_name(n).frame_id for a, n in (("request", "HCU_DiagRequest"),
                                                              ("functional", "OBD_DiagFunctionalRequest"),
                                                              ("response", "HCU_DiagResponse"))}
    uds = UdsServer(diag["request"], diag["functional"], diag["response"], bus.send, memory, monitors)
    print(f"plain hcu: on {bus.channel_info}, time scale {scale:g}", file=sys.stderr, flush=True)
    period, t0, n, sent = CYCLE_S / scale, time.monotonic(), 0, 0
    try:
        while running:
            n += 1
            delay = t0 + n * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            now = (time.monotonic() - t0) * scale                       # simulated seconds
            while (msg := bus.recv(0.0)) is not None:
                if msg.arbitration_id in uds.ids:
                    uds.on_frame(msg)
                else:
                    supervision.on_frame(msg, now)
            uds.cycle()
            supervision.diagnose(monitors, now)
            if len(supervision.values) < len(NEEDED):
                continue                           # wait until every peer has spoken once
            isg_usable = all(supervision.valid(name, now) for name in ISG_NEEDS)
            for message, values in zip(commands, strategy.plan(supervision.values, isg_usable)):
                values[f"{message.name}_CRC"] = 0
                values[f"{message.name}_Counter"] = counters[message.frame_id]
                payload = bytearray(message.encode(values))
                payload[0] = compute_profile2_crc(bytes(payload), data_id[message.frame_id])
                bus.send(can.Message(arbitration_id=message.frame_id, data=payload, is_extended_id=False))
                counters[message.frame_id] = (counters[message.frame_id] + 1) % 16
                sent += 1
    finally:
        bus.shutdown()
        print(f"plain hcu: {n} cycles, {sent} frames sent", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
