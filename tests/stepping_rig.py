"""A simulated world for the plant process: a clock that only moves when the plant waits, a bus whose
HCU frames arrive at fixed simulated instants, and the record of every frame the plant sends.

`tests/test_stepping_equivalence.py` drives `PlantProcess` in it with the HCU frames and the fault
schedule of `tests/data/stepping_reference.npz` and compares every frame the plant sends (its
instant, ID and bytes), the per-cycle log and the timeseries with what that file holds, bit for bit.
The file was recorded by the per-step plant shell (one 1 ms step at a time, the shell before the
event-driven one), in closed loop with our HCU (`HcuNode`) stepping in the same simulated world at a
phase of its own; `python tests/stepping_rig.py` records it anew with the current shell (only meaningful when the plant's
behaviour is meant to change).

No wall time is read anywhere: the time scale is 1, so simulated seconds are the world's seconds.
The bus contract is the project's DBC with the send offsets the reference was recorded with (the
status messages at 0, 1, ..., 9 ms of the cycle, in DBC order; `reference_contract`), whatever
offsets the project's DBC sets.
"""

from __future__ import annotations

import heapq
import json
import sys
from pathlib import Path

import can
import numpy as np

REFERENCE = Path(__file__).resolve().parent / "data" / "stepping_reference.npz"
CYCLE = ("nedc", 0.0, 70.0)            # the cycle and segment: idle, launch, shifts, stops, regen
HCU_PHASE_S = 0.00337                  # the HCU's cycles start off the plant's step grid
LATENCY_S = 0.00021                    # bus latency between a send and its arrival
HCU_SILENT = (30.0, 30.06)             # the HCU's frames are lost: timeouts, the plant's safe state
HCU_BAD_CRC_AT = 12.0                  # one HCU frame with a wrong CRC
HCU_OUT_OF_RANGE_AT = 40.0             # one HCU frame with a signal beyond its DBC range
FAULTS = [                             # (from_s, to_s, kind, message, options) of the bench's injector
    (5.0, 5.5, "drop", "EMS_Torque", {}),
    (8.0, 9.0, "delay", "BMS_Status", {"delay_s": 0.015}),
    (15.0, 15.2, "disconnect", None, {}),
    (20.0, 21.0, "contactor_open", None, {}),
    (25.0, 25.1, "flood", None, {"rate": 3000.0}),
    (33.0, 34.0, "bad_crc", "MCU_Status", {}),
    (50.0, None, "out_of_range", "TCU_Status", {"signal": "GearActual", "value": 6.0, "frames": 3}),
]


REFERENCE_OFFSETS_MS = {"EMS_Status": 0, "EMS_Torque": 1, "MCU_Status": 2, "MCU_Limits": 3, "TCU_Status": 4,
                        "BMS_Status": 5, "BMS_Limits": 6, "ESC_Status": 7, "APS_Status": 8, "GSL_Status": 9}


def reference_contract():
    """The project's DBC with the reference's send offsets (GenMsgStartDelayTime), as a BusContract."""
    import tempfile

    from isg_hil.bus.codec import BusContract, dbc_with_send_offsets, default_dbc

    by_name = BusContract(None).by_name
    text = dbc_with_send_offsets(default_dbc().read_text(),
                                 {by_name[name].frame_id: ms for name, ms in REFERENCE_OFFSETS_MS.items()})
    with tempfile.NamedTemporaryFile("w", suffix=".dbc", delete=False) as f:
        f.write(text)
    try:
        return BusContract(f.name)
    finally:
        Path(f.name).unlink()


class World:
    """The simulated clock and what is on the wire, in time order."""

    def __init__(self):
        self.now = 0.0
        self.to_plant: list[tuple[float, int, can.Message]] = []     # heap of (arrival, seq, frame)
        self.to_hcu: list[tuple[float, int, can.Message]] = []
        self.sent: list[tuple[float, int, bytes]] = []               # every frame the plant sent
        self.seq = 0
        self.hcu = None                                              # (HcuNode, next step instant)

    def deliver(self, queue, arrival: float, msg: can.Message) -> None:
        self.seq += 1
        heapq.heappush(queue, (arrival, self.seq, msg))

    def next_arrival(self) -> float | None:
        self._run_hcu(self.now)
        return self.to_plant[0][0] if self.to_plant else None

    def advance(self, t: float) -> None:
        """Move the clock to `t` (never back), running every HCU cycle due up to then."""
        if t > self.now:
            self._run_hcu(t)
            self.now = t

    def _run_hcu(self, until: float) -> None:
        while self.hcu is not None and self.hcu[1] <= until:
            node, at = self.hcu
            node.bus.now = at
            node.step()
            self.hcu = (node, at + node.cycle_s)


