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

import numpy as np

from isg_hil.bus.codec import BusContract
from isg_hil.bus.supervision import (COUNT_COLUMNS, COUNTER_ERRORS, CRC_ERRORS, EVER_VALID, LENGTH_ERRORS,
                                     RANGE_ERRORS, SILENT_S, TIME_COLUMNS, TIMEOUT_S, UNHEARD_S, Supervision)
from isg_hil.config import HcuDiagnostics
from isg_hil.diag.dtc import PEER_CODES, FaultMemory
from isg_hil.jit import compiled

NOT_RUN, PASSED, FAILED = -1, 0, 1       # a monitor's result in one cycle
LOST, E2E, RANGE = range(3)             # the columns of a peer's results


@compiled
def peer_results(counts, times, peer_of, established, seen, bad, out):
    """This cycle's result (NOT_RUN, PASSED or FAILED) of each peer's lost, e2e and range monitor
    into the rows of `out`, from the supervision's arrays (`bus.supervision`); `peer_of[m]`: the
    peer of message row m, or -1. `seen[m, k]` and `bad[m, k]` are what the e2e (k = 0) and the
    range (k = 1) monitor remember of message m: its error total at the last cycle, and whether
    its last event was an error. Returns per message row whether a valid frame was used this cycle."""
    peers = out.shape[0]
    silent = np.zeros(peers, dtype=np.bool_)
    fresh_of = np.zeros(peers, dtype=np.bool_)
    failed = np.zeros((peers, 2), dtype=np.bool_)
    still_bad = np.zeros((peers, 2), dtype=np.bool_)
    used = np.zeros(peer_of.size, dtype=np.bool_)
    for m in range(peer_of.size):
        used[m] = times[m, SILENT_S] == 0.0 and counts[m, EVER_VALID] == 1
        p = peer_of[m]
        if p < 0:
            continue
        silent[p] |= times[m, UNHEARD_S] >= times[m, TIMEOUT_S]
        fresh_of[p] |= used[m]
        totals = (counts[m, CRC_ERRORS] + counts[m, COUNTER_ERRORS] + counts[m, LENGTH_ERRORS], counts[m, RANGE_ERRORS])
        for k in range(2):
            if totals[k] > seen[m, k]:
                failed[p, k] = True
                bad[m, k] = True
            elif used[m]:
                bad[m, k] = False
            seen[m, k] = totals[k]
            still_bad[p, k] |= bad[m, k]
    awake = peers - np.sum(silent)
    for p in range(peers):
        out[p, LOST] = NOT_RUN
        if established and awake - (not silent[p]) > 0:
            out[p, LOST] = FAILED if silent[p] else PASSED
        for k in range(2):
            out[p, E2E + k] = FAILED if failed[p, k] else PASSED if fresh_of[p] and not still_bad[p, k] else NOT_RUN
    return used


class _Peer:
    """One sender's monitors."""

    __slots__ = ("lost", "e2e", "range")

    def __init__(self, node: str):
        self.lost, self.e2e, self.range = f"lost:{node}", f"e2e:{node}", f"range:{node}"


class Monitors:
    def __init__(self, contract: BusContract, settings: HcuDiagnostics):
        nodes = list(dict.fromkeys(c.sender for c in contract.status if c.sender in PEER_CODES))
        self.peers = [_Peer(node) for node in nodes]
        self.peer_of = np.array([nodes.index(c.sender) if c.sender in PEER_CODES else -1 for c in contract.status],
                                dtype=np.int64)
        self.bms_status = [m for m, c in enumerate(contract.status) if "soc" in {b.field for b in c.bindings}]
        self.soc_low, self.soc_high = settings.soc_window.low, settings.soc_window.high
        # what the e2e and range monitors remember of each message, kept across restarts of the HCU
        self.seen = np.zeros((len(contract.status), 2), dtype=np.int64)
        self.bad = np.zeros((len(contract.status), 2), dtype=np.bool_)
        self.results = np.zeros((len(self.peers), 3), dtype=np.int64)
        nothing = np.zeros(0, dtype=np.int64)          # loads (or compiles) it now, not in a real-time cycle
        peer_results(np.zeros((0, COUNT_COLUMNS), dtype=np.int64), np.zeros((0, TIME_COLUMNS)), nothing, False, self.seen[:0], self.bad[:0],
                     self.results[:0])

    def run(self, memory: FaultMemory, supervision: Supervision, status, commands, established: bool) -> None:
        """This cycle's test result of every monitor, into `memory`; `supervision` holds the status
        messages in the order of the contract's."""
        report = memory.report
        used = peer_results(supervision.counts, supervision.times, self.peer_of, established, self.seen, self.bad,
                            self.results)
        for peer, (lost, e2e, range_) in zip(self.peers, self.results.tolist()):
            if lost != NOT_RUN:
                report(peer.lost, lost == FAILED)
            if e2e != NOT_RUN:
                report(peer.e2e, e2e == FAILED)
            if range_ != NOT_RUN:
                report(peer.range, range_ == FAILED)
        if any(used[m] for m in self.bms_status):
            report("soc:low", status.soc <= self.soc_low)
            report("soc:high", status.soc >= self.soc_high)
            if commands is not None:
                report("contactor", bool(commands.contactor_request) and not status.contactor_closed)
