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
UNSETTLED = -2                           # a monitor whose debounce counter a repeated result would move
LOST, E2E, RANGE = range(3)             # the columns of a peer's results


# columns of `peer_results`' scratch rows (one per peer)
SILENT, FRESH, FAILED_E2E, FAILED_RANGE, STILL_BAD_E2E, STILL_BAD_RANGE = range(SCRATCH_COLUMNS := 6)


@compiled
def peer_results(counts, times, peer_of, established, seen, bad, watched, scratch, out, settled):
    """This cycle's result (NOT_RUN, PASSED or FAILED) of each peer's lost, e2e and range monitor
    into the rows of `out`, from the supervision's arrays (`bus.supervision`); `peer_of[m]`: the
    peer of message row m, or -1. `seen[m, k]` and `bad[m, k]` are what the e2e (k = 0) and the
    range (k = 1) monitor remember of message m: its error total at the last cycle, and whether
    its last event was an error. `scratch`: a (peers, SCRATCH_COLUMNS) bool work space.
    `settled[p, c]`: the result into which monitor (p, c)'s debounce counter is saturated, or
    UNSETTLED. Returns whether a valid frame of one of the message rows `watched` was used this
    cycle, and how many results are to be reported (run, and not the one their monitor settled on)."""
    peers = out.shape[0]
    scratch[:, :] = False
    watched_used = False
    for m in range(peer_of.size):
        used = times[m, SILENT_S] == 0.0 and counts[m, EVER_VALID] == 1
        if used:
            for w in watched:
                watched_used |= w == m
        p = peer_of[m]
        if p < 0:
            continue
        scratch[p, SILENT] |= times[m, UNHEARD_S] >= times[m, TIMEOUT_S]
        scratch[p, FRESH] |= used
        totals = (counts[m, CRC_ERRORS] + counts[m, COUNTER_ERRORS] + counts[m, LENGTH_ERRORS], counts[m, RANGE_ERRORS])
        for k in range(2):
            if totals[k] > seen[m, k]:
                scratch[p, FAILED_E2E + k] = True
                bad[m, k] = True
            elif used:
                bad[m, k] = False
            seen[m, k] = totals[k]
            scratch[p, STILL_BAD_E2E + k] |= bad[m, k]
    awake = peers - np.sum(scratch[:, SILENT])
    for p in range(peers):
        silent = scratch[p, SILENT]
        out[p, LOST] = NOT_RUN
        if established and awake - (not silent) > 0:
            out[p, LOST] = FAILED if silent else PASSED
        for k in range(2):
            out[p, E2E + k] = (FAILED if scratch[p, FAILED_E2E + k] else
                               PASSED if scratch[p, FRESH] and not scratch[p, STILL_BAD_E2E + k] else NOT_RUN)
    pending = 0
    for p in range(peers):
        for c in range(3):
            pending += out[p, c] != NOT_RUN and out[p, c] != settled[p, c]
    return watched_used, pending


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
        self.bms_status = np.array([m for m, c in enumerate(contract.status) if "soc" in {b.field for b in c.bindings}],
                                   dtype=np.int64)
        self.soc_low, self.soc_high = settings.soc_window.low, settings.soc_window.high
        # what the e2e and range monitors remember of each message, kept across restarts of the HCU
        self.seen = np.zeros((len(contract.status), 2), dtype=np.int64)
        self.bad = np.zeros((len(contract.status), 2), dtype=np.bool_)
        self.results = np.zeros((len(self.peers), 3), dtype=np.int64)
        self.scratch = np.zeros((len(self.peers), SCRATCH_COLUMNS), dtype=np.bool_)
        # per monitor, the result its debounce counter is saturated into (reporting it again would change
        # nothing), valid at `memory.resets` = `_settled_at`: most cycles have nothing to report
        self.settled = np.full((len(self.peers), 3), UNSETTLED, dtype=np.int64)
        self._soc_settled: tuple | None = None
        self._settled_at = -1
        nothing = np.zeros(0, dtype=np.int64)          # loads (or compiles) it now, not in a real-time cycle
        peer_results(np.zeros((0, COUNT_COLUMNS), dtype=np.int64), np.zeros((0, TIME_COLUMNS)), nothing, False,
                     self.seen[:0], self.bad[:0], nothing, self.scratch[:0], self.results[:0], self.settled[:0])

    def run(self, memory: FaultMemory, supervision: Supervision, status, commands, established: bool) -> None:
        """This cycle's test result of every monitor, into `memory`; `supervision` holds the status
        messages in the order of the contract's."""
        if memory.resets != self._settled_at:         # counters set back (a clear, an operation cycle)
            self.settled.fill(UNSETTLED)
            self._soc_settled, self._settled_at = None, memory.resets
        bms_used, pending = peer_results(supervision.counts, supervision.times, self.peer_of, established, self.seen,
                                         self.bad, self.bms_status, self.scratch, self.results, self.settled)
        report = memory.report
        if pending:
            settled = self.settled
            for p, (peer, row) in enumerate(zip(self.peers, self.results.tolist())):
                for c, monitor in enumerate((peer.lost, peer.e2e, peer.range)):
                    if row[c] != NOT_RUN:
                        settled[p, c] = row[c] if report(monitor, row[c] == FAILED) else UNSETTLED
        if bms_used:
            soc = float(status["soc"])
            results = (soc <= self.soc_low, soc >= self.soc_high,
                       None if commands is None else bool(commands["contactor_request"]) and not status["contactor_closed"])
            if results != self._soc_settled:
                soc_low, soc_high, contactor_open = results
                all_settled = report("soc:low", soc_low) & report("soc:high", soc_high)
                if contactor_open is not None:
                    all_settled &= report("contactor", contactor_open)
                self._soc_settled = results if all_settled else None
