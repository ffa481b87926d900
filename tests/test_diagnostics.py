"""The HCU's diagnostics without a bench: fault memory (ISO 14229-1 D.2 status bits, debounce,
aging, the memory file), the UDS server's answers and NRCs, and the whole path from a udsoncan
tester through can-isotp to our HCU node on python-can's in-process virtual bus."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import can
import pytest
import udsoncan
from hypothesis import given, settings
from hypothesis import strategies as st

from isg_hil import config, sim
from isg_hil.bus.codec import BusContract
from isg_hil.diag import dids
from isg_hil.diag.dtc import (CONFIRMED, FAILED_SINCE_CLEAR, INITIAL_STATUS, NOT_COMPLETED_SINCE_CLEAR,
                              NOT_COMPLETED_THIS_CYCLE, PENDING, TEST_FAILED, TEST_FAILED_THIS_CYCLE,
                              WARNING_INDICATOR, FaultMemory, dtc_table, format_dtc, parse_dtc)
from isg_hil.diag.ecu import DiagnosticServer
from isg_hil.diag.memory_file import MemoryFile
from isg_hil.diag.server import UdsServer
from isg_hil.diag.tester import P2_TIMEOUT_S, UdsTester
from isg_hil.shell.hcu import HcuNode

CONTRACT = BusContract()
SETTINGS = config.load_table(None, "hcu", "diagnostics", config.HcuDiagnostics)
SENDERS = list(dict.fromkeys(c.sender for c in CONTRACT.status))
U0111 = parse_dtc("U0111-87")


def memory(**changes) -> FaultMemory:
    s = dataclasses.replace(SETTINGS, **changes)
    m = FaultMemory(dtc_table(SENDERS, s), s)
    m.start_operation_cycle()
    return m


def test_dtc_numbers_follow_j2012_and_udsoncan():
    assert parse_dtc("U0111-87") == 0xC11187
    assert format_dtc(0xC11187) == "U0111-87" == udsoncan.Dtc(0xC11187).id_iso()
    assert format_dtc(parse_dtc("P0A7D-84")) == "P0A7D-84"
    with pytest.raises(ValueError, match="not a DTC"):
        parse_dtc("X0111")
    names = [d.name for d in dtc_table(SENDERS, SETTINGS)]
    assert len(names) == len(set(names))
    assert {"U0100-87", "U0110-87", "U0101-87", "U0111-87", "U0412-81", "P0AA2-00"} <= set(names)


def test_status_bits_through_debounce_confirmation_and_healing():
    m = memory()
    fail = int(SETTINGS.lost_communication.fail_cycles)
    assert m.status_of(U0111) == INITIAL_STATUS
    for _ in range(fail - 1):
        m.report("lost:BMS", True)
    assert m.status_of(U0111) == INITIAL_STATUS, "not before the debounce count"
    m.report("lost:BMS", True)
    s = m.status_of(U0111)
    assert s & TEST_FAILED and s & TEST_FAILED_THIS_CYCLE and s & PENDING and s & CONFIRMED and s & FAILED_SINCE_CLEAR
    assert s & WARNING_INDICATOR and not s & (NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE)
    for _ in range(int(SETTINGS.lost_communication.pass_cycles)):
        m.report("lost:BMS", False)
    s = m.status_of(U0111)
    assert not s & TEST_FAILED and s & CONFIRMED and s & TEST_FAILED_THIS_CYCLE
    m.start_operation_cycle()                 # next start: failed last cycle, so still pending
    s = m.status_of(U0111)
    assert s & PENDING and s & CONFIRMED and not s & TEST_FAILED_THIS_CYCLE and s & NOT_COMPLETED_THIS_CYCLE
    for _ in range(int(SETTINGS.lost_communication.pass_cycles)):
        m.report("lost:BMS", False)
    m.start_operation_cycle()                 # a cycle that completed clean: pending and lamp off
    s = m.status_of(U0111)
    assert not s & PENDING and not s & WARNING_INDICATOR and s & CONFIRMED


def test_a_flickering_fault_is_debounced_and_a_jump_to_zero_restarts_the_count():
    m = memory()
    for _ in range(50):
        m.report("e2e:EMS", True)
        m.report("e2e:EMS", False)
    assert m.status_of(parse_dtc("U0401-81")) & TEST_FAILED == 0


def test_aging_clears_confirmed_after_clean_operation_cycles():
    m = memory(aging_cycles=3)
    for _ in range(20):
        m.report("lost:BMS", True)
    for cycle in range(3):
        m.start_operation_cycle()
        assert m.status_of(U0111) & CONFIRMED, f"aged out after {cycle} clean cycles"
        for _ in range(5):
            m.report("lost:BMS", False)
    m.start_operation_cycle()
    assert not m.status_of(U0111) & CONFIRMED


def test_clear_restores_the_initial_status():
    m = memory()
    for _ in range(20):
        m.report("lost:BMS", True)
    m.clear()
    assert m.status_of(U0111) == INITIAL_STATUS
    assert not m.matching(CONFIRMED)


def test_the_memory_file_survives_a_restart_and_a_damaged_file_is_kept_aside(tmp_path):
    path = tmp_path / "mem.json"
    m = memory()
    for _ in range(20):
        m.report("lost:BMS", True)
    f = MemoryFile(path)
    assert f.wait_written(f.save(m.snapshot()), 5.0)
    f.close()
    again = memory()
    again.restore(MemoryFile(path).load())
    again.start_operation_cycle()
    assert again.status_of(U0111) & CONFIRMED and again.status_of(U0111) & PENDING
    path.write_text("{not json")
    f = MemoryFile(path)
    assert f.load() is None and "damaged" in f.errors[0]
    assert (tmp_path / "mem.json.damaged").read_text() == "{not json"


def test_a_killed_writer_leaves_a_whole_file(tmp_path):
    """SIGKILL while the fault memory is written over and over: the file is always complete JSON."""
    path = tmp_path / "mem.json"
    code = ("import sys, time; from isg_hil.diag.memory_file import MemoryFile\n"
            f"f = MemoryFile({str(path)!r})\n"
            "i = 0\n"
            "while True:\n"
            "    f.save({'operation_cycle': i, 'dtcs': {'U0111-87': {'status': i % 256}}, 'pad': 'x' * 20000}); i += 1\n"
            "    time.sleep(0.001)\n")
    for _ in range(3):
        p = subprocess.Popen([sys.executable, "-c", code])
        deadline = time.monotonic() + 20
        while not path.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)
        p.send_signal(signal.SIGKILL)
        p.wait()
        data = json.loads(path.read_text())
        assert data["format"].startswith("isg-hil fault memory")
    assert not [n for n in os.listdir(tmp_path) if n.endswith(".damaged")]


# --- the server alone ---------------------------------------------------------------------------
class Clock:
    def __init__(self):
        self.t = 100.0


def server(write_after: int = 0, **changes):
    s = dataclasses.replace(SETTINGS, **changes)
    m = FaultMemory(dtc_table(SENDERS, s), s)
    m.start_operation_cycle()
    polls = {"left": write_after}

    def clear(group):
        m.clear(group)

        def done():
            polls["left"] -= 1
            return True if polls["left"] < 0 else None
        return done
    live = {dids.SOC: 0.6, dids.ENGINE_MODE: 1, dids.ISG_MODE: 0, dids.STRATEGY: 0, dids.DEGRADED: 0, dids.CYCLES: 5,
            "vehicle_moving": False}
    return UdsServer(s, m, lambda: live, clear, "isg-hil test"), m, live


@pytest.mark.parametrize("request_bytes,answer", [
    (b"\x10\x03", b"\x50\x03\x00\x32\x01\xf4"),          # extended session: P2 50 ms, P2* 500 x 10 ms
    (b"\x10\x02", b"\x7f\x10\x12"),                      # programming session: not here
    (b"\x10", b"\x7f\x10\x13"),
    (b"\x10\x01\x00", b"\x7f\x10\x13"),
    (b"\x3e\x00", b"\x7e\x00"),
    (b"\x3e\x80", None),                                 # suppressPosRspMsgIndicationBit
    (b"\x3e\x01", b"\x7f\x3e\x12"),
    (b"\x11\x01", b"\x7f\x11\x7f"),                      # ECUReset only in the extended session
    (b"\x22\xf1\x90", b"\x62\xf1\x90" + SETTINGS.vin.encode()),
    (b"\x22\x12\x34", b"\x7f\x22\x31"),
    (b"\x22\xf1", b"\x7f\x22\x13"),
    (b"\x22", b"\x7f\x22\x13"),
    (b"\x19\x01\x08", b"\x59\x01\xff\x01\x00\x00"),
    (b"\x19\x02", b"\x7f\x19\x13"),
    (b"\x19\x42\x08", b"\x7f\x19\x12"),
    (b"\x14\x12\x34\x56", b"\x7f\x14\x31"),
    (b"\x14\xff\xff", b"\x7f\x14\x13"),
    (b"\x31\x01\x02\x03", b"\x7f\x31\x11"),              # RoutineControl: not supported
    (b"\xba", b"\x7f\xba\x11"),                          # no such service at all
])
def test_answers_and_negative_responses(request_bytes, answer):
    srv, _, _ = server()
    out = srv.handle(request_bytes, False, 100.0)
    assert out == ([answer] if answer is not None else [])


def test_functional_requests_get_no_0x11_0x12_0x31():
    srv, _, _ = server()
    assert srv.handle(b"\x31\x01\x02\x03", True, 0.0) == []
    assert srv.handle(b"\x22\x12\x34", True, 0.0) == []
    assert srv.handle(b"\x3e\x00", True, 0.0) == [b"\x7e\x00"]
    assert srv.handle(b"\x22\xf1", True, 0.0) == [b"\x7f\x22\x13"]     # 0x13 is not suppressed


def test_reset_needs_a_standing_vehicle_and_s3_ends_the_extended_session():
    srv, _, live = server(s3_ms=1000)
    srv.handle(b"\x10\x03", False, 0.0)
    live["vehicle_moving"] = True
    assert srv.handle(b"\x11\x01", False, 0.5) == [b"\x7f\x11\x22"]
    live["vehicle_moving"] = False
    assert srv.handle(b"\x11\x01", False, 1.0) == [b"\x51\x01"] and srv.reset_requested == 1
    srv.poll(1.9)
    assert srv.session == 0x03                     # 0.9 s since the last request
    srv.poll(2.1)
    assert srv.session == 0x01 and srv.stats.s3_timeouts == 1
    assert srv.handle(b"\x22\xf1\x86", False, 2.2) == [b"\x62\xf1\x86\x01"]


def test_a_slow_clear_answers_response_pending_then_positive():
    srv, m, _ = server(write_after=30)
    for _ in range(20):
        m.report("lost:BMS", True)
    assert srv.handle(b"\x14\xff\xff\xff", False, 0.0) == []
    assert srv.handle(b"\x22\xf1\x90", False, 0.001) == [b"\x7f\x22\x21"]     # busy with the clear
    out = []
    for i in range(1, 40):
        out += srv.poll(i * 0.01)
    assert out[0] == b"\x7f\x14\x78" and out[-1] == b"\x54"
    assert not m.matching(CONFIRMED)


def test_read_dtc_lists_what_the_memory_holds():
    srv, m, _ = server()
    for _ in range(20):
        m.report("lost:BMS", True)
    (answer,) = srv.handle(b"\x19\x02\x08", False, 0.0)
    assert answer[:3] == b"\x59\x02\xff" and answer[3:6] == bytes.fromhex("C11187")
    (supported,) = srv.handle(b"\x19\x0a", False, 0.0)
    assert (len(supported) - 3) // 4 == len(m.table)


class ListWire(can.BusABC):
    """A bus whose receive side is a list of frames; what the node sends goes to `sent`."""

    def __init__(self, frames, sent):
        super().__init__(channel="list")
        self.queue, self.sent = list(frames), sent

    def _recv_internal(self, timeout):
        return (self.queue.pop(0) if self.queue else None), False

    def send(self, msg, timeout=None):
        self.sent.append(msg)


# --- the whole path: udsoncan tester -> can-isotp -> our HCU node ------------------------------
class VirtualBench:
    """Our HCU node (waiting for peers, as a real HCU on a bench without a plant) on python-can's
    virtual bus, stepped every 2 ms in a thread; a tester on another connection of that bus."""

    def __init__(self, tmp_path, **changes):
        channel = f"diag-{uuid.uuid4().hex}"
        self.hcu_bus = can.Bus(interface="virtual", channel=channel)
        self.tester_bus = can.Bus(interface="virtual", channel=channel)
        cal = config.load_calibration()
        self.node = HcuNode(self.hcu_bus, CONTRACT, sim.Hcu(cal, sim.RunOptions()), 0.01)
        s = dataclasses.replace(SETTINGS, **changes)
        self.node.diag = DiagnosticServer(CONTRACT, s, tmp_path / "mem.json", self.node.send_diagnostic)
        self.running = True
        self.errors = []
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self):
        while self.running:
            try:
                self.node.step()
            except Exception as exc:  # the test fails on it below
                self.errors.append(exc)
                return
            time.sleep(0.002)

    def tester(self):
        return UdsTester(self.tester_bus, CONTRACT.diagnostics)

    def close(self):
        self.running = False
        self.thread.join(5)
        self.node.diag.close()
        self.hcu_bus.shutdown()
        self.tester_bus.shutdown()
        assert not self.errors


@pytest.fixture
def bench(tmp_path):
    b = VirtualBench(tmp_path, s3_ms=300)
    yield b
    b.close()


@pytest.mark.bus
def test_tester_reads_dids_and_dtcs_through_isotp(bench):
    with bench.tester() as t:
        assert t.answered_wall is None                   # nothing asked yet
        asked = time.time()
        values = t.read(dids.VIN, dids.SOFTWARE_VERSION, dids.SOC, dids.DEGRADED, dids.STRATEGY)
        assert asked <= t.answered_wall <= time.time()   # when its answer had come (the harness's evidence)
        assert values[dids.VIN] == SETTINGS.vin
        assert values[dids.SOFTWARE_VERSION].startswith("isg-hil")
        assert values[dids.DEGRADED] & dids.WAITING_FOR_PEERS
        supported = t.supported_dtcs()                   # a multi-frame response (flow control both ways)
        assert len(supported) == len(bench.node.diag.memory.table) > 2
        assert t.dtcs(CONFIRMED) == []
        assert t.raw(b"\x22\x12\x34") == b"\x7f\x22\x31"
        assert t.raw(b"\x99") == b"\x7f\x99\x11"
        assert t.raw(b"\x22\xf1") == b"\x7f\x22\x13"
        asked = time.time()
        assert t.raw(b"\x22\x12\x34", functional=True) is None            # suppressed for functional
        assert t.answered_wall >= asked + P2_TIMEOUT_S - 0.001             # the wait that ended without one
        assert t.raw(b"\x3e\x00", functional=True) == b"\x7e\x00"


@pytest.mark.bus
def test_s3_timeout_and_reset_over_the_bus(bench):
    with bench.tester() as t:
        t.client.change_session(3)
        assert t.read(dids.ACTIVE_SESSION)[dids.ACTIVE_SESSION] == 3
        time.sleep(0.6)                                   # S3 is 300 ms here: no request meanwhile
        assert t.read(dids.ACTIVE_SESSION)[dids.ACTIVE_SESSION] == 1
        t.client.change_session(3)
        cycles = t.read(dids.CYCLES)[dids.CYCLES]
        t.client.ecu_reset(1)
        time.sleep(0.05)
        assert t.read(dids.CYCLES)[dids.CYCLES] < cycles and bench.node.resets == 1
        assert t.read(dids.ACTIVE_SESSION)[dids.ACTIVE_SESSION] == 1


@pytest.mark.bus
def test_clear_over_the_bus_waits_for_the_memory_file(bench, tmp_path):
    mem = bench.node.diag.memory
    for _ in range(20):
        mem.report("lost:BMS", True)
    mem.changed = True
    with bench.tester() as t:
        assert [format_dtc(n) for n, _ in t.dtcs(CONFIRMED)] == ["U0111-87"]
        t.clear()
        assert t.dtcs(CONFIRMED) == []
    saved = json.loads((tmp_path / "mem.json").read_text())
    assert saved["dtcs"]["U0111-87"]["status"] == INITIAL_STATUS


isotp_frames = st.lists(st.builds(
    lambda fid, data: can.Message(arbitration_id=fid, data=data, is_extended_id=False),
    st.sampled_from([CONTRACT.diagnostics.request, CONTRACT.diagnostics.functional]),
    st.binary(min_size=0, max_size=8)), max_size=30)


@settings(max_examples=300, deadline=None)
@given(isotp_frames)
def test_malformed_isotp_frames_and_payloads_never_stop_the_control_cycle(wire):
    """Random ISO-TP frames (truncated first frames, stray consecutive and flow-control frames,
    random single-frame payloads) reach the HCU with its peers silent: every cycle completes, every
    answer is well-formed UDS, and what can-isotp drops is counted."""
    sent = []
    node = HcuNode(ListWire(wire, sent), CONTRACT, sim.Hcu(config.load_calibration(), sim.RunOptions()), 0.01)
    node.diag = DiagnosticServer(CONTRACT, SETTINGS, None, node.send_diagnostic)
    for _ in range(5):
        node.step()
    for msg in sent:
        assert msg.arbitration_id == CONTRACT.diagnostics.response and len(msg.data) == 8
    single = [bytes(m.data) for m in sent if m.data[0] >> 4 == 0]
    for frame in single:
        payload = frame[1:1 + frame[0]]
        assert payload[0] == 0x7F and len(payload) == 3 or payload[0] & 0x40, payload
    assert node.cycles_since_start == 5
    node.bus.shutdown()


def test_docs_list_every_dtc_and_did():
    text = (Path(__file__).resolve().parents[1] / "docs" / "diagnostics.md").read_text()
    for d in dtc_table(SENDERS, SETTINGS):
        row = next((line for line in text.splitlines() if line.startswith(f"| {d.name} ")), None)
        assert row is not None, f"docs/diagnostics.md has no row for {d.name}"
        assert f"`{d.monitor}`" in row and f"{int(d.debounce.fail_cycles)} / {int(d.debounce.pass_cycles)}" in row, row
    for did in dids.CODECS:
        assert f"| {did:04X} |" in text, f"docs/diagnostics.md has no row for DID {did:04X}"


def test_stray_isotp_frames_are_dropped_and_counted():
    """A consecutive frame without a first frame, a flow control while nothing is being sent and a
    first frame cut short: dropped by can-isotp, counted by name, and the cycle goes on."""
    sent = []
    rq = CONTRACT.diagnostics.request
    frames = [can.Message(arbitration_id=rq, data=bytes([0x21, 1, 2, 3, 4, 5, 6, 7]), is_extended_id=False),
              can.Message(arbitration_id=rq, data=bytes([0x30, 0, 0, 0, 0, 0, 0, 0]), is_extended_id=False),
              can.Message(arbitration_id=rq, data=bytes([0x10]), is_extended_id=False)]
    node = HcuNode(ListWire(frames, sent), CONTRACT, sim.Hcu(config.load_calibration(), sim.RunOptions()), 0.01)
    node.diag = DiagnosticServer(CONTRACT, SETTINGS, None, node.send_diagnostic)
    for _ in range(3):
        node.step()
    assert sum(node.diag.transport.errors.values()) >= 3, node.diag.transport.errors
    assert node.cycles_since_start == 3 and not sent
    assert "ISO-TP errors" in node.diag.report()
    node.bus.shutdown()
