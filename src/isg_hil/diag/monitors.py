"""The HCU's DTC monitors: one test result per HCU cycle for each DTC of `dtc.dtc_table`.

- ``lost:<node>`` (Uxxxx-87): failed while a status message of the node brought no frame at all
  for its timeout (3 of its cycles, the HCU's supervision); run only once the HCU has heard every
  peer (before that nothing is established that could be lost, as a network's start-up delay)
  and while another peer is still heard: a bus on which every node fell silent at once has gone to
  sleep (the bench ended), which is no peer's fault (AUTOSAR's enable condition on the network
  state). A cut bus line looks the same to the HCU and sets no lost-communication DTC either;
- ``e2e:<node>`` (Uxxxx-81): failed in a cycle in which a frame of the node failed its CRC, alive
  counter or length check; passed in a cycle with a fresh valid frame and no such error, once
  every message of the node that had an error brought a valid frame again (so a message whose
  every frame is corrupt never reports a pass between its errors, whatever the phase of its frames
  against the HCU's cycle);
- ``range:<node>`` (Uxxxx-86): the same for E2E-valid frames with a signal outside its DBC range;
- ``soc:low`` / ``soc:high`` (P0A7D-84/-85): the SoC of a valid BMS status at or beyond the hard
  window of `[diagnostics.soc_window]`;
- ``contactor`` (P0AA2-00): the BMS reports its contactor open while the HCU requests it closed.

Monitors whose input was not there this cycle report nothing (the test did not run).
"""

from __future__ import annotations

from isg_hil.bus.codec import BusContract
from isg_hil.bus.supervision import MessageSupervisor
from isg_hil.config import HcuDiagnostics
from isg_hil.diag.dtc import PEER_CODES, FaultMemory


class Monitors:
    def __init__(self, contract: BusContract, settings: HcuDiagnostics):
        self.by_sender: dict[str, list[int]] = {}
        for codec in contract.status:
            if codec.sender in PEER_CODES:
                self.by_sender.setdefault(codec.sender, []).append(codec.frame_id)
        self.bms_status = [c.frame_id for c in contract.status if "soc" in {b.field for b in c.bindings}]
        self.soc_low, self.soc_high = settings.soc_window.low, settings.soc_window.high
        self.seen_e2e: dict[int, int] = {}
        self.seen_range: dict[int, int] = {}
        self.bad_e2e: dict[int, bool] = {}          # per message: its last event was an error
        self.bad_range: dict[int, bool] = {}

    def run(self, memory: FaultMemory, supervisors: dict[int, MessageSupervisor], status, commands,
            established: bool) -> None:
        silent = {node: any(supervisors[f].unheard for f in frame_ids) for node, frame_ids in self.by_sender.items()}
        awake = sum(not s for s in silent.values())
        for node, frame_ids in self.by_sender.items():
            sups = [supervisors[f] for f in frame_ids]
            if established and awake - (not silent[node]) > 0:
                memory.report(f"lost:{node}", silent[node])
            fresh = [s.silent_s == 0.0 and s.ever_valid for s in sups]      # a valid frame used this cycle
            for kind, seen, bad, totals in (("e2e", self.seen_e2e, self.bad_e2e, [s.e2e_errors for s in sups]),
                                            ("range", self.seen_range, self.bad_range, [s.range_errors for s in sups])):
                failed = False
                for fid, total, ok in zip(frame_ids, totals, fresh):
                    if total > seen.get(fid, 0):
                        failed = bad[fid] = True
                    elif ok:
                        bad[fid] = False
                    seen[fid] = total
                if failed:
                    memory.report(f"{kind}:{node}", True)
                elif any(fresh) and not any(bad.get(fid, False) for fid in frame_ids):
                    memory.report(f"{kind}:{node}", False)
        bms_valid = any(supervisors[f].silent_s == 0.0 and supervisors[f].ever_valid for f in self.bms_status)
        if bms_valid:
            memory.report("soc:low", status.soc <= self.soc_low)
            memory.report("soc:high", status.soc >= self.soc_high)
            if commands is not None:
                memory.report("contactor", bool(commands.contactor_request) and not status.contactor_closed)
