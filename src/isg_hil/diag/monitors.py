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
from isg_hil.bus.supervision import (COUNTER_ERRORS, CRC_ERRORS, EVER_VALID, LENGTH_ERRORS, RANGE_ERRORS, SILENT_S,
                                     TIMEOUT_S, UNHEARD_S, Supervision)
from isg_hil.config import HcuDiagnostics
from isg_hil.diag.dtc import PEER_CODES, FaultMemory


class _ErrorCounts:
    """One e2e or range monitor of a peer, and what it remembers of each of the peer's messages."""

    __slots__ = ("monitor", "seen", "bad")

    def __init__(self, monitor: str, messages: int):
        self.monitor = monitor
        self.seen = [0] * messages          # error totals at the last cycle
        self.bad = [False] * messages       # per message: its last event was an error

    def result(self, totals: list[int], fresh: list[bool]) -> bool | None:
        """Failed (True) in a cycle with a new error of any message; passed (False) with a fresh
        frame once no message's last event is an error; else None (the test did not complete)."""
        failed = False
        for i, total in enumerate(totals):
            if total > self.seen[i]:
                failed = self.bad[i] = True
            elif fresh[i]:
                self.bad[i] = False
            self.seen[i] = total
        if failed:
            return True
        return False if True in fresh and True not in self.bad else None


class _Peer:
    """One sender's status messages and its three monitors."""

    __slots__ = ("frame_ids", "lost", "e2e", "range")

    def __init__(self, node: str, frame_ids: list[int]):
        self.frame_ids = frame_ids
        self.lost = f"lost:{node}"
        self.e2e = _ErrorCounts(f"e2e:{node}", len(frame_ids))
        self.range = _ErrorCounts(f"range:{node}", len(frame_ids))


class Monitors:
    def __init__(self, contract: BusContract, settings: HcuDiagnostics):
        by_sender: dict[str, list[int]] = {}
        for codec in contract.status:
            if codec.sender in PEER_CODES:
                by_sender.setdefault(codec.sender, []).append(codec.frame_id)
        self.peers = [_Peer(node, frame_ids) for node, frame_ids in by_sender.items()]
        self.bms_status = [c.frame_id for c in contract.status if "soc" in {b.field for b in c.bindings}]
        self.soc_low, self.soc_high = settings.soc_window.low, settings.soc_window.high
        self._supervision: Supervision | None = None
        self._by_peer: list[list[int]] = []      # per peer, the supervision rows of its messages
        self._bms: list[int] = []

    def run(self, memory: FaultMemory, supervision: Supervision, status, commands, established: bool) -> None:
        report = memory.report
        if supervision is not self._supervision:          # a new one at each (re)start of the HCU
            self._supervision = supervision
            row = {codec.frame_id: m for m, codec in enumerate(supervision.codecs)}
            self._by_peer = [[row[f] for f in peer.frame_ids] for peer in self.peers]
            self._bms = [row[f] for f in self.bms_status]
        counts, times = supervision.counts.tolist(), supervision.times.tolist()     # read once, as plain lists
        # a valid frame was used this cycle
        used = [times[m][SILENT_S] == 0.0 and counts[m][EVER_VALID] == 1 for m in range(len(counts))]
        silent = [any(times[m][UNHEARD_S] >= times[m][TIMEOUT_S] for m in rows) for rows in self._by_peer]
        awake = silent.count(False)
        for peer, rows, peer_silent in zip(self.peers, self._by_peer, silent):
            if established and awake - (not peer_silent) > 0:
                report(peer.lost, peer_silent)
            fresh = [used[m] for m in rows]
            e2e = [counts[m][CRC_ERRORS] + counts[m][COUNTER_ERRORS] + counts[m][LENGTH_ERRORS] for m in rows]
            for monitor, totals in ((peer.e2e, e2e), (peer.range, [counts[m][RANGE_ERRORS] for m in rows])):
                failed = monitor.result(totals, fresh)
                if failed is not None:
                    report(monitor.monitor, failed)
        if any(used[m] for m in self._bms):
            report("soc:low", status.soc <= self.soc_low)
            report("soc:high", status.soc >= self.soc_high)
            if commands is not None:
                report("contactor", bool(commands.contactor_request) and not status.contactor_closed)
