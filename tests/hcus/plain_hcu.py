"""An HCU written from the DBC alone, as a team without isg-hil would write it: python-can and cantools.

    python plain_hcu.py [--dbc dbc/isg_hybrid.dbc] [--pedal KIND:K] [--regen1 NM] [--regen2 NM] [--regen-min-rpm RPM]

It imports nothing from isg-hil. It opens the bus python-can's configuration names (`can.Bus()`:
the `CAN_INTERFACE`, `CAN_CHANNEL` and `CAN_CONFIG` environment variables, e.g. the embedded bus's
socketcand endpoint), runs its 10 ms cycle `ISG_HIL_TIME_SCALE` times faster than wall time,
and is a different HCU from ours, so that the bench's assumptions about ours are visible:

- a pedal map of its own: demand = Phi(AccelPedal) x (EngineTorqueMax + IsgMotorLimit), Phi linear
  by default (the paper's eq. 45) or `--pedal` progressive:K (alpha^K), regressive:K
  (1 - (1 - alpha)^K), steep:K (min(1, K alpha)) or flat:K (K alpha, K < 1);
- the engine takes the demand up to its full load, the ISG only the rest (no charging, no stop-start);
- with the gas released the engine cuts fuel and the ISG regenerates a fixed torque above a speed
  (a REG3-like rule of its own): `--regen1` N m (default 0) without, `--regen2` (default 20) with
  the brake switch, above `--regen-min-rpm` (default 1100);
- gear and clutch follow the driver's GearSelect and ClutchOpenRequest;
- E2E: the CRC of AUTOSAR profile 2 over each message's E2EDataID (cantools), an alive counter.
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

CYCLE_S = 0.010
SHAPES = {"linear": lambda a, k: a, "progressive": lambda a, k: a ** k, "regressive": lambda a, k: 1.0 - (1.0 - a) ** k,
          "steep": lambda a, k: min(1.0, k * a), "flat": lambda a, k: k * a}
NEEDED = ("EMS_Status", "EMS_Torque", "MCU_Limits", "TCU_Status", "BMS_Status", "ESC_Status", "APS_Status", "GSL_Status")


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
    rules = {"phi": lambda a: SHAPES[kind](min(max(a, 0.0), 1.0), shape), "regen1": args.regen1,
             "regen2": args.regen2, "regen_min_rpm": args.regen_min_rpm}
    logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)   # per straddled TCP read
    db = cantools.database.load_file(args.dbc)
    scale = float(os.environ.get("ISG_HIL_TIME_SCALE", "1"))
    commands = [db.get_message_by_name(n) for n in ("HCU_EmsCommand", "HCU_McuCommand", "HCU_TcuCommand",
                                                     "HCU_BmsCommand")]
    data_id = {m.frame_id: int(m.dbc.attributes["E2EDataID"].value) for m in db.messages
               if "E2EDataID" in m.dbc.attributes}        # the diagnostic messages carry no E2E
    by_id = {db.get_message_by_name(n).frame_id: n for n in NEEDED}
    counters = {m.frame_id: 0 for m in commands}
    status: dict[str, dict] = {}
    running = True

    def stop(*_):
        nonlocal running
        running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    bus = can.Bus()
    print(f"plain hcu: on {bus.channel_info}, time scale {scale:g}", file=sys.stderr, flush=True)
    period, t0, n, sent, bad = CYCLE_S / scale, time.monotonic(), 0, 0, 0
    try:
        while running:
            n += 1
            delay = t0 + n * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            while (msg := bus.recv(0.0)) is not None:
                name = by_id.get(msg.arbitration_id)
                if name is None:
                    continue
                payload = bytes(msg.data)
                if payload[0] != compute_profile2_crc(payload, data_id[msg.arbitration_id]):
                    bad += 1
                    continue
                status[name] = db.decode_message(msg.arbitration_id, payload, decode_choices=False)
            if len(status) < len(NEEDED):
                continue                           # wait until every peer has spoken once
            for message, values in zip(commands, plan(status, rules)):
                values[f"{message.name}_CRC"] = 0
                values[f"{message.name}_Counter"] = counters[message.frame_id]
                payload = bytearray(message.encode(values))
                payload[0] = compute_profile2_crc(bytes(payload), data_id[message.frame_id])
                bus.send(can.Message(arbitration_id=message.frame_id, data=payload, is_extended_id=False))
                counters[message.frame_id] = (counters[message.frame_id] + 1) % 16
                sent += 1
    finally:
        bus.shutdown()
        print(f"plain hcu: {n} cycles, {sent} frames sent, {bad} frames with a wrong CRC", file=sys.stderr, flush=True)
    return 0


def plan(s: dict, rules: dict) -> tuple[dict, dict, dict, dict]:
    """The four command messages' signals for one cycle from the latest status of each peer."""
    ems, torque, limits, tcu = s["EMS_Status"], s["EMS_Torque"], s["MCU_Limits"], s["TCU_Status"]
    esc, aps, gsl = s["ESC_Status"], s["APS_Status"], s["GSL_Status"]
    alpha, rpm = aps["AccelPedal"] / 100.0, ems["EngineSpeed"]
    engine_max, motor_limit = max(torque["EngineTorqueMax"], 0.0), limits["IsgMotorLimit"]
    demand = rules["phi"](alpha) * (engine_max + motor_limit)            # its pedal map
    clutch_open = gsl["ClutchOpenRequest"] == 1 or gsl["GearSelect"] == 0
    engine_mode, engine_nm, isg_mode, isg_nm = 1, 0.0, 0, 0.0             # TORQUE, OFF
    if ems["EngineState"] in (0, 1):                                      # STOPPED, CRANKING: crank it
        isg_mode = 3
    elif alpha <= 0.004:                                                  # gas released
        engine_mode = 3                                                   # FUEL_CUT
        coupled = tcu["GearActual"] > 0 and tcu["ClutchState"] == 2 and not clutch_open
        regen = rules["regen2"] if esc["BrakeSwitch"] == 1 else rules["regen1"]
        if regen > 0.0 and coupled and rpm > rules["regen_min_rpm"]:
            isg_mode, isg_nm = 2, -min(regen, limits["IsgGeneratorLimit"])
    elif not clutch_open:
        engine_nm = min(demand, engine_max)
        isg_nm = min(demand - engine_nm, motor_limit)
        isg_mode = 1
    return ({"EngineTorqueRequest": engine_nm, "EngineSpeedRequest": 0.0, "EngineMode": engine_mode,
             "EngineStartRequest": 1},
            {"IsgTorqueRequest": isg_nm, "IsgMode": isg_mode},
            {"GearRequest": gsl["GearSelect"], "ClutchRequest": 0 if clutch_open else 1, "DriverDemandTorque": demand},
            {"ContactorRequest": 1})


if __name__ == "__main__":
    sys.exit(main())
