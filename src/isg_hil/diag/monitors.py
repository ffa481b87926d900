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


class _Peer:
    """One sender's status messages and what its e2e and range monitors remember of each."""

    __slots__ = ("node", "frame_ids", "lost", "e2e", "range", "seen_e2e", "seen_range", "bad_e2e", "bad_range")

    def __init__(self, node: str, frame_ids: list[int]):
        self.node, self.frame_ids = node, frame_ids
        self.lost, self.e2e, self.range = f"lost:{node}", f"e2e:{node}", f"range:{node}"
        n = len(frame_ids)
        self.seen_e2e, self.seen_range = [0] * n, [0] * n      # error totals at the last cycle
        self.bad_e2e, self.bad_range = [False] * n, [False] * n  # per message: its last event was an error


class Monitors:
    def __init__(self, contract: BusContract, settings: HcuDiagnostics):
        by_sender: dict[str, list[int]] = {}
        for codec in contract.status:
            if codec.sender in PEER_CODES:
                by_sender.setdefault(codec.sender, []).append(codec.frame_id)
        self.peers = [_Peer(node, frame_ids) for node, frame_ids in by_sender.items()]
        self.bms_status = [c.frame_id for c in contract.status if "soc" in {b.field for b in c.bindings}]
        self.soc_low, self.soc_high = settings.soc_window.low, settings.soc_window.high
        self._supervisors: dict | None = None
        self._by_peer: list[list[MessageSupervisor]] = []
        self._bms: list[MessageSupervisor] = []

    def run(self, memory: FaultMemory, supervisors: dict[int, MessageSupervisor], status, commands,
            established: bool) -> None:
        report = memory.report
        if supervisors is not self._supervisors:          # new ones at each (re)start of the HCU
            self._supervisors = supervisors
            self._by_peer = [[supervisors[f] for f in peer.frame_ids] for peer in self.peers]
            self._bms = [supervisors[f] for f in self.bms_status]
        silent = [any(s.unheard for s in sups) for sups in self._by_peer]
        awake = silent.count(False)
        for peer, sups, peer_silent in zip(self.peers, self._by_peer, silent):
            if established and awake - (not peer_silent) > 0:
                report(peer.lost, peer_silent)
            any_fresh = e2e_failed = range_failed = False
            seen_e2e, bad_e2e, seen_range, bad_range = peer.seen_e2e, peer.bad_e2e, peer.seen_range, peer.bad_range
            for i, s in enumerate(sups):
                fresh = s.silent_s == 0.0 and s.ever_valid                 # a valid frame used this cycle
                any_fresh = any_fresh or fresh
                total = s.e2e_errors
                if total > seen_e2e[i]:
                    e2e_failed = bad_e2e[i] = True
                elif fresh:
                    bad_e2e[i] = False
                seen_e2e[i] = total
                total = s.range_errors
                if total > seen_range[i]:
                    range_failed = bad_range[i] = True
                elif fresh:
                    bad_range[i] = False
                seen_range[i] = total
            # failed with a new error of any of the peer's messages; passed with a fresh frame
            # once no message's last event is an error
            if e2e_failed:
                report(peer.e2e, True)
            elif any_fresh and True not in bad_e2e:
                report(peer.e2e, False)
            if range_failed:
                report(peer.range, True)
            elif any_fresh and True not in bad_range:
                report(peer.range, False)
        if any(s.silent_s == 0.0 and s.ever_valid for s in self._bms):
            report("soc:low", status.soc <= self.soc_low)
            report("soc:high", status.soc >= self.soc_high)
            if commands is not None:
                report("contactor", bool(commands.contactor_request) and not status.contactor_closed)