class WorldTimebase:
    """The world's clock as the plant's `Timebase`: waiting moves the world to the deadline (the HCU's
    frames that arrive meanwhile wait on the plant's bus until it reads them)."""

    def __init__(self, world: World):
        self.world = world

    def perf(self) -> float:
        return self.world.now

    wall = perf

    def sleep(self, seconds: float) -> None:
        self.world.advance(self.world.now + seconds)

    def wait(self, deadline: float) -> bool:
        self.world.advance(deadline)
        return False


class PlantSideBus(can.BusABC):
    """The plant's bus in the world: frames arrive at their instants; every send is recorded."""

    def __init__(self, world: World, **kwargs):
        self.world = world
        self.channel_info = "simulated bus"
        super().__init__(channel="sim", **kwargs)

    def _recv_internal(self, timeout):
        world = self.world
        world.next_arrival()
        if world.to_plant and world.to_plant[0][0] <= world.now:
            return heapq.heappop(world.to_plant)[2], False
        return None, False

    def send(self, msg, timeout=None):
        world = self.world
        world.sent.append((world.now, msg.arbitration_id, bytes(msg.data)))
        if world.hcu is not None:
            world.deliver(world.to_hcu, world.now + LATENCY_S, msg)


class HcuSideBus(can.BusABC):
    """The HCU's end: it sees the plant's frames that arrived by its cycle's instant; its own frames
    are recorded as the reference's input (with the test's HCU-side faults applied)."""

    def __init__(self, world: World, contract, **kwargs):
        self.world, self.contract = world, contract
        self.now = 0.0
        self.channel_info = "simulated bus (HCU)"
        self.inputs: list[tuple[float, int, bytes]] = []
        self.bad_crc_done = self.out_of_range_done = False
        super().__init__(channel="sim-hcu", **kwargs)

    def _recv_internal(self, timeout):
        queue = self.world.to_hcu
        if queue and queue[0][0] <= self.now:
            return heapq.heappop(queue)[2], False
        return None, False

    def send(self, msg, timeout=None):
        data = bytearray(msg.data)
        if HCU_SILENT[0] <= self.now < HCU_SILENT[1]:
            return
        if not self.bad_crc_done and self.now >= HCU_BAD_CRC_AT:
            self.bad_crc_done = True
            data[0] ^= 0x5A
        elif not self.out_of_range_done and self.now >= HCU_OUT_OF_RANGE_AT and msg.arbitration_id == 0x0A2:
            self.out_of_range_done = True
            codec = self.contract.by_id[msg.arbitration_id]
            values = codec.message.decode(bytes(data), decode_choices=False)
            values["GearRequest"] = 7
            data = bytearray(codec.message.encode(values, strict=False))
            data[0] = codec.crc(data)
        arrival = self.now + LATENCY_S
        self.inputs.append((arrival, msg.arbitration_id, bytes(data)))
        self.world.deliver(self.world.to_plant, arrival, frame_of(arrival, msg.arbitration_id, bytes(data)))


def frame_of(arrival: float, frame_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, timestamp=arrival)


def plant_inputs():
    """Calibration, options, cycle and bus contract of the reference run."""
    from isg_hil import config
    from isg_hil.cycles import load_cycle
    from isg_hil.options import RunOptions

    cal = config.load_calibration(None)
    opts = RunOptions()
    name, t_from, t_to = CYCLE
    return cal, opts, load_cycle(name, opts.cycle_s, 1, t_from, t_to), reference_contract()


def fault_control(plant, injector):
    """The injector's schedule, applied at the plant's controller-cycle boundaries (as the harness's
    bench control applies it)."""
    from isg_hil.shell.faults import Fault

    pending = list(enumerate(FAULTS))
    on: dict[int, float | None] = {}

    def poll(t: float) -> None:
        if plant.started_wall is None:
            return
        for i, (t_on, t_off, kind, message, options) in list(pending):
            if t >= t_on:
                pending.remove((i, (t_on, t_off, kind, message, options)))
                injector.on(i, Fault(kind, message, **options), t)
                on[i] = t_off
        for i, t_off in list(on.items()):
            if t_off is not None and t >= t_off:
                injector.off(i, t)
                del on[i]
    return poll


def build_plant(world: World, contract=None, **realtime):
    """The plant process in `world`, with the reference's fault schedule (and its send offsets,
    unless another `contract` is given)."""
    from isg_hil.shell.plant import PlantProcess, RealtimeOptions
    from isg_hil.shell.faults import FaultInjector

    cal, opts, cycle, reference = plant_inputs()
    contract = reference if contract is None else contract
    plant = PlantProcess(PlantSideBus(world), {"interface": "sim", "channel": "sim"}, contract, cal, cycle, opts,
                         RealtimeOptions(time_scale=1.0, hcu_wait_s=5.0, priority=False, **realtime),
                         timebase=WorldTimebase(world))
    plant.injector = injector = FaultInjector(contract, 1.0)
    plant.on_cycle = fault_control(plant, injector)
    return plant


# state fields added after the reference was recorded (the learning driver's, off in the reference):
# the comparison packs the others in the recorded layout
ADDED_STATE_FIELDS = ("learned_phi", "learned_phi_var", "learned_regen", "learned_regen_var", "seen_alpha",
                      "seen_omega", "seen_coupled", "seen_switch", "seen_count", "learned_pedal_updates",
                      "learned_regen_updates", "commands_valid")


def _recorded_fields(state: np.ndarray) -> np.ndarray:
    """The state record in the layout the reference was recorded with."""
    kept = [name for name in state.dtype.names if name not in ADDED_STATE_FIELDS]
    layout = np.dtype([(name, state.dtype.fields[name][0]) for name in kept], align=True)
    packed = np.zeros(1, dtype=layout)
    for name in kept:
        packed[name] = state[name]
    return packed


def outputs(world: World, plant, result) -> dict[str, np.ndarray]:
    """What the comparison covers: every frame sent, the per-cycle log, the timeseries, the final
    state record and the frame statistics of the bus summary (all but wall-time figures)."""
    sent = world.sent
    bus = plant.bus_summary()
    book = {key: bus[key] for key in ("messages", "e2e", "timeouts", "safe_state_s", "safe_state_events",
                                      "unknown_frames")}
    log = np.column_stack([result.v, result.alpha, result.beta, result.soc, result.engine_on, result.fuel_g,
                           result.distance_m_log])
    return {"sent_t": np.array([s[0] for s in sent]), "sent_id": np.array([s[1] for s in sent], dtype=np.uint16),
            "sent_data": _bytes_array([s[2] for s in sent]),
            "sent_len": np.array([len(s[2]) for s in sent], dtype=np.uint8),
            "log": log, "timeseries": np.asarray(result.timeseries, dtype=float),
            "state": np.frombuffer(_recorded_fields(plant.records.state).tobytes(), dtype=np.uint8),
            "book": np.array(json.dumps(book, sort_keys=True))}


def record_reference(run_plant) -> dict[str, np.ndarray]:
    """Run the plant (`run_plant(world) -> result`) in closed loop with our HCU in the world; the
    HCU's frames (the inputs) and the plant's output."""
    from isg_hil import config, sim
    from isg_hil.options import RunOptions
    from isg_hil.shell.hcu import HcuNode

    world = World()
    contract = reference_contract()
    hcu_bus = HcuSideBus(world, contract)
    node = HcuNode(hcu_bus, contract, sim.Hcu(config.load_calibration(None), RunOptions()), RunOptions().cycle_s)
    world.hcu = (node, HCU_PHASE_S)
    plant, result = run_plant(world)
    inputs = hcu_bus.inputs
    return {"in_t": np.array([i[0] for i in inputs]), "in_id": np.array([i[1] for i in inputs], dtype=np.uint16),
            "in_data": _bytes_array([i[2] for i in inputs]), "in_len": np.array([len(i[2]) for i in inputs], dtype=np.uint8),
            **outputs(world, plant, result)}


def _bytes_array(payloads) -> np.ndarray:
    """Payloads of up to 8 bytes as rows of 8 (zero-padded; the lengths are kept beside)."""
    return np.frombuffer(b"".join((p + bytes(8))[:8] for p in payloads), dtype=np.uint8).reshape(-1, 8)


def replay_world(reference) -> World:
    """A world whose HCU frames are the reference's inputs, open loop."""
    world = World()
    for t, frame_id, data, n in zip(reference["in_t"], reference["in_id"], reference["in_data"], reference["in_len"]):
        world.deliver(world.to_plant, float(t), frame_of(float(t), int(frame_id), bytes(data[:n])))
    return world


def run_in(world: World, contract=None):
    plant = build_plant(world, contract)
    return plant, plant.run()


def main() -> int:
    data = record_reference(run_in)
    np.savez_compressed(REFERENCE, **data)
    print(f"{REFERENCE}: {len(data['in_t'])} HCU frames in, {len(data['sent_t'])} frames out, {len(data['log'])} cycles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
